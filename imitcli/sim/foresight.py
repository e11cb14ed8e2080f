"""Foresight: where a path from the robot's pose first touches something solid.

The autopilot's second output, the throttle, is the paper's safety signal. Braking for walls and
impassable obstacles depends only on where the robot is along the road; it does not see a robot
that has drifted (or that a learning agent steered) onto an obstacle it would otherwise pass. The
autopilot therefore looks ahead along its own path: it drives the robot forward in thought, with
its own steering, and measures how far it gets before the footprint touches an obstacle or a
roadside object. Walls and impassable obstacles stay with the along-road stop, so it still stops
in front of those instead of turning away.

Everything here is plane geometry (shapely), independent of pybullet and of speed: the
differential drive's path depends only on the steering (curvature = -2 steer / wheel base).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from shapely.geometry import Point, Polygon
from shapely.geometry.base import BaseGeometry

from imitcli.sim.ahead import signed_delta
from imitcli.sim.robot import LENGTH, WHEEL_BASE, Pose, footprint
from imitcli.sim.scene import Obstacle, Scene

STEP_M = 0.04  # the path is checked every 4 cm of travel (the thinnest obstacle is 8 cm)
TURN_STEP = math.radians(10.0)  # ... and every 10 degrees of turn
REACH_M = LENGTH  # a shape this far beyond the look-ahead along the road can still be touched
MARGIN_M = 0.015  # solids grow by this much: pybullet reports contact a few millimetres early


def _shape(scene: Scene, s: float, lateral: float, shape: str, length: float, width: float) -> BaseGeometry:
    """The ground footprint of a box (aligned with the road at ``s``) or an upright cylinder."""
    x, y, h = scene.track.point_at(s, lateral)
    if shape == "cylinder":
        return Point(x, y).buffer(0.5 * length, 16)
    c, si = math.cos(h), math.sin(h)
    corners = ((0.5, -0.5), (0.5, 0.5), (-0.5, 0.5), (-0.5, -0.5))
    return Polygon([(x + c * a * length - si * b * width, y + si * a * length + c * b * width) for a, b in corners])


class Solids:
    """The footprints of a scene's obstacles and roadside objects, grown by MARGIN_M, with their arc lengths."""

    def __init__(self, scene: Scene, skip: Callable[[Obstacle], bool] = lambda ob: False) -> None:
        self.scene = scene
        w = scene.track.lane_width
        items = [
            (ob.s, _shape(scene, ob.s, ob.lateral(w), ob.shape, ob.length, ob.width))
            for ob in scene.obstacles
            if not skip(ob)
        ]
        items += [
            (obj.s, _shape(scene, obj.s, obj.lateral(w), obj.shape, obj.size[0], obj.size[1])) for obj in scene.objects
        ]
        self.items = [(s, shape.buffer(MARGIN_M, join_style="mitre")) for s, shape in items]
        self.exact = [shape for _, shape in items]

    def near(self, s: float, reach: float) -> list[BaseGeometry]:
        """The (grown) shapes within ``reach`` metres along the road of arc length ``s``, either way."""
        return [shape for s_item, shape in self.items if abs(signed_delta(self.scene.track, s, s_item)) <= reach]

    def touches(self, pose: Pose, shapes: list[BaseGeometry]) -> bool:
        """Whether the robot's footprint at ``pose`` touches any of ``shapes``."""
        robot = Polygon(footprint(pose))
        return any(robot.intersects(shape) for shape in shapes)

    def inside(self, pose: Pose) -> bool:
        """Whether the footprint overlaps a solid itself (not only its margin): a collision already."""
        return self.touches(pose, self.exact)


def follow(pose: Pose, steer_at: Callable[[Pose], float], distance: float, step: float = STEP_M) -> list[Pose]:
    """The poses, every ``step`` metres, of a robot driving ``distance`` with the steering ``steer_at(pose)``
    recomputed at each (the closed loop of a controller)."""
    out = []
    for _ in range(max(1, math.ceil(distance / step))):
        pose = arc(pose, steer_at(pose), step)
        out.append(pose)
    return out


def arc(pose: Pose, steer: float, length: float) -> Pose:
    """The pose after ``length`` metres of the centre's travel at a constant ``steer`` (exact arc)."""
    curvature = -2.0 * steer / WHEEL_BASE
    if abs(curvature) < 1e-9:
        return Pose(pose.x + length * math.cos(pose.yaw), pose.y + length * math.sin(pose.yaw), pose.yaw)
    yaw = pose.yaw + curvature * length
    r = 1.0 / curvature
    x = pose.x + r * (math.sin(yaw) - math.sin(pose.yaw))
    y = pose.y - r * (math.cos(yaw) - math.cos(pose.yaw))
    return Pose(x, y, math.atan2(math.sin(yaw), math.cos(yaw)))


def sweep(pose: Pose, steer: float, distance: float, max_turn: float = math.pi / 2) -> list[Pose]:
    """Poses of a constant ``steer`` every STEP_M of travel or TURN_STEP of turn, whichever is shorter,
    for ``distance`` metres of the centre's travel; once the heading has turned ``max_turn`` it goes
    straight on (a tight turn away from something, then the way out)."""
    curvature = abs(-2.0 * steer / WHEEL_BASE)
    step = min(STEP_M, TURN_STEP / curvature) if curvature > 1e-9 else STEP_M
    out, turned, travelled = [], 0.0, 0.0
    while travelled < distance - 1e-9:
        turning = turned < max_turn
        pose = arc(pose, steer if turning else 0.0, step if turning else STEP_M)
        turned += curvature * step if turning else 0.0
        travelled += step if turning else STEP_M
        out.append(pose)
    return out


def first_touch(poses: list[Pose], solids: Solids, shapes: list[BaseGeometry]) -> int | None:
    """The index of the first pose whose footprint touches a shape (None: none does)."""
    for k, pose in enumerate(poses):
        if solids.touches(pose, shapes):
            return k
    return None
