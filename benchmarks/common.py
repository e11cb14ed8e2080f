"""Shared pieces of the benchmarks: sizes, result rows, timing, the machine description, test frames."""

from __future__ import annotations

import json
import os
import platform
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Sizes:
    """How big each benchmark runs: the full sizes are the configured defaults, quick ones are tiny."""

    quick: bool
    camera: int  # frame side in pixels
    input_size: int  # network input side (each backbone's own minimum applies)
    backbones: tuple[str, ...]
    batch: int  # the large batch of the extraction benchmark
    reps: int  # timed calls per extraction figure
    rollout_frames: int
    rollout_repeats: int
    eval_episodes: int
    iteration_frames: tuple[int, int]  # (f, eval frames) of one DAgger iteration's driving
    retrain_rows: tuple[int, ...]
    real_rows: int  # rows of real hypervectors the retraining data is tiled from
    finetune_frames: int  # frames the one-epoch CNN fine-tuning is timed on
    deploy_frames: int
    sustained_seconds: float
    train_overrides: tuple[str, ...]
    sweep_runs: int
    sweep_overrides: tuple[str, ...]

    @classmethod
    def make(cls, quick: bool) -> Sizes:
        """The full (configured-default) or the quick (CI) sizes."""
        if quick:
            return cls(
                quick=True,
                camera=32,
                input_size=32,
                backbones=("mobilenet", "vgg19", "inceptionv3"),
                batch=4,
                reps=2,
                rollout_frames=10,
                rollout_repeats=1,
                eval_episodes=2,
                iteration_frames=(10, 6),
                retrain_rows=(100, 1000),
                real_rows=40,
                finetune_frames=8,
                deploy_frames=20,
                sustained_seconds=1.0,
                train_overrides=(
                    "camera=small",
                    "backbone.input_size=32",
                    "dagger.iterations=1",
                    "dagger.frames=10",
                    "dagger.eval_episodes=1",
                    "dagger.eval_frames=5",
                ),
                sweep_runs=2,
                sweep_overrides=(
                    "dagger.iterations=1",
                    "dagger.frames=5",
                    "dagger.eval_episodes=1",
                    "dagger.eval_frames=5",
                ),
            )
        return cls(
            quick=False,
            camera=128,
            input_size=96,
            backbones=("mobilenet", "vgg19", "inceptionv3"),
            batch=32,
            reps=20,
            rollout_frames=60,
            rollout_repeats=2,
            eval_episodes=3,
            iteration_frames=(300, 200),  # conf/dagger/default.yaml
            retrain_rows=(1_000, 10_000, 100_000),
            real_rows=500,
            finetune_frames=128,
            deploy_frames=1000,  # p99 is then the 10th-slowest of 1000, not the 2nd of 200
            sustained_seconds=10.0,
            # The default run (128 px camera, NatureCNN at 96 px, 300 frames per iteration) with fewer iterations.
            train_overrides=("dagger.iterations=2", "dagger.eval_episodes=1", "dagger.eval_frames=100"),
            sweep_runs=4,
            sweep_overrides=(),
        )


@dataclass
class Row:
    """One line of the table: a figure, its unit, and the target it is held against (if any)."""

    benchmark: str
    name: str
    value: float
    unit: str
    target: str = ""
    met: bool | None = None
    note: str = ""


@dataclass
class Section:
    """What one benchmark measured: table rows and the raw details written to the JSON file."""

    name: str
    rows: list[Row] = field(default_factory=list)
    details: dict[str, Any] = field(default_factory=dict)

    def add(
        self, name: str, value: float, unit: str, target: str = "", met: bool | None = None, note: str = ""
    ) -> None:
        """Append a row."""
        self.rows.append(Row(self.name, name, float(value), unit, target, met, note))

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"name": self.name, "rows": [asdict(r) for r in self.rows], "details": self.details}


def seconds_per_call(fn: Callable[[], object], n: int, warmup: int = 1) -> float:
    """Mean wall seconds of ``fn`` over ``n`` calls after ``warmup`` untimed ones."""
    for _ in range(warmup):
        fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / max(n, 1)


def percentile(values: list[float], q: float) -> float:
    """The ``q``-th percentile (0..100) of ``values``."""
    return float(np.percentile(np.asarray(values, dtype=np.float64), q))


