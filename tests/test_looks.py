"""Random looks, sensor jitter, and which conditions pretraining and DAgger may render."""

from __future__ import annotations

import csv
import subprocess
import sys
import tempfile

import numpy as np
import pytest

from imitcli.config import compose
from imitcli.errors import ConfigError
from imitcli.learn.scenes import run_conditions
from imitcli.perception.augment import sensor_jitter
from imitcli.perception.scenedata import generate_scene_images
from imitcli.sim import SimWorld
from imitcli.sim.looks import random_look, resolve_conditions
from imitcli.sim.scene import SURFACES, TEXTURES

from .conftest import smoke_cache


def test_random_looks_are_seeded_varied_and_keep_paint_lighter_than_road() -> None:
    a = [random_look(np.random.default_rng([5, k])) for k in range(50)]
    b = [random_look(np.random.default_rng([5, k])) for k in range(50)]
    assert a == b
    assert len({look.colours["road"] for look in a}) == 50
    assert {look.textures["road"] for look in a} == set(TEXTURES)
    for look in a:
        assert set(look.colours) <= set(SURFACES)
        assert max(look.colours["markings"]) > max(look.colours["road"])
        assert abs(np.linalg.norm(look.light_direction) - 1.0) < 1e-3
        assert 0.5 <= look.brightness <= 1.4


def test_a_look_changes_the_frame_but_not_the_state() -> None:
    with SimWorld("overtake") as world:
        noon = world.reset(start=0)
        targets = world.scene_targets()
        world.set_look(random_look(np.random.default_rng(1)))
        frame = world.reset(start=0)
        assert world.condition_name == "random"
        assert np.abs(frame.astype(int) - noon.astype(int)).mean() > 10
        assert np.array_equal(world.scene_targets(), targets)


def test_sensor_jitter_is_seeded_and_stays_a_frame() -> None:
    frame = np.random.default_rng(0).integers(0, 256, (32, 32, 3), dtype=np.uint8)
    one = sensor_jitter(frame, np.random.default_rng(3))
    assert one.dtype == np.uint8 and one.shape == frame.shape
    assert np.array_equal(one, sensor_jitter(frame, np.random.default_rng(3)))
    assert not np.array_equal(one, frame)


def test_pretraining_never_renders_a_held_out_condition_in_training_rows() -> None:
    cfg = compose(
        "pretrain",
        [
            "camera=small",
            "perception.scenes=[lane_keep,overtake]",
            "perception.conditions=[noon,dusk,bright_haze]",
            "perception.holdout_conditions=1",
            "perception.images_per_condition=24",
            "perception.random_looks=0.5",
        ],
    ).perception
    train, heldout = resolve_conditions(cfg)
    images = generate_scene_images(cfg, compose("pretrain", ["camera=small"]).camera, None, train + heldout, 24, 0)
    training_rows = images.condition < len(train)
    rendered = set(images.look[training_rows])
    assert "random" in rendered and rendered <= {"random", "noon", "dusk"}
    assert set(images.look[~training_rows]) == {"bright_haze"}


def _train_cfg(*extra: str):
    return compose("train", ["perception.holdout_conditions=2", *extra])


def test_random_training_conditions_leave_out_the_held_out_ones() -> None:
    training, evaluation = run_conditions(_train_cfg())
    assert "bright_haze" not in training and "worn_paint" not in training
    assert len(training) == 10 and evaluation == ["noon"]
    assert run_conditions(_train_cfg("dagger.conditions=[noon]"))[0] == ["noon"]
    assert run_conditions(_train_cfg("dagger.conditions=dusk", "dagger.eval_conditions=[dusk,noon]")) == (
        ["dusk"],
        ["dusk", "noon"],
    )


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("dagger.conditions=[noon,bright_haze]", "bright_haze is held out"),
        ("dagger.conditions=[mars]", "has no condition 'mars'"),
        ("dagger.eval_conditions=venus", "has no condition 'venus'"),
        ("dagger.conditions=[]", "give random, a condition name or a list"),
    ],
)
def test_bad_training_conditions_are_one_line_errors(override: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        run_conditions(_train_cfg(override))


def test_dagger_draws_training_rollouts_from_the_training_conditions(cli, tmp_path, smoke_perception) -> None:
    out, cache = tmp_path / "run", smoke_cache(smoke_perception, tmp_path / "cache")
    result = cli("train", "+experiment=smoke", f"hydra.run.dir={out}", f"perception.cache_dir={cache}")
    assert result.returncode == 0, result.stderr
    with open(out / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    drawn = [r["train_condition"] for r in rows]
    # smoke holds out the last condition (worn_paint); the draw is seeded per iteration.
    assert "worn_paint" not in drawn and len(set(drawn)) > 1
    assert all(float(r["progress"]) > 0.2 and float(r["expert_progress"]) > 0.2 for r in rows)


def _small_images(*extra: str):
    cfg = compose(
        "pretrain",
        [
            "camera=small",
            "perception.scenes=[lane_keep,overtake]",
            "perception.conditions=[noon,dusk,bright_haze]",
            "perception.holdout_conditions=1",
            "perception.random_scenes=1",
            *extra,
        ],
    ).perception
    train, heldout = resolve_conditions(cfg)
    return generate_scene_images(cfg, compose("pretrain", ["camera=small"]).camera, None, train + heldout, 12, 0)


def test_render_processes_give_the_same_images_as_one_process(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # the worlds' folders, in the processes too
    one = _small_images("perception.render_processes=1")
    three = _small_images("perception.render_processes=3")
    assert len(one.frames) == 36
    assert not list(tmp_path.glob("imitcli_sim_*"))  # every world closed, in the render processes too
    for field in ("frames", "targets", "condition", "drive", "look"):
        assert np.array_equal(getattr(one, field), getattr(three, field)), field


def test_looks_per_pose_render_one_pose_in_several_looks() -> None:
    images = _small_images("perception.looks_per_pose=2", "perception.random_looks=1.0")
    training = images.condition < 2
    pairs = images.subset(training)
    assert np.array_equal(pairs.drive[0::2], pairs.drive[1::2])
    assert np.array_equal(pairs.targets[0::2], pairs.targets[1::2])  # one state ...
    change = np.abs(pairs.frames[0::2].astype(int) - pairs.frames[1::2].astype(int)).mean(axis=(1, 2, 3))
    assert (change > 5).all()  # ... in two looks
    held_out = images.subset(~training)
    assert len(np.unique(held_out.drive)) == len(held_out.drive)  # held-out conditions: one image a pose
    with pytest.raises(ConfigError, match="looks_per_pose=5"):
        _small_images("perception.looks_per_pose=5")


def test_left_lane_poses_put_that_share_of_poses_in_the_overtaking_lane() -> None:
    right = _small_images("perception.left_lane_poses=0")
    mixed = _small_images("perception.left_lane_poses=0.5")
    lateral = mixed.targets[:, 0]
    assert (np.abs(right.targets[:, 0]) < 0.35).all()
    assert 0.2 <= (lateral > 0.3).mean() <= 0.8


def test_the_scene_and_look_checks_import_no_torch() -> None:
    """A mistake in a scene or a look is refused before torch loads (about 2.5 s a command)."""
    code = (
        "import sys; from imitcli.config import compose; from imitcli.learn.scenes import check_scenes; "
        "print(check_scenes(compose('train', ['dagger.scenes=[lane_keep,brake_wall]'])), 'torch' in sys.modules)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.split() == ["['lane_keep',", "'brake_wall']", "False"]
