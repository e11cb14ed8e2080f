"""The bodies of `imitcli pretrain` and `imitcli describe` (the CLI and Hydra apps only call these)."""

from __future__ import annotations

import contextlib
import json
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from imitcli.device import resolve_device
from imitcli.errors import UserError
from imitcli.perception.cache import load_or_pretrain, load_or_pretrain_sections, locate
from imitcli.perception.checkpoint import checkpoint_path, load_perception
from imitcli.perception.describe import describe_model
from imitcli.perception.shipped import compare, ship, write_comparison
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
    """`imitcli pretrain`: find or make the perception checkpoint, print and save its report;
    with ``ship`` also copy it into the package, with ``compare_shipped`` pretrain afresh and
    compare with the shipped file."""
    apply_threads(cfg.threads)
    if cfg.compare_shipped:
        _compare_shipped(cfg, out)
        return
    found = locate(cfg.backbone, cfg.pooling, cfg.perception, cfg.camera, cfg.expert)
    perception = load_or_pretrain(cfg)
    report = perception.report
    out.mkdir(parents=True, exist_ok=True)
    write_text(
        out / "pretrain_report.json",
        json.dumps(
            {"checkpoint": str(found.path), "cached": found.exists, "source": found.source, **perception.manifest(),
             "report": report},
            indent=2,
        ),
    )  # fmt: skip
    if report:
        print(format_r2(report))
        seconds = report.get("seconds_total")
        if seconds is not None and not found.exists:
            print(
                f"pretrain took {seconds:.1f} s; frozen parameters identical: {report['frozen_parameters_identical']}"
            )
    print(f"perception checkpoint ({'made now' if found.source == 'pretrain' else found.source}): {found.path}")
    if cfg.ship:
        if found.source == "shipped":
            print("already shipped with the package under this key")
        else:
            ship(checkpoint_path(cfg.backbone, cfg.perception, str(found.key)))


def _compare_shipped(cfg: Any, out: Path) -> None:
    """Pretrain the config's perception afresh (in the run folder, not the cache) and print how far
    its R^2 read-outs and weights are from the checkpoint shipped under the same key."""
    import dataclasses

    import torch

    found = locate(cfg.backbone, cfg.pooling, cfg.perception, cfg.camera, cfg.expert)
    if found.source != "shipped":
        raise UserError(
            f"no checkpoint is shipped for this config's perception (key {str(found.key)[:16]}); "
            "`make checkpoint` ships one, or use the default config"
        )
    shipped = load_perception(found.path)
    fresh_cfg = dataclasses.replace(cfg.perception, cache_dir=str(out / "fresh"))
    device = resolve_device(cfg.device)
    fresh = load_or_pretrain_sections(
        cfg.backbone, cfg.pooling, fresh_cfg, cfg.camera, cfg.expert, force=True, device=device
    )
    a, b = shipped.state_dict(), fresh.state_dict()
    same = a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    table, worst = compare(fresh.report, shipped.report, same)
    write_comparison(out, fresh.report, shipped.report, same, worst)
    made = shipped.report.get("provenance", {}).get("command", "?")
    print(f"shipped {found.path.name} ({made}) against a fresh pretraining:")
    print(table)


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
