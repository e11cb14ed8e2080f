"""Label-free adaptation of the perception to a new look: AdaBN (Li et al., 2016).

Each BatchNorm layer of the frozen CNN standardises its channels with running statistics
estimated on the frames the perception was made on. Under another look (light, road colour, a
real camera instead of the simulator's) the activations shift and those statistics stop fitting,
so the hypervectors drift away from what the heads were trained on. AdaBN re-estimates the
running mean and variance of every BatchNorm layer on unlabelled frames of the new look, with
:func:`~imitcli.perception.batchnorm.reestimate_batchnorm`; no label is needed and every
parameter (every weight, BatchNorm's own scale and shift included) stays bit-identical.

Frames come from the sources of :mod:`.frames` (a video, a folder, the simulator, a camera's read
function). They are hashed as read and turned into network inputs by the perception's own
preprocessing (:meth:`~imitcli.perception.model.Perception.input_batches`). The adapted
perception gets its own content key: a hash of the source's key and of the frames used.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from imitcli.errors import ConfigError, UserError
from imitcli.perception.batchnorm import batchnorm_layers, reestimate_batchnorm
from imitcli.perception.frames import FrameSource, folder_source, scene_source, video_source
from imitcli.perception.model import Perception

# Bump when a change here changes what the same source and frames produce (it is part of the key).
ADAPT_VERSION = 1
STATISTICS = ("running_mean", "running_var")
Log = Callable[[str], None]


# ------------------------------------------------------------------------------- network inputs
@dataclass
class FrameInputs:
    """The frames used, as network inputs, and what identifies them."""

    inputs: torch.Tensor  # (N, 3, S, S), the perception's preprocessing of each frame
    count: int
    digest: str  # sha256 over every frame's shape and bytes, in order
    source: str
    shapes: list[list[int]]  # the distinct frame shapes, (H, W)


def collect_inputs(perception: Perception, source: FrameSource, limit: int, chunk: int = 64) -> FrameInputs:
    """Read at most ``limit`` frames of ``source``, hash them and preprocess them for ``perception``.

    Frames are preprocessed chunk by chunk as they arrive (a long video of large frames is never
    held whole), and frames of different sizes are fine: each is resized by the preprocessing.

    Raises:
        UserError: the source gave no frame, or a frame that is not RGB uint8.
    """
    if limit < 1:
        raise ValueError(f"limit={limit}: at least one frame is needed")
    digest = hashlib.sha256()
    parts: list[torch.Tensor] = []
    pending: list[np.ndarray] = []
    shapes: list[list[int]] = []
    count = 0

    def flush() -> None:
        if pending:
            parts.extend(perception.input_batches(np.stack(pending), chunk))
            pending.clear()

    try:
        for frame in itertools.islice(source.frames, limit):
            frame = np.ascontiguousarray(frame)
            if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
                raise UserError(f"{source.name}: frame {count} is {frame.dtype} {frame.shape}, not RGB uint8 (H, W, 3)")
            if pending and pending[0].shape != frame.shape:
                flush()
            if list(frame.shape[:2]) not in shapes:
                shapes.append(list(frame.shape[:2]))
            digest.update(repr(frame.shape).encode())
            digest.update(frame.tobytes())
            pending.append(frame)
            count += 1
            if len(pending) == chunk:
                flush()
        flush()
    finally:
        close = getattr(source.frames, "close", None)
        if close is not None:
            close()  # release a video or close the simulator now, not at garbage collection
    if not count:
        raise UserError(source.empty)
    return FrameInputs(torch.cat(parts), count, digest.hexdigest(), source.name, shapes)


# ------------------------------------------------------------------------------------------ AdaBN
def named_batchnorm_layers(perception: Perception) -> list[tuple[str, nn.modules.batchnorm._BatchNorm]]:
    """Every BatchNorm layer of the trunk with its name in the trunk's state dict (``layers.0.bn``)."""
    names = {id(m): n for n, m in perception.trunk.body.named_modules()}
    return [(names.get(id(bn), f"batchnorm_{i}"), bn) for i, bn in enumerate(batchnorm_layers(perception.trunk))]


