"""A gymnasium environment around :class:`SimWorld` that other RL/IL libraries can use as it is.

Observation: the RGB camera frame (uint8, H x W x 3). Action: [steer in [-1, 1], throttle in
[0, 1]]. Ids: one per shipped scene (``imitcli/Overtake-v0`` ...), registered by
:mod:`imitcli.envs`; ``scene=`` takes any scene name or file.

**``info`` describes the frame the action was taken on**, exactly as imitcli records its rollouts
(the state BEFORE the step): ``info['x1']``, ``['x2']``, ``['x3']`` (collision, other lane, off
road; Eq. 1), ``['aef']`` (their sum), ``['expert_action']`` (the autopilot's label of that
frame), ``['pose']`` and ``['frame']`` (its index k, from 0). The mean of ``info['aef']`` over the f
steps of an episode is therefore imitcli's AEF of that episode. The reward is minus x1 + x2 + x3
of the state the step *reached* (the consequence of the action). ``reset``'s info has the pose,
frame and expert label of the first frame; its errors come with the first step.

Episodes run ``max_frames`` steps (f) and are then truncated; like imitcli's rollouts they drive on
through collisions unless ``terminate_on_collision=True``. The autopilot is a callable expert:
``env.unwrapped.expert_action()`` labels the current state (``AsyncVectorEnv.call('expert_action')``
from worker processes).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from imitcli.config import CameraConfig, ExpertConfig, compose, validate
from imitcli.errors import ConfigError
from imitcli.sim.aef import FrameErrors
from imitcli.sim.autopilot import Autopilot
from imitcli.sim.robot import TOP_SPEED, Pose
from imitcli.sim.scene import Scene
from imitcli.sim.scene_file import load_scene
from imitcli.sim.world import SimWorld

DEFAULT_START_SIGMA = (0.08, 10.0)  # dagger.start_lateral_m, dagger.start_heading_deg


def camera_config(camera: CameraConfig | Mapping[str, Any] | str | None) -> CameraConfig:
    """A camera from a config, a mapping of its fields, or a preset name of conf/camera (``small``)."""
    if camera is None or isinstance(camera, CameraConfig):
        return camera or CameraConfig()
    if isinstance(camera, str):
        return compose("drive", [f"camera={camera}"]).camera
    try:
        return validate(dict(camera), CameraConfig)
    except ConfigError as exc:
        raise ConfigError(f"camera: {exc}") from None


def expert_config(expert: ExpertConfig | Mapping[str, Any] | None) -> ExpertConfig:
    """The autopilot's settings from a config or a mapping of its fields."""
    if expert is None or isinstance(expert, ExpertConfig):
        return expert or ExpertConfig()
    try:
        return validate(dict(expert), ExpertConfig)
    except ConfigError as exc:
        raise ConfigError(f"expert: {exc}") from None


def _pose(value: Pose | Sequence[float]) -> Pose:
    if isinstance(value, Pose):
        return value
    x, y, yaw = (float(v) for v in np.asarray(value, dtype=np.float64).reshape(3))
    return Pose(x, y, yaw)


def _sigma(value: float | Sequence[float] | Mapping[str, float]) -> tuple[float, float]:
    """(lateral m, heading deg) from a pair or a mapping with ``lateral_m`` / ``heading_deg``."""
    if isinstance(value, Mapping):
        pair = (value.get("lateral_m", DEFAULT_START_SIGMA[0]), value.get("heading_deg", DEFAULT_START_SIGMA[1]))
    else:
        pair = tuple(np.asarray(value, dtype=np.float64).reshape(-1))  # type: ignore[assignment]
    if len(pair) != 2 or not all(math.isfinite(v) and v >= 0 for v in pair):
        raise ValueError(f"start_sigma={value!r}: give (lateral_m, heading_deg), both >= 0")
    return float(pair[0]), float(pair[1])


