"""Keras' MobileNet v1 weights (``keras.applications.MobileNet(include_top=False)``) as a torch state dict.

Keras publishes the ImageNet weights of the paper's backbone as ``mobilenet_1_0_224_tf_no_top.h5``,
an HDF5 file in the legacy Keras 2 layout: the root lists ``layer_names``; the group of each layer
lists its ``weight_names`` (``conv1/kernel:0`` in Keras 2's file, ``conv1/kernel`` from Keras 3's
legacy writer) and holds them under those names. This module reads the 27 convolutions and their
BatchNorm layers (``conv1``, ``conv_dw_<i>``, ``conv_pw_<i>`` and ``<name>_bn``) with h5py and
transposes the kernels from Keras' ``(kh, kw, in, out)`` to torch's ``(out, in, kh, kw)``; the
result loads into :class:`~imitcli.perception.mobilenet.MobileNetV1` (Keras' padding), which then
computes what Keras computes, given Keras' input scaling to [-1, 1].
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from imitcli.errors import UserError
from imitcli.perception.mobilenet import BLOCKS

KERAS_URL = "https://storage.googleapis.com/tensorflow/keras-applications/mobilenet/mobilenet_1_0_224_tf_no_top.h5"
KERAS_FILE = "mobilenet_1_0_224_tf_no_top.h5"
# The published file's MD5 and size (the hash Keras-weight mirrors list; Keras itself checks none).
KERAS_MD5 = "725ccbd03d61d7ced5b5c4cd17e7d527"
KERAS_BYTES = 17_225_924
# What these weights expect: Keras' ``mobilenet.preprocess_input``, x / 127.5 - 1.
PREPROCESSING = "minus_one_one"
_BN = ("gamma", "beta", "moving_mean", "moving_variance")
_TORCH_BN = ("weight", "bias", "running_mean", "running_var")


def keras_layer_names() -> list[str]:
    """The 27 Keras convolution layers in the order of ``MobileNetV1.layers``."""
    names = ["conv1"]
    for i in range(1, len(BLOCKS) + 1):
        names += [f"conv_dw_{i}", f"conv_pw_{i}"]
    return names


def _weights_of(group: Any, layer: str, source: str) -> dict[str, np.ndarray]:
    """``{short name: array}`` of one layer group (``conv1/kernel:0`` -> ``kernel``)."""
    raw = group.attrs.get("weight_names")
    if raw is None:
        raise UserError(f"{source}: layer {layer} lists no weight_names; pass a Keras MobileNet .h5 weights file")
    out: dict[str, np.ndarray] = {}
    for name in raw:
        text = name.decode() if isinstance(name, bytes) else str(name)
        short = text.rsplit("/", 1)[-1].split(":", 1)[0]
        out["kernel" if short == "depthwise_kernel" else short] = np.asarray(group[text], dtype=np.float32)
    return out


def _open_root(f: Any, source: str) -> Any:
    if "layer_names" in f.attrs:
        return f
    if "model_weights" in f and "layer_names" in f["model_weights"].attrs:  # a whole model saved by Keras 2
        return f["model_weights"]
    if "layers" in f and "vars" in f:
        raise UserError(
            f"{source} is a Keras 3 .weights.h5 file (layers named by class, not by name); save the model's "
            "weights in the legacy layout (model.save_weights('x.h5') in Keras 2, or Keras' legacy_h5_format)"
        )
    raise UserError(f"{source} has no Keras layer_names; pass Keras' {KERAS_FILE} or a file of that layout")


def read_keras_mobilenet(path: str | Path) -> dict[str, torch.Tensor]:
    """The state dict of :class:`MobileNetV1` read from a Keras MobileNet v1 (alpha 1.0) ``.h5`` file.

    Raises:
        UserError: a missing, damaged or foreign file, or a layer of the wrong shape, in one line.
    """
    import h5py

    path = Path(path).expanduser()
    source = f"Keras weights file {path}"
    if not path.is_file():
        raise UserError(f"{source} not found; pass the path of {KERAS_FILE} (or a file of its layout)")
    try:
        with h5py.File(path, "r") as f:
            return _convert(_open_root(f, source), source)
    except UserError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as exc:  # not HDF5, truncated, a missing dataset
        reason = f"{type(exc).__name__}: {exc}".splitlines()[0]
        raise UserError(f"cannot read {source} ({reason}); download {KERAS_FILE} again from {KERAS_URL}") from None


def _convert(root: Any, source: str) -> dict[str, torch.Tensor]:
    present = {n.decode() if isinstance(n, bytes) else str(n) for n in root.attrs["layer_names"]}
    state: dict[str, torch.Tensor] = {}
    c_in = 3
    channels = [32] + [c for c_out, _ in BLOCKS for c in (0, c_out)]
    for index, layer in enumerate(keras_layer_names()):
        for needed in (layer, f"{layer}_bn"):
            if needed not in present:
                raise UserError(f"{source} has no layer {needed}; it is not the weights of Keras' MobileNet v1 1.0")
        kernel = _weights_of(root[layer], layer, source).get("kernel")
        depthwise = layer.startswith("conv_dw")
        c_out = c_in if depthwise else channels[index]
        k = 1 if layer.startswith("conv_pw") else 3
        expected = (k, k, c_in, 1) if depthwise else (k, k, c_in, c_out)
        if kernel is None or kernel.shape != expected:
            got = None if kernel is None else kernel.shape
            raise UserError(f"{source}: {layer} kernel has shape {got}, Keras' MobileNet v1 1.0 has {expected}")
        # Keras (kh, kw, in, out) -> torch (out, in, kh, kw); a depthwise (kh, kw, C, 1) -> (C, 1, kh, kw).
        torch_kernel = kernel.transpose(2, 3, 0, 1) if depthwise else kernel.transpose(3, 2, 0, 1)
        state[f"layers.{index}.conv.weight"] = torch.from_numpy(np.ascontiguousarray(torch_kernel))
        bn = _weights_of(root[f"{layer}_bn"], f"{layer}_bn", source)
        for keras_name, torch_name in zip(_BN, _TORCH_BN, strict=True):
            value = bn.get(keras_name)
            if value is None or value.shape != (c_out,):
                raise UserError(f"{source}: {layer}_bn/{keras_name} is missing or not of shape ({c_out},)")
            state[f"layers.{index}.bn.{torch_name}"] = torch.from_numpy(value.copy())
        state[f"layers.{index}.bn.num_batches_tracked"] = torch.zeros((), dtype=torch.long)
        c_in = c_out
    return state
