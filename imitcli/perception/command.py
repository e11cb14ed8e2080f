"""The bodies of `imitcli pretrain` and `imitcli describe` (the CLI and Hydra apps only call these)."""

from __future__ import annotations

import contextlib
import json
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from imitcli.perception.cache import find_checkpoint, load_or_pretrain
from imitcli.perception.describe import describe_model
from imitcli.storage import write_text
from imitcli.threads import apply_threads


def format_r2(report: dict[str, Any]) -> str:
    """The held-out R^2 table of a pretrain report, one target a line."""
    before = report.get("r2_heldout_before", {})
    within = report.get("r2_within", {})
    scene = report.get("r2_heldout_scene", {})
    trained = report.get("r2_heldout_trained_readout", {})
    nan = float("nan")
    lines = [
        f"R^2 of a ridge read-out of the hypervector (fitted on {report.get('readout_images', '?')} images of "
        f"unseen drives of the training looks) on (b) the held-out conditions "
        f"({', '.join(report.get('heldout_conditions', []))}) before and after training, (a) other unseen drives "
        f"of the training looks, and (c) the held-out scenes ({', '.join(report.get('heldout_scenes', [])) or 'none'})"
        "; "
        "(b*) is (b) with the read-out fitted on the trained layers' own images"
    ]
    lines.append(f"{'target':<20}{'(b) before':>12}{'(b) after':>12}{'(a) known':>12}{'(c) new scene':>15}{'(b*)':>8}")
    for name, value in report.get("r2_heldout", {}).items():
        lines.append(
            f"{name:<20}{before.get(name, nan):>12.3f}{value:>12.3f}{within.get(name, nan):>12.3f}"
            f"{scene.get(name, nan):>15.3f}{trained.get(name, nan):>8.3f}"
        )
    return "\n".join(lines)


def run_pretrain(cfg: Any, out: Path) -> None:
    """`imitcli pretrain`: find or make the perception checkpoint, print and save its report."""
    apply_threads(cfg.threads)
    path, cached = find_checkpoint(cfg)
    perception = load_or_pretrain(cfg)
    report = perception.report
    out.mkdir(parents=True, exist_ok=True)
    write_text(
        out / "pretrain_report.json",
        json.dumps({"checkpoint": str(path), "cached": cached, **perception.manifest(), "report": report}, indent=2),
    )
    if report:
        print(format_r2(report))
        seconds = report.get("seconds_total")
        if seconds is not None and not cached:
            print(
                f"pretrain took {seconds:.1f} s; frozen parameters identical: {report['frozen_parameters_identical']}"
            )
    print(f"perception checkpoint: {path}")


@contextlib.contextmanager
def _stdout_to_stderr() -> Iterator[None]:
    """Send file descriptor 1 to stderr: pybullet prints its build time from C on import."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def run_describe(cfg: Any) -> str:
    """`imitcli describe`: the composed model as indented JSON (stdout holds only the JSON)."""
    apply_threads(cfg.threads)
    with _stdout_to_stderr():
        description = describe_model(cfg)
    return json.dumps(description, indent=2)
