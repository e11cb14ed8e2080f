"""Scene-state targets: what a camera frame shows of the road and of what stands on it.

Pretraining (:mod:`imitcli.perception.transfer`) teaches the perception to read these from a
single frame, so each obstacle target counts only an obstacle the camera can see: one beyond a
bend or beside the robot is not in the picture, and a target that says it is there would teach
the network to guess the track instead of looking. Distances are "free road": from the robot's
front edge to the near face of the thing, along the centreline (:mod:`imitcli.sim.ahead`).

``mirrored`` targets are those of the left-right mirror image of a state (what a frame flipped
about its vertical axis shows; the camera sits on the robot's axis and its view is symmetric):
lateral quantities, heading, curvature and sides are negated, distances and times are the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import pybullet as p

from imitcli.sim.ahead import Ahead, obstacles_near, wall_gap
from imitcli.sim.robot import LENGTH, WIDTH, Pose
from imitcli.sim.scene import Obstacle, Scene
from imitcli.sim.track import wrap_angle

TARGET_NAMES = (
    "lateral_offset",  # m from the right-lane centre, positive left, clipped to [-1, 1]
    "heading_error",  # rad, robot yaw minus track heading, clipped to [-pi/2, pi/2]
    "curvature_ahead",  # 1/m, mean centreline curvature over the next 0.5 m, clipped to [-3, 3]
    "obstacle_distance",  # m of free road to the nearest visible obstacle in the robot's path, clipped to [0, 2.5]
    "obstacle_gap",  # m of lateral room between the robot and the nearest visible obstacle ahead, [-0.3, 0.5]
    "obstacle_side",  # its centre's offset left of the robot's centre line / 0.3 m, in [-1, 1]; 0 none in view
    "time_to_collision",  # s until the footprint, straight on at 0.3 m/s, touches anything solid, [0, 4]
    "wall_distance",  # m of free road to the next wall ahead, clipped to [0, 3]
)
OBSTACLE_RANGE_M = 2.5  # obstacles farther along the road than this count as "none ahead"
GAP_RANGE_M = (-0.3, 0.5)  # obstacle_gap's clip; "none ahead" reads as the top of it
SIDE_SCALE_M = 0.3  # obstacle_side's unit: a lane and a half of offset reads as fully to one side
PATH_MARGIN_M = 0.02  # an obstacle this close beside the footprint's line still counts as in the path
TTC_SPEED = 0.3  # m/s: the default autopilot's cruise (0.6 throttle x 0.5 m/s top speed)
TTC_MAX_S = 4.0
WALL_RANGE_M = 3.0
MIN_VISIBLE_PX = 6.0  # an obstacle covering fewer pixels of a 128 x 128 frame is not "in view"
RAYS = 7  # rays across the footprint's width for time_to_collision (2.7 cm apart: every obstacle is wider)
RAY_HEIGHT_M = 0.03  # below the lowest obstacle's top, above the road


class TargetWorld(Protocol):
    """What the targets read from a world: its state, its camera and its pybullet client."""

    scene: Scene
    cid: int
    robot: int

    @property
    def pose(self) -> Pose: ...

    def view_projection(self) -> np.ndarray: ...

    def collision(self) -> bool: ...


@dataclass(frozen=True)
class Seen:
    """An obstacle ahead that the camera shows, relative to the robot."""

    ahead: Ahead
    lateral: float  # its centre's lateral offset from the robot's centre (m, positive left)


def scene_targets(world: TargetWorld, mirrored: bool = False) -> np.ndarray:
    """The TARGET_NAMES quantities of the world's current state, float32 (see the module docstring)."""
    scene, pose = world.scene, world.pose
    track = scene.track
    tp = track.project(pose.x, pose.y)
    sign = -1.0 if mirrored else 1.0
    lateral = sign * tp.lateral + 0.5 * track.lane_width
    heading = sign * wrap_angle(pose.yaw - tp.heading)
    curv = track.mean_curvature(tp.s, tp.s + 0.5) if track.closed or tp.s < track.length else 0.0
    seen = visible_obstacles(world, tp.s, tp.lateral)
    distance, gap, side = OBSTACLE_RANGE_M, GAP_RANGE_M[1], 0.0
    if seen:
        nearest = seen[0]
        gap = abs(nearest.lateral) - 0.5 * (WIDTH + nearest.ahead.obstacle.width)
        side = sign * float(np.clip(nearest.lateral / SIDE_SCALE_M, -1.0, 1.0))
        in_path = [v for v in seen if abs(v.lateral) < 0.5 * (WIDTH + v.ahead.obstacle.width) + PATH_MARGIN_M]
        if in_path:
            distance = max(in_path[0].ahead.gap, 0.0)
    values = [
        np.clip(lateral, -1.0, 1.0),
        np.clip(heading, -math.pi / 2, math.pi / 2),
        np.clip(sign * curv, -3.0, 3.0),
        np.clip(distance, 0.0, OBSTACLE_RANGE_M),
        np.clip(gap, *GAP_RANGE_M),
        side,
        np.clip(time_to_collision(world), 0.0, TTC_MAX_S),
        np.clip(min(wall_gap(scene, tp.s), WALL_RANGE_M), 0.0, WALL_RANGE_M),
    ]
    return np.asarray(values, dtype=np.float32)


