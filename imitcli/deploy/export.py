"""`imitcli export POLICY --format onnx|torchscript`: a saved policy as one graph for the robot.

The graph is the whole :class:`~imitcli.learn.policy.Agent`: uint8 frames ``(N, H, W, 3)`` in
(the policy's frame shape), then the preprocessing of :func:`~imitcli.perception.preprocess_frames`
(the antialiased bilinear resize as two fixed matrices, which is what that resize is for one frame
size; then the fixed mean/std or the per-frame standardisation), the perception and both heads; out
come ``steer`` ``(N,)``, ``throttle`` ``(N,)`` and ``hypervector`` ``(N, D)``. The policy's manifest
(backbone, weights, preprocessing, input size, normalisation, perception key, frame shape, head)
travels in the ONNX metadata (``imitcli_manifest``) and in the TorchScript file's extra files.

A perception checkpoint (``runs/perception_cache/<backbone>-<key>.pt``) exports as the perception
part alone: uint8 frames of ``--frame-shape`` in, ``hypervector`` out (format
``imitcli-perception-onnx/1``), the ONNX perception of the torch-free ``deploy --train``.
``--quantize int8`` runs :mod:`imitcli.deploy.quantize` on the ONNX graph before it is written.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from imitcli.deploy.onnx_policy import MANIFEST_KEY, ONNX_FORMAT, PERCEPTION_FORMAT
from imitcli.errors import UserError
from imitcli.learn.policy import Agent
from imitcli.perception.model import Perception
from imitcli.perception.preprocess import PER_FRAME_STD_FLOOR
from imitcli.runs import atomic_path

FORMATS = ("onnx", "torchscript")
SUFFIX = {"onnx": ".onnx", "torchscript": ".ts"}
OPSET = 18


def resize_matrix(size_in: int, size_out: int) -> torch.Tensor:
    """``(size_out, size_in)``: the antialiased bilinear resize of one axis as a matrix.

    The resize of :func:`torch.nn.functional.interpolate` is linear and separable, so applying it to
    the unit vectors gives its matrix; the other axis keeps its size, 2 (an identity: torch 2.14's
    antialiased kernel gives wrong weights for a side of 1).
    """
    eye = torch.eye(size_in).reshape(size_in, 1, size_in, 1).expand(size_in, 1, size_in, 2)
    out = F.interpolate(eye, size=(size_out, 2), mode="bilinear", align_corners=False, antialias=True)
    return out[..., 0].reshape(size_in, size_out).T.contiguous()


def pool_matrix(size_in: int, size_out: int) -> torch.Tensor:
    """``(size_out, size_in)``: adaptive average pooling of one axis as a matrix (its bins' means)."""
    eye = torch.eye(size_in).reshape(size_in, 1, size_in, 1).expand(size_in, 1, size_in, 2)
    return F.adaptive_avg_pool2d(eye, (size_out, 2))[..., 0].reshape(size_in, size_out).T.contiguous()


class FixedAdaptivePool(nn.Module):
    """``AdaptiveAvgPool2d`` for one input size as two matrices: ONNX has no pooling to bins that do
    not divide the map (NatureCNN's 4x4 of a 7x7 map), but a fixed linear map it can run."""

    rows: torch.Tensor
    cols: torch.Tensor

    def __init__(self, in_hw: tuple[int, int], out_hw: tuple[int, int]) -> None:
        super().__init__()
        self.register_buffer("rows", pool_matrix(in_hw[0], out_hw[0]))
        self.register_buffer("cols", pool_matrix(in_hw[1], out_hw[1]).T.contiguous())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Pool ``(N, C, h, w)`` to the fixed bins."""
        return torch.matmul(torch.matmul(self.rows, x), self.cols)


def _fix_adaptive_pools(module: nn.Module, example: torch.Tensor) -> None:
    """Replace each ``AdaptiveAvgPool2d`` in ``module`` by a :class:`FixedAdaptivePool` of its input size."""
    sizes: dict[str, tuple[int, int]] = {}
    hooks = []
    for name, sub in module.named_modules():
        if isinstance(sub, nn.AdaptiveAvgPool2d):

            def record(m: nn.Module, args: tuple[torch.Tensor, ...], name: str = name) -> None:
                sizes[name] = (int(args[0].shape[-2]), int(args[0].shape[-1]))

            hooks.append(sub.register_forward_pre_hook(record))
    with torch.no_grad():
        module(example)
    for hook in hooks:
        hook.remove()
    for name, in_hw in sizes.items():
        parent_name, _, child = name.rpartition(".")
        parent = module.get_submodule(parent_name) if parent_name else module
        pool = getattr(parent, child)
        out = pool.output_size
        out_hw = (out, out) if isinstance(out, int) else (int(out[0]), int(out[1]))
        setattr(parent, child, FixedAdaptivePool(in_hw, out_hw))


class PerceptionGraph(nn.Module):
    """uint8 frames -> hypervector: preprocessing and the frozen perception in exportable operations."""

    rows: torch.Tensor
    cols: torch.Tensor
    mean: torch.Tensor
    std: torch.Tensor

    def __init__(self, perception: Perception, frame_shape: tuple[int, int]) -> None:
        super().__init__()
        # A copy: the export swaps modules and must leave the perception as it was.
        p = copy.deepcopy(perception)
        self.perception = p
        height, width = frame_shape
        size = p.input_size
        self.resize = (height, width) != (size, size)
        self.register_buffer("rows", resize_matrix(height, size))  # (S, H)
        self.register_buffer("cols", resize_matrix(width, size).T.contiguous())  # (W, S)
        self.per_frame = p.normalisation == "per_frame"
        self.register_buffer("mean", torch.tensor(p.mean, dtype=torch.float32).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(p.std, dtype=torch.float32).view(1, 3, 1, 1))
        self.pixels = size * size
        _fix_adaptive_pools(p, torch.zeros((1, 3, size, size)))

    def preprocess(self, frames: torch.Tensor) -> torch.Tensor:
        """uint8 ``(N, H, W, 3)`` -> the network input ``(N, 3, S, S)``."""
        x = frames.permute(0, 3, 1, 2).to(torch.float32) / 255.0
        if self.resize:
            x = torch.matmul(torch.matmul(self.rows, x), self.cols)
        if self.per_frame:
            m = x.mean(dim=(2, 3), keepdim=True)
            var = (x - m).pow(2).sum(dim=(2, 3), keepdim=True) / (self.pixels - 1)  # torch.std's (unbiased)
            return (x - m) / var.sqrt().clamp_min(PER_FRAME_STD_FLOOR)
        return (x - self.mean) / self.std

    def forward(self, frames: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        """Frames -> hypervector ``(N, D)``."""
        return self.perception(self.preprocess(frames))


class PolicyGraph(PerceptionGraph):
    """uint8 frames -> (steer, throttle, hypervector), the Agent's computation in exportable operations.

    With ``head.memory`` k the graph has a second input, ``memory`` ``(N, k D)``: the k hypervectors
    before each frame, newest first (:mod:`imitcli.memory`), which the caller keeps; the heads read
    the frame's hypervector and them side by side.
    """

    def __init__(self, agent: Agent, frame_shape: tuple[int, int]) -> None:
        super().__init__(agent.perception, frame_shape)
        self.heads = copy.deepcopy(agent.heads)

    def forward(  # type: ignore[override]
        self, frames: torch.Tensor, memory: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Frames (and memory) -> steer ``(N,)``, throttle ``(N,)``, hypervector ``(N, D)``."""
        h = self.perception(self.preprocess(frames))
        steer, throttle = self.heads(h if memory is None else torch.cat([h, memory], dim=1))
        return steer, throttle, h


def graph_of(agent: Agent) -> PolicyGraph:
    """The exportable graph of ``agent`` (eval mode, no gradients); needs the manifest's frame shape."""
    shape = agent.manifest.get("frame_shape")
    if not shape:
        raise UserError("export: the policy has no frame_shape in its manifest; export a policy saved by train")
    graph = PolicyGraph(agent, (int(shape[0]), int(shape[1]))).eval()
    graph.requires_grad_(False)
    return graph


def _example(frame_shape: Sequence[int], memory_size: int = 0) -> tuple[torch.Tensor, ...]:
    """Example inputs of a graph: two frames, and their memory rows when the heads have memory."""
    frames = torch.zeros((2, int(frame_shape[0]), int(frame_shape[1]), 3), dtype=torch.uint8)
    return (frames, torch.zeros((2, memory_size))) if memory_size else (frames,)


def memory_size(agent: Agent) -> int:
    """Length of the ``memory`` input of ``agent``'s graph: k hypervectors (0 without memory)."""
    return agent.memory * agent.heads.hypervector_size


def _onnx_model(
    graph: nn.Module,
    frame_shape: Sequence[int],
    outputs: list[str],
    meta: dict[str, str],
    doc: str,
    memory: int = 0,
) -> Any:
    """``graph`` traced to ONNX with a dynamic batch, ``meta`` in its metadata; checked by ``onnx.checker``.
    ``memory`` > 0: the graph's second input, ``memory`` of that many values a row."""
    import io

    import onnx

    inputs = ["frames", "memory"] if memory else ["frames"]
    buffer = io.BytesIO()
    with torch.no_grad():
        torch.onnx.export(
            graph,
            _example(frame_shape, memory),
            buffer,  # type: ignore[arg-type]  # the TorchScript exporter writes to any binary file object
            input_names=inputs,
            output_names=outputs,
            dynamic_axes={name: {0: "batch"} for name in [*inputs, *outputs]},
            opset_version=OPSET,
            dynamo=False,
        )
    model = onnx.load_from_string(buffer.getvalue())
    for key, value in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    model.producer_name = "imitcli"
    model.doc_string = doc
    onnx.checker.check_model(model, full_check=True)
    return model


def policy_onnx(agent: Agent) -> Any:
    """``agent`` as an ONNX model: frames -> steer, throttle, hypervector, its manifest in the metadata."""
    meta = {"imitcli_format": ONNX_FORMAT, MANIFEST_KEY: json.dumps(agent.manifest, sort_keys=True)}
    memory = f", memory (N, {agent.memory} x D)" if agent.memory else ""
    doc = f"imitcli policy: uint8 frames (N, H, W, 3){memory} -> steer, throttle, hypervector"
    outputs = ["steer", "throttle", "hypervector"]
    return _onnx_model(graph_of(agent), agent.manifest["frame_shape"], outputs, meta, doc, memory_size(agent))


def perception_onnx(perception: Perception, frame_shape: tuple[int, int]) -> Any:
    """A perception as an ONNX model: frames of ``frame_shape`` -> hypervector (the torch-free ``deploy --train``)."""
    graph = PerceptionGraph(perception, frame_shape).eval()
    graph.requires_grad_(False)
    manifest = {**perception.manifest(), "frame_shape": [int(frame_shape[0]), int(frame_shape[1])]}
    meta = {"imitcli_format": PERCEPTION_FORMAT, MANIFEST_KEY: json.dumps(manifest, sort_keys=True)}
    doc = "imitcli perception: uint8 frames (N, H, W, 3) -> hypervector"
    return _onnx_model(graph, frame_shape, ["hypervector"], meta, doc)


def export_onnx(agent: Agent, out: Path) -> Path:
    """Write ``agent`` as an ONNX model with its manifest in the metadata; checked by ``onnx.checker``."""
    model = policy_onnx(agent)
    with atomic_path(out) as tmp:
        tmp.write_bytes(model.SerializeToString())
    return out


def export_torchscript(agent: Agent, out: Path) -> Path:
    """Write ``agent`` as a traced TorchScript module; ``imitcli_manifest.json`` rides as an extra file."""
    graph = graph_of(agent)
    with torch.no_grad():
        traced = torch.jit.trace(graph, _example(agent.manifest["frame_shape"], memory_size(agent)), check_trace=False)
    extra = {f"{MANIFEST_KEY}.json": json.dumps(agent.manifest, sort_keys=True)}
    with atomic_path(out) as tmp:
        torch.jit.save(traced, str(tmp), _extra_files=extra)
    return out


def parse_frame_shape(text: str) -> tuple[int, int]:
    """``HxW`` (e.g. ``128x128``) -> (height, width).

    Raises:
        UserError: anything else, in one line.
    """
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() and int(p) > 0 for p in parts):
        raise UserError(f"export: --frame-shape {text}: give HEIGHTxWIDTH in pixels, e.g. 128x128")
    return int(parts[0]), int(parts[1])


