"""Perception module: backbone sizes, pooling, preprocessing, weight loading, BatchNorm re-estimation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from imitcli.config import BackboneConfig, PoolingConfig
from imitcli.errors import UserError
from imitcli.perception import build_perception, build_trunk, parameter_counts, preprocess_frames
from imitcli.perception.batchnorm import reestimate_batchnorm
from imitcli.perception.weights import IMAGENET_MEAN, IMAGENET_STD, imagenet_file

torch.set_num_threads(1)
SIZES = {"mobilenet": 1024, "vgg19": 512, "inceptionv3": 2048}
INPUT = {"mobilenet": 32, "vgg19": 32, "inceptionv3": 75}


def _frames(n: int, size: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, size, size, 3), dtype=np.uint8)


def test_parameter_counts_match_the_paper() -> None:
    mobilenet = parameter_counts(build_trunk("mobilenet"))
    assert mobilenet["parameters"] == 3_206_976
    assert mobilenet["bn_statistics"] == 21_888
    assert mobilenet["parameters_with_bn_statistics"] == 3_228_864  # the Keras count the paper quotes
    assert parameter_counts(build_trunk("vgg19"))["parameters"] == 20_024_384
    inception = parameter_counts(build_trunk("inceptionv3"))
    # Keras' InceptionV3(include_top=False) has 21,768,352 trainable weights; its BatchNorm has no
    # gamma (scale=False), torchvision's has 17,216 of them.
    assert inception["parameters"] == 21_768_352 + 17_216
    assert inception["bn_statistics"] == 34_432


@pytest.mark.parametrize("name", ["mobilenet", "vgg19", "inceptionv3"])
@pytest.mark.parametrize("pooling", ["avg", "max"])
def test_hypervector_sizes(name: str, pooling: str) -> None:
    perception = build_perception(BackboneConfig(name=name, input_size=INPUT[name]), PoolingConfig(pooling))
    x = perception.features(_frames(2, 40))
    assert perception.hypervector_size == SIZES[name]
    assert x.shape == (2, SIZES[name])
    assert x.dtype == np.float32


def test_preprocessing_resizes_and_normalises() -> None:
    frames = np.full((2, 64, 48, 3), 255, dtype=np.uint8)
    x = preprocess_frames(frames, 32, [0.5, 0.5, 0.5], [0.5, 0.5, 0.5])
    assert x.shape == (2, 3, 32, 32)
    assert torch.allclose(x, torch.ones_like(x))
    single = preprocess_frames(np.zeros((32, 32, 3), np.uint8), 32, [0.485, 0.456, 0.406], [0.229, 0.224, 0.225])
    assert single.shape == (1, 3, 32, 32)
    assert single[0, 0, 0, 0].item() == pytest.approx(-0.485 / 0.229)
    with pytest.raises(ValueError, match="uint8"):
        preprocess_frames(np.zeros((32, 32, 3), np.float32), 32, [0, 0, 0], [1, 1, 1])


def test_per_frame_normalisation_removes_gain_and_offset_per_channel() -> None:
    rng = np.random.default_rng(0)
    frame = rng.integers(20, 100, (40, 40, 3), dtype=np.uint8)
    # Twice the red, twice the green plus 30, the blue plus 50: exact in uint8 (no clipping).
    changed = frame.astype(np.int32) * np.array([2, 2, 1]) + np.array([0, 30, 50])
    a = preprocess_frames(frame, 32, [0.5] * 3, [0.5] * 3, "per_frame")
    b = preprocess_frames(changed.astype(np.uint8), 32, [0.5] * 3, [0.5] * 3, "per_frame")
    assert torch.allclose(a, b, atol=1e-5)
    assert a.mean(dim=(2, 3)).abs().max().item() < 1e-5
    assert torch.allclose(a.std(dim=(2, 3)), torch.ones(1, 3), atol=1e-5)
    fixed_a = preprocess_frames(frame, 32, [0.5] * 3, [0.5] * 3)
    fixed_b = preprocess_frames(changed.astype(np.uint8), 32, [0.5] * 3, [0.5] * 3)
    assert (fixed_a - fixed_b).abs().max().item() > 0.3
    # A flat frame stays finite: its std is floored.
    flat = preprocess_frames(np.full((8, 8, 3), 77, np.uint8), 8, [0.5] * 3, [0.5] * 3, "per_frame")
    assert torch.equal(flat, torch.zeros_like(flat))


def test_normalisation_is_in_the_manifest() -> None:
    fixed = build_perception(BackboneConfig(input_size=32), PoolingConfig())
    per_frame = build_perception(BackboneConfig(input_size=32, normalisation="per_frame"), PoolingConfig())
    assert fixed.manifest()["normalisation"] == "fixed"
    assert per_frame.manifest()["normalisation"] == "per_frame"
    frames = np.random.default_rng(1).integers(0, 128, (2, 40, 40, 3), dtype=np.uint8)
    # The Perception's own preprocessing follows its normalisation.
    assert torch.allclose(per_frame.preprocess(frames), per_frame.preprocess(frames * 2), atol=1e-5)
    assert (fixed.preprocess(frames * 2) - fixed.preprocess(frames)).abs().max().item() > 0.9


def test_random_weights_are_seeded() -> None:
    a = build_trunk("mobilenet", seed=3).body.state_dict()
    b = build_trunk("mobilenet", seed=3).body.state_dict()
    c = build_trunk("mobilenet", seed=4).body.state_dict()
    key = "layers.0.conv.weight"
    assert torch.equal(a[key], b[key])
    assert not torch.equal(a[key], c[key])


def test_checkpoint_path_loads_exact_weights(tmp_path) -> None:
    source = build_trunk("mobilenet", seed=7)
    path = tmp_path / "mobilenet.pt"
    torch.save(source.body.state_dict(), path)
    perception = build_perception(BackboneConfig(weights=str(path), input_size=32), PoolingConfig())
    loaded = perception.trunk.body.state_dict()
    assert all(torch.equal(loaded[k], v) for k, v in source.body.state_dict().items())
    assert perception.weights == str(path)


def test_checkpoint_of_another_backbone_is_refused(tmp_path) -> None:
    path = tmp_path / "mobilenet.pt"
    torch.save(build_trunk("mobilenet").body.state_dict(), path)
    with pytest.raises(UserError, match="does not fit backbone vgg19") as info:
        build_perception(BackboneConfig(name="vgg19", weights=str(path), input_size=32), PoolingConfig())
    assert "\n" not in str(info.value)


def test_imagenet_loader_reads_files_under_torch_home(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    # MobileNet's is Keras' file (tests/test_keras_weights.py reads one made by Keras).
    assert imagenet_file("mobilenet") == tmp_path / "hub" / "checkpoints" / "mobilenet_1_0_224_tf_no_top.h5"
    assert imagenet_file("vgg19") == tmp_path / "hub" / "checkpoints" / "vgg19-dcbb9e9d.pth"
    imagenet_file("vgg19").parent.mkdir(parents=True)
    vgg = build_trunk("vgg19", seed=12)
    # torchvision's file holds the whole VGG19; the loader keeps the 'features.' part.
    torch.save({f"features.{k}": v for k, v in vgg.body.state_dict().items()}, imagenet_file("vgg19"))
    cfg = BackboneConfig(name="vgg19", weights="imagenet", input_size=32, mean=IMAGENET_MEAN, std=IMAGENET_STD)
    perception = build_perception(cfg, PoolingConfig())
    got = perception.trunk.body.state_dict()
    assert all(torch.equal(got[k], v) for k, v in vgg.body.state_dict().items())
    assert perception.manifest()["preprocessing"] == "torchvision_imagenet"
    # ImageNet weights imply their preprocessing: the config's [-1, 1] is refused for VGG19's.
    with pytest.raises(UserError, match=r"expects torchvision_imagenet preprocessing .* set backbone.normalisation"):
        build_perception(BackboneConfig(name="vgg19", weights="imagenet", input_size=32), PoolingConfig())


@pytest.mark.parametrize("name", ["mobilenet", "inceptionv3"])
def test_missing_imagenet_weights_are_one_line_naming_the_file(tmp_path, monkeypatch, name: str) -> None:
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    cfg = BackboneConfig(name=name, weights="imagenet", download=False, input_size=96)
    with pytest.raises(UserError) as info:
        build_perception(cfg, PoolingConfig())
    message = str(info.value)
    assert "\n" not in message
    assert str(imagenet_file(name).parent) in message
    assert imagenet_file(name).name in message


def test_batchnorm_reestimation_restores_varying_features() -> None:
    perception = build_perception(BackboneConfig(input_size=32), PoolingConfig())
    frames = _frames(16, 32)
    before = perception.features(frames).std(axis=0).mean()
    weights = {
        k: v.clone()
        for k, v in perception.state_dict().items()
        if not k.endswith(("running_mean", "running_var", "num_batches_tracked"))
    }
    seen = reestimate_batchnorm(perception, perception.input_batches(frames, 8))
    after = perception.features(frames).std(axis=0).mean()
    assert seen == 16
    # Random features fade through 27 eval-mode BatchNorms; with re-estimated statistics they do not.
    assert after > 10 * before
    state = perception.state_dict()
    assert all(torch.equal(state[k], v) for k, v in weights.items())
    bn = perception.trunk.units[0].bn
    assert bn.momentum == pytest.approx(0.1)
    assert not bn.training