def require_batchnorm(perception: Perception) -> None:
    """Refuse a perception whose trunk has no BatchNorm (VGG19): AdaBN would change nothing.

    Raises:
        UserError: one line naming the backbone and what to use instead.
    """
    if not batchnorm_layers(perception.trunk):
        raise UserError(
            f"the {perception.backbone} perception has no BatchNorm layers, so AdaBN has no statistics to "
            "re-estimate; adapt a mobilenet or inceptionv3 perception instead"
        )


def source_key(perception: Perception) -> str:
    """The perception's content key, or a digest of its weights when it came from no checkpoint."""
    if perception.key:
        return perception.key
    digest = hashlib.sha256()
    for name, tensor in sorted(perception.state_dict().items()):
        digest.update(name.encode())
        digest.update(tensor.detach().contiguous().numpy().tobytes())
    return f"weights:{digest.hexdigest()}"


def adapted_key(key: str, data: FrameInputs, batch_size: int) -> str:
    """The content key of ``key``'s perception adapted on ``data``: sha256 of both (and of the method)."""
    payload = {
        "method": ["adabn", ADAPT_VERSION],
        "source_key": key,
        "frames": data.count,
        "frames_sha256": data.digest,
        "batch_size": batch_size,
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def _relative(new: torch.Tensor, old: torch.Tensor) -> float | None:
    """||new - old|| / ||old||, or None when the old statistics are all zero."""
    norm = float(torch.linalg.vector_norm(old.double()))
    if norm == 0.0:
        return None
    return float(torch.linalg.vector_norm(new.double() - old.double())) / norm


def _summary(values: list[float | None]) -> dict[str, float | None]:
    known = [v for v in values if v is not None]
    return {"mean": sum(known) / len(known) if known else None, "max": max(known) if known else None}


@dataclass
class Adaptation:
    """What AdaBN did: the report (also kept in the adapted perception's ``report["adaptation"]``)."""

    report: dict[str, Any]

    def summary(self) -> str:
        """One line: how far the statistics moved, over all layers."""
        r = self.report
        moved = ", ".join(f"{stat} {_fmt(r[stat]['mean'])} mean / {_fmt(r[stat]['max'])} max" for stat in STATISTICS)
        return (
            f"AdaBN on {r['frames']} frames ({r['frame_source']}): the BatchNorm statistics moved by {moved} "
            f"(||new - old|| / ||old|| over {r['batchnorm_layers']} layers); every parameter unchanged"
        )

    def table(self) -> str:
        """Per layer the relative change of running_mean and running_var, then their mean and max."""
        rows = [(layer["name"], layer["running_mean"], layer["running_var"]) for layer in self.report["layers"]]
        width = max([len(name) for name, _, _ in rows] + [24])
        lines = [
            "relative change of the BatchNorm statistics, ||new - old|| / ||old||",
            f"{'layer':<{width}}{'running_mean':>14}{'running_var':>14}",
        ]
        lines += [f"{name:<{width}}{_fmt(m):>14}{_fmt(v):>14}" for name, m, v in rows]
        r = self.report
        for which in ("mean", "max"):
            label = f"{which} over {len(rows)} layers"
            lines.append(f"{label:<{width}}{_fmt(r['running_mean'][which]):>14}{_fmt(r['running_var'][which]):>14}")
        return "\n".join(lines)


def _fmt(value: float | None) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.4f}"


def _statistics(bn: nn.modules.batchnorm._BatchNorm) -> tuple[torch.Tensor, torch.Tensor]:
    assert bn.running_mean is not None and bn.running_var is not None  # track_running_stats layers only
    return bn.running_mean, bn.running_var


