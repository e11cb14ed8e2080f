"""`imitcli report ... --records DIR`: the small files of every finished run, kept in a folder that is
committed, so that a figure outlives the machine and the git-ignored ``runs/`` folder it ran in.

A record of a run is its folder name with the files the report reads (:data:`RECORD_FILES`): its
configs, status, identity, metrics and evaluation episodes, a few kB. Datasets, policies and plots
stay behind. ``imitcli report DIR`` reads a records folder as it reads a sweep folder.

Records are added to, never rewritten: a run already recorded with the same bytes is left as it is,
and one recorded with other bytes (another run under the same name) is refused before anything is
written. Each record is written into a temporary folder and renamed into place, so a full disk or a
kill leaves no half-written record.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from imitcli.errors import UserError
from imitcli.runs import DONE, RunDir
from imitcli.storage import check_writable, disk_errors

# What the report reads of a run: what every finished run has, then what a run of an older version may lack.
REQUIRED_FILES = (".hydra/config.yaml", ".hydra/overrides.yaml", ".hydra/hydra.yaml", "status.json", "metrics.csv")
RECORD_FILES = (*REQUIRED_FILES, "identity.json", "eval_episodes.csv")


@dataclass(frozen=True)
class Exported:
    """What an export did: the runs recorded now, those recorded before (same bytes) and those left out."""

    added: tuple[Path, ...]
    kept: tuple[Path, ...]
    unfinished: tuple[Path, ...]


def _files(run: Path) -> dict[str, bytes]:
    """The record of ``run``: its recorded files' bytes by relative path."""
    return {name: (run / name).read_bytes() for name in RECORD_FILES if (run / name).is_file()}


def _stored(record: Path) -> dict[str, bytes]:
    return {str(p.relative_to(record)): p.read_bytes() for p in sorted(record.rglob("*")) if p.is_file()}


def export_records(runs: list[Path], dest: Path) -> Exported:
    """Record every finished run of ``runs`` (run directories) in ``dest``, one folder per run.

    Raises:
        UserError: a run's record in ``dest`` holds other bytes (records are never rewritten), or a
            finished run lacks a file every finished run has; nothing is written then.
        DiskError: ``dest`` cannot be written (read-only, forbidden, full).
    """
    done: list[Path] = []
    unfinished: list[Path] = []
    for run in runs:
        (done if RunDir(run).status().get("state") == DONE else unfinished).append(run)
    names = [run.name for run in done]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise UserError(f"--records: two runs are both named {twice[0]}; record them into separate folders")
    plans: list[tuple[Path, dict[str, bytes]]] = []
    kept = []
    for run in done:
        files = _files(run)
        lacking = [name for name in REQUIRED_FILES if name not in files]
        if lacking:
            raise UserError(f"--records: {run} is finished but has no {lacking[0]}; nothing was recorded")
        record = dest / run.name
        if record.exists():
            if _stored(record) != files:
                raise UserError(
                    f"--records: {record} holds another record of {run.name} (records are never rewritten); "
                    "record into a new folder"
                )
            kept.append(run)
            continue
        plans.append((run, files))
    if plans:
        check_writable(dest, "--records DIR")
    for run, files in plans:
        _write_record(dest / run.name, files)
    return Exported(tuple(run for run, _ in plans), tuple(kept), tuple(unfinished))


def _write_record(record: Path, files: dict[str, bytes]) -> None:
    """Write one record through a temporary folder beside it, renamed into place at the end."""
    tmp = record.with_name(f".{record.name}.{os.getpid()}.tmp")
    try:
        with disk_errors(record):
            for name, data in files.items():
                path = tmp / name
                path.parent.mkdir(parents=True, exist_ok=True)
                with open(path, "wb") as fh:
                    fh.write(data)
                    fh.flush()
                    os.fsync(fh.fileno())
            os.rename(tmp, record)
    finally:
        with contextlib.suppress(OSError):
            shutil.rmtree(tmp)


def describe_export(exported: Exported, dest: Path) -> list[str]:
    """What the export prints."""
    lines = [f"records: {len(exported.added)} runs recorded in {dest}"]
    if exported.kept:
        lines.append(f"records: {len(exported.kept)} runs were recorded there before (the same files)")
    if exported.unfinished:
        lines.append(f"records: {len(exported.unfinished)} unfinished runs not recorded")
    return lines


def record_and_report(
    paths: list[Path], dest: Path, out: Path | None = None, power: float | None = None, margin: float | None = None
) -> str:
    """Record the finished runs under ``paths`` in ``dest``, then write the report from ``dest``
    (into ``dest/report`` unless ``out``): what was recorded, and the report's own lines.

    Raises:
        UserError: as :func:`export_records`, or no finished run under ``paths`` and none in ``dest``.
    """
    from imitcli.report.summary import check_paths, describe, find_runs, write_report

    check_paths(paths)
    exported = export_records(find_runs(paths), dest)
    if not exported.added and not exported.kept and not dest.is_dir():
        raise UserError(f"--records: no finished run under {', '.join(map(str, paths))}; nothing was recorded")
    report = write_report([dest], out or dest / "report", power, margin)
    return "\n".join([*describe_export(exported, dest), describe(report)])
