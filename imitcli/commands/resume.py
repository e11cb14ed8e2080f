"""Resuming a run with damaged files: name the first bad one, and go on from the last intact iteration.

A resume needs every file the completed iterations left: the policies ``pi_0 .. pi_k``, the
dataset blocks ``iter_001 .. iter_k`` and ``k`` rows of ``metrics.csv``. :func:`check_intact`
reads them all before anything is written and refuses in one line naming the first damaged file,
its iteration and the resume that works (``resume_from=<last intact iteration>``).
:func:`rewind` is that resume: the files of the later iterations (and the plots, which show
them) are moved aside into ``set_aside/after_iteration_<i>_<time>/`` with the metrics and status
as they were, never deleted, and the run goes on from iteration ``i + 1``.
"""

from __future__ import annotations

import csv
import shutil
import sys
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imitcli.errors import RunDamaged, UserError
from imitcli.eval_log import EPISODES_FILE, PATHS_DIR, paths_file
from imitcli.runs import INTERRUPTED, METRIC_COLUMNS, RunDir
from imitcli.storage import NPZ_UNREADABLE

SET_ASIDE = "set_aside"


@dataclass(frozen=True)
class Damage:
    """The first file a resume needs that cannot be read."""

    path: Path
    iteration: int
    reason: str


def _policy_problem(path: Path) -> str:
    # A policy is torch's zip format: every member read back against its CRC (which torch.load
    # itself does not check), without importing torch, so that a refusal stays quick.
    if not path.is_file():
        return "missing"
    if path.suffix == ".onnx":
        return _onnx_problem(path)
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
            names = archive.namelist()
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        return f"unreadable: {type(exc).__name__}"
    if bad is not None:
        return f"unreadable: {bad} fails its checksum"
    if not any(name.endswith("/data.pkl") for name in names):
        return "not a torch file"
    return ""


def _onnx_problem(path: Path) -> str:
    # An on-robot run's ONNX policy (no torch there): it must parse and carry the imitcli manifest.
    from imitcli.deploy.onnx_policy import ONNX_FORMAT

    try:
        import onnx

        model = onnx.load(str(path))
    except Exception as exc:  # truncated or not protobuf: whatever onnx raised
        return f"unreadable: {type(exc).__name__}"
    if {p.key: p.value for p in model.metadata_props}.get("imitcli_format") != ONNX_FORMAT:
        return "not an imitcli ONNX policy"
    return ""


def _block_problem(path: Path) -> str:
    if not path.is_file():
        return "missing"
    try:  # every array read back (the zip's checksums checked), as the resume will
        with np.load(path) as data:
            for key in data.files:
                data[key]
    except NPZ_UNREADABLE as exc:
        return f"unreadable: {type(exc).__name__}"
    return ""


def first_damage(run: RunDir, last: int) -> Damage | None:
    """The first damaged or missing file of iterations 0..``last``, in the order they were written.

    Raises:
        RunDamaged: metrics.csv itself is not a table (see :meth:`RunDir.read_metrics`).
    """
    rows = len(run.read_metrics())
    if last == 0:  # nothing completed: pi_0 is written again at the start
        return None
    episodes = _episode_counts(run)
    for i in range(last + 1):
        problem = _policy_problem(run.policy_path(i))
        if problem:
            return Damage(run.policy_path(i), i, problem)
        if i == 0:
            continue
        problem = _block_problem(run.dataset_path(i))
        if problem:
            return Damage(run.dataset_path(i), i, problem)
        if rows < i:
            return Damage(run.metrics_path, i, f"it has {rows} rows; the row of iteration {i} is missing")
        if episodes is not None and (episodes.get(i, 0) == 0 or episodes.get(i) != episodes.get(1)):
            n, n1 = episodes.get(i, 0), episodes.get(1, 0)
            problem = f"{n} evaluation episode rows of iteration {i}, {n1} of iteration 1"
            return Damage(run.root / EPISODES_FILE, i, problem)
        paths = paths_file(run.root, i)
        problem = _block_problem(paths) if paths.exists() else ""  # none kept (an older run): the plot drives again
        if problem:
            return Damage(paths, i, problem)
    return None


