"""The run directory: atomic writes, status, the metrics log and resume bookkeeping.

Layout (see DESIGN.md)::

    runs/<name>/
      .hydra/config.yaml       the exact resolved config
      metrics.csv              one row per DAgger iteration
      dataset/iter_<i>.npz     hypervectors + expert labels + per-frame metadata of iteration i
      eval_episodes.csv        one row per evaluation episode (imitcli.eval_log)
      eval_paths/iter_<i>.npz  where iteration i's evaluation episodes drove (for trajectories.png)
      policies/pi_<i>.pt       the policy trained after iteration i (pi_0: the untrained start)
      plots/                   aef.png, trajectories.png, head_weights.png
      status.json              running / done / failed / interrupted, last completed iteration
      identity.json            the run's identity: its config less the keys that cannot change results
      .lock                    pid and host of the process writing the run (only while it does)
      mlflow.json              the run's MLflow run id and store (tracking=mlflow only; imitcli.tracking)

Every file is written through :func:`imitcli.storage.atomic_path` (a temporary name in the same
folder, renamed into place), so a run killed at any moment (even with kill -9) never leaves a
half-written file behind, and a full or read-only disk is one line (DiskError). One process at a
time writes a run directory (:func:`locked`), and a run is only ever continued with the config it
was started with, up to the keys of :data:`FREE_KEYS` (:func:`check_identity`).
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from imitcli.errors import DiskError, RunDamaged, RunMismatch, UserError
from imitcli.log_files import empty_logs_under
from imitcli.runlock import LOCK_FILE, check_unlocked, holds_lock, locked, writer_alive
from imitcli.stopping import exit_status, handled, stop_note, stop_reason
from imitcli.storage import atomic_path, disk_error, write_json, write_npz, write_text

# Re-exported: the run directory's writes go through storage, its lock is runlock's.
__all__ = ["LOCK_FILE", "atomic_path", "check_unlocked", "locked", "write_json", "write_npz", "write_text"]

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

IDENTITY_FILE = "identity.json"
# Config keys that cannot change a run's results (names, places, machine resources, hardware that
# deploy --resume may re-apply): a run may be continued with other values of these. Every other
# key is the run's identity. hydra.* is never part of the task config.
FREE_KEYS = (
    "run_name",
    "resume",
    "threads",
    "device",
    "perception.cache_dir",
    "backbone.download",
    "onrobot.port",
    "onrobot.camera",
    "onrobot.boot_wait",
    "onrobot.arm",
    "onrobot.dry_run",
    "onrobot.gamepad_wait_s",
    "tracking.kind",
    "tracking.uri",
    "tracking.experiment",
)


@dataclass
class RunDir:
    """One training run's folder.

    ``policy_suffix``: ``.pt`` (torch policies) or ``.onnx`` (the torch-free on-robot run's); left
    empty, it is read from the folder (``.onnx`` where ``policies/pi_0.onnx`` is, else ``.pt``).
    """

    root: Path
    policy_suffix: str = ""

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
        suffix = self.policy_suffix or (".onnx" if (self.root / "policies" / "pi_0.onnx").is_file() else ".pt")
        return self.root / "policies" / f"pi_{i}{suffix}"

    def dataset_path(self, i: int) -> Path:
        """Where the frames aggregated in iteration ``i`` live."""
        return self.root / "dataset" / f"iter_{i:03d}.npz"

    def plots_dir(self) -> Path:
        path = self.root / "plots"
        path.mkdir(parents=True, exist_ok=True)
        return path

    @property
    def identity_path(self) -> Path:
        return self.root / IDENTITY_FILE

    # ----------------------------------------------------------------------------------- status
    def status(self) -> dict[str, Any]:
        """The current status, or an empty dict for a new run.

        A run whose status says ``running`` but whose writer is gone (no live process holds its
        lock: killed with kill -9, the machine went down, or a full disk kept even ``failed`` from
        being written) reads as ``interrupted``, with the reason in ``error``.

        Raises:
            RunDamaged: status.json is not a JSON object (truncated, overwritten, not ours).
        """
        data = self._stored_status()
        if data.get("state") == RUNNING and not self._writing(data):
            pid = data.get("pid", "?")
            gone = f"its writer (pid {pid}) stopped without finishing (killed, or the machine went down)"
            data.update(state=INTERRUPTED, error=data.get("error") or gone)
        return data

    def _stored_status(self) -> dict[str, Any]:
        if not self.status_path.exists():
            return {}
        return _read_json_object(self.status_path, "status.json")

    def _writing(self, data: dict[str, Any]) -> bool:
        """Whether the writer that recorded ``data`` still writes the run. When this process holds
        the lock it is the writer; the status is its own only once it has recorded its pid."""
        if holds_lock(self.root):
            return data.get("pid") == os.getpid()
        return writer_alive(self.root)

    def set_status(self, state: str, **fields: Any) -> None:
        """Record the run's state (and e.g. ``last_completed``, ``error``)."""
        data = self._stored_status()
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
        """The metrics rows written so far, as strings.

        Raises:
            RunDamaged: metrics.csv is not the table this module writes (no ``iteration`` column,
                ragged rows, iterations that are not 1, 2, ..., undecodable bytes).
        """
        if not self.metrics_path.exists():
            return []
        try:
            with open(self.metrics_path, newline="") as fh:
                reader = csv.DictReader(fh)
                rows = list(reader)
                header = list(reader.fieldnames or [])
        except (UnicodeDecodeError, csv.Error) as exc:
            raise RunDamaged(f"{self.metrics_path} is damaged ({type(exc).__name__}); {_DAMAGED_HINT}") from None
        problem = _metrics_problem(header, rows)
        if problem:
            raise RunDamaged(f"{self.metrics_path} is damaged ({problem}); {_DAMAGED_HINT}")
        return rows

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


_DAMAGED_HINT = "this run cannot be continued; start a new one in another folder"


def _read_json_object(path: Path, what: str) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        reason = f"not JSON: {exc.msg if isinstance(exc, json.JSONDecodeError) else 'undecodable bytes'}"
        raise RunDamaged(f"{path} is damaged ({reason}); {_DAMAGED_HINT}") from None
    if not isinstance(data, dict):
        raise RunDamaged(f"{path} is damaged (a JSON {type(data).__name__}, not the object of {what}); {_DAMAGED_HINT}")
    return data


def _metrics_problem(header: list[str], rows: list[dict[str, Any]]) -> str:
    """Why ``metrics.csv`` is not a table this module wrote ('' when it is)."""
    if not header:
        return "empty"
    if header[0] != "iteration":
        return f"its first column is {header[0][:40]!r}, not 'iteration'"
    for n, row in enumerate(rows, start=1):
        if None in row or any(v is None for v in row.values()):
            return f"row {n} has {'more' if None in row else 'fewer'} fields than the header"
        if row["iteration"] != str(n):
            return f"row {n} is iteration {row['iteration'][:20]!r}, expected {n}"
    return ""


# ----------------------------------------------------------------------------------- identity
def _flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            out.update(_flatten(value, name + "."))
        else:
            out[name] = value
    return out


def run_identity(cfg: Any) -> dict[str, Any]:
    """A validated config (a schema dataclass) as flat ``key: value`` pairs, less :data:`FREE_KEYS`."""
    flat = _flatten(json.loads(json.dumps(dataclasses.asdict(cfg))))
    return {k: v for k, v in flat.items() if k not in FREE_KEYS and not k.startswith("hydra.")}


def stored_identity(run: RunDir, schema: type) -> dict[str, Any] | None:
    """The identity the run was started with: ``identity.json``, else (a run of an older version)
    derived from its ``.hydra/config.yaml``; None for a folder that holds no run yet.

    Raises:
        RunDamaged: identity.json or .hydra/config.yaml cannot be read.
        RunMismatch: the saved config is not one of ``schema`` (e.g. another command's run).
    """
    if run.identity_path.exists():
        data = _read_json_object(run.identity_path, IDENTITY_FILE)
        keys = data.get("keys")
        if not isinstance(keys, dict):
            raise RunDamaged(f"{run.identity_path} is damaged (no 'keys' object); {_DAMAGED_HINT}")
        return keys
    if not run.config_path.exists():
        return None
    from imitcli.config import validate
    from imitcli.errors import ConfigError

    saved = saved_config(run.root)
    try:
        return run_identity(validate(saved, schema))
    except ConfigError as exc:
        raise RunMismatch(
            f"{run.root} holds a run whose saved config does not fit this command ({exc}); use another folder"
        ) from None


def saved_config(run_dir: Path, option: str = "") -> Any:
    """The config Hydra saved for a run (``.hydra/config.yaml``), as a DictConfig.

    Raises:
        UserError: there is no run in ``run_dir`` (``option``, e.g. ``resume=``, names the flag).
        RunDamaged: the file is not a YAML mapping.
    """
    import yaml
    from omegaconf import DictConfig, OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    path = RunDir(run_dir).config_path
    if not path.exists():
        raise UserError(f"{option}{run_dir}: no run there ({path} is missing); pass a run directory")
    try:
        saved = OmegaConf.load(path)
    except (OSError, ValueError, yaml.YAMLError, OmegaConfBaseException) as exc:
        raise RunDamaged(f"{path} is damaged ({type(exc).__name__}); {_DAMAGED_HINT}") from None
    if not isinstance(saved, DictConfig):
        raise RunDamaged(f"{path} is damaged (not a mapping); {_DAMAGED_HINT}")
    return saved


def _show(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value, separators=(",", ":"))


def identity_difference(stored: dict[str, Any], asked: dict[str, Any], limit: int = 8) -> tuple[str, str]:
    """The differing keys as ``key=value`` lists: (what the run has, what the command asks for)."""
    keys = [k for k in asked if stored.get(k) != asked[k]]
    shown = keys[:limit]
    more = f" (and {len(keys) - limit} more keys)" if len(keys) > limit else ""
    had = " ".join(f"{k}={_show(stored.get(k))}" for k in shown)
    wants = " ".join(f"{k}={_show(asked[k])}" for k in shown)
    return had + more, wants + more


def check_identity(run: RunDir, cfg: Any, hint: str = "use another hydra.run.dir") -> None:
    """Refuse to write ``run`` with ``cfg`` when the run was started with a different identity.

    Raises:
        RunMismatch: one line naming the differing keys, both ways, and ``hint``.
        RunDamaged: the stored identity cannot be read.
    """
    stored = stored_identity(run, type(cfg))
    if stored is None:
        return
    # Keys on one side only come from another version of the schema (a key added since the run
    # started takes its default, which keeps the old behaviour): only shared keys are compared.
    asked = {k: v for k, v in run_identity(cfg).items() if k in stored}
    stored = {k: v for k, v in stored.items() if k in asked}
    if stored != asked:
        had, wants = identity_difference(stored, asked)
        raise RunMismatch(f"{run.root}: this run was started with {had}; the command asks for {wants}; {hint}")


def store_identity(run: RunDir, cfg: Any) -> None:
    """Write ``identity.json`` at the run's first start (kept as it is afterwards)."""
    if not run.identity_path.exists():
        write_json(run.identity_path, {"schema": type(cfg).__name__, "keys": run_identity(cfg)})


def skipped_line(run: RunDir) -> str:
    """What a command says about a finished run it leaves alone."""
    return f"{run.root}: already done, skipped (delete status.json to run it again)"


def supervise(run: RunDir, body: Callable[[int], None], resume_hint: str, cfg: Any = None) -> bool:
    """Run ``body(first)`` from the first iteration not yet completed, with ``status.json`` kept true.

    The run directory's lock is held throughout (a second writer is refused with RunBusy). With
    ``cfg`` (the validated config), a run started with another identity is refused (RunMismatch)
    and a new run stores its identity. A damaged status.json is refused (RunDamaged). In each of
    these cases nothing has been written. A finished run is skipped (returns False). While ``body``
    runs the state is ``running``; Ctrl-C (or SIGTERM) marks it ``interrupted`` and exits 130 (143)
    with ``resume_hint``; an error marks it ``failed`` with the message and propagates; otherwise it
    ends ``done``. Each iteration's own saves update ``last_completed``, so whatever stops the run,
    it resumes after the last completed iteration, and the temporary files a killed writer left
    behind are removed.
    """
    with locked(run.root):
        return _supervise(run, body, resume_hint, cfg)


def _supervise(run: RunDir, body: Callable[[int], None], resume_hint: str, cfg: Any) -> bool:
    state = run.status().get("state")
    if cfg is not None:
        check_identity(run, cfg)
    if state == DONE:
        print(skipped_line(run))
        return False
    if cfg is not None:
        store_identity(run, cfg)
    first = run.last_completed() + 1
    # Half-written by a process that was killed: atomic_path's .<name>.<pid>.tmp, Agent.save's <name>.tmp.
    for stale in {*run.root.rglob(".*.tmp"), *run.root.rglob("*.tmp")}:
        stale.unlink()
    started = time.time()
    run.set_status(RUNNING, last_completed=first - 1, pid=os.getpid(), error=None)
    try:
        body(first)
        wall = round(time.time() - started + run.status().get("wall_seconds", 0), 2)
        run.set_status(DONE, error=None, wall_seconds=wall)
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (imitcli.stopping)
        handled()
        _record(run, INTERRUPTED, f"interrupted by {stop_reason(exc)}; resume with {resume_hint}")
        print(f"\ninterrupted{stop_note(exc)}; resume with: {resume_hint}", file=sys.stderr)
        raise SystemExit(exit_status(exc)) from None
    except DiskError as exc:
        error = DiskError(f"{exc}; {_kept(run, resume_hint)}")
        _record(run, FAILED, str(error))
        raise error from None
    except UserError as exc:
        _record(run, FAILED, str(exc))
        raise
    except Exception as exc:
        where = Path(getattr(exc, "filename", None) or run.root)
        disk = disk_error(where, exc) if isinstance(exc, OSError) else None
        if disk is not None:  # a write outside atomic_path (a folder made, a library's file)
            error = DiskError(f"{disk}; {_kept(run, resume_hint)}")
            _record(run, FAILED, str(error))
            raise error from None
        _record(run, FAILED, f"{type(exc).__name__}: {exc}")
        raise
    return True


def _kept(run: RunDir, resume_hint: str) -> str:
    """What a run stopped by its disk keeps, and how to go on."""
    k = int(run.status().get("last_completed", 0))
    kept = f"iterations 1..{k} are kept" if k else "no iteration was completed"
    return f"{kept}; resume with {resume_hint}"


def _record(run: RunDir, state: str, error: str) -> None:
    """Set the final state when it can be written. On a full disk the run's own log (Hydra's
    ``hydra_app.log``) is emptied to make room, once, since the status outranks it; when even then
    it cannot be written (a read-only disk) the status stays ``running`` on disk, and reads as
    ``interrupted`` once this process (the lock holder) is gone."""
    try:
        run.set_status(state, error=error)
    except DiskError:
        emptied = empty_logs_under(run.root)
        if not emptied:
            return
        print(f"note: emptied {', '.join(map(str, emptied))} (the log) to make room for the status", file=sys.stderr)
        with contextlib.suppress(DiskError):
            run.set_status(state, error=error)