@torch.no_grad()
def adapt_perception(perception: Perception, data: FrameInputs, batch_size: int = 64) -> Adaptation:
    """AdaBN in place: re-estimate every BatchNorm layer's running statistics on ``data``.

    The inputs are split into near-equal batches of at most ``batch_size`` frames whose statistics
    are averaged (:func:`~imitcli.perception.batchnorm.reestimate_batchnorm`). Parameters and every
    other buffer are untouched (checked); the perception gets its new content key, and its report
    becomes ``{"adaptation": <the report>, "source_report": <the old report>}``.

    Raises:
        UserError: no BatchNorm layer, or too few frames to estimate a variance.
    """
    require_batchnorm(perception)
    named = named_batchnorm_layers(perception)
    key = source_key(perception)
    old = {name: tuple(s.clone() for s in _statistics(bn)) for name, bn in named}
    saved = {k: v.clone() for k, v in perception.state_dict().items()}
    bn_buffers = {id(b) for _, bn in named for b in bn.buffers(recurse=False)}
    kept = {
        n: t.clone()
        for n, t in [*perception.named_parameters(), *perception.named_buffers()]
        if id(t) not in bn_buffers
    }
    t0 = time.perf_counter()
    batches = list(torch.tensor_split(data.inputs, math.ceil(data.count / batch_size)))
    try:
        seen = reestimate_batchnorm(perception, batches)
    except ValueError as exc:  # a batch of one frame whose feature map is 1x1 has no variance
        perception.load_state_dict(saved)
        perception.freeze()
        raise UserError(
            f"{data.source}: {data.count} frame(s) are too few to estimate BatchNorm statistics "
            f"({str(exc).splitlines()[0]}); use more frames"
        ) from None
    seconds = time.perf_counter() - t0
    now = dict([*perception.named_parameters(), *perception.named_buffers()])
    changed = sorted(n for n, t in kept.items() if not torch.equal(t, now[n]))
    if changed:  # reestimate_batchnorm only runs forward passes; anything else is a bug
        raise RuntimeError(f"AdaBN changed more than BatchNorm statistics: {changed[:3]}")
    layers: list[dict[str, Any]] = []
    for name, bn in named:
        mean, var = _statistics(bn)
        layers.append(
            {"name": name, "running_mean": _relative(mean, old[name][0]), "running_var": _relative(var, old[name][1])}
        )
    new_key = adapted_key(key, data, batch_size)
    report: dict[str, Any] = {
        "method": "AdaBN (Li et al. 2016): BatchNorm running statistics re-estimated on unlabelled frames",
        "version": ADAPT_VERSION,
        "backbone": perception.backbone,
        "input_size": perception.input_size,
        "frame_source": data.source,
        "frames": seen,
        "frame_shapes": data.shapes,
        "frames_sha256": data.digest,
        "batch_size": batch_size,
        "batches": len(batches),
        "source_key": key,
        "key": new_key,
        "batchnorm_layers": len(named),
        "parameters_identical": True,
        "layers": layers,
        "running_mean": _summary([layer["running_mean"] for layer in layers]),
        "running_var": _summary([layer["running_var"] for layer in layers]),
        "seconds": round(seconds, 3),
    }
    perception.report = {"adaptation": report, "source_report": perception.report}
    perception.key = new_key
    perception.freeze()
    return Adaptation(report)


# --------------------------------------------------------------------------- source and outputs
@dataclass
class SourceModel:
    """What `imitcli adapt` was given: a policy (perception + heads) or a perception checkpoint."""

    path: Path
    perception: Perception
    agent: Any | None = None  # imitcli.learn.policy.Agent for a policy

    @property
    def kind(self) -> str:
        """``policy`` or ``perception``."""
        return "policy" if self.agent is not None else "perception"


SOURCE_HINT = "pass a policy (runs/<run>/policies/pi_N.pt) or a perception checkpoint (runs/perception_cache/*.pt)"


def load_source(value: str | Path) -> SourceModel:
    """Read a saved policy or a perception checkpoint, whichever the file is.

    Raises:
        UserError: a missing, damaged or foreign file, in one line.
    """
    from imitcli.learn.policy import POLICY_FORMAT, Agent
    from imitcli.perception.checkpoint import CHECKPOINT_FORMAT, load_perception, load_tensors

    path = Path(value).expanduser()
    if not path.is_file():
        raise UserError(f"source model {value}: no such file; {SOURCE_HINT}")
    try:
        payload = load_tensors(path)
    except Exception as exc:  # truncated, not ours, or pickled objects we do not execute
        raise UserError(f"cannot read source model {path} ({type(exc).__name__}: damaged?); {SOURCE_HINT}") from None
    fmt = payload.get("format") if isinstance(payload, dict) else None
    if fmt == POLICY_FORMAT:
        agent = Agent.load(path)
        return SourceModel(path, agent.perception, agent)
    if fmt == CHECKPOINT_FORMAT:
        return SourceModel(path, load_perception(path))
    raise UserError(f"{path} is neither an imitcli policy nor a perception checkpoint; {SOURCE_HINT}")


