"""Random pretraining layouts (imitcli.sim.procedural): right-turning loops beside the shipped left ones."""

from __future__ import annotations

import numpy as np

from imitcli.sim import SimWorld
from imitcli.sim.procedural import random_scenes
from imitcli.sim.robot import Pose


def _curvature(scene) -> np.ndarray:  # noqa: ANN001
    track = scene.track
    return np.array([track.curvature_at(float(s)) for s in np.linspace(0.0, track.length, 400, endpoint=False)])


def test_right_loops_turn_the_closed_layouts_and_leave_everything_else() -> None:
    left = random_scenes(20, seed=4, template="overtake")
    right = random_scenes(20, seed=4, template="overtake", right_loops=1.0)
    assert sum(s.track.closed for s in left) >= 5
    for a, b in zip(left, right, strict=True):
        ka, kb = _curvature(a), _curvature(b)
        assert a.track.closed == b.track.closed and abs(a.track.length - b.track.length) < 1e-9
        if a.track.closed:
            assert ka.min() >= 0.0 and ka.max() > 0.3  # the old loops: left bends only
            np.testing.assert_allclose(kb, -ka, atol=1e-9)  # the same loop the other way round
        else:
            np.testing.assert_array_equal(ka, kb)  # open roads, colours, obstacles: unchanged
            assert a.colours == b.colours and a.obstacles == b.obstacles


def test_right_loops_is_the_share_of_clockwise_loops() -> None:
    scenes = random_scenes(120, seed=0, template="lane_keep", right_loops=0.5)
    loops = [s for s in scenes if s.track.closed]
    clockwise = sum(_curvature(s).min() < -0.3 for s in loops)
    # Binomial(n ~ 48, 0.5): 4 standard deviations either side.
    assert abs(clockwise - len(loops) / 2) < 2 * np.sqrt(len(loops))
    assert random_scenes(3, 0, "lane_keep", 0.5)[2].track.length == scenes[2].track.length


def test_a_clockwise_loop_renders_and_reads_a_right_bend_ahead() -> None:
    loop = next(s for s in random_scenes(20, seed=4, template="overtake", right_loops=1.0) if s.track.closed)
    k = _curvature(loop)
    s_bend = float(np.linspace(0.0, loop.track.length, 400, endpoint=False)[np.argmin(k)])
    with SimWorld(loop) as world:
        x, y, heading = loop.track.point_at(max(0.0, s_bend - 0.3), -loop.track.lane_width / 2)
        frame = world.reset(pose=Pose(x, y, heading))
        curvature_ahead = world.scene_targets()[2]
    assert frame.std() > 5.0
    assert curvature_ahead < -0.3  # 1/m, negative: the road bends right
