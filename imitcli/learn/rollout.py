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
from imitcli.memory import memory_stride, with_memory
from imitcli.sim import FrameErrors, Pose
from imitcli.stopping import raise_if_lost


class World(Protocol):
    """What an episode drives: the simulator (``SimWorld``) or the robot (``deploy.robot_world``).

    ``errors`` and ``lane_state`` are ground truth in the simulator; a robot has none and
    reports zeros (its AEF is Eq. 2, from the steering alone).
    """

    @property
    def pose(self) -> Pose: ...

    def reset(self, pose: Pose | None = None) -> np.ndarray: ...
    def step(self, steer: float, throttle: float, render: bool = True) -> np.ndarray | None: ...
    def errors(self) -> FrameErrors: ...
    def lane_state(self) -> tuple[float, float]: ...


class ExpertLike(Protocol):
    """The Expert interface: any state -> (steer, throttle)."""

    def act(self, world: Any) -> Action: ...


class Learner(Protocol):
    """The agent as a rollout sees it: a frozen feature map and the heads on top.

    A learner may also have the batch forms ``hypervectors(frames) -> (N, D)`` and
    ``act_hypervectors(X) -> (steer (N,), throttle (N,))``; :func:`batch_act` uses them where it can.
    With ``memory`` k > 0 the heads' input of a frame is its hypervector and the k before it in the
    episode (:func:`imitcli.memory.with_memory`), which the episode keeps; then every frame's hypervector is
    computed as it comes, none deferred. A learner without ``memory`` has none (k = 0).
    """

    @property
    def memory(self) -> int: ...

    def hypervector(self, frame: np.ndarray) -> np.ndarray: ...
    def act_hypervector(self, h: np.ndarray) -> Action: ...


DEFER_BATCH = 32  # frames per CNN call for the agent's actions of expert-driven frames


