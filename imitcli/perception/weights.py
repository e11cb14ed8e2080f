"""Weight loading for the backbones: ``random`` (seeded at build), ``imagenet`` and a checkpoint path.

``imagenet`` uses torchvision's weight enums for VGG19 and InceptionV3 and, for MobileNet v1 (which
torchvision lacks), Keras' ``mobilenet_1_0_224_tf_no_top.h5``, converted on reading
(:mod:`imitcli.perception.keras_weights`); all are cached under TORCH_HOME
(``<TORCH_HOME>/hub/checkpoints/<file>``, torchvision's own place) and fetched once when missing.
A missing file that cannot be fetched is one :class:`~imitcli.errors.UserError` line naming the URL,
the file and the folder. A checkpoint path may be a torch state dict, a Keras ``.h5`` (MobileNet) or
what ``imitcli weights convert`` wrote.

Weights imply their preprocessing (:data:`PREPROCESSINGS`): torchvision's ImageNet mean and std for
VGG19, [-1, 1] for InceptionV3 (what torchvision's ``transform_input`` turns its mean and std into)
and for Keras' MobileNet. :func:`check_preprocessing` refuses a config that asks for another one.
"""

from __future__ import annotations

import hashlib
import socket
import urllib.request
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from imitcli.errors import ConfigError, UserError
from imitcli.perception import keras_weights
from imitcli.perception.backbones import Trunk
from imitcli.runs import atomic_path

DOWNLOAD_TIMEOUT_S = 30.0
CONVERTED_FORMAT = "imitcli-keras-weights/1"
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
# name -> (mean, std) of [0, 1] pixels, with normalisation=fixed.
PREPROCESSINGS: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    "torchvision_imagenet": (IMAGENET_MEAN, IMAGENET_STD),
    "minus_one_one": ((0.5, 0.5, 0.5), (0.5, 0.5, 0.5)),
}
IMAGENET_PREPROCESSING = {"vgg19": "torchvision_imagenet", "inceptionv3": "minus_one_one", "mobilenet": "minus_one_one"}


@dataclass(frozen=True)
class LoadedWeights:
    """Where weights came from and the preprocessing they imply (``""``: none, the config's)."""

    source: str
    preprocessing: str = ""


def hub_checkpoint_dir() -> Path:
    """torchvision's download folder: ``<TORCH_HOME>/hub/checkpoints`` (TORCH_HOME read at call time)."""
    return Path(torch.hub.get_dir()) / "checkpoints"


def torchvision_weights(name: str) -> Any:
    """The torchvision weight enum entry of ``name`` (VGG19 / InceptionV3 ImageNet-1k)."""
    from torchvision import models  # only for these two backbones: the import costs ~2 s

    if name == "vgg19":
        return models.VGG19_Weights.IMAGENET1K_V1
    if name == "inceptionv3":
        return models.Inception_V3_Weights.IMAGENET1K_V1
    raise ValueError(f"torchvision ships no ImageNet weights for {name!r}")


def imagenet_url(name: str) -> str:
    """Where the ImageNet weights of backbone ``name`` are published."""
    return keras_weights.KERAS_URL if name == "mobilenet" else str(torchvision_weights(name).url)


def imagenet_file(name: str) -> Path:
    """Where the ImageNet weights of backbone ``name`` are expected on disk."""
    return hub_checkpoint_dir() / Path(imagenet_url(name)).name


def _read(path: Path) -> tuple[dict[str, torch.Tensor], str]:
    """A state dict (and its implied preprocessing) from a torch file or a Keras ``.h5``."""
    if path.suffix == ".h5":
        return keras_weights.read_keras_mobilenet(path), keras_weights.PREPROCESSING
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # unreadable, truncated or not a tensor-only pickle
        text = str(exc)
        if "Weights only load failed" in text and "GLOBAL" not in text:  # neither tensors nor objects: garbage
            raise UserError(f"cannot read weights file {path}: not a torch file of tensors (damaged?)") from None
        if "Weights only load failed" in text:  # torch's text goes on to advise weights_only=False: not ours
            raise UserError(
                f"cannot read weights file {path}: it holds Python objects besides tensors, which imitcli never "
                "loads (loading them could run code); pass a file of tensors (a state dict saved with torch.save)"
            ) from None
        reason = f"{type(exc).__name__}: {exc}".splitlines()[0][:200]
        raise UserError(f"cannot read weights file {path}: {reason}") from None
    preprocessing = ""
    if isinstance(data, dict) and isinstance(data.get("state_dict"), dict):
        preprocessing = str(data.get("preprocessing", ""))
        data = data["state_dict"]
    if not isinstance(data, dict):
        raise UserError(f"weights file {path} holds no state dict (a dict of tensors)")
    return data, preprocessing


def _download_keras(path: Path) -> None:
    """Fetch Keras' MobileNet file into ``path``, written only once its size and MD5 check out."""
    with urllib.request.urlopen(keras_weights.KERAS_URL, timeout=DOWNLOAD_TIMEOUT_S) as response:
        data = response.read()
    digest = hashlib.md5(data).hexdigest()
    if len(data) != keras_weights.KERAS_BYTES or digest != keras_weights.KERAS_MD5:
        raise ValueError(f"hash mismatch: {len(data)} bytes, md5 {digest}")
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def _fetch_imagenet(name: str, download: bool) -> tuple[dict[str, torch.Tensor], str]:
    path = imagenet_file(name)
    if path.is_file():
        state, _ = _read(path)
        return state, IMAGENET_PREPROCESSING[name]
    url = imagenet_url(name)
    hint = f"put {path.name} (from {url}) into {path.parent}, or use backbone.weights=random"
    if not download:
        raise UserError(f"{name} ImageNet weights not found and backbone.download=false: {hint}")
    previous = socket.getdefaulttimeout()
    socket.setdefaulttimeout(DOWNLOAD_TIMEOUT_S)
    try:
        if name == "mobilenet":
            _download_keras(path)
            state = keras_weights.read_keras_mobilenet(path)
        else:
            state = torch.hub.load_state_dict_from_url(
                url, model_dir=str(path.parent), map_location="cpu", check_hash=True, weights_only=True
            )
    except UserError:
        raise
    except Exception as exc:  # no network, proxy, hash mismatch: all end in the same instruction
        raise UserError(f"cannot fetch {name} ImageNet weights ({type(exc).__name__}): {hint}") from None
    finally:
        socket.setdefaulttimeout(previous)
    return state, IMAGENET_PREPROCESSING[name]