def _episode_counts(run: RunDir) -> dict[int, int] | None:
    """Rows per iteration of eval_episodes.csv (None: a run without the file, or one with no episodes)."""
    path = run.root / EPISODES_FILE
    if not path.exists():
        return None
    counts: dict[int, int] = {}
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            for row in csv.DictReader(fh):
                it = (row.get("iteration") or "").strip()
                if it.isdigit():
                    counts[int(it)] = counts.get(int(it), 0) + 1
    except (OSError, UnicodeDecodeError, csv.Error):
        return {}
    return counts


def check_intact(run: RunDir, resume_hint: str) -> None:
    """Refuse to resume when a file of a completed iteration is damaged; read-only.

    Raises:
        RunDamaged: one line naming the file, its iteration and ``resume_hint resume_from=<i>``.
    """
    damage = first_damage(run, run.last_completed())
    if damage is None:
        return
    good = max(damage.iteration - 1, 0)
    intact = f"iterations 1..{good} are intact" if good else "no iteration is intact"
    raise RunDamaged(
        f"{damage.path} (iteration {damage.iteration}) is damaged ({damage.reason}); {intact}: "
        f"resume from there with {resume_hint} resume_from={good} (later files are set aside, not deleted)"
    )


def check_resumable(run: RunDir, resume_hint: str) -> None:
    """:func:`check_intact`, then one line on stderr when the run was interrupted: where it goes on."""
    check_intact(run, resume_hint)
    status = run.status()
    if status.get("state") == INTERRUPTED:
        k = int(status.get("last_completed", 0))
        print(f"{run.root}: interrupted ({status.get('error')}); resuming from iteration {k + 1}", file=sys.stderr)


def parse_resume_from(text: str) -> int:
    """The iteration of ``resume_from=<i>``.

    Raises:
        UserError: not a whole number >= 0.
    """
    if not text.isdigit():
        raise UserError(f"resume_from={text}: give the iteration to continue after, a whole number >= 0")
    return int(text)


def rewind(run: RunDir, i: int) -> Path | None:
    """Make ``run`` continue after iteration ``i``: later iterations' files moved aside, metrics
    cut to ``i`` rows, status ``interrupted`` at ``i``. Returns the folder they went to (None when
    there was nothing after ``i``). The caller holds the run's lock.

    Raises:
        UserError: ``i`` is beyond the last completed iteration.
        RunDamaged: a file of iterations 0..``i`` is damaged too (name it; pick a smaller ``i``).
    """
    last = run.last_completed()
    if i > last:
        raise UserError(f"resume_from={i}: {run.root} has completed iterations 1..{last} only; pick one of 0..{last}")
    damage = first_damage(run, i)
    if damage is not None:
        good = max(damage.iteration - 1, 0)
        raise RunDamaged(
            f"resume_from={i}: {damage.path} (iteration {damage.iteration}) is damaged ({damage.reason}); "
            f"use resume_from={good}"
        )
    rows = run.read_metrics()
    later = [p for p in _iteration_files(run) if _iteration(p) > i]
    if (run.root / "plots").is_dir():
        later.append(run.root / "plots")
    aside = None
    if later or len(rows) > i:
        aside = run.root / SET_ASIDE / f"after_iteration_{i}_{time.strftime('%Y%m%d-%H%M%S')}"
        aside.mkdir(parents=True)
        for name in ("metrics.csv", "status.json"):
            if (run.root / name).exists():
                shutil.copy2(run.root / name, aside / name)
        for path in later:
            target = aside / path.relative_to(run.root)
            target.parent.mkdir(parents=True, exist_ok=True)
            path.rename(target)
    run.write_metrics(rows[:i], list(rows[0]) if rows else METRIC_COLUMNS)
    where = f"; the later files are in {aside}" if aside else ""
    run.set_status(INTERRUPTED, last_completed=i, error=f"set back to iteration {i} by resume_from={i}{where}")
    return aside


def _iteration_files(run: RunDir) -> list[Path]:
    policies = [*run.root.glob("policies/pi_*.pt"), *run.root.glob("policies/pi_*.onnx")]
    return [*policies, *run.root.glob("dataset/iter_*.npz"), *run.root.glob(f"{PATHS_DIR}/iter_*.npz")]


def _iteration(path: Path) -> int:
    digits = path.stem.rsplit("_", 1)[-1]
    return int(digits) if digits.isdigit() else -1