def is_perception_checkpoint(path: Path) -> bool:
    """Whether ``path`` is a perception checkpoint (``runs/perception_cache/<backbone>-<key>.pt``)."""
    from imitcli.perception.checkpoint import CHECKPOINT_FORMAT, load_tensors

    if not path.is_file():
        return False
    try:
        payload = load_tensors(path)
    except Exception:  # not a torch file: Agent.load names it in one line
        return False
    return isinstance(payload, dict) and payload.get("format") == CHECKPOINT_FORMAT


def export_policy(
    policy: Path,
    fmt: str,
    out: Path | None = None,
    frame_shape: tuple[int, int] | None = None,
    quantize: str | None = None,
    calibration_frames: int = 64,
) -> Path:
    """Export the policy (or perception checkpoint) ``policy`` in ``fmt`` to ``out`` (default: beside it).

    A perception checkpoint (``runs/perception_cache/<backbone>-<key>.pt``) becomes a hypervector-only
    ONNX graph for frames of ``frame_shape`` (default: the camera config's). ``quantize="int8"``
    writes the ONNX graph with onnxruntime's static int8 quantisation, calibrated on scene frames
    rendered by the simulator (:mod:`imitcli.deploy.quantize`).

    Raises:
        UserError: an unknown format, a file that is neither a policy nor a perception checkpoint, or an
            output path of another type.
    """
    from imitcli.perception.checkpoint import load_perception

    if fmt not in FORMATS:
        raise UserError(f"export: --format {fmt} is not one of {', '.join(FORMATS)}")
    if quantize not in (None, "int8"):
        raise UserError(f"export: --quantize {quantize} is not supported; use --quantize int8 (or leave it out)")
    if quantize and fmt != "onnx":
        raise UserError("export: --quantize int8 is for --format onnx (onnxruntime's static quantisation)")
    suffix = ".int8.onnx" if quantize else SUFFIX[fmt]
    target = out if out is not None else policy.with_suffix(suffix)
    if target.suffix != SUFFIX[fmt]:
        raise UserError(f"export: --out {target} must end in {SUFFIX[fmt]} for --format {fmt}")
    if is_perception_checkpoint(policy):
        if fmt != "onnx":
            raise UserError("export: a perception checkpoint exports as --format onnx only (hypervector output)")
        from imitcli.config import CameraConfig

        shape = frame_shape or (CameraConfig().height, CameraConfig().width)
        model = perception_onnx(load_perception(policy), shape)
    else:
        if frame_shape is not None:
            raise UserError("export: --frame-shape is for a perception checkpoint; a policy keeps its own frame shape")
        agent = Agent.load(policy)
        if fmt == "torchscript":
            return export_torchscript(agent, target)
        model = policy_onnx(agent)
    if quantize:
        from imitcli.deploy.quantize import quantize_int8

        model = quantize_int8(model, calibration_frames)
    with atomic_path(target) as tmp:
        tmp.write_bytes(model.SerializeToString())
    return target
