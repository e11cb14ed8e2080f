"""Pretraining: the default perception pretrained afresh, its time per step and its peak RSS.

The full run is ``imitcli pretrain compare_shipped=true`` (``make compare-shipped``): the default
recipe from nothing, in a child process, beside the checkpoint shipped with the package, so the
table also gives the largest R^2 difference from the shipped report. The quick run pretrains the
smoke preset's perception into an empty cache. The steps are the report's own timings: the
scene images (rendered by the workers into their files on disk), the network inputs written to
disk, the training epochs (with the BatchNorm re-estimation after them), and the rest (the
held-out scenes' images, the R^2 read-outs before and after). Peak RSS is the child's VmHWM
(the render workers are its children and end before the epochs begin).

Usage: python -m benchmarks.pretrain_speed [--quick]
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path
from typing import Any

from benchmarks.common import Section, Sizes, run_measured, script_main

MIB = 1024 * 1024
WALL_TARGET_S = 360.0  # the aim for the default pretraining on 2 quiet cores
RSS_TARGET_MIB = 1536.0
R2_TARGET = 0.01  # a fresh pretraining's R^2 read-outs within this of the shipped checkpoint's


def pretrain_run(sizes: Sizes, folder: Path) -> dict[str, Any]:
    """Pretrain in a child process under ``folder``; wall seconds, peak RSS and the report."""
    run_dir = folder / "run"
    cmd = [sys.executable, "-m", "imitcli", "pretrain", f"hydra.run.dir={run_dir}"]
    if sizes.quick:
        cmd += ["+experiment=smoke", f"perception.cache_dir={folder / 'cache'}"]
    else:
        cmd += ["compare_shipped=true"]
    seconds, rss, _ = run_measured(cmd)
    if sizes.quick:
        report = json.loads((run_dir / "pretrain_report.json").read_text())["report"]
        difference = None
    else:
        comparison = json.loads((run_dir / "compare_shipped.json").read_text())
        report, difference = comparison["fresh"], comparison["largest_difference"]
    return {"seconds": seconds, "peak_rss_bytes": rss, "report": report, "largest_r2_difference": difference}


def steps(report: dict[str, Any]) -> dict[str, float]:
    """The pretraining's steps in seconds, from its report's timings (they add up to its total)."""
    images, cache, train = (float(report[k]) for k in ("seconds_images", "seconds_cache", "seconds_train"))
    total = float(report["seconds_total"])
    return {
        "scene images (render workers)": images,
        "network inputs to disk": cache,
        "training epochs": train,
        "held-out scenes and R^2 read-outs": max(total - images - cache - train, 0.0),
        "total (the report's)": total,
    }


def run(sizes: Sizes) -> Section:
    """The pretraining measurement."""
    section = Section("pretraining")
    with tempfile.TemporaryDirectory(prefix="imitcli_bench_") as tmp:
        result = pretrain_run(sizes, Path(tmp))
    report = result["report"]
    what = "smoke preset" if sizes.quick else f"default recipe, {report['images']} images, {report['epochs']} epochs"
    for name, seconds in steps(report).items():
        section.add(f"pretraining: {name}", seconds, "s", note=what if name.startswith("total") else "")
    full = not sizes.quick

    def against(name: str, value: float, unit: str, limit: float) -> None:
        """A row held against its aim (the full sizes only: the quick run's figures mean nothing)."""
        section.add(name, value, unit, target=f"<= {limit:g}" if full else "", met=value <= limit if full else None)

    against("pretraining: wall, start-up included", result["seconds"], "s", WALL_TARGET_S)
    against("pretraining: peak RSS", result["peak_rss_bytes"] / MIB, "MiB", RSS_TARGET_MIB)
    if result["largest_r2_difference"] is not None:
        against("pretraining: largest R^2 difference from the shipped", result["largest_r2_difference"], "", R2_TARGET)
    section.details = result
    return section


def main() -> None:
    """Measure and print."""
    script_main(run, __doc__ or "")


if __name__ == "__main__":
    main()
