"""The body of `imitcli adapt SOURCE_MODEL [overrides]`: AdaBN of a policy's or a checkpoint's perception.

Everything a user can get wrong is checked before anything is written: the source model, that its
perception has BatchNorm layers, the output folder, the frame source and its frames. The logic
lives in :mod:`imitcli.perception.adapt`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from imitcli.config import AdaptApp
from imitcli.perception.adapt import (
    adapt_perception,
    check_writable,
    collect_inputs,
    frame_source,
    load_source,
    output_paths,
    require_batchnorm,
    save_adapted,
)
from imitcli.threads import apply_threads


def run_adapt(source_model: str, cfg: AdaptApp, log: Callable[[str], None] = print) -> list[Path]:
    """Adapt the perception of ``source_model`` to the frames ``cfg.adapt`` names; return the files written."""
    apply_threads(cfg.threads)
    a = cfg.adapt
    source = load_source(source_model)
    require_batchnorm(source.perception)
    outputs = output_paths(source, a.out)
    check_writable(outputs)
    frames = frame_source(cfg)
    shape = source.agent.manifest.get("frame_shape") if source.agent is not None else None
    if a.scene and shape and list(shape) != [cfg.camera.height, cfg.camera.width]:
        log(
            f"note: rendering {cfg.camera.width}x{cfg.camera.height} frames, but the policy was trained on "
            f"{shape[1]}x{shape[0]}; set camera.width={shape[1]} camera.height={shape[0]} to match its camera"
        )
    log(f"{source.kind} {source.path}: reading up to {a.frames} frames from {frames.name} ...")
    data = collect_inputs(source.perception, frames, a.frames, a.batch_size)
    adaptation = adapt_perception(source.perception, data, a.batch_size)
    log(adaptation.table())
    log(adaptation.summary())
    written = save_adapted(source, source.perception, outputs)
    if outputs.policy is not None:
        log(f"adapted policy: {outputs.policy}")
    log(f"adapted perception checkpoint: {outputs.perception} (key {source.perception.key[:16]})")
    log(f"report: {outputs.report}")
    return written
