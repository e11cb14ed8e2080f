"""Track geometry and the AEF area terms (x2, x3) with exact numbers, on straights and curves."""

from __future__ import annotations

import math

import pytest
from shapely.geometry import Polygon

from imitcli.sim import EpisodeAEF, FrameErrors, Pose, load_scene, steer_aef
from imitcli.sim.lanes import LaneAreas
from imitcli.sim.robot import LENGTH, WIDTH, footprint
from imitcli.sim.track import Segment, Track

HL, HW = LENGTH / 2, WIDTH / 2
AREA = LENGTH * WIDTH


@pytest.fixture(scope="module")
def loop() -> Track:
    """lane_keep: straight 0..2.5 m, then a 180-degree left arc of radius 0.9 m."""
    return load_scene("lane_keep").track


def pose_at(track: Track, s: float, lateral: float) -> Pose:
    x, y, h = track.point_at(s, lateral)
    return Pose(x, y, h)


def sagitta_area(radius: float) -> float:
    """Area between a circle of ``radius`` and its tangent over the footprint length (exact)."""
    r, a = radius, HL
    return 2 * a * r - (a * math.sqrt(r * r - a * a) + r * r * math.asin(a / r))


def test_loop_closes_and_has_the_right_length(loop: Track) -> None:
    assert loop.closed
    assert loop.length == pytest.approx(5.0 + 2 * math.pi * 0.9)
    assert loop.end_gap < 1e-9
    assert loop.road.area == pytest.approx(2 * 0.45 * loop.length, rel=1e-4)


def test_projection_gives_arc_length_lateral_and_heading(loop: Track) -> None:
    x, y, h = loop.point_at(3.9, -0.2)  # on the first arc
    tp = loop.project(x, y)
    assert tp.s == pytest.approx(3.9, abs=2e-3)
    assert tp.lateral == pytest.approx(-0.2, abs=1e-3)
    assert tp.heading == pytest.approx(h, abs=1e-2)
    assert tp.curvature == pytest.approx(1 / 0.9)


@pytest.mark.parametrize("s", [1.0, 3.9])  # a straight and the middle of the first arc
def test_footprint_inside_own_lane_has_no_error(loop: Track, s: float) -> None:
    x2, x3 = LaneAreas(loop).fractions(pose_at(loop, s, -0.225))
    assert (x2, x3) == (0.0, 0.0)


def test_straddling_the_centre_line_by_half_on_a_straight(loop: Track) -> None:
    x2, x3 = LaneAreas(loop).fractions(pose_at(loop, 1.0, 0.0))
    assert x2 == pytest.approx(0.5, abs=0.01)
    assert x3 == 0.0


def test_straddling_the_centre_line_on_a_curve_matches_the_exact_area(loop: Track) -> None:
    # On a left arc of radius R the centre line bends towards the other lane, so a tangent
    # footprint has the sagitta area less than half inside it: x2 = 1/2 - sagitta / area.
    x2, x3 = LaneAreas(loop).fractions(pose_at(loop, 3.9, 0.0))
    exact = 0.5 - sagitta_area(0.9) / AREA
    assert x2 == pytest.approx(exact, abs=0.002)
    assert x2 == pytest.approx(0.5, abs=0.03)
    assert x3 == 0.0


def test_half_off_the_road_on_a_curve_matches_the_exact_area(loop: Track) -> None:
    # The right road edge of a left arc is the outer circle of radius R + lane width.
    x2, x3 = LaneAreas(loop).fractions(pose_at(loop, 3.9, -0.45))
    assert x3 == pytest.approx(0.5 + sagitta_area(0.9 + 0.45) / AREA, abs=0.002)
    assert x2 == 0.0


def test_straddling_the_left_edge_splits_other_lane_and_offroad(loop: Track) -> None:
    x2, x3 = LaneAreas(loop).fractions(pose_at(loop, 1.0, 0.45))
    assert x2 == pytest.approx(0.5, abs=0.01)
    assert x3 == pytest.approx(0.5, abs=0.01)
    assert x2 + x3 <= 1.0 + 1e-9


def test_quarter_in_other_lane_on_a_straight(loop: Track) -> None:
    x2, _ = LaneAreas(loop).fractions(pose_at(loop, 1.0, -HW / 2))
    assert x2 == pytest.approx(0.25, abs=0.01)


def test_footprint_is_the_chassis_rectangle() -> None:
    poly = Polygon(footprint(Pose(1.0, 2.0, 0.7)))
    assert poly.area == pytest.approx(AREA)
    assert poly.centroid.x == pytest.approx(1.0)
    assert poly.centroid.y == pytest.approx(2.0)


def test_open_track_band_and_curvature() -> None:
    track = Track([Segment("straight", 2.0), Segment("arc", math.pi / 2, 1.0, math.pi / 2)], 0.45)
    assert not track.closed
    assert track.right_lane.area == pytest.approx(0.45 * 2.0 + math.pi / 4 * (1.45**2 - 1.0**2), rel=1e-3)
    assert track.curvature_at(1.0) == 0.0
    assert track.curvature_at(2.5) == pytest.approx(1.0)
    x, y, h = track.point_at(track.length)
    assert (x, y, h) == pytest.approx((3.0, 1.0, math.pi / 2), abs=1e-6)


def test_episode_aef_means_components_and_eq2() -> None:
    acc = EpisodeAEF()
    acc.add(FrameErrors(1.0, 0.5, 0.0), agent_steer=0.5, expert_steer=-0.5)
    acc.add(FrameErrors(0.0, 0.0, 0.25), agent_steer=0.0, expert_steer=0.0)
    assert (acc.collision, acc.other_lane, acc.offroad) == (0.5, 0.25, 0.125)
    assert acc.aef == pytest.approx(0.875)
    assert acc.steer == pytest.approx(0.5)
    assert steer_aef([1.0, -1.0, 0.0], [-1.0, -1.0, 0.5]) == pytest.approx(2.5 / 3)


def test_every_public_name_of_imitcli_sim_still_imports() -> None:
    """`imitcli.sim` loads its names lazily (the robot imports Pose without pybullet): all still resolve."""
    import imitcli.sim
    import imitcli.sim.aef
    from imitcli.sim.world import SimWorld

    assert imitcli.sim.SimWorld is SimWorld
    assert set(imitcli.sim.__all__) <= set(dir(imitcli.sim))
    assert all(callable(getattr(imitcli.sim, name)) for name in imitcli.sim.__all__)
    assert imitcli.sim.aef.LaneAreas is LaneAreas  # its old home
    with pytest.raises(AttributeError, match="has no attribute 'Nope'"):
        _ = imitcli.sim.Nope  # type: ignore[attr-defined]
