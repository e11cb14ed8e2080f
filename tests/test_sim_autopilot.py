"""The autopilot drives every shipped scene for 2000 frames: no collision, and AEF only where due."""

from __future__ import annotations

import numpy as np
import pytest

from imitcli.config import CameraConfig, ExpertConfig
from imitcli.sim import Autopilot, EpisodeAEF, Pose, SimWorld
from imitcli.sim.ahead import signed_delta, wall_gap
from imitcli.sim.robot import LENGTH

FRAMES = 2000
TINY = CameraConfig(width=16, height=16)


def drive(scene: str, frames: int = FRAMES, pose: Pose | None = None) -> tuple[SimWorld, np.ndarray, EpisodeAEF]:
    """Drive the autopilot without rendering; rows of (s, lateral, x1, x2, x3, throttle, speed)."""
    world = SimWorld(scene, TINY)
    world.reset(pose=pose)
    expert = Autopilot()
    acc = EpisodeAEF()
    rows = []
    for _ in range(frames):
        steer, throttle = expert.act(world)
        world.step(steer, throttle, render=False)
        err = world.errors()
        acc.add(err)
        tp = world.track.project(world.pose.x, world.pose.y)
        rows.append((tp.s, tp.lateral, err.collision, err.other_lane, err.offroad, throttle, world.speed))
    return world, np.array(rows), acc


def test_lane_keep_stays_in_lane() -> None:
    world, rows, acc = drive("lane_keep")
    assert acc.collision == 0.0
    assert acc.aef <= 0.02
    # 2000 frames at 0.3 m/s is 60 m: more than five laps of the 10.65 m loop.
    assert rows[:, 6].sum() * world.dt > 5 * world.track.length
    world.close()


@pytest.mark.parametrize("scene", ["obstacle", "overtake"])
def test_passing_enters_the_other_lane_only_around_obstacles(scene: str) -> None:
    world, rows, acc = drive(scene)
    cfg = ExpertConfig()
    assert acc.collision == 0.0
    assert acc.offroad == 0.0
    assert acc.other_lane > 0.0
    in_window = np.zeros(len(rows), dtype=bool)
    for ob in world.scene.obstacles:
        rel = np.array([signed_delta(world.track, ob.s, s) for s in rows[:, 0]])
        before = -0.5 * ob.length - cfg.pass_ahead_m - LENGTH / 2
        after = 0.5 * ob.length + cfg.pass_behind_m + cfg.ramp_m + LENGTH / 2
        window = (rel > before) & (rel < after)
        in_window |= window
        assert rows[window, 3].max() > 0.2, f"obstacle at s={ob.s} was not passed"
    x2 = rows[:, 3]
    assert np.all(x2[~in_window] == 0.0)
    # "partly entering the other lane": never more than 60 % of the footprint over the centre line.
    assert x2.max() < 0.6
    world.close()


def test_brake_wall_stops_before_the_wall() -> None:
    world, rows, acc = drive("brake_wall")
    s_end = world.track.project(world.pose.x, world.pose.y).s
    gap = wall_gap(world.scene, s_end)
    assert acc.aef == 0.0
    assert rows[-1, 6] == 0.0 and rows[-1, 5] == 0.0  # final speed and throttle 0
    assert np.all(rows[-100:, 0] == rows[-1, 0])  # standing still
    cfg = ExpertConfig()
    # It creeps until the ramped throttle falls below min_throttle, then stops outright.
    creep = cfg.slow_zone_m * cfg.min_throttle / cfg.cruise_throttle
    assert cfg.brake_distance_m <= gap <= cfg.brake_distance_m + creep
    world.close()


def test_recovers_from_a_pose_in_the_other_lane() -> None:
    world = SimWorld("lane_keep", TINY)
    x, y, h = world.track.point_at(1.0, 0.3)
    world.close()
    world, rows, acc = drive("lane_keep", frames=150, pose=Pose(x, y, h + 0.5))
    assert acc.collision == 0.0
    assert np.all(rows[-50:, 3] == 0.0)  # back in the right lane
    assert abs(rows[-1, 1] + 0.225) < 0.03
    world.close()


def test_labels_any_state_within_the_action_box() -> None:
    world = SimWorld("overtake", TINY, seed=3)
    expert = Autopilot()
    rng = np.random.default_rng(3)
    for _ in range(50):
        world.reset(pose=world.random_pose(rng, lateral_sigma=0.3, heading_sigma=1.5))
        steer, throttle = expert.act(world)
        assert -1.0 <= steer <= 1.0 and 0.0 <= throttle <= 1.0
    world.close()


def _aimed_at_obstacle(world: SimWorld, ahead: float) -> Pose:
    """A pose in the right lane ``ahead`` m (centre to centre) before the first obstacle, aimed straight at it."""
    ob = world.scene.obstacles[0]
    x, y, h = world.track.point_at(ob.s - ahead, -0.225)
    return Pose(x, y, h)


def _collides(world: SimWorld, expert: Autopilot, pose: Pose, frames: int = 40) -> tuple[bool, float]:
    """(whether it touched anything, its lowest throttle) driving ``frames`` from ``pose``."""
    world.reset(pose=pose)
    hit, lowest = False, 1.0
    for _ in range(frames):
        steer, throttle = expert.act(world)
        lowest = min(lowest, throttle)
        world.step(steer, throttle, render=False)
        hit |= world.errors().collision > 0
    return hit, lowest


def test_foresight_steers_clear_of_an_obstacle_its_own_path_would_touch() -> None:
    """Dropped 0.36 m before an obstacle, aimed at it: pure pursuit alone clips it; looking along its own
    path, the autopilot turns harder and slows (the label the throttle head learns to brake from)."""
    world = SimWorld("obstacle", TINY)
    pose = _aimed_at_obstacle(world, 0.36)
    blind = Autopilot(ExpertConfig(foresight_m=0.0))
    hit, lowest = _collides(world, blind, pose)
    assert hit and lowest == ExpertConfig().cruise_throttle
    seeing = Autopilot(ExpertConfig())
    hit, lowest = _collides(world, seeing, pose)
    assert not hit and lowest <= ExpertConfig().evade_throttle
    world.close()


def test_foresight_brakes_to_a_stop_where_no_steer_avoids_it() -> None:
    world = SimWorld("obstacle", TINY)
    pose = _aimed_at_obstacle(world, 0.26)  # 5 cm from its face: no turn clears it
    expert = Autopilot(ExpertConfig())
    world.reset(pose=pose)
    steer, throttle = expert.act(world)
    assert throttle == 0.0
    world.close()


def test_stops_at_the_end_of_an_open_road_without_a_wall(tmp_path) -> None:  # noqa: ANN001
    from imitcli.sim.procedural import layout, layout_seeds

    seed = next(s for s in layout_seeds("test", 60) if not layout(s).track.closed and not layout(s).walls)
    world = SimWorld(layout(seed), TINY)
    track = world.track
    x, y, h = track.point_at(track.length - 1.2, -0.225)
    _, rows, acc = drive(world.scene, 120, Pose(x, y, h))
    assert acc.collision == 0.0 and rows[-1, 6] == 0.0  # it stands
    cfg = ExpertConfig()  # it stops where the ramped throttle falls below min_throttle, as before a wall
    stop = cfg.brake_distance_m + cfg.slow_zone_m * cfg.min_throttle / cfg.cruise_throttle
    assert track.length - rows[-1, 0] - LENGTH / 2 == pytest.approx(stop, abs=0.02)
    world.close()
