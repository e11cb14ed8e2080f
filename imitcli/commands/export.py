"""`imitcli export POLICY --format onnx|torchscript`: one graph of a saved policy (see imitcli.deploy.export)."""

from __future__ import annotations

from pathlib import Path

from imitcli.errors import UserError


def run_export(
    policy: Path,
    fmt: str,
    out: Path | None = None,
    quantize: str | None = None,
    frame_shape: str | None = None,
    calibration_frames: int = 64,
) -> str:
    """Export ``policy`` (or a perception checkpoint); return the line to print (what was written, how to run it)."""
    if calibration_frames < 1:
        raise UserError(f"export: --calibration-frames {calibration_frames}: must be >= 1")
    try:
        from imitcli.deploy.export import export_policy, is_perception_checkpoint, parse_frame_shape
    except ModuleNotFoundError as exc:
        raise UserError(f"export needs {exc.name}; pip install 'imitcli[export]'") from None
    shape = parse_frame_shape(frame_shape) if frame_shape is not None else None
    try:
        written = export_policy(policy, fmt, out, shape, quantize, calibration_frames)
    except ModuleNotFoundError as exc:
        raise UserError(f"export --format {fmt} needs {exc.name}; pip install 'imitcli[export]'") from None
    kind = f"{fmt}{', int8' if quantize else ''}"
    if is_perception_checkpoint(policy):
        return (
            f"wrote {written} ({kind}: uint8 frames -> hypervector; manifest in its metadata); "
            f"train on the robot with: imitcli deploy --train perception.checkpoint={written} head.solver=ridge"
        )
    run = f"imitcli deploy --policy {written}" if fmt == "onnx" else "torch.jit.load"
    return (
        f"wrote {written} ({kind}: uint8 frames -> steer, throttle, hypervector; manifest in its metadata); run: {run}"
    )
