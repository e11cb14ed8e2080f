"""`imitcli export POLICY --format onnx|torchscript`: one graph of a saved policy (see imitcli.deploy.export)."""

from __future__ import annotations

from pathlib import Path

from imitcli.errors import UserError


def run_export(policy: Path, fmt: str, out: Path | None = None) -> str:
    """Export ``policy``; return the line to print (what was written and how to run it)."""
    try:
        from imitcli.deploy.export import export_policy
    except ModuleNotFoundError as exc:
        raise UserError(f"export needs {exc.name}; pip install 'imitcli[export]'") from None
    try:
        written = export_policy(policy, fmt, out)
    except ModuleNotFoundError as exc:
        raise UserError(f"export --format {fmt} needs {exc.name}; pip install 'imitcli[export]'") from None
    run = f"imitcli deploy --policy {written}" if fmt == "onnx" else "torch.jit.load"
    return (
        f"wrote {written} ({fmt}: uint8 frames -> steer, throttle, hypervector; manifest in its metadata); run: {run}"
    )