def batch_act(learner: Learner, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hypervectors (N, D) float32 and actions (N, 2) of ``frames``, DEFER_BATCH frames per CNN call
    (a learner without memory: with memory no frame is deferred)."""
    if not len(frames):
        return np.zeros((0, 0), np.float32), np.zeros((0, 2))
    batched = hasattr(learner, "hypervectors") and hasattr(learner, "act_hypervectors")
    H, A = [], []
    for start in range(0, len(frames), DEFER_BATCH):
        chunk = frames[start : start + DEFER_BATCH]
        if batched:
            h = np.asarray(learner.hypervectors(chunk), np.float32)  # type: ignore[attr-defined]
            steer, throttle = learner.act_hypervectors(h)  # type: ignore[attr-defined]
            a = np.stack([np.asarray(steer, np.float64), np.asarray(throttle, np.float64)], axis=1)
        else:
            h = np.stack([learner.hypervector(f) for f in chunk]).astype(np.float32)
            a = np.array([learner.act_hypervector(x) for x in h], np.float64)
        H.append(h)
        A.append(a)
    return np.concatenate(H), np.concatenate(A)


def merge_hypervectors(n: int, deferred: np.ndarray, driven: list[np.ndarray], H_deferred: np.ndarray) -> np.ndarray:
    """The (n, D) hypervectors of an episode: ``driven`` (the agent-driven frames, in order) and the deferred rows."""
    dims = [h.shape[0] for h in driven[:1]] or [H_deferred.shape[1] if H_deferred.size else 0]
    out = np.zeros((n, dims[0]), np.float32)
    mask = np.ones(n, dtype=bool)
    mask[deferred] = False
    if driven:
        out[mask] = np.stack(driven)
    if len(deferred):
        out[deferred] = H_deferred
    return out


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

    ``frame`` is the camera frame of the current state. :meth:`needs_agent` says whether the mix of
    that frame needs the agent's action (not when the expert alone drives it: beta = 1, ``sample``'s
    coin chose the expert, ``gated``'s expert has control). :meth:`advance` takes the agent's
    hypervector and action for that frame, or :meth:`advance_deferred` leaves them for later (the
    frame is kept, and :meth:`fill` writes the actions a batched CNN call computed); either has the
    expert label the state, mixes, records the row (labels, actions, AEF components, pose) and steps
    the world, which renders the next frame. ``end_early`` (a person's button on the robot) ends the
    episode after at least one frame. ``render=False``: no frame after the first is rendered, for
    the expert's own episodes, where nothing looks at them (the expert reads the world's state).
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
        render: bool = True,
    ) -> None:
        self.t0 = time.perf_counter()
        self.world, self.expert, self.mixer = world, expert, mixer
        if condition is not None:
            world.set_condition(condition)  # type: ignore[attr-defined]
        self.frames, self.constant_throttle, self.keep_frames = frames, constant_throttle, keep_frames
        self.end_early = end_early
        self.render = render or keep_frames
        self.frame = world.reset(pose=start_pose)
        self.j = 0
        self.dim = 0
        self.hyper: list[np.ndarray] = []
        self.rows = np.zeros((frames, 12), dtype=np.float64)
        self.control = np.zeros(frames, dtype=bool)
        self.kept: list[np.ndarray] = []
        self.deferred: list[int] = []  # frames whose agent action comes later (expert-driven)
        self.deferred_frames: list[np.ndarray] = []
        self._decided = -1  # the frame whose mix the mixer has decided
        self._expert_drives = False

    @property
    def done(self) -> bool:
        """Whether all ``frames`` frames are recorded (or the episode was ended early)."""
        if self.j >= self.frames:
            return True
        return self.j > 0 and self.end_early is not None and self.end_early()

    def needs_agent(self) -> bool:
        """Whether frame j's executed action needs the agent's (decides the frame's mix, once)."""
        if self._decided != self.j:
            lateral, heading = self.world.lane_state()
            self._expert_drives = self.mixer.decide(lateral, heading)
            self._decided = self.j
        return not self._expert_drives

    def advance_deferred(self) -> None:
        """Record an expert-driven frame j whose agent action :meth:`fill` writes later, then step."""
        assert not self.needs_agent(), "the agent drives this frame; its action is needed now"
        self.deferred.append(self.j)
        self.deferred_frames.append(self.frame)
        self.advance(None, (0.0, 0.0))

    def pending(self) -> tuple[np.ndarray, np.ndarray]:
        """The deferred frames' indices and frames ``(k, H, W, 3)``."""
        frames = np.stack(self.deferred_frames) if self.deferred_frames else np.zeros((0, 0, 0, 3), np.uint8)
        return np.asarray(self.deferred, dtype=np.int64), frames

    def fill(self, actions: np.ndarray) -> None:
        """Write the agent's actions ``(k, 2)`` of the deferred frames (in :meth:`pending`'s order)."""
        if len(self.deferred):
            self.rows[np.asarray(self.deferred), 2:4] = actions
        self.deferred_frames = []

    def advance(self, h: np.ndarray | None, agent_action: Action) -> None:
        """Record frame j with the agent's hypervector ``h`` (None: no agent) and action, then step."""
        world, j = self.world, self.j
        expert_drives = not self.needs_agent()
        expert_action = self.expert.act(world)
        if h is not None:
            self.hyper.append(h)
            self.dim = h.shape[0]
        executed, in_control = self.mixer.mix(expert_action, agent_action, expert_drives)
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
        next_frame = world.step(executed[0], executed[1], render=self.render and not last)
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


EPISODE_META = "episode"  # the per-frame column of a joined block: which of its episodes a row was driven in
SCENE_META = "scene"  # the per-frame column of a run over several scenes: the index of the scene a row was driven in


def join(rollouts: list[Rollout], meta: dict[str, np.ndarray] | None = None) -> Rollout:
    """One block of D from several episodes, in order, each row tagged with its episode's index
    (``EPISODE_META``, so the heads' memory never reaches across two); ``meta``: more per-frame columns.
    A single episode is returned as it is, with ``meta`` added."""
    extra = dict(meta or {})
    if len(rollouts) == 1:
        r = rollouts[0]
        r.meta = {**r.meta, **extra}
        return r
    cat = lambda key: np.concatenate([getattr(r, key) for r in rollouts])  # noqa: E731
    episode = np.concatenate([np.full(r.n, k, dtype=np.int16) for k, r in enumerate(rollouts)])
    return Rollout(
        hypervectors=cat("hypervectors"),
        expert=cat("expert"),
        agent=cat("agent"),
        executed=cat("executed"),
        errors=cat("errors"),
        poses=cat("poses"),
        expert_in_control=cat("expert_in_control"),
        seconds=sum(r.seconds for r in rollouts),
        takeovers=sum(r.takeovers for r in rollouts),
        meta={EPISODE_META: episode, **extra},
        progress=float(np.mean([r.progress for r in rollouts])),
        condition=";".join(r.condition for r in rollouts),
    )


def episodes_of(block: Rollout) -> list[slice]:
    """The rows of each episode in a block of D (the whole block when it holds one)."""
    tags = block.meta.get(EPISODE_META)
    if tags is None or len(tags) == 0:
        return [slice(0, block.n)]
    cuts = [0, *(np.flatnonzero(np.diff(tags)) + 1).tolist(), len(tags)]
    return [slice(a, b) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]


def progress(world: World, poses: np.ndarray, complete: bool) -> float:
    """Metres along the centreline from the first recorded pose to where the world stands now.

    Summed over consecutive frames with the closed track's wrap undone, so laps add up and
    driving backwards counts against. ``complete``: the episode ran all its frames, so the world
    stands after its last step. nan for a world without a track (a robot).
    """
    track = getattr(world, "track", None)
    if track is None or len(poses) == 0:
        return float("nan")
    from imitcli.sim.track import track_progress  # shapely: a world with a track is the simulator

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
    args = (mixer, frames, start_pose, constant_throttle, keep_frames, end_early, condition)
    episode = Episode(world, expert, *args, render=learner is not None)  # the expert's own: no frames
    while not episode.done:
        raise_if_lost()  # a Ctrl-C whose KeyboardInterrupt Python swallowed (imitcli.stopping)
        if learner is None:
            episode.advance(None, (0.0, 0.0))
        elif getattr(learner, "memory", 0) or episode.needs_agent():
            h, m, stride = learner.hypervector(episode.frame), getattr(learner, "memory", 0), memory_stride(learner)
            episode.advance(h, learner.act_hypervector(with_memory(h, episode.hyper, m, stride)))
        else:
            episode.advance_deferred()
    if learner is None:
        return episode.result()
    return complete(episode, learner, episode.hyper)


def complete(episode: Episode, learner: Learner, driven: list[np.ndarray]) -> Rollout:
    """The rollout of a finished ``episode``: the deferred frames' hypervectors and actions computed in batches.

    ``driven`` holds the hypervectors of the agent-driven frames, in order.
    """
    deferred, frames = episode.pending()
    H, actions = batch_act(learner, frames)
    episode.fill(actions)
    result = episode.result()
    result.hypervectors = merge_hypervectors(result.n, deferred, driven, H)
    return result