@dataclass
class Outputs:
    """Where the adapted files go: the perception checkpoint and, for a policy, the policy."""

    perception: Path
    policy: Path | None = None

    @property
    def report(self) -> Path:
        """The JSON beside the main output (the policy's, or the perception checkpoint's)."""
        return (self.policy or self.perception).with_suffix(".json")

    def paths(self) -> list[Path]:
        """Every file that will be written."""
        main = [self.perception, self.perception.with_suffix(".json")]
        return main + ([self.policy, self.policy.with_suffix(".json")] if self.policy else [])


def output_paths(source: SourceModel, out: str | None) -> Outputs:
    """``adapt.out`` or ``<stem>_adapted.pt`` next to the source; a policy's perception as ``<stem>_perception.pt``.

    Raises:
        UserError: an output that is not a ``.pt`` file, or one that would overwrite the source.
    """
    target = Path(out).expanduser() if out else source.path.with_name(f"{source.path.stem}_adapted.pt")
    if target.suffix != ".pt":
        raise UserError(f"adapt.out={out}: name a .pt file (a .json report is written beside it)")
    outputs = (
        Outputs(target.with_name(f"{target.stem}_perception.pt"), target)
        if source.agent is not None
        else Outputs(target)
    )
    for path in outputs.paths():
        if path.resolve() == source.path.resolve():
            raise UserError(f"adapt.out={out}: {path} is the source model itself; choose another file")
    return outputs


def check_writable(outputs: Outputs) -> None:
    """Make sure every output can be written before anything is: nothing is left half-done.

    Raises:
        UserError: a folder that cannot be created or written, or an output path that is a folder.
    """
    for path in outputs.paths():
        if path.is_dir():
            raise UserError(f"cannot write {path}: it is a folder; set adapt.out=FILE.pt")
        existing = path.parent
        while not existing.exists() and existing != existing.parent:
            existing = existing.parent
        if not existing.is_dir():
            raise UserError(f"cannot write {path}: {existing} is not a folder; set adapt.out=FILE.pt elsewhere")
        try:
            with tempfile.TemporaryFile(dir=existing):
                pass
        except OSError as exc:
            raise UserError(
                f"cannot write {path}: folder {existing} is not writable ({exc.strerror}); "
                "set adapt.out=FILE.pt elsewhere"
            ) from None


def adapted_agent(agent: Any, perception: Perception) -> Any:
    """The policy ``agent``'s heads on the adapted ``perception``, its manifest with the new key."""
    from imitcli.learn.policy import Agent

    adaptation = perception.report.get("adaptation", {})
    extra = {
        "adapted_from": {
            "perception_key": adaptation.get("source_key", ""),
            "frames": adaptation.get("frames"),
            "frame_source": adaptation.get("frame_source", ""),
        }
    }
    return Agent(perception, agent.heads, {**agent.manifest, **perception.manifest(), **extra})


def save_adapted(source: SourceModel, perception: Perception, outputs: Outputs) -> list[Path]:
    """Write the adapted perception checkpoint (and policy), each atomically, with a JSON report beside each."""
    from imitcli.perception.checkpoint import save_perception
    from imitcli.runs import atomic_path, write_json

    save_perception(perception, outputs.perception)
    written = [outputs.perception, outputs.perception.with_suffix(".json")]
    if outputs.policy is not None:
        agent = adapted_agent(source.agent, perception)
        with atomic_path(outputs.policy) as tmp:
            agent.save(tmp)
        write_json(outputs.policy.with_suffix(".json"), {"manifest": agent.manifest, "report": perception.report})
        written += [outputs.policy, outputs.policy.with_suffix(".json")]
    return written


def adapt_from(
    perception: Perception, source: FrameSource, frames: int, batch_size: int = 64, log: Log = print
) -> Adaptation:
    """Read the frames of ``source`` and adapt ``perception`` on them in place (on-robot training uses this)."""
    log(f"AdaBN: reading {frames} frames from {source.name} ...")
    data = collect_inputs(perception, source, frames, batch_size)
    return adapt_perception(perception, data, batch_size)


def frame_source(cfg: Any) -> FrameSource:
    """The frame source an ``adapt`` config section names (exactly one; the schema checked it)."""
    a = cfg.adapt
    if a.video:
        return video_source(a.video)
    if a.folder:
        return folder_source(a.folder)
    if a.scene and a.condition:
        return scene_source(a.scene, a.condition, cfg.camera, cfg.expert, cfg.seed)
    raise ConfigError("config error: adapt: no frame source; give adapt.video, adapt.folder or adapt.scene")
