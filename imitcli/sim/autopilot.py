"""The autopilot expert: ground-truth pure pursuit on the right lane, passing and braking.

It is a pure function of the world's state (pose, track, obstacles, walls), so it can label any
frame, including states a learning agent drove into: far off the lane it steers back to the
right-lane centre. The reference path is the right-lane centre shifted left just enough, near
each passable obstacle in the right lane, for the robot to clear it by ``pass_clearance_m``
(so it enters the other lane only partly); the shift ramps in before the obstacle and out as
soon as the robot has passed it. Before a wall, or an obstacle it cannot pass, it brakes to a
stop ``brake_distance_m`` short of it.
"""

from __future__ import annotations

import math
from typing import Protocol

from imitcli.config import ExpertConfig
from imitcli.mixing import clamp
from imitcli.sim.ahead import obstacles_near, signed_delta, wall_gap
from imitcli.sim.foresight import REACH_M, STEP_M, Solids, first_touch, follow, sweep
from imitcli.sim.robot import LENGTH, WHEEL_BASE, WIDTH, Pose
from imitcli.sim.scene import Obstacle, Scene

EDGE_MARGIN = 0.02  # the passing robot keeps this far inside the road's left edge
STOP_MARGIN_M = 0.04  # when nothing steers clear, it stops this far short of the touch
EVASIONS = (0.25, 0.5, 1.0)  # how much harder than its own steer it tries, either way, nearest first


class WorldView(Protocol):
    """What an expert reads from a world: the ground-truth pose and the scene."""

    @property
    def pose(self) -> Pose: ...

    scene: Scene


