"""Closed-loop episodes in the simulator: one frame -> hypervector -> actions -> mix -> step.

A rollout records, for every visited frame, the hypervector, the expert's label, the agent's
action, the executed command and the AEF components (Eq. 1) of the state the frame shows.
Training rollouts, evaluation episodes and the expert's floor all go through :func:`rollout`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from imitcli.learn.mixed_policy import Action, Mixer
from imitcli.sim import FrameErrors, Pose
from imitcli.sim.track import track_progress


class World(Protocol):
    """What an episode drives: the simulator (``SimWorld``) or the robot (``deploy.robot_world``).

    ``errors`` and ``scene_targets`` are ground truth in the simulator; a robot has none and
    reports zeros (its AEF is Eq. 2, from the steering alone).
    """

    @property
    def pose(self) -> Pose: ...

    def reset(self, pose: Pose | None = None) -> np.ndarray: ...
    def step(self, steer: float, throttle: float, render: bool = True) -> np.ndarray | None: ...
    def errors(self) -> FrameErrors: ...
    def scene_targets(self) -> np.ndarray: ...


class ExpertLike(Protocol):
    """The Expert interface: any state -> (steer, throttle)."""

    def act(self, world: Any) -> Action: ...


class Learner(Protocol):
    """The agent as a rollout sees it: a frozen feature map and the heads on top."""

    def hypervector(self, frame: np.ndarray) -> np.ndarray: ...
    def act_hypervector(self, h: np.ndarray) -> Action: ...


@dataclass
class Rollout:
    """Everything one episode recorded, one row per frame."""

    hypervectors: np.ndarray  # (f, D) float32; empty (f, 0) when no agent was asked
    expert: np.ndarray  # (f, 2) the expert's (steer, throttle) label of each visited state
    agent: np.ndarray  # (f, 2) the agent's action (zeros when no agent)
    executed: np.ndarray  # (f, 2) the command that was sent
    errors: np.ndarray  # (f, 3) x1 collision, x2 other lane, x3 off road
    poses: np.ndarray  # (f, 3) x, y, yaw
    expert_in_control: np.ndarray  # (f,) bool
    seconds: float
    takeovers: int = 0
    frames: np.ndarray | None = None  # (f, H, W, 3) uint8 when kept
    meta: dict[str, np.ndarray] = field(default_factory=dict)  # extra per-frame columns (on-robot log)
    progress: float = float("nan")  # metres driven along the centreline (nan without a track: a robot)
    condition: str = ""  # the look the episode was rendered in ("" where a world has none: a robot)

    @property
    def n(self) -> int:
        """Number of frames."""
        return int(self.expert.shape[0])

    def aef(self) -> float:
        """Eq. 1: mean over frames of x1 + x2 + x3."""
        return float(self.errors.sum(axis=1).mean()) if self.n else 0.0

    def aef_components(self) -> np.ndarray:
        """Mean of x1, x2, x3 separately."""
        return self.errors.mean(axis=0) if self.n else np.zeros(3)

    def aef_steer(self) -> float:
        """Eq. 2: mean |steer_agent - steer_expert| over the visited states."""
        return float(np.abs(self.agent[:, 0] - self.expert[:, 0]).mean()) if self.n else 0.0

    def fps(self) -> float:
        """Frames per second of wall time."""
        return self.n / self.seconds if self.seconds > 0 else 0.0


class Episode:
    """One closed-loop episode advanced a frame at a time; :func:`rollout` and lock-step runs share it.

    ``frame`` is the camera frame of the current state. :meth:`advance` takes the agent's
    hypervector and action for that frame, has the expert label the state, mixes, records the row
    (labels, actions, AEF components, pose) and steps the world, which renders the next frame.
    ``end_early`` (a person's button on the robot) ends the episode after at least one frame.
    """

    def __init__(
        self,
        world: World,
        expert: ExpertLike,
        mixer: Mixer,
        frames: int,
        start_pose: Pose | None,
        constant_throttle: float | None = None,
        keep_frames: bool = False,
        end_early: Callable[[], bool] | None = None,
        condition: str | None = None,
    ) -> None:
        self.t0 = time.perf_counter()
        self.world, self.expert, self.mixer = world, expert, mixer
        if condition is not None:
            world.set_condition(condition)  # type: ignore[attr-defined]
        self.frames, self.constant_throttle, self.keep_frames = frames, constant_throttle, keep_frames
        self.end_early = end_early
        self.frame = world.reset(pose=start_pose)
        self.j = 0
        self.dim = 0
        self.hyper: list[np.ndarray] = []
        self.rows = np.zeros((frames, 12), dtype=np.float64)
        self.control = np.zeros(frames, dtype=bool)
        self.kept: list[np.ndarray] = []

    @property
    def done(self) -> bool:
        """Whether all ``frames`` frames are recorded (or the episode was ended early)."""
        if self.j >= self.frames:
            return True
        return self.j > 0 and self.end_early is not None and self.end_early()

    def advance(self, h: np.ndarray | None, agent_action: Action) -> None:
        """Record frame j with the agent's hypervector ``h`` (None: no agent) and action, then step."""
        world, j = self.world, self.j
        expert_action = self.expert.act(world)
        if h is not None:
            self.hyper.append(h)
            self.dim = h.shape[0]
        targets = world.scene_targets()
        executed, in_control = self.mixer(expert_action, agent_action, float(targets[0]), float(targets[1]))
        if self.constant_throttle is not None:
            executed = (executed[0], self.constant_throttle)
        pose, errors = world.pose, world.errors()
        self.rows[j] = (
            *expert_action,
            *agent_action,
            *executed,
            errors.collision,
            errors.other_lane,
            errors.offroad,
            pose.x,
            pose.y,
            pose.yaw,
        )
        self.control[j] = in_control
        if self.keep_frames:
            self.kept.append(self.frame)
        last = j == self.frames - 1
        next_frame = world.step(executed[0], executed[1], render=not last)
        if next_frame is not None:
            self.frame = next_frame
        self.j += 1

    def result(self) -> Rollout:
        """The recorded episode (its wall time runs from construction to now)."""
        frames = self.j  # fewer than self.frames when ended early
        rows, hyper = self.rows[:frames], self.hyper
        return Rollout(
            hypervectors=np.stack(hyper).astype(np.float32) if hyper else np.zeros((frames, self.dim), np.float32),
            expert=rows[:, 0:2].copy(),
            agent=rows[:, 2:4].copy(),
            executed=rows[:, 4:6].copy(),
            errors=rows[:, 6:9].copy(),
            poses=rows[:, 9:12].copy(),
            expert_in_control=self.control[:frames],
            seconds=time.perf_counter() - self.t0,
            takeovers=self.mixer.takeovers,
            frames=np.stack(self.kept) if self.kept else None,
            progress=progress(self.world, rows[:, 9:12], frames == self.frames),
            condition=str(getattr(self.world, "condition_name", "")),
        )


def progress(world: World, poses: np.ndarray, complete: bool) -> float:
    """Metres along the centreline from the first recorded pose to where the world stands now.

    Summed over consecutive frames with the closed track's wrap undone, so laps add up and
    driving backwards counts against. ``complete``: the episode ran all its frames, so the world
    stands after its last step. nan for a world without a track (a robot).
    """
    track = getattr(world, "track", None)
    if track is None or len(poses) == 0:
        return float("nan")
    points = [*(tuple(p[:2]) for p in poses)]
    if complete:
        here = world.pose
        points.append((here.x, here.y))
    return track_progress(track, np.asarray(points))


def rollout(
    world: World,
    expert: ExpertLike,
    learner: Learner | None,
    mixer: Mixer,
    frames: int,
    start_pose: Pose | None,
    constant_throttle: float | None = None,
    keep_frames: bool = False,
    end_early: Callable[[], bool] | None = None,
    condition: str | None = None,
) -> Rollout:
    """Drive ``frames`` control steps from ``start_pose`` with the mixed policy.

    Args:
        world: the simulator, reset here to ``start_pose``.
        expert: labels every visited state.
        learner: the agent; ``None`` for an expert-only episode (no CNN runs).
        mixer: pi_mix of this iteration (beta and the mixing mode).
        frames: f, the number of frames.
        start_pose: where the episode starts.
        constant_throttle: if set, the executed throttle is this constant (the paper's simulation
            held speed constant); otherwise it comes from the mix of the safety heads.
        keep_frames: keep the RGB frames in the result.
        end_early: polled before each frame after the first; True ends the episode there.
        condition: the named condition to drive in (None: the world's current one).
    """
    episode = Episode(world, expert, mixer, frames, start_pose, constant_throttle, keep_frames, end_early, condition)
    while not episode.done:
        if learner is not None:
            h = learner.hypervector(episode.frame)
            episode.advance(h, learner.act_hypervector(h))
        else:
            episode.advance(None, (0.0, 0.0))
    return episode.result()
