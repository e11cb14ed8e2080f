"""The default perception shipped inside the package, and where a perception came from.

A checkpoint in ``imitcli/checkpoints/`` is found by the content key of the config that asks for
it, before the cache: a user of the default config never pretrains. ``imitcli pretrain ship=true``
(``make checkpoint``) writes it; ``imitcli pretrain compare_shipped=true`` (``make compare-shipped``)
pretrains afresh and reports how far its R^2 read-outs are from the shipped file's.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

from imitcli.storage import write_text

SHIPPED_DIR = Path(__file__).resolve().parent.parent / "checkpoints"


def shipped_path(backbone_name: str, key: str) -> Path:
    """Where the shipped checkpoint of ``key`` would be."""
    return SHIPPED_DIR / f"{backbone_name}-{key[:16]}.pt"


def shipped_files() -> list[Path]:
    """Every shipped checkpoint."""
    return sorted(SHIPPED_DIR.glob("*.pt"))


def commit() -> str | None:
    """The git commit of the code that runs, ``+changes`` when the checkout has uncommitted edits;
    None outside a git checkout."""
    where = Path(__file__).resolve().parent
    try:
        git = ["git", "-C", str(where)]
        head = subprocess.run([*git, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(
            [*git, "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return head.stdout.strip() + ("+changes" if dirty.stdout.strip() else "")


def provenance(threads: int, device: str = "cpu") -> dict[str, Any]:
    """How a checkpoint is being made here: command, commit, torch threads, device, versions, machine, date."""
    import numpy
    import torch

    from imitcli.device import describe_device

    return {
        "command": " ".join(["imitcli", *sys.argv[1:]]) if Path(sys.argv[0]).name == "imitcli" else " ".join(sys.argv),
        "commit": commit(),
        "threads": threads,
        "device": describe_device(device),
        "torch": torch.__version__,
        "numpy": numpy.__version__,
        "python": platform.python_version(),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }


def ship(path: Path, log: Any = print) -> Path:
    """Copy the checkpoint ``path`` (and its ``.json``) into the package; other shipped files of
    the same backbone go (one default per backbone). Returns the shipped path."""
    backbone = path.name.split("-")[0]
    SHIPPED_DIR.mkdir(exist_ok=True)
    target = SHIPPED_DIR / path.name
    for old in SHIPPED_DIR.glob(f"{backbone}-*"):
        if old.stem != target.stem:
            old.unlink()
            log(f"removed the older shipped {old.name}")
    for source in (path, path.with_suffix(".json")):
        tmp = SHIPPED_DIR / f".{source.name}.tmp"
        shutil.copyfile(source, tmp)
        os.replace(tmp, SHIPPED_DIR / source.name)
    log(f"shipped {target} ({target.stat().st_size / 1e6:.1f} MB)")
    return target


def compare(fresh: dict[str, Any], shipped: dict[str, Any], same_weights: bool) -> tuple[str, float]:
    """A table of the fresh and shipped R^2 read-outs, (b) held-out conditions and (c) held-out
    scenes per target, and the largest absolute difference."""
    lines = [f"{'target':<20}{'(b) shipped':>12}{'(b) fresh':>11}{'(c) shipped':>13}{'(c) fresh':>11}"]
    worst = 0.0
    for name, value in shipped.get("r2_heldout", {}).items():
        b = fresh.get("r2_heldout", {}).get(name, float("nan"))
        c0 = shipped.get("r2_heldout_scene", {}).get(name, float("nan"))
        c1 = fresh.get("r2_heldout_scene", {}).get(name, float("nan"))
        worst = max([worst, *(abs(x - y) for x, y in ((b, value), (c1, c0)) if x == x and y == y)])
        lines.append(f"{name:<20}{value:>12.3f}{b:>11.3f}{c0:>13.3f}{c1:>11.3f}")
    lines.append(
        f"largest difference {worst:.4f}; weights {'bit-identical' if same_weights else 'differ'} "
        "(threads, library versions and CPU can move the bits)"
    )
    return "\n".join(lines), worst


def write_comparison(out: Path, fresh: dict[str, Any], shipped: dict[str, Any], same: bool, worst: float) -> None:
    """The comparison as JSON in the run folder."""
    write_text(
        out / "compare_shipped.json",
        json.dumps({"largest_difference": worst, "bit_identical": same, "fresh": fresh, "shipped": shipped}, indent=2),
    )