class ImitEnv(gym.Env):
    """Drive a scene from camera frames; ``info`` is imitcli's per-frame record of the frame acted on."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        scene: Scene | str | Path = "lane_keep",
        camera: CameraConfig | Mapping[str, Any] | str | None = None,
        expert: ExpertConfig | Mapping[str, Any] | None = None,
        condition: str | None = None,
        start: int = 0,
        max_frames: int = 300,
        start_sigma: float | Sequence[float] | Mapping[str, float] | None = None,
        terminate_on_collision: bool = False,
        render_mode: str | None = None,
    ) -> None:
        """Args:
        scene: a shipped scene name, a scene file, or a loaded Scene.
        camera: a CameraConfig, a mapping of its fields ({"width": 64, "height": 64}) or a preset (``small``).
        expert: the autopilot's ExpertConfig or a mapping of its fields.
        condition: a named condition of the scene (None: its first, ``noon`` in the shipped scenes).
        start: the scene's start pose an episode begins at (``reset(options={"start": k})``).
        max_frames: f, steps before the episode is truncated (dagger.frames defaults to 300).
        start_sigma: if set, episodes begin at a random pose along the track perturbed by (lateral m,
            heading deg), drawn from the env's seeded generator, as imitcli's DAgger rollouts do.
        terminate_on_collision: end the episode at the first collision; imitcli's rollouts do not.
        render_mode: ``rgb_array`` or None.
        """
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode={render_mode!r}: pick None or one of {self.metadata['render_modes']}")
        cam = camera_config(camera)
        scene = scene if isinstance(scene, Scene) else load_scene(scene)
        condition = condition if condition is not None else scene.condition_names[0]
        scene.condition(condition)  # an unknown condition fails before pybullet starts
        self.world = SimWorld(scene, cam, condition=condition, seed=0)
        self.autopilot = Autopilot(expert_config(expert))
        self.start = start
        self.world.start_pose(start)  # a start the scene lacks fails here, not at the first reset
        self.max_frames = int(max_frames)
        self.start_sigma = None if start_sigma is None else _sigma(start_sigma)
        self.terminate_on_collision = terminate_on_collision
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": cam.rate_hz}
        self.observation_space = spaces.Box(0, 255, shape=(cam.height, cam.width, 3), dtype=np.uint8)
        self.action_space = spaces.Box(
            low=np.array([-1.0, 0.0], dtype=np.float32), high=np.array([1.0, 1.0], dtype=np.float32)
        )
        self._frame = np.zeros((cam.height, cam.width, 3), dtype=np.uint8)
        self._errors = FrameErrors(0.0, 0.0, 0.0)

    # ------------------------------------------------------------------------ the expert
    def expert_action(self) -> np.ndarray:
        """The autopilot's [steer, throttle] for the current state (the last observation returned).

        float64, the autopilot's exact command (rounding it to the action space's float32 would move
        the robot by ~1e-8 and its AEF by ~1e-9 from imitcli's own drives)."""
        return np.asarray(self.autopilot.act(self.world), dtype=np.float64)

    # ---------------------------------------------------------------------- the episode
    def _start_pose(self, options: Mapping[str, Any]) -> Pose:
        if options.get("pose") is not None:
            return _pose(options["pose"])
        sigma = options.get("start_sigma", self.start_sigma)
        if sigma is None:
            return self.world.start_pose(int(options.get("start", self.start)))
        lateral, heading_deg = _sigma(sigma)
        # Leave the road the expert covers in f frames ahead on an open track (learn.parts.expert_distance).
        ahead = self.max_frames / self.world.cfg.rate_hz * TOP_SPEED * self.autopilot.cfg.cruise_throttle
        return self.world.random_pose(self.np_random, lateral, math.radians(heading_deg), ahead_m=ahead)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode; ``options``: ``pose`` ((x, y, yaw) or a Pose), ``start`` (a scene start
        index), ``start_sigma`` ((lateral m, heading deg): a random pose along the track, as DAgger's
        rollouts draw them), ``condition`` (switch the look). ``pose`` wins over the others."""
        super().reset(seed=seed)
        options = dict(options or {})
        if options.get("condition") is not None:
            self.world.set_condition(str(options["condition"]))
        self._frame = self.world.reset(pose=self._start_pose(options))
        self._errors = self.world.errors()
        return self._frame, self._state_info(self.expert_action())

    def _state_info(self, expert_action: np.ndarray) -> dict[str, Any]:
        pose = self.world.pose
        return {
            "frame": self.world.frame_index,
            "pose": np.asarray([pose.x, pose.y, pose.yaw], dtype=np.float64),
            "expert_action": expert_action,
        }

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Apply [steer, throttle] for one control step; ``info`` describes the frame it was taken on."""
        steer, throttle = (float(v) for v in np.asarray(action, dtype=np.float64).reshape(2))
        err = self._errors
        info = self._state_info(self.expert_action())
        info.update(x1=err.collision, x2=err.other_lane, x3=err.offroad, aef=err.total)
        frame = self.world.step(steer, throttle, render=True)
        assert frame is not None
        self._frame = frame
        self._errors = self.world.errors()  # the reached state: this step's reward, the next step's info
        terminated = self.terminate_on_collision and self._errors.collision > 0.0
        truncated = self.world.frame_index >= self.max_frames
        return frame, -float(self._errors.total), bool(terminated), bool(truncated), info

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """The current camera frame (``render_mode='rgb_array'``)."""
        return self._frame.copy() if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        """Release the pybullet client."""
        self.world.close()
