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


def test_layouts_are_reproducible_from_their_seed_and_test_seeds_are_disjoint() -> None:
    from imitcli.sim.procedural import SPLIT_SIZE, SPLITS, expand_scene_names, layout, layout_data, layout_seeds

    test = layout_seeds("test", 20)
    assert layout_data(test[3]) == layout_data(test[3])  # the same data from the same seed
    assert layout_data(test[3]) != layout_data(test[4])
    # Every pretraining layout of any perception seed, and every training layout, lies below the test split.
    pretrain = {int(s.name.split("_")[1]) for seed in (0, 1, 7, 12345) for s in random_scenes(16, seed, "overtake")}
    assert max(pretrain) < SPLITS["pretrain"] + SPLIT_SIZE <= SPLITS["train"]
    assert max(layout_seeds("train", SPLIT_SIZE)) < min(test) and not pretrain & set(test)
    assert expand_scene_names(["procedural:2", "chicane"]) == [f"layout:{test[0]}", f"layout:{test[1]}", "chicane"]
    names = expand_scene_names(["procedural:train:1"])
    assert names == [f"layout:{SPLITS['train']}"] and layout(SPLITS["train"]).name == f"layout_{SPLITS['train']}"


def test_a_written_layout_opens_as_the_same_scene(tmp_path) -> None:  # noqa: ANN001
    from imitcli.sim import load_scene
    from imitcli.sim.procedural import write_layout

    seed = 2_000_007
    path = write_layout(seed, tmp_path / "layout.yaml")
    written, named = load_scene(path), load_scene(f"layout:{seed}")
    assert written.obstacles == named.obstacles and written.objects == named.objects
    assert abs(written.track.length - named.track.length) < 1e-9
    assert written.condition_names == named.condition_names and len(named.condition_names) == 12


def test_layouts_hold_obstacles_of_every_kind_the_autopilot_drives_past() -> None:
    """Obstacles of both shapes, in both lanes, offset in their lane, with their own colours and
    textures, in bends too; the autopilot drives 10 of them without touching one."""
    from imitcli.config import CameraConfig
    from imitcli.sim import Autopilot
    from imitcli.sim.procedural import layout, layout_seeds

    scenes = [layout(s) for s in layout_seeds("test", 20)]
    obstacles = [ob for sc in scenes for ob in sc.obstacles]
    assert len(obstacles) >= 40
    assert {ob.shape for ob in obstacles} == {"box", "cylinder"} and {ob.lane for ob in obstacles} == {"left", "right"}
    assert len({ob.colour for ob in obstacles}) > 20 and len({ob.texture for ob in obstacles}) >= 4
    assert np.ptp([ob.offset for ob in obstacles]) > 0.1
    assert sum(abs(sc.track.curvature_at(ob.s)) > 0.3 for sc in scenes for ob in sc.obstacles) >= 5  # in bends
    expert = Autopilot()
    for scene in scenes[:10]:
        with SimWorld(scene, CameraConfig(width=16, height=16)) as world:
            world.reset(pose=world.random_pose(np.random.default_rng(0), 0.04, 0.1, ahead_m=2.0))
            for _ in range(200):
                world.step(*expert.act(world), render=False)
                assert world.errors().collision == 0.0, scene.name