class Autopilot:
    """The Expert interface for simulation: ``act(world) -> (steer, throttle)``."""

    def __init__(self, cfg: ExpertConfig | None = None) -> None:
        self.cfg = cfg or ExpertConfig()
        self._solids_of: dict[int, Solids] = {}

    def act(self, world: WorldView) -> tuple[float, float]:
        """(steer in [-1, 1], throttle in [0, 1]) for the world's current state."""
        scene, pose = world.scene, world.pose
        s = scene.track.project(pose.x, pose.y).s
        steer, throttle = self.steer(scene, pose, s), self.throttle(scene, s)
        if self.cfg.foresight_m > 0.0 and throttle > 0.0:
            return self.safe(scene, pose, s, steer, throttle)
        return steer, throttle

    # --------------------------------------------------------------------------- foresight
    def safe(self, scene: Scene, pose: Pose, s: float, steer: float, throttle: float) -> tuple[float, float]:
        """The command once the path ahead is looked at (:mod:`imitcli.sim.foresight`).

        Its own steering's path over the next ``foresight_m`` touches nothing: the command as it is.
        Otherwise the constant steer nearest its own that touches nothing, at ``evade_throttle`` at
        most; when none does, it brakes to a stop just short of the touch. Closer than the solids'
        margin it stops; already in a collision, it drives on (standing would keep it there).
        """
        solids = self._solids(scene)
        shapes = solids.near(s, self.cfg.foresight_m + REACH_M)
        if not shapes:
            return steer, throttle
        if solids.touches(pose, shapes):  # within the margin: stop; in a collision already: drive out of it
            return (steer, throttle) if solids.inside(pose) else (steer, 0.0)
        look = self.cfg.foresight_m
        path = follow(pose, lambda q: self.steer(scene, q, scene.track.project(q.x, q.y).s), look)
        touch = first_touch(path, solids, shapes)
        if touch is None:
            return steer, throttle
        for candidate in _evasions(steer):
            if first_touch(sweep(pose, candidate, look), solids, shapes) is None:
                return candidate, min(throttle, self.cfg.evade_throttle)
        room = touch * STEP_M - STOP_MARGIN_M
        t = throttle * clamp(room / self.cfg.slow_zone_m, 0.0, 1.0)
        return steer, t if t >= self.cfg.min_throttle else 0.0

    def _solids(self, scene: Scene) -> Solids:
        """The scene's solids it steers clear of: every obstacle but those it stops for, and the objects."""
        cached = self._solids_of.get(id(scene))
        if cached is None or cached.scene is not scene:
            cached = Solids(scene, skip=lambda ob: self._stops_for(scene, ob))
            self._solids_of[id(scene)] = cached
        return cached

    # --------------------------------------------------------------------------- steering
    def reference_lateral(self, scene: Scene, s: float) -> float:
        """Lateral offset of the reference path at arc length ``s`` (right-lane centre + pass shift)."""
        w = scene.track.lane_width
        shift = 0.0
        for ob in scene.obstacles:
            if ob.lane == "right" and self.passable(scene, ob):
                shift = max(shift, self._pass_shift(scene, ob, s))
        return -0.5 * w + shift

    def pass_lateral(self, scene: Scene, ob: Obstacle) -> float:
        """Lateral position of the robot centre that clears ``ob`` on its left by the clearance."""
        left_edge = ob.lateral(scene.track.lane_width) + 0.5 * ob.width
        return max(-0.5 * scene.track.lane_width, left_edge + self.cfg.pass_clearance_m + 0.5 * WIDTH)

    def passable(self, scene: Scene, ob: Obstacle) -> bool:
        """Whether the robot fits between ``ob`` and the road's left edge, with no obstacle there."""
        w = scene.track.lane_width
        lateral = self.pass_lateral(scene, ob)
        if lateral + 0.5 * WIDTH > w - EDGE_MARGIN:
            return False
        corridor = (
            lateral - 0.5 * WIDTH - self.cfg.pass_clearance_m,
            lateral + 0.5 * WIDTH + self.cfg.pass_clearance_m,
        )
        for other in scene.obstacles:
            if other is ob or other.lane != "left":
                continue
            along = abs(signed_delta(scene.track, ob.s, other.s)) - 0.5 * (ob.length + other.length)
            low, high = other.lateral(w) - 0.5 * other.width, other.lateral(w) + 0.5 * other.width
            if along < LENGTH + self.cfg.pass_ahead_m and high > corridor[0] and low < corridor[1]:
                return False
        return True

    def _pass_shift(self, scene: Scene, ob: Obstacle, s: float) -> float:
        """The reference's leftward shift for one obstacle at arc length ``s`` (0 far from it)."""
        cfg = self.cfg
        full = self.pass_lateral(scene, ob) + 0.5 * scene.track.lane_width
        rel = signed_delta(scene.track, ob.s, s)  # query point relative to the obstacle centre
        start_up = -0.5 * ob.length - cfg.pass_ahead_m
        end_up = start_up + cfg.ramp_m
        start_down = 0.5 * ob.length + cfg.pass_behind_m
        end_down = start_down + cfg.ramp_m
        if rel <= start_up or rel >= end_down:
            return 0.0
        if rel < end_up:
            return full * _smooth((rel - start_up) / cfg.ramp_m)
        if rel > start_down:
            return full * (1.0 - _smooth((rel - start_down) / cfg.ramp_m))
        return full

    def steer(self, scene: Scene, pose: Pose, s: float) -> float:
        """Pure pursuit towards the reference path ``lookahead_m`` ahead of the robot."""
        look = self.cfg.lookahead_m
        s_target = s + look
        tx, ty, _ = scene.track.point_at(s_target, self.reference_lateral(scene, scene.track.wrap_s(s_target)))
        dx, dy = tx - pose.x, ty - pose.y
        c, si = math.cos(pose.yaw), math.sin(pose.yaw)
        ahead, left = c * dx + si * dy, -si * dx + c * dy
        dist = max(math.hypot(ahead, left), 1e-6)
        curvature = 2.0 * left / (dist * dist)  # pure pursuit: 2 sin(alpha) / distance
        # mix() turns steer u into wheel speeds t(1 + u), t(1 - u): curvature = -2 u / wheel base.
        return clamp(-self.cfg.steer_gain * curvature * WHEEL_BASE / 2.0, -1.0, 1.0)

    # --------------------------------------------------------------------------- throttle
    def stop_gap(self, scene: Scene, s: float) -> float:
        """Free road to the nearest thing it must stop for: a wall, an obstacle it cannot pass, or
        the end of an open road."""
        gap = wall_gap(scene, s)
        if not scene.track.closed:
            gap = min(gap, scene.track.length - s - 0.5 * LENGTH)
        for near in obstacles_near(scene, s):
            if near.behind < 0.0 and self._stops_for(scene, near.obstacle):
                gap = min(gap, near.gap)
        return gap

    def _stops_for(self, scene: Scene, ob: Obstacle) -> bool:
        """Whether it brakes to a stop before ``ob`` (in its way and not passable) rather than steer round it."""
        return not (ob.lane == "right" and self.passable(scene, ob)) and self._blocks(scene, ob)

    def _blocks(self, scene: Scene, ob: Obstacle) -> bool:
        """Whether ``ob`` is in the way of the robot on its (unshifted) right-lane path."""
        w = scene.track.lane_width
        if ob.lane == "right":
            return True
        return ob.lateral(w) - 0.5 * ob.width < -0.5 * w + 0.5 * WIDTH + self.cfg.pass_clearance_m

    def throttle(self, scene: Scene, s: float) -> float:
        """Cruise throttle, ramped down over ``slow_zone_m`` to 0 at ``brake_distance_m`` from a stop."""
        cfg = self.cfg
        room = self.stop_gap(scene, s) - cfg.brake_distance_m
        t = cfg.cruise_throttle * clamp(room / cfg.slow_zone_m, 0.0, 1.0)
        # Below a creeping throttle it stops outright, so a stop really is a stop (speed 0).
        return t if t >= cfg.min_throttle else 0.0


def _evasions(steer: float) -> list[float]:
    """Constant steers to try when its own path touches something: harder its own way first, then the other."""
    side = 1.0 if steer >= 0.0 else -1.0
    own = [clamp(steer + side * k, -1.0, 1.0) for k in EVASIONS]
    other = [clamp(steer - side * k, -1.0, 1.0) for k in EVASIONS]
    out: list[float] = []
    for u in [v for pair in zip(own, other, strict=True) for v in pair]:
        if u not in out:
            out.append(u)
    return out


def _smooth(u: float) -> float:
    """Cosine ease from 0 to 1 on [0, 1]."""
    return 0.5 - 0.5 * math.cos(math.pi * clamp(u, 0.0, 1.0))