def median(values: list[float]) -> float:
    """Median of a non-empty list."""
    return float(statistics.median(values))


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (or platform's answer elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> dict[str, Any]:
    """What the figures were measured on: CPU, cores, load, thread settings and versions."""
    import pybullet
    import torch

    def version(name: str) -> str:
        from importlib.metadata import PackageNotFoundError
        from importlib.metadata import version as v

        try:
            return v(name)
        except PackageNotFoundError:
            return "not installed"

    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=False
        ).stdout.strip()
    except OSError:
        commit = ""
    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "cores_usable": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else [],
        "torch_threads": torch.get_num_threads(),
        "torch_interop_threads": torch.get_num_interop_threads(),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS", ""),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "torch": torch.__version__,
        "pybullet_numpy": bool(pybullet.isNumpyEnabled()),
        "versions": {n: version(n) for n in ("imitcli", "torch", "torchvision", "pybullet", "numpy", "hydra-core")},
        "git_commit": commit,
    }


def expert_frames(camera: int, n: int, scene: str = "overtake", seed: int = 0) -> np.ndarray:
    """``n`` real camera frames (uint8, ``camera`` px square) of the autopilot driving from random poses."""
    from imitcli.config import CameraConfig
    from imitcli.sim import Autopilot, SimWorld

    rng = np.random.default_rng(seed)
    expert = Autopilot()
    out: list[np.ndarray] = []
    with SimWorld(scene, CameraConfig(width=camera, height=camera), seed=seed) as world:
        while len(out) < n:
            frame = world.reset(pose=world.random_pose(rng))
            for _ in range(min(25, n - len(out))):
                out.append(frame)
                stepped = world.step(*expert.act(world))
                frame = stepped if stepped is not None else world.render()
    return np.stack(out)


def random_perception_checkpoint(path: Path, backbone: str, input_size: int) -> Path:
    """Write a random-weight perception checkpoint, so benchmark runs skip transfer learning."""
    from imitcli.config import BackboneConfig, PoolingConfig
    from imitcli.perception import build_perception
    from imitcli.perception.checkpoint import save_perception

    perception = build_perception(BackboneConfig(name=backbone, input_size=input_size), PoolingConfig("avg"), seed=0)
    return save_perception(perception, path)


def peak_rss(pid: int) -> int:
    """The peak RSS in bytes of process ``pid`` so far (VmHWM), or 0 once it is gone."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except (FileNotFoundError, ProcessLookupError):
        pass
    return 0


def run_measured(cmd: list[str], env: dict[str, str] | None = None, cwd: Path = ROOT) -> tuple[float, int, str]:
    """Run ``cmd`` to completion; (wall seconds, peak RSS in bytes of that process, combined output).

    The peak is the child's VmHWM, polled while it runs: ``ru_maxrss`` from ``wait4`` would not
    do, because Linux carries the parent's high-water mark into a child across fork and exec
    (a 2 GB benchmark process made every child look 2 GB).

    Raises:
        RuntimeError: the command failed (its last output lines are in the message).
    """
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        cmd, cwd=cwd, env={**os.environ, **(env or {})}, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    )
    assert proc.stdout is not None
    peak = [0]
    done = threading.Event()

    def poll() -> None:
        while not done.wait(0.02):
            peak[0] = max(peak[0], peak_rss(proc.pid))

    poller = threading.Thread(target=poll, daemon=True)
    poller.start()
    output = proc.stdout.read().decode(errors="replace")  # until the child closes its output
    peak[0] = max(peak[0], peak_rss(proc.pid))
    proc.wait()
    done.set()
    poller.join()
    seconds = time.perf_counter() - t0
    if proc.returncode != 0:
        tail = "\n".join(output.splitlines()[-15:])
        raise RuntimeError(f"{' '.join(cmd)} exited with {proc.returncode}:\n{tail}")
    return seconds, peak[0], output


def write_json(path: Path, payload: dict[str, Any]) -> Path:
    """Write ``payload`` as indented JSON atomically."""
    from imitcli.storage import write_text

    write_text(path, json.dumps(payload, indent=2, default=str) + "\n")
    return path


def script_main(run: Callable[[Sizes], Section], doc: str, argv: list[str] | None = None) -> None:
    """The command line of one benchmark module: ``--quick``, then one printed line per row."""
    import argparse

    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    for row in run(Sizes.make(args.quick)).rows:
        print(f"{row.name:56s} {row.value:12.3f} {row.unit:9s} {row.target} {row.note}".rstrip())
