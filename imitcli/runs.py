"""The run directory: atomic writes, status, the metrics log and resume bookkeeping.

Layout (see DESIGN.md)::

    runs/<name>/
      .hydra/config.yaml       the exact resolved config
      metrics.csv              one row per DAgger iteration
      dataset/iter_<i>.npz     hypervectors + expert labels + per-frame metadata of iteration i
      policies/pi_<i>.pt       the policy trained after iteration i (pi_0: the untrained start)
      plots/                   aef.png, trajectories.png, head_weights.png
      status.json              running / done / failed / interrupted, last completed iteration

Every file is written to a temporary name in the same folder and renamed into place, so a run
killed at any moment (even with kill -9) never leaves a half-written file behind.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from imitcli.errors import UserError

RUNNING, DONE, FAILED, INTERRUPTED = "running", "done", "failed", "interrupted"

METRIC_COLUMNS = (
    "iteration",
    "beta",
    "frames_total",
    "aef",
    "aef_collision",
    "aef_other_lane",
    "aef_offroad",
    "aef_steer",
    "expert_aef",
    "progress",
    "expert_progress",
    "train_condition",
    "train_aef",
    "train_aef_steer",
    "takeovers",
    "train_seconds",
    "rollout_fps",
)
# Wall-clock columns differ between two runs of the same seed; everything else must not.
TIMING_COLUMNS = ("train_seconds", "rollout_fps")


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success, rename it over ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON, atomically."""
    write_text(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def write_npz(path: Path, **arrays: np.ndarray) -> None:
    """Write arrays to an ``.npz`` file atomically."""
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)  # type: ignore[arg-type]
    with atomic_path(path) as tmp:
        tmp.write_bytes(buffer.getvalue())


@dataclass
class RunDir:
    """One training run's folder."""

    root: Path

    @property
    def metrics_path(self) -> Path:
        return self.root / "metrics.csv"

    @property
    def status_path(self) -> Path:
        return self.root / "status.json"

    @property
    def config_path(self) -> Path:
        return self.root / ".hydra" / "config.yaml"

    def policy_path(self, i: int) -> Path:
        """Where the policy trained after iteration ``i`` lives."""
        return self.root / "policies" / f"pi_{i}.pt"

    def dataset_path(self, i: int) -> Path:
        """Where the frames aggregated in iteration ``i`` live."""
        return self.root / "dataset" / f"iter_{i:03d}.npz"

    def plots_dir(self) -> Path:
        path = self.root / "plots"
        path.mkdir(parents=True, exist_ok=True)
        return path

    # ----------------------------------------------------------------------------------- status
    def status(self) -> dict[str, Any]:
        """The current status, or an empty dict for a new run."""
        if not self.status_path.exists():
            return {}
        return dict(json.loads(self.status_path.read_text()))

    def set_status(self, state: str, **fields: Any) -> None:
        """Record the run's state (and e.g. ``last_completed``, ``error``)."""
        data = self.status()
        data.update(fields)
        data["state"] = state
        data["updated"] = time.strftime("%Y-%m-%dT%H:%M:%S")
        data.setdefault("started", data["updated"])
        write_json(self.status_path, data)

    def last_completed(self) -> int:
        """The last iteration whose outputs are all on disk (0 for a fresh run)."""
        return int(self.status().get("last_completed", 0))

    # ---------------------------------------------------------------------------------- metrics
    def read_metrics(self) -> list[dict[str, str]]:
        """The metrics rows written so far, as strings."""
        if not self.metrics_path.exists():
            return []
        with open(self.metrics_path, newline="") as fh:
            return list(csv.DictReader(fh))

    def write_metrics(self, rows: Sequence[dict[str, Any]], columns: Sequence[str] = METRIC_COLUMNS) -> None:
        """Rewrite ``metrics.csv`` atomically with ``rows`` (``columns``: METRIC_COLUMNS and any extra)."""
        out = io.StringIO()
        writer = csv.DictWriter(out, fieldnames=list(columns), lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _fmt(row[k]) for k in columns})
        write_text(self.metrics_path, out.getvalue())


def _fmt(value: Any) -> str:
    if isinstance(value, float | np.floating):
        return f"{float(value):.6g}"
    return str(value)


def supervise(run: RunDir, body: Callable[[int], None], resume_hint: str) -> bool:
    """Run ``body(first)`` from the first iteration not yet completed, with ``status.json`` kept true.

    A finished run is skipped (returns False). While ``body`` runs the state is ``running``; Ctrl-C
    marks it ``interrupted`` and exits 130 with ``resume_hint``; an error marks it ``failed`` with
    the message and propagates; otherwise it ends ``done``. Each iteration's own saves update
    ``last_completed``, so whatever stops the run, it resumes after the last completed iteration,
    and the temporary files a killed writer left behind are removed.
    """
    if run.status().get("state") == DONE:
        print(f"{run.root}: already done, skipped (delete status.json to run it again)")
        return False
    first = run.last_completed() + 1
    for stale in run.root.rglob(".*.tmp"):  # half-written by a process that was killed
        stale.unlink()
    started = time.time()
    run.set_status(RUNNING, last_completed=first - 1, pid=os.getpid())
    try:
        body(first)
        wall = round(time.time() - started + run.status().get("wall_seconds", 0), 2)
        run.set_status(DONE, error=None, wall_seconds=wall)
    except KeyboardInterrupt:
        run.set_status(INTERRUPTED, error=f"interrupted by the user (Ctrl-C); resume with {resume_hint}")
        print(f"\ninterrupted; resume with: {resume_hint}", file=sys.stderr)
        raise SystemExit(130) from None
    except UserError as exc:
        run.set_status(FAILED, error=str(exc))
        raise
    except Exception as exc:
        run.set_status(FAILED, error=f"{type(exc).__name__}: {exc}")
        raise
    return True
