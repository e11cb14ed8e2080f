"""`imitcli export POLICY --format onnx|torchscript`: a saved policy as one graph for the robot.

The graph is the whole :class:`~imitcli.learn.policy.Agent`: uint8 frames ``(N, H, W, 3)`` in
(the policy's frame shape), then the preprocessing of :func:`~imitcli.perception.preprocess_frames`
(the antialiased bilinear resize as two fixed matrices, which is what that resize is for one frame
size; then the fixed mean/std or the per-frame standardisation), the perception and both heads; out
come ``steer`` ``(N,)``, ``throttle`` ``(N,)`` and ``hypervector`` ``(N, D)``. The policy's manifest
(backbone, weights, preprocessing, input size, normalisation, perception key, frame shape, head)
travels in the ONNX metadata (``imitcli_manifest``) and in the TorchScript file's extra files.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from imitcli.deploy.onnx_policy import MANIFEST_KEY, ONNX_FORMAT
from imitcli.errors import UserError
from imitcli.learn.policy import Agent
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


class PolicyGraph(nn.Module):
    """uint8 frames -> (steer, throttle, hypervector), the Agent's computation in exportable operations."""

    rows: torch.Tensor
    cols: torch.Tensor
    mean: torch.Tensor
    std: torch.Tensor

    def __init__(self, agent: Agent, frame_shape: tuple[int, int]) -> None:
        super().__init__()
        # A copy: the export swaps modules and must leave the agent as it was.
        p = copy.deepcopy(agent.perception)
        self.perception = p
        self.heads = copy.deepcopy(agent.heads)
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

    def forward(self, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Frames -> steer ``(N,)``, throttle ``(N,)``, hypervector ``(N, D)``."""
        h = self.perception(self.preprocess(frames))
        steer, throttle = self.heads(h)
        return steer, throttle, h


def graph_of(agent: Agent) -> PolicyGraph:
    """The exportable graph of ``agent`` (eval mode, no gradients); needs the manifest's frame shape."""
    shape = agent.manifest.get("frame_shape")
    if not shape:
        raise UserError("export: the policy has no frame_shape in its manifest; export a policy saved by train")
    graph = PolicyGraph(agent, (int(shape[0]), int(shape[1]))).eval()
    graph.requires_grad_(False)
    return graph


def _example(agent: Agent) -> torch.Tensor:
    height, width = agent.manifest["frame_shape"]
    return torch.zeros((2, int(height), int(width), 3), dtype=torch.uint8)


def export_onnx(agent: Agent, out: Path) -> Path:
    """Write ``agent`` as an ONNX model with its manifest in the metadata; checked by ``onnx.checker``."""
    import io

    import onnx

    graph = graph_of(agent)
    buffer = io.BytesIO()
    with torch.no_grad():
        torch.onnx.export(
            graph,
            (_example(agent),),
            buffer,  # type: ignore[arg-type]  # the TorchScript exporter writes to any binary file object
            input_names=["frames"],
            output_names=["steer", "throttle", "hypervector"],
            dynamic_axes={
                "frames": {0: "batch"},
                "steer": {0: "batch"},
                "throttle": {0: "batch"},
                "hypervector": {0: "batch"},
            },
            opset_version=OPSET,
            dynamo=False,
        )
    model = onnx.load_from_string(buffer.getvalue())
    for key, value in (("imitcli_format", ONNX_FORMAT), (MANIFEST_KEY, json.dumps(agent.manifest, sort_keys=True))):
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    model.producer_name = "imitcli"
    model.doc_string = "imitcli policy: uint8 frames (N, H, W, 3) -> steer, throttle, hypervector"
    onnx.checker.check_model(model, full_check=True)
    with atomic_path(out) as tmp:
        tmp.write_bytes(model.SerializeToString())
    return out


def export_torchscript(agent: Agent, out: Path) -> Path:
    """Write ``agent`` as a traced TorchScript module; ``imitcli_manifest.json`` rides as an extra file."""
    graph = graph_of(agent)
    with torch.no_grad():
        traced = torch.jit.trace(graph, (_example(agent),), check_trace=False)
    extra = {f"{MANIFEST_KEY}.json": json.dumps(agent.manifest, sort_keys=True)}
    with atomic_path(out) as tmp:
        torch.jit.save(traced, str(tmp), _extra_files=extra)
    return out


def export_policy(policy: Path, fmt: str, out: Path | None = None) -> Path:
    """Export the policy file ``policy`` in ``fmt`` to ``out`` (default: beside it, ``.onnx`` / ``.ts``).

    Raises:
        UserError: an unknown format, a file that is not a policy, or an output path of another type.
    """
    if fmt not in FORMATS:
        raise UserError(f"export: --format {fmt} is not one of {', '.join(FORMATS)}")
    target = out if out is not None else policy.with_suffix(SUFFIX[fmt])
    if target.suffix != SUFFIX[fmt]:
        raise UserError(f"export: --out {target} must end in {SUFFIX[fmt]} for --format {fmt}")
    agent = Agent.load(policy)
    return export_onnx(agent, target) if fmt == "onnx" else export_torchscript(agent, target)
