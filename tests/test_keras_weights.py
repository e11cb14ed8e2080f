"""Keras' MobileNet v1 weights: imitcli's MobileNet computes what the real Keras computes with them.

Keras 3 runs on its torch backend (no TensorFlow). The reference is built with
``keras.applications.MobileNet(weights=None, include_top=False)``, given seeded random weights and
written with Keras' own legacy HDF5 writer, the layout of the published ``..._tf_no_top.h5``.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from torchvision import models

from imitcli.commands.weights import convert
from imitcli.config import BackboneConfig, PoolingConfig
from imitcli.errors import UserError
from imitcli.perception import build_perception
from imitcli.perception.keras_weights import KERAS_FILE, KERAS_URL, read_keras_mobilenet

from .conftest import run_cli

torch.set_num_threads(1)
SIZE = 224
# Keras 3's torch backend converts tensors with a NumPy 1 idiom; it warns, not fails.
pytestmark = pytest.mark.filterwarnings("ignore:__array__ implementation:DeprecationWarning")


@pytest.fixture(scope="module")
def keras_model():
    """Keras' MobileNet (alpha 1.0, no top) with seeded random weights, and its global-average-pooled twin."""
    os.environ.setdefault("KERAS_BACKEND", "torch")
    keras = pytest.importorskip("keras")
    if keras.backend.backend() != "torch":
        pytest.skip("Keras runs on another backend here")
    model = keras.applications.MobileNet(weights=None, include_top=False, input_shape=(SIZE, SIZE, 3))
    rng = np.random.default_rng(0)
    weights = []
    for w in model.weights:
        shape, name = tuple(w.shape), w.path
        if "moving_variance" in name or "gamma" in name:
            value = rng.uniform(0.5, 1.5, shape)
        elif "beta" in name or "moving_mean" in name:
            value = rng.normal(0.0, 0.1, shape)
        else:  # a kernel: He-scaled so activations neither vanish nor saturate at 6
            fan_in = int(np.prod(shape[:3])) if len(shape) == 4 and shape[-1] != 1 else int(np.prod(shape[:2]))
            value = rng.normal(0.0, np.sqrt(2.0 / fan_in), shape)
        weights.append(value.astype(np.float32))
    model.set_weights(weights)
    pooled = keras.Model(model.inputs, keras.layers.GlobalAveragePooling2D()(model.outputs[0]))
    return keras, model, pooled


@pytest.fixture(scope="module")
def keras_file(keras_model, tmp_path_factory) -> Path:
    """The weights in the legacy Keras 2 HDF5 layout, written by Keras' own writer."""
    from keras.src.legacy.saving import legacy_h5_format

    _, model, _ = keras_model
    path = tmp_path_factory.mktemp("keras") / KERAS_FILE
    with h5py.File(path, "w") as f:
        legacy_h5_format.save_weights_to_hdf5_group(f, model)
    return path


def _images(n: int = 4) -> np.ndarray:
    """Smooth seeded RGB images (blurry blobs, not white noise) of 224x224."""
    rng = np.random.default_rng(1)
    coarse = torch.as_tensor(rng.uniform(0, 255, (n, 3, 14, 14)), dtype=torch.float32)
    fine = torch.nn.functional.interpolate(coarse, size=(SIZE, SIZE), mode="bicubic", align_corners=False)
    noisy = fine + torch.as_tensor(rng.normal(0, 12, fine.shape), dtype=torch.float32)
    return noisy.clamp(0, 255).round().to(torch.uint8).permute(0, 2, 3, 1).numpy()


def test_the_file_is_the_published_layout(keras_model, keras_file: Path) -> None:
    _, model, _ = keras_model
    assert model.count_params() == 3_228_864
    with h5py.File(keras_file) as f:
        names = [str(n.decode() if isinstance(n, bytes) else n) for n in f.attrs["layer_names"]]
        assert len(names) == 86 and sum(len(f[n].attrs["weight_names"]) > 0 for n in names) == 54
        assert [str(n.decode() if isinstance(n, bytes) else n) for n in f["conv1"].attrs["weight_names"]] == [
            "conv1/kernel"
        ]
    assert len(read_keras_mobilenet(keras_file)) == 27 * 6


def test_mobilenet_equals_keras_on_the_same_images(keras_model, keras_file: Path) -> None:
    _, _, pooled = keras_model
    images = _images()
    expected = np.asarray(pooled.predict(images.astype(np.float32) / 127.5 - 1.0, verbose=0))
    backbone = BackboneConfig(name="mobilenet", weights=str(keras_file), input_size=SIZE)
    perception = build_perception(backbone, PoolingConfig("avg"))
    assert perception.preprocessing == "minus_one_one"
    assert perception.manifest()["padding"] == "keras"
    mine = perception.features(images)
    diff = float(np.abs(mine - expected).max())
    print(f"imitcli MobileNet vs Keras MobileNet, pooled 1024-vector: max abs difference {diff:.2e}")
    assert mine.shape == (4, 1024)
    assert float(expected.std()) > 0.05  # the random weights give activations, not zeros or clipped sixes
    assert diff < 1e-4


