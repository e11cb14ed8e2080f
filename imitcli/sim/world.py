"""The simulated world: a headless pybullet scene with the robot, its camera and the per-frame AEF.

The robot is driven kinematically: each control step (1 / ``camera.rate_hz`` s) integrates the
differential drive in 1/240 s substeps from the wheel speeds that :func:`imitcli.mixing.mix`
gives, then sets the base pose. That is exact and deterministic; pybullet is used for rendering
and for collision queries (closest points between the robot and walls, obstacles and objects).
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pybullet as p

from imitcli.config import CameraConfig
from imitcli.errors import SceneError
from imitcli.sim.aef import FrameErrors
from imitcli.sim.appearance import apply_condition
from imitcli.sim.build import build_scene
from imitcli.sim.camera import Camera
from imitcli.sim.lanes import LaneAreas
from imitcli.sim.robot import LENGTH, Pose, integrate, wheel_speeds, write_urdf
from imitcli.sim.scene import Condition, Scene
from imitcli.sim.scene_file import load_scene
from imitcli.sim.targets import TARGET_NAMES, scene_targets
from imitcli.sim.track import Track, wrap_angle

NEAR_OBSTACLE_M = (0.25, 1.0)  # a start "near an obstacle" is this far before its centre (the foresight's reach)


class SimWorld:
    """One scene in its own pybullet client, with the robot, camera, AEF and ground-truth targets."""

    TARGET_NAMES = TARGET_NAMES

    def __init__(
        self,
        scene: Scene | str | Path,
        camera_cfg: CameraConfig | None = None,
        condition: str = "noon",
        seed: int = 0,
        geometry: str = "tiles",
    ) -> None:
        self.scene = scene if isinstance(scene, Scene) else load_scene(scene)
        self.cfg = camera_cfg or CameraConfig()
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.dt = 1.0 / self.cfg.rate_hz
        self.cid = p.connect(p.DIRECT)
        self._tmp = tempfile.TemporaryDirectory(prefix="imitcli_sim_")
        folder = Path(self._tmp.name)
        # The camera first: the EGL plugin only draws bodies created after it was loaded.
        self.camera = Camera(self.cid, self.cfg)
        self.built = build_scene(self.cid, self.scene, folder, geometry)
        self.robot = p.loadURDF(str(write_urdf(folder, self.cfg.mount_height_m)), physicsClientId=self.cid)
        self.lanes = LaneAreas(self.scene.track)
        self.condition_name = ""
        self._condition = Condition()
        self.set_condition(condition)
        self._pose = Pose(0.0, 0.0, 0.0)
        self.t = 0.0
        self.frame_index = 0
        self.speed = 0.0
        self.reset()

    # ---------------------------------------------------------------------------- state
    @property
    def track(self) -> Track:
        """The track geometry (projection, lanes, curvature)."""
        return self.scene.track

    @property
    def pose(self) -> Pose:
        """Ground-truth pose of the robot."""
        return self._pose

    @property
    def condition(self) -> Condition:
        """The active condition."""
        return self._condition

    def start_pose(self, start: int = 0) -> Pose:
        """World pose of the scene's start pose number ``start``."""
        if not 0 <= start < len(self.scene.starts):
            raise SceneError(
                f"{self.scene.path}: starts: start pose {start} does not exist; "
                f"the scene has {len(self.scene.starts)} (scene.start=0..{len(self.scene.starts) - 1})"
            )
        st = self.scene.starts[start]
        x, y, h = self.track.point_at(st.s, -0.5 * self.track.lane_width + st.offset)
        return Pose(x, y, wrap_angle(h + math.radians(st.heading_deg)))

    def set_condition(self, name: str) -> None:
        """Switch lighting, sky and surface colours/textures to the named condition."""
        self._condition = self.scene.condition(name)
        self.condition_name = name
        apply_condition(self.cid, self.built, self.scene, self._condition)

    def set_look(self, look: Condition, name: str = "random") -> None:
        """Switch to a condition that is not one of the scene's (a random look for pretraining)."""
        self._condition = look
        self.condition_name = name
        apply_condition(self.cid, self.built, self.scene, look)

    def _place(self, pose: Pose) -> None:
        orn = p.getQuaternionFromEuler([0.0, 0.0, pose.yaw])
        p.resetBasePositionAndOrientation(self.robot, [pose.x, pose.y, 0.0], orn, physicsClientId=self.cid)
        self._pose = pose

    # ------------------------------------------------------------------------- stepping
    def reset(self, pose: Pose | None = None, start: int = 0) -> np.ndarray:
        """Put the robot at ``pose`` (or the scene's start pose ``start``) and return its frame."""
        self._place(pose if pose is not None else self.start_pose(start))
        self.t = 0.0
        self.frame_index = 0
        self.speed = 0.0
        return self.render()

    def step(self, steer: float, throttle: float, render: bool = True) -> np.ndarray | None:
        """Apply (steer, throttle) for one control step; return the new frame (None if not rendered)."""
        v_left, v_right = wheel_speeds(float(steer), float(throttle))
        self._place(integrate(self._pose, v_left, v_right, self.dt))
        self.speed = 0.5 * (v_left + v_right)
        self.t += self.dt
        self.frame_index += 1
        return self.render() if render else None

    def render(self) -> np.ndarray:
        """The camera frame of the current state, RGB uint8 (height, width, 3)."""
        return self.camera.render(self._pose, self._condition)

    # ------------------------------------------------------------------------ measures
    def collision(self) -> bool:
        """Whether the robot touches a wall, an obstacle or a roadside object."""
        for body in self.built.collidable:
            if p.getClosestPoints(self.robot, body, 0.0, physicsClientId=self.cid):
                return True
        return False

    def errors(self) -> FrameErrors:
        """The AEF components (Eq. 1) of the current state."""
        x2, x3 = self.lanes.fractions(self._pose)
        return FrameErrors(collision=1.0 if self.collision() else 0.0, other_lane=x2, offroad=x3)

    def scene_targets(self, mirrored: bool = False) -> np.ndarray:
        """Ground-truth scene quantities (see TARGET_NAMES) for pretraining perception, float32;
        ``mirrored``: those of the frame flipped left-right (:mod:`imitcli.sim.targets`)."""
        return scene_targets(self, mirrored)

    def lane_state(self) -> tuple[float, float]:
        """(lateral offset from the right-lane centre in m, heading error in rad), clipped as the first two
        targets are: what the gated mixer's envelope reads, without the cost of the obstacle targets."""
        tp = self.track.project(self._pose.x, self._pose.y)
        lateral = min(max(tp.lateral + 0.5 * self.track.lane_width, -1.0), 1.0)
        return lateral, min(max(wrap_angle(self._pose.yaw - tp.heading), -math.pi / 2), math.pi / 2)

    def view_projection(self) -> np.ndarray:
        """The camera's 4x4 projection @ view matrix for the current pose (world -> clip coordinates)."""
        view = np.asarray(self.camera.view(self._pose)).reshape(4, 4).T
        return np.asarray(self.camera.projection).reshape(4, 4).T @ view

    def random_pose(
        self,
        rng: np.random.Generator | None = None,
        lateral_sigma: float = 0.08,
        heading_sigma: float = 0.25,
        tries: int = 100,
        ahead_m: float = 0.0,
        left_lane: float = 0.0,
        near_obstacles: float = 0.0,
    ) -> Pose:
        """A collision-free pose along the track near the right-lane centre, perturbed by Gaussians.

        With probability ``left_lane`` the pose is near the left-lane centre instead (the lane an
        overtaking robot drives in); with 0 no extra number is drawn, so the poses stay as they were.
        With probability ``near_obstacles`` (and a scene with obstacles) the pose is NEAR_OBSTACLE_M
        before one of them, drawn evenly: the approach where a perturbed robot must evade; with 0,
        as with ``left_lane``, nothing extra is drawn.

        The lateral offset is kept on the road; on an open track the pose stays clear of the
        ends and, with ``ahead_m``, leaves that much road before the first wall or the end (at
        most 60% of the road, so a short road still has a span of starts; there the stop at
        the wall is the episode's end for the expert too). The robot is left where it was.
        """
        rng = rng if rng is not None else self.rng
        old = self._pose
        w = self.track.lane_width
        lo, hi = (0.0, self.track.length) if self.track.closed else (LENGTH, self.track.length - 2 * LENGTH)
        if not self.track.closed and ahead_m > 0.0:
            stop = min([wall.s for wall in self.scene.walls if wall.s > lo] + [self.track.length])
            hi = min(hi, max(lo, stop - min(ahead_m, 0.6 * (stop - lo))))
        try:
            for _ in range(tries):
                s = float(rng.uniform(lo, hi))
                if near_obstacles > 0.0 and self.scene.obstacles and rng.random() < near_obstacles:
                    s = self._before_obstacle(rng, lo, hi)
                centre = 0.5 * w if left_lane > 0.0 and rng.random() < left_lane else -0.5 * w
                lateral = float(np.clip(centre + rng.normal(0.0, lateral_sigma), -w, w))
                x, y, h = self.track.point_at(s, lateral)
                pose = Pose(x, y, wrap_angle(h + float(rng.normal(0.0, heading_sigma))))
                self._place(pose)
                if not self.collision():
                    return pose
        finally:
            self._place(old)
        raise SceneError(f"{self.scene.path}: no collision-free pose found in {tries} tries; is the road blocked?")

    def _before_obstacle(self, rng: np.random.Generator, lo: float, hi: float) -> float:
        """An arc length NEAR_OBSTACLE_M before one of the scene's obstacles (kept in [lo, hi] on an open track)."""
        ob = self.scene.obstacles[int(rng.integers(len(self.scene.obstacles)))]
        s = ob.s - float(rng.uniform(*NEAR_OBSTACLE_M))
        if self.track.closed:
            return s % self.track.length
        return float(np.clip(s, lo, hi))

    def close(self) -> None:
        """Disconnect the pybullet client and delete the temporary URDF and textures."""
        if self.cid >= 0:
            p.disconnect(physicsClientId=self.cid)
            self.cid = -1
            self._tmp.cleanup()

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