def check_preprocessing(
    preprocessing: str,
    mean: Sequence[float],
    std: Sequence[float],
    normalisation: str,
    source: str,
    fix: str = "",
) -> None:
    """Refuse a mean, std or normalisation other than what weights of ``preprocessing`` expect.

    Raises:
        ConfigError: one line naming the weights, what they expect and ``fix`` (default: the overrides to set).
    """
    if not preprocessing:
        return
    if preprocessing not in PREPROCESSINGS:
        raise UserError(f"{source}: unknown preprocessing {preprocessing!r}; one of {', '.join(PREPROCESSINGS)}")
    want_mean, want_std = PREPROCESSINGS[preprocessing]
    close = all(abs(a - b) < 1e-6 for a, b in zip([*mean, *std], [*want_mean, *want_std], strict=True))
    if normalisation != "fixed" or not close:
        overrides = f"backbone.normalisation=fixed backbone.mean=[{','.join(map(str, want_mean))}] " + (
            f"backbone.std=[{','.join(map(str, want_std))}]"
        )
        raise ConfigError(
            f"config error: {source} expects {preprocessing} preprocessing (mean {list(want_mean)}, std "
            f"{list(want_std)}) but has normalisation={normalisation} mean={list(mean)} std={list(std)}; "
            f"{fix or 'set ' + overrides}"
        )


def _body_state(trunk: Trunk, state: dict[str, torch.Tensor], source: str) -> dict[str, torch.Tensor]:
    """Keep the keys of ``trunk.body`` (accepting a full torchvision VGG or our own prefixes)."""
    wanted = trunk.body.state_dict()
    for prefix in ("", "features.", "trunk.body.", "body."):
        cut = len(prefix)
        picked = {k[cut:]: v for k, v in state.items() if k.startswith(prefix) and k[cut:] in wanted}
        if len(picked) == len(wanted):
            break
    missing = [k for k in wanted if k not in picked]
    if missing:
        raise UserError(
            f"{source} does not fit backbone {trunk.name}: {len(missing)} keys missing, e.g. {missing[0]!r}"
        )
    for key, value in picked.items():
        if tuple(value.shape) != tuple(wanted[key].shape):
            raise UserError(
                f"{source} does not fit backbone {trunk.name}: {key} has shape {tuple(value.shape)}, "
                f"expected {tuple(wanted[key].shape)}"
            )
    return picked


def load_weights(trunk: Trunk, weights: str, download: bool = True) -> LoadedWeights:
    """Load ``weights`` into ``trunk`` in place and say where they came from.

    Args:
        trunk: a freshly built (randomly initialised, seeded) trunk.
        weights: ``"random"`` (keep the seeded init), ``"imagenet"`` or a checkpoint path.
        download: whether ``imagenet`` may fetch a missing torchvision file.

    Returns:
        The source (``"random"`` or the file read) and the preprocessing the weights imply.

    Raises:
        UserError: a missing or unfitting file, in one line naming the file and the fix.
    """
    if weights == "random":
        return LoadedWeights("random")
    if weights == "imagenet":
        if trunk.name == "nature_cnn":
            raise UserError(
                "backbone.weights=imagenet: nature_cnn has no ImageNet weights (it is trained in pretraining); "
                "use backbone.weights=random or a checkpoint"
            )
        state, preprocessing = _fetch_imagenet(trunk.name, download)
        source = str(imagenet_file(trunk.name))
    else:
        path = Path(weights).expanduser()
        if not path.is_file():
            raise UserError(f"backbone.weights={weights}: no such file (use random, imagenet or a file path)")
        if path.suffix == ".h5" and trunk.name != "mobilenet":
            raise UserError(f"backbone.weights={weights}: a Keras .h5 file fits backbone=mobilenet only")
        state, preprocessing = _read(path)
        source = str(path)
    trunk.body.load_state_dict(_body_state(trunk, state, source), strict=True)
    return LoadedWeights(source, preprocessing)


def convert_keras_file(src: Path, out: Path) -> Path:
    """``imitcli weights convert``: a Keras MobileNet ``.h5`` -> a torch file ``backbone.weights=`` takes.

    The file holds the state dict and the preprocessing the weights expect; it is written atomically
    and only after the whole source was read and checked (its MobileNet must load it).
    """
    from imitcli.perception.backbones import build_trunk

    state = keras_weights.read_keras_mobilenet(src)
    trunk = build_trunk("mobilenet")
    trunk.body.load_state_dict(_body_state(trunk, state, str(src)), strict=True)
    payload = {
        "format": CONVERTED_FORMAT,
        "preprocessing": keras_weights.PREPROCESSING,
        "source": str(src),
        "state_dict": state,
    }
    with atomic_path(out) as tmp:
        torch.save(payload, tmp)
    return out
