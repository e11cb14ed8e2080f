"""Sweep throughput: smoke runs through ``imitcli sweep`` with the joblib launcher at n_jobs=2 against sequentially.

Both sweeps run the same grid (seeds 0..n-1 of ``+experiment=smoke``) on one random-weight
perception checkpoint, one after the other in child processes. The speed-up (sequential wall time
over parallel) shows whether the per-job thread settings of ``hydra/launcher=parallel`` fit the
cores: near n_jobs when they do, below 1 when the jobs oversubscribe them.

Usage: python -m benchmarks.sweep_speed [--quick]
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from benchmarks.common import Section, Sizes, random_perception_checkpoint, run_measured, script_main


def sweep_seconds(folder: Path, sizes: Sizes, ckpt: Path, launcher: str | None) -> float:
    """Wall seconds of one sweep over the seeds (``launcher`` None: Hydra's basic, sequential)."""
    seeds = ",".join(str(s) for s in range(sizes.sweep_runs))
    cmd = [sys.executable, "-m", "imitcli", "sweep", "+experiment=smoke", f"seed={seeds}"]
    cmd += ["backbone=mobilenet", "backbone.input_size=32"]  # the checkpoint below
    cmd += [f"perception.checkpoint={ckpt}", f"hydra.sweep.dir={folder / (launcher or 'basic')}"]
    if launcher:
        cmd.append(f"hydra/launcher={launcher}")
    seconds, _, _ = run_measured([*cmd, *sizes.sweep_overrides])
    return seconds


def run(sizes: Sizes) -> Section:
    """The sweep measurement."""
    section = Section("sweep")
    with tempfile.TemporaryDirectory(prefix="imitcli_bench_") as tmp:
        folder = Path(tmp)
        ckpt = random_perception_checkpoint(folder / "perception.pt", "mobilenet", 32)
        sequential = sweep_seconds(folder, sizes, ckpt, None)
        parallel = sweep_seconds(folder, sizes, ckpt, "parallel")
    n = sizes.sweep_runs
    section.add(f"{n} smoke runs, sequential", sequential, "s", note="hydra basic launcher")
    section.add(f"{n} smoke runs, joblib n_jobs=2", parallel, "s", note="hydra/launcher=parallel, 1 thread a job")
    section.add("speed-up parallel vs sequential", sequential / parallel, "x", note="2 = ideal on 2 free cores")
    section.details = {"runs": n, "sequential_s": sequential, "parallel_s": parallel}
    return section


def main() -> None:
    """Measure and print."""
    script_main(run, __doc__ or "")


if __name__ == "__main__":
    main()