def visible_obstacles(world: TargetWorld, s: float, robot_lateral: float) -> list[Seen]:
    """The obstacles not yet passed within OBSTACLE_RANGE_M that the camera shows, nearest first."""
    scene = world.scene
    near = [a for a in obstacles_near(scene, s) if a.behind < 0.0 and a.gap < OBSTACLE_RANGE_M]
    if not near:
        return []
    clip = world.view_projection()
    out = [
        Seen(a, a.obstacle.lateral(scene.track.lane_width) - robot_lateral)
        for a in near
        if pixels_covered(clip, corners(scene, a.obstacle)) >= MIN_VISIBLE_PX
    ]
    return sorted(out, key=lambda v: v.ahead.gap)


def corners(scene: Scene, ob: Obstacle) -> np.ndarray:
    """The eight corners of an obstacle's bounding box in world coordinates, homogeneous ``(8, 4)``."""
    x, y, heading = scene.track.point_at(ob.s, ob.lateral(scene.track.lane_width))
    c, s = math.cos(heading), math.sin(heading)
    out = []
    for dl in (-0.5, 0.5):
        for dw in (-0.5, 0.5):
            for z in (0.0, ob.height):
                a, b = dl * ob.length, dw * ob.width
                out.append((x + a * c - b * s, y + a * s + b * c, z, 1.0))
    return np.asarray(out)


def pixels_covered(clip: np.ndarray, points: np.ndarray, size: int = 128) -> float:
    """Pixels of a ``size`` x ``size`` frame that the screen box of ``points`` covers (0 if all behind the camera).

    ``clip`` is the 4x4 projection @ view matrix; the box of the points in front of the camera is a
    slight overestimate for an object the image plane cuts, which is what "partly in view" means.
    """
    h = points @ clip.T
    front = h[:, 3] > 1e-6
    if not front.any():
        return 0.0
    ndc = h[front, :2] / h[front, 3:4]
    low, high = np.clip(ndc.min(axis=0), -1.0, 1.0), np.clip(ndc.max(axis=0), -1.0, 1.0)
    return float(np.prod(np.maximum(high - low, 0.0)) * size * size / 4.0)


def time_to_collision(world: TargetWorld) -> float:
    """Seconds until the robot's footprint, driven straight on at TTC_SPEED, touches a solid body
    (obstacle, wall or object); 0 when it touches one now, TTC_MAX_S when nothing is that close."""
    if world.collision():
        return 0.0
    pose, reach = world.pose, TTC_SPEED * TTC_MAX_S
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    starts, ends = [], []
    for k in range(RAYS):
        side = (k / (RAYS - 1) - 0.5) * WIDTH
        x = pose.x + (0.5 * LENGTH + 1e-3) * c - side * s
        y = pose.y + (0.5 * LENGTH + 1e-3) * s + side * c
        starts.append((x, y, RAY_HEIGHT_M))
        ends.append((x + reach * c, y + reach * s, RAY_HEIGHT_M))
    hits = p.rayTestBatch(starts, ends, physicsClientId=world.cid)
    fraction = min((h[2] for h in hits if h[0] >= 0 and h[0] != world.robot), default=1.0)
    return fraction * reach / TTC_SPEED
