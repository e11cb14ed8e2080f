"""The default perception ships inside the package under its content key, found before the cache."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from imitcli.config import compose
from imitcli.perception import shipped as shipped_module
from imitcli.perception.backbones import OUT_CHANNELS
from imitcli.perception.cache import load_or_pretrain, locate
from imitcli.perception.checkpoint import config_manifest, load_perception
from imitcli.sim.targets import TARGET_NAMES

from .conftest import REPO

# Every app whose config has a perception section (drive, evaluate and adapt take a policy's), its default config.
APPS: dict[str, list[str]] = {"train": [], "pretrain": [], "describe": []}


@pytest.mark.parametrize("app", APPS)
def test_the_default_configs_content_key_is_the_shipped_checkpoints(app: str) -> None:
    """A change to the pretraining recipe (a default, the targets, a scene file) changes the key and
    fails here until `make checkpoint` ships the new perception."""
    cfg = compose(app, APPS[app])
    found = locate(cfg.backbone, cfg.pooling, cfg.perception, cfg.camera, getattr(cfg, "expert", None))
    assert found.source == "shipped", (
        f"the default perception (key {str(found.key)[:16]}) is not shipped: run `make checkpoint` and commit it"
    )
    perception = load_perception(
        found.path, {**config_manifest(cfg.backbone, cfg.pooling, OUT_CHANNELS[cfg.backbone.name]),
                     "perception_key": found.key},
    )  # fmt: skip
    manifest = perception.manifest()
    assert manifest["perception_key"] == found.key
    # the preprocessing the policy files and the robot reproduce
    assert (manifest["input_size"], manifest["normalisation"]) == (cfg.backbone.input_size, cfg.backbone.normalisation)
    assert manifest["mean"] == list(cfg.backbone.mean) and manifest["std"] == list(cfg.backbone.std)
    frame = np.full((1, cfg.camera.height, cfg.camera.width, 3), 128, np.uint8)
    x = perception.preprocess(frame)
    assert tuple(x.shape) == (1, 3, cfg.backbone.input_size, cfg.backbone.input_size)
    h = perception.features(frame)
    assert h.shape == (1, manifest["hypervector_size"]) and np.isfinite(h).all()


@pytest.mark.parametrize("side", [96, 128, 200])
def test_with_render_size_the_shipped_perception_serves_a_square_camera_of_any_resolution(side: int) -> None:
    """perception.render_size=128 renders the pretraining images 128 px high whatever the camera, so a
    square camera of any resolution finds the shipped perception; the camera's optics and aspect ratio
    stay in the key, and without render_size so does its own size."""

    def source(*overrides: str) -> str:
        cfg = compose("train", [f"camera.width={side}", f"camera.height={side}", *overrides])
        return locate(cfg.backbone, cfg.pooling, cfg.perception, cfg.camera, cfg.expert).source

    assert source("perception.render_size=128") == "shipped"
    assert (source() == "shipped") is (side == 128)
    assert source("perception.render_size=128", "camera.fov_deg=60") != "shipped"
    assert source("perception.render_size=128", f"camera.width={side * 4 // 3}") != "shipped"


def test_the_shipped_file_says_how_it_was_made_and_fits_the_package() -> None:
    files = shipped_module.shipped_files()
    assert [f.name.split("-")[0] for f in files] == ["nature_cnn"]  # one default, one file
    (path,) = files
    assert path.stat().st_size < 8e6
    report = json.loads(path.with_suffix(".json").read_text())["report"]
    made = report["provenance"]
    assert made["command"].startswith("imitcli pretrain") and made["threads"] >= 1
    assert len(made["commit"].split("+")[0]) == 40 and made["date"].startswith("20")
    assert set(report["r2_heldout"]) == set(TARGET_NAMES) == set(report["r2_heldout_scene"])
    assert report["images"] == 48000
    # the held-out read-outs the docs quote: lane keeping and obstacles readable on unseen looks and an unseen scene
    assert report["r2_heldout"]["lateral_offset"] > 0.85 and report["r2_heldout_scene"]["lateral_offset"] > 0.7
    assert report["r2_heldout_scene"]["obstacle_distance"] > 0.6
    results = (REPO / "docs/results.md").read_text()
    assert f"{report['r2_heldout_scene']['obstacle_distance']:.3f}" in results  # the results page is this file's


def _tiny(tmp_path: Path):
    return compose(
        "pretrain",
        [
            "camera=small",
            "backbone=nature_cnn",
            "backbone.input_size=36",
            "perception.scenes=[lane_keep]",
            "perception.conditions=[noon,dusk,overcast]",
            "perception.holdout_conditions=1",
            "perception.images_per_condition=6",
            "perception.bn_images=8",
            "perception.epochs=1",
            "perception.batch_size=4",
            "perception.random_scenes=1",
            "perception.holdout_scene_images=4",
            f"perception.cache_dir={tmp_path / 'cache'}",
        ],
    )


def test_a_shipped_checkpoint_comes_before_the_cache_and_pretraining(tmp_path: Path, monkeypatch) -> None:
    cfg = _tiny(tmp_path)
    assert locate(cfg.backbone, cfg.pooling, cfg.perception, cfg.camera, cfg.expert).source == "pretrain"
    lines: list[str] = []
    made = load_or_pretrain(cfg, log=lines.append)
    assert any("pretraining" in line for line in lines)
    cached = locate(cfg.backbone, cfg.pooling, cfg.perception, cfg.camera, cfg.expert)
    assert cached.source == "cache" and made.report["provenance"]["threads"] == torch.get_num_threads()
    # ship it into a package folder of this test's own
    monkeypatch.setattr(shipped_module, "SHIPPED_DIR", tmp_path / "package")
    (tmp_path / "package").mkdir()
    (tmp_path / "package" / "nature_cnn-0123456789abcdef.pt").write_bytes(b"an older default")
    target = shipped_module.ship(cached.path, log=lines.append)
    assert sorted(p.name for p in (tmp_path / "package").iterdir()) == sorted(
        [target.name, target.with_suffix(".json").name]
    )
    cached.path.unlink()  # the cache is empty now: only the shipped file can serve
    lines.clear()
    found = locate(cfg.backbone, cfg.pooling, cfg.perception, cfg.camera, cfg.expert)
    assert (found.source, found.path) == ("shipped", target)
    again = load_or_pretrain(cfg, log=lines.append)
    assert lines == [f"perception: shipped checkpoint {target}"]
    a, b = made.state_dict(), again.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    # an explicit perception.checkpoint still wins
    explicit = compose("pretrain", [f"perception.checkpoint={target}"])
    assert locate(explicit.backbone, explicit.pooling, explicit.perception, explicit.camera).source == (
        "perception.checkpoint"
    )