def test_weights_convert_writes_a_file_backbone_weights_takes(keras_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "mobilenet_keras.pt"
    result = run_cli("weights", "convert", str(keras_file), "--out", str(out))
    assert result.returncode == 0, result.stderr[-800:]
    assert f"backbone.weights={out}" in result.stdout
    from_pt = build_perception(BackboneConfig(name="mobilenet", weights=str(out), input_size=64), PoolingConfig())
    from_h5 = build_perception(
        BackboneConfig(name="mobilenet", weights=str(keras_file), input_size=64), PoolingConfig()
    )
    assert from_pt.preprocessing == "minus_one_one"
    images = _images(2)
    assert np.array_equal(from_pt.features(images), from_h5.features(images))


def test_keras_weights_refuse_another_preprocessing(keras_file: Path) -> None:
    backbone = BackboneConfig(
        name="mobilenet", weights=str(keras_file), input_size=64, mean=[0.485, 0.456, 0.406], std=[0.229, 0.224, 0.225]
    )
    with pytest.raises(UserError, match=r"expects minus_one_one preprocessing .* set backbone.normalisation=fixed"):
        build_perception(backbone, PoolingConfig())


def test_bad_h5_files_are_one_line_and_write_nothing(keras_file: Path, tmp_path: Path) -> None:
    truncated = tmp_path / "truncated.h5"
    truncated.write_bytes(keras_file.read_bytes()[:50_000])
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f.attrs["layer_names"] = [b"dense"]
        f.create_group("dense").attrs["weight_names"] = [b"dense/kernel"]
    cases = [
        (truncated, "cannot read Keras weights file"),
        (foreign, "has no layer conv1; it is not the weights of Keras' MobileNet v1 1.0"),
        (tmp_path / "absent.h5", "not found; pass the path of mobilenet_1_0_224_tf_no_top.h5"),
    ]
    for src, message in cases:
        out = tmp_path / f"{src.stem}.pt"
        with pytest.raises(UserError, match=re.escape(message)):
            convert(src, out)
        assert not out.exists() and not list(tmp_path.glob(".*.tmp"))
    result = run_cli("weights", "convert", str(truncated))  # the same through the CLI: one line, exit 2
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert result.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: cannot read Keras"), lines
    assert not truncated.with_suffix(".pt").exists()


def test_offline_imagenet_mobilenet_is_one_line_naming_url_file_and_folder(tmp_path: Path) -> None:
    # A proxy that refuses connections: "offline" at once, whatever this machine's network.
    env = {"TORCH_HOME": str(tmp_path / "torch"), "https_proxy": "http://127.0.0.1:9", "HTTPS_PROXY": ""}
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        args = ["backbone=mobilenet", "backbone.weights=imagenet", f"perception.cache_dir={tmp_path / 'cache'}"]
        result = run_cli("pretrain", *args, timeout=120)
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    lines = [ln for ln in result.stderr.splitlines() if ln.strip() and "pybullet build time" not in ln]
    folder = tmp_path / "torch" / "hub" / "checkpoints"
    assert result.returncode == 2 and len(lines) == 1, result.stderr[-1500:]
    assert KERAS_URL in lines[0] and KERAS_FILE in lines[0] and str(folder) in lines[0]
    assert lines[0].startswith("error: cannot fetch mobilenet ImageNet weights")
    assert not (folder / KERAS_FILE).exists()


def test_vgg19_imagenet_path_gives_torchvisions_features(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    torch.manual_seed(5)
    reference = models.vgg19(weights=None, init_weights=True).features.eval()
    folder = tmp_path / "hub" / "checkpoints"
    folder.mkdir(parents=True)
    url = models.VGG19_Weights.IMAGENET1K_V1.url
    torch.save({f"features.{k}": v for k, v in reference.state_dict().items()}, folder / Path(url).name)
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    backbone = BackboneConfig(
        name="vgg19", weights="imagenet", download=False, input_size=64, mean=[0.485, 0.456, 0.406],
        std=[0.229, 0.224, 0.225],
    )  # fmt: skip
    perception = build_perception(backbone, PoolingConfig()).freeze()
    assert perception.preprocessing == "torchvision_imagenet"
    x = perception.preprocess(_images(2)[:, :64, :64])
    with torch.no_grad():
        diff = float((perception.trunk(x) - reference(x)).abs().max())
    assert diff == 0.0


def test_imagenet_mobilenet_reads_keras_file_from_the_hub_folder(
    keras_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    folder = tmp_path / "hub" / "checkpoints"
    folder.mkdir(parents=True)
    (folder / KERAS_FILE).write_bytes(keras_file.read_bytes())
    cfg = BackboneConfig(name="mobilenet", weights="imagenet", download=False, input_size=64)
    from_hub = build_perception(cfg, PoolingConfig())
    from_path = build_perception(
        BackboneConfig(name="mobilenet", weights=str(keras_file), input_size=64), PoolingConfig()
    )
    assert from_hub.weights == str(folder / KERAS_FILE) and from_hub.preprocessing == "minus_one_one"
    images = _images(2)
    assert np.array_equal(from_hub.features(images), from_path.features(images))
