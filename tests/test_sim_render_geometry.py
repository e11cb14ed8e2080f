"""The tiled scene geometry (issue 13): it builds for every scene, covers the old ground, and looks the same."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box

from imitcli.paths import scenes_dir
from imitcli.sim import SimWorld
from imitcli.sim.build import STRAIGHT_STEP, _mesh_samples
from imitcli.sim.ground import ground_rectangle, ground_tiles
from imitcli.sim.looks import random_look
from imitcli.sim.procedural import random_scenes
from imitcli.sim.scene_file import load_scene

SHIPPED = sorted(p.stem for p in scenes_dir().glob("*.yaml"))


def _ground_gap(scene) -> float:  # noqa: ANN001
    """Area (m^2) of the ground rectangle that neither the tiled ground nor the road covers."""
    vertices, indices, _ = ground_tiles(scene, _mesh_samples(scene.track, straight_step=STRAIGHT_STEP))
    triangles = [Polygon([vertices[i][:2] for i in indices[t : t + 3]]) for t in range(0, len(indices), 3)]
    covered = shapely.union_all([scene.track.road, *triangles])
    return box(*ground_rectangle(scene)).difference(covered).area


@pytest.mark.parametrize("name", SHIPPED)
def test_tiled_ground_leaves_no_gap_in_shipped_scenes(name: str) -> None:
    assert _ground_gap(load_scene(name)) < 1e-6


def test_tiled_ground_leaves_no_gap_in_random_layouts() -> None:
    for scene in random_scenes(8, seed=3, template="overtake"):
        assert _ground_gap(scene) < 1e-6, scene.name


def test_tiled_frames_match_the_old_geometry() -> None:
    """Same poses, conditions and random looks: the frames differ in a few single pixels at most."""
    quad = SimWorld("overtake", geometry="quad")
    tiles = SimWorld("overtake", geometry="tiles")
    rng = np.random.default_rng(0)
    poses = [quad.random_pose(rng) for _ in range(12)]
    diffs = []
    for look in ("noon", "dusk", 1, 2):
        for world in (quad, tiles):
            if isinstance(look, str):
                world.set_condition(look)
            else:
                world.set_look(random_look(np.random.default_rng(look)))
        for pose in poses:
            diffs.append(np.abs(quad.reset(pose).astype(int) - tiles.reset(pose).astype(int)))
    d = np.stack(diffs)
    assert d.mean() < 0.02
    assert (d.max(axis=3) > 8).mean() < 1e-3
    quad.close()
    tiles.close()


def test_random_layouts_build_and_render() -> None:
    for scene in random_scenes(3, seed=5, template="overtake"):
        with SimWorld(scene) as world:
            frame = world.reset(world.random_pose(np.random.default_rng(1)))
            assert frame.shape == (128, 128, 3)
            assert frame.std() > 5.0  # a road, a verge and a sky, not an empty frame


def test_unknown_geometry_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown scene geometry 'cubes'"):
        SimWorld("overtake", geometry="cubes")
