"""Weight loading for the backbones: ``random`` (seeded at build), ``imagenet`` and a checkpoint path.

``imagenet`` uses torchvision's weight enums for VGG19 and InceptionV3, cached under TORCH_HOME
(``<TORCH_HOME>/hub/checkpoints/<file>``, torchvision's own place). MobileNet v1 has no torchvision
weights: the user puts a state dict with the key layout documented in
:mod:`imitcli.perception.mobilenet` at ``<TORCH_HOME>/hub/checkpoints/mobilenet_v1_1.0_imagenet.pth``.
A missing file is one :class:`~imitcli.errors.UserError` line that names the file and the folder.
"""

from __future__ import annotations

import socket
from pathlib import Path
from typing import Any

import torch
from torchvision import models

from imitcli.errors import UserError
from imitcli.perception.backbones import Trunk

MOBILENET_IMAGENET_FILE = "mobilenet_v1_1.0_imagenet.pth"
DOWNLOAD_TIMEOUT_S = 30.0


def hub_checkpoint_dir() -> Path:
    """torchvision's download folder: ``<TORCH_HOME>/hub/checkpoints`` (TORCH_HOME read at call time)."""
    return Path(torch.hub.get_dir()) / "checkpoints"


def torchvision_weights(name: str) -> Any:
    """The torchvision weight enum entry of ``name`` (VGG19 / InceptionV3 ImageNet-1k)."""
    if name == "vgg19":
        return models.VGG19_Weights.IMAGENET1K_V1
    if name == "inceptionv3":
        return models.Inception_V3_Weights.IMAGENET1K_V1
    raise ValueError(f"torchvision ships no ImageNet weights for {name!r}")


def imagenet_file(name: str) -> Path:
    """Where the ImageNet weights of backbone ``name`` are expected on disk."""
    if name == "mobilenet":
        return hub_checkpoint_dir() / MOBILENET_IMAGENET_FILE
    return hub_checkpoint_dir() / Path(torchvision_weights(name).url).name


def _read(path: Path) -> dict[str, torch.Tensor]:
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # unreadable, truncated or not a tensor-only pickle
        reason = f"{type(exc).__name__}: {exc}".splitlines()[0]
        raise UserError(f"cannot read weights file {path}: {reason}") from None
    if isinstance(data, dict) and isinstance(data.get("state_dict"), dict):
        data = data["state_dict"]
    if not isinstance(data, dict):
        raise UserError(f"weights file {path} holds no state dict (a dict of tensors)")
    return data


def _fetch_imagenet(name: str, download: bool) -> dict[str, torch.Tensor]:
    path = imagenet_file(name)
    if path.is_file():
        return _read(path)
    if name == "mobilenet":
        raise UserError(
            f"MobileNet v1 ImageNet weights not found: put a state dict in imitcli's MobileNetV1 key layout "
            f"(see imitcli/perception/mobilenet.py) at {path}, or use backbone.weights=random"
        )
    url = torchvision_weights(name).url
    hint = f"put {path.name} (from {url}) into {path.parent}, or use backbone.weights=random"
    if not download:
        raise UserError(f"{name} ImageNet weights not found and backbone.download=false: {hint}")
    previous = socket.getdefaulttimeout()
    socket.setdefaulttimeout(DOWNLOAD_TIMEOUT_S)
    try:
        return torch.hub.load_state_dict_from_url(
            url, model_dir=str(path.parent), map_location="cpu", check_hash=True, weights_only=True
        )
    except Exception as exc:  # no network, proxy, hash mismatch: all end in the same instruction
        raise UserError(f"cannot fetch {name} ImageNet weights ({type(exc).__name__}): {hint}") from None
    finally:
        socket.setdefaulttimeout(previous)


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


def load_weights(trunk: Trunk, weights: str, download: bool = True) -> str:
    """Load ``weights`` into ``trunk`` in place and say where they came from.

    Args:
        trunk: a freshly built (randomly initialised, seeded) trunk.
        weights: ``"random"`` (keep the seeded init), ``"imagenet"`` or a checkpoint path.
        download: whether ``imagenet`` may fetch a missing torchvision file.

    Returns:
        ``"random"``, or the path of the file the weights were read from.

    Raises:
        UserError: a missing or unfitting file, in one line naming the file and the fix.
    """
    if weights == "random":
        return "random"
    if weights == "imagenet":
        if trunk.name == "nature_cnn":
            raise UserError(
                "backbone.weights=imagenet: nature_cnn has no ImageNet weights (it is trained in pretraining); "
                "use backbone.weights=random or a checkpoint"
            )
        state = _fetch_imagenet(trunk.name, download)
        source = str(imagenet_file(trunk.name))
    else:
        path = Path(weights).expanduser()
        if not path.is_file():
            raise UserError(f"backbone.weights={weights}: no such file (use random, imagenet or a file path)")
        state = _read(path)
        source = str(path)
    trunk.body.load_state_dict(_body_state(trunk, state, source), strict=True)
    return source
