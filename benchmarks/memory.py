"""Memory: peak RSS of a default-sized training run and of the deploy loop, and dataset bytes per frame.

The training run is ``imitcli train`` in a child process on the default pipeline (128 px camera,
the shipped NatureCNN perception at 96 px, 300 frames per iteration) with fewer iterations; the
quick run drives a random-weight MobileNet at 32 px instead (no perception is shipped for it, and
pretraining is its own benchmark). Peak RSS is the child's VmHWM. Bytes per frame are the run's
``dataset/`` files over its frames.

Usage: python -m benchmarks.memory [--quick]
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from benchmarks.common import Section, Sizes, random_perception_checkpoint, run_measured, script_main

MIB = 1024 * 1024


def training_run(sizes: Sizes, folder: Path) -> dict[str, float]:
    """Run the reduced default training in ``folder``; its wall seconds, peak RSS and dataset size."""
    from imitcli.runs import RunDir

    run_dir = folder / "train"
    cmd = [sys.executable, "-m", "imitcli", "train", f"hydra.run.dir={run_dir}"]
    if sizes.quick:
        ckpt = random_perception_checkpoint(folder / "perception.pt", "mobilenet", 32)
        cmd += ["backbone=mobilenet", f"perception.checkpoint={ckpt}"]
    seconds, rss, _ = run_measured([*cmd, *sizes.train_overrides])
    frames = int(RunDir(run_dir).read_metrics()[-1]["frames_total"])
    dataset = sum(f.stat().st_size for f in (run_dir / "dataset").iterdir() if f.is_file())
    return {"seconds": seconds, "peak_rss_bytes": rss, "frames": frames, "dataset_bytes": dataset}


def run(sizes: Sizes, deploy_rss: int | None = None) -> Section:
    """The memory measurement (``deploy_rss`` comes from the deploy benchmark's child process)."""
    section = Section("memory")
    with tempfile.TemporaryDirectory(prefix="imitcli_bench_") as tmp:
        train = training_run(sizes, Path(tmp))
    what = "quick-sized" if sizes.quick else "default-sized, " + " ".join(o for o in sizes.train_overrides)
    section.add("peak RSS, training run", train["peak_rss_bytes"] / MIB, "MiB", note=what)
    if deploy_rss is not None:
        section.add("peak RSS, deploy loop", deploy_rss / MIB, "MiB", note="agent + BoardLink + emulator")
    per_frame = train["dataset_bytes"] / max(train["frames"], 1)
    section.add("dataset bytes per frame", per_frame, "B", note="hypervector + labels + metadata, npz")
    section.details = {"training": train, "deploy_peak_rss_bytes": deploy_rss}
    return section


def main() -> None:
    """Measure and print."""
    script_main(run, __doc__ or "")


if __name__ == "__main__":
    main()
