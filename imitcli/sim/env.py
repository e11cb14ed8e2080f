"""A gymnasium environment around :class:`SimWorld`, for use with standard RL/IL tooling.

Observation: the RGB camera frame (uint8, H x W x 3). Action: [steer in [-1, 1], throttle in
[0, 1]]. Reward: minus the frame's AEF terms (x1 + x2 + x3). The episode ends (terminated) on a
collision and is truncated after ``max_frames``. ``info`` carries the AEF components, the
autopilot's action for the state and the ground-truth pose.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from imitcli.config import CameraConfig, ExpertConfig
from imitcli.sim.autopilot import Autopilot
from imitcli.sim.scene import Scene
from imitcli.sim.world import SimWorld


class ImitEnv(gym.Env):
    """Drive a scene from camera frames; the autopilot's label is in ``info['expert_action']``."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        scene: Scene | str | Path = "lane_keep",
        camera_cfg: CameraConfig | None = None,
        expert_cfg: ExpertConfig | None = None,
        condition: str = "noon",
        start: int = 0,
        max_frames: int = 500,
        random_start: bool = False,
        render_mode: str | None = None,
    ) -> None:
        self.world = SimWorld(scene, camera_cfg, condition=condition, seed=0)
        self.expert = Autopilot(expert_cfg)
        self.start = start
        self.max_frames = max_frames
        self.random_start = random_start
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": self.world.cfg.rate_hz}
        h, w = self.world.cfg.height, self.world.cfg.width
        self.observation_space = spaces.Box(0, 255, shape=(h, w, 3), dtype=np.uint8)
        self.action_space = spaces.Box(
            low=np.array([-1.0, 0.0], dtype=np.float32), high=np.array([1.0, 1.0], dtype=np.float32)
        )
        self._frame = np.zeros((h, w, 3), dtype=np.uint8)

    def _info(self) -> dict[str, Any]:
        err = self.world.errors()
        pose = self.world.pose
        return {
            "collision": err.collision,
            "other_lane": err.other_lane,
            "offroad": err.offroad,
            "aef": err.total,
            "expert_action": np.asarray(self.expert.act(self.world), dtype=np.float32),
            "pose": np.asarray([pose.x, pose.y, pose.yaw], dtype=np.float64),
            "frame": self.world.frame_index,
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode at the scene's start pose (``options['start']``) or, with
        ``random_start``, at a random perturbed pose drawn from the env's seeded generator."""
        super().reset(seed=seed)
        options = options or {}
        if options.get("random_start", self.random_start):
            self._frame = self.world.reset(pose=self.world.random_pose(self.np_random))
        else:
            self._frame = self.world.reset(start=int(options.get("start", self.start)))
        return self._frame, self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Apply [steer, throttle] for one control step."""
        steer, throttle = (float(v) for v in np.asarray(action, dtype=np.float64).reshape(2))
        frame = self.world.step(steer, throttle, render=True)
        assert frame is not None
        self._frame = frame
        info = self._info()
        terminated = info["collision"] > 0.0
        truncated = self.world.frame_index >= self.max_frames
        return frame, -float(info["aef"]), bool(terminated), bool(truncated), info

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """The current camera frame (``render_mode='rgb_array'``)."""
        return self._frame.copy() if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        """Release the pybullet client."""
        self.world.close()
