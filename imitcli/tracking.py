"""MLflow tracking of runs and sweeps (``tracking=mlflow``; off by default).

A training run becomes one MLflow run, named after its run directory: the resolved config
flattened as params; every numeric ``metrics.csv`` column as a step metric (step = DAgger
iteration; the values as written to ``metrics.csv``, so the store and the file agree value by
value); tags for the perception key, the git commit of the code, and the run's state (running,
done, failed, interrupted); the plots and the last policy as artifacts. A sweep is a parent run
with one child run per job (MLflow's ``mlflow.parentRunId`` tag).

The MLflow run id is kept in the run directory (``mlflow.json``; a sweep's in its sweep folder),
so a resumed run, or a re-run sweep, continues its MLflow run instead of starting another, and
rows that an earlier attempt wrote to ``metrics.csv`` but could not log are logged then.

Tracking never costs a run: the first failure (store unreachable, disk full, a bug in a plugin)
prints one warning line and the run goes on untracked. ``mlflow`` is imported only when tracking
is on, so imitcli works without it (the ``track`` extra installs it).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import logging
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from imitcli.errors import ConfigError
from imitcli.runs import DONE, FAILED, INTERRUPTED, RUNNING, RunDir
from imitcli.storage import write_json

MLFLOW = "mlflow"
ID_FILE = "mlflow.json"  # in a run directory (its run) or a sweep folder (the sweep's parent run)
DB_NAME = "mlflow.db"
PARENT_TAG = "mlflow.parentRunId"
_MLFLOW_STATUS = {RUNNING: "RUNNING", DONE: "FINISHED", FAILED: "FAILED", INTERRUPTED: "KILLED"}
_PARAM_CHARS = 6000  # MLflow's limit on a param value
_BATCH = 100  # MLflow takes at most 100 params (1000 metrics) per log_batch
# An unreachable tracking server: a few quick retries, not MLflow's minutes of back-off.
_HTTP_DEFAULTS = {"MLFLOW_HTTP_REQUEST_MAX_RETRIES": "1", "MLFLOW_HTTP_REQUEST_TIMEOUT": "10"}


def enabled(cfg: Any) -> bool:
    """Whether ``cfg`` (a validated config with or without a ``tracking`` section) asks for MLflow."""
    tracking = getattr(cfg, "tracking", None)
    return tracking is not None and tracking.kind == MLFLOW


def check_available(cfg: Any) -> None:
    """Refuse ``tracking=mlflow`` up front when MLflow is not installed.

    Raises:
        ConfigError: one line naming the extra to install; nothing has been written.
    """
    if enabled(cfg) and importlib.util.find_spec("mlflow") is None:
        raise ConfigError(
            "config error: tracking=mlflow needs MLflow, which is not installed; "
            "pip install 'imitcli[track]' (make setup installs it), or drop tracking=mlflow"
        )


def default_uri(runs_folder: Path) -> str:
    """``sqlite:///<runs folder>/mlflow.db`` (absolute, so every job of a sweep finds the same store)."""
    return f"sqlite:///{(runs_folder / DB_NAME).resolve()}"


def flat_params(cfg: Any) -> dict[str, str]:
    """The resolved config as ``section.key: value`` strings (MLflow params)."""
    out: dict[str, str] = {}

    def walk(data: dict[str, Any], prefix: str) -> None:
        for key, value in data.items():
            if isinstance(value, dict) and value:
                walk(value, f"{prefix}{key}.")
            else:
                shown = value if isinstance(value, str) else json.dumps(value)
                out[f"{prefix}{key}"] = shown[:_PARAM_CHARS]

    walk(json.loads(json.dumps(dataclasses.asdict(cfg))), "")
    return out


def git_commit() -> str:
    """The commit of the imitcli code that runs ('unknown' outside a git checkout)."""
    root = Path(__file__).resolve().parent.parent
    if not (root / ".git").exists():
        return "unknown"
    try:
        done = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10, check=True
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return done.stdout.strip() or "unknown"


def _read_id(folder: Path) -> dict[str, Any]:
    path = folder / ID_FILE
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


class _Store:
    """An MLflow client on one tracking URI that turns its first failure into one warning line."""

    def __init__(self, uri: str, experiment: str) -> None:
        self.uri = uri
        self.experiment = experiment
        self.broken = False
        self._client: Any = None

    def guard(self, what: str, action: Callable[[], Any]) -> Any:
        """``action()``, or None (with one warning, then silence) once tracking has failed."""
        if self.broken:
            return None
        try:
            return action()
        except Exception as exc:  # tracking must never stop a run
            self.broken = True
            first = (str(exc).strip().splitlines() or [""])[0][:200]
            print(
                f"warning: MLflow tracking to {self.uri} failed while {what} ({type(exc).__name__}: {first}); "
                "the run goes on without tracking",
                file=sys.stderr,
                flush=True,
            )
            return None

    @property
    def client(self) -> Any:
        if self._client is None:
            for key, value in _HTTP_DEFAULTS.items():
                os.environ.setdefault(key, value)
            for name in ("alembic", "mlflow.store.db.utils"):  # the sqlite store's migrations, at its creation
                logging.getLogger(name).setLevel(logging.WARNING)
            from mlflow.tracking import MlflowClient

            self._client = MlflowClient(tracking_uri=self.uri)
        return self._client

    def experiment_id(self) -> str:
        found = self.client.get_experiment_by_name(self.experiment)
        if found is not None:
            return str(found.experiment_id)
        location = None
        if self.uri.startswith("sqlite:///"):  # artifacts beside the database, not in the cwd's ./mlruns
            location = (Path(self.uri[len("sqlite:///") :]).parent / "mlartifacts").resolve().as_uri()
        return str(self.client.create_experiment(self.experiment, artifact_location=location))

    def open_run(self, folder: Path, name: str, tags: dict[str, str]) -> str:
        """Continue the MLflow run recorded in ``folder`` (same store), else start one and record it."""
        saved = _read_id(folder)
        if saved.get("uri") == self.uri and saved.get("run_id"):
            run_id = str(saved["run_id"])
            self.client.get_run(run_id)  # still in the store (raises when it is not)
            self.client.update_run(run_id, status="RUNNING")
            return run_id
        run = self.client.create_run(self.experiment_id(), run_name=name, tags=tags)
        run_id = str(run.info.run_id)
        write_json(folder / ID_FILE, {"uri": self.uri, "experiment": self.experiment, "run_id": run_id})
        return run_id

    def log_params(self, run_id: str, params: dict[str, str]) -> None:
        """Log the params the run does not have yet (a param cannot change once logged)."""
        from mlflow.entities import Param

        have = self.client.get_run(run_id).data.params
        new = [Param(k, v) for k, v in params.items() if k not in have]
        for i in range(0, len(new), _BATCH):
            self.client.log_batch(run_id, params=new[i : i + _BATCH])

    def set_state(self, run_id: str, state: str) -> None:
        self.client.set_tag(run_id, "state", state)


def _number(value: str) -> float | None:
    try:
        return float(value)
    except ValueError:
        return None


class RunTracker:
    """The MLflow side of one training run; every method is a no-op when tracking is off."""

    def __init__(self, cfg: Any, run: RunDir, sweep_dir: Path | None = None) -> None:
        self.cfg = cfg
        self.run = run
        self.sweep_dir = sweep_dir
        self.run_id: str | None = None
        self.logged = 0  # iterations whose metrics are in the store
        self.store: _Store | None = None
        if enabled(cfg):
            uri = cfg.tracking.uri or _read_id(run.root).get("uri")
            uri = uri or default_uri(sweep_dir.parent if sweep_dir else run.root.parent)
            self.store = _Store(str(uri), cfg.tracking.experiment)

    def sync(self) -> None:
        """Open (or continue) the MLflow run on the first call; then log the metrics rows and the
        state that the run directory holds and the store does not have yet."""
        if self.store is not None:
            self.store.guard("logging the run", self._sync)

    def finish(self) -> None:
        """Log what is left, the plots and the last policy, and close the MLflow run with its state."""
        if self.store is not None and self.run_id is not None:
            self.store.guard("finishing the run", self._finish)

    def _open(self) -> None:
        assert self.store is not None
        tags = {"git_commit": git_commit(), "run_dir": str(self.run.root.resolve())}
        parent = _read_id(self.sweep_dir).get("run_id") if self.sweep_dir else None
        if parent:
            tags[PARENT_TAG] = str(parent)
        self.run_id = self.store.open_run(self.run.root, self.run.root.name, tags)
        self.store.log_params(self.run_id, flat_params(self.cfg))
        history = self.store.client.get_metric_history(self.run_id, "iteration")
        self.logged = max((int(m.step) for m in history), default=0)

    def _sync(self) -> None:
        from mlflow.entities import Metric

        if self.run_id is None:
            self._open()
        assert self.store is not None and self.run_id is not None
        rows = self.run.read_metrics()
        now = int(time.time() * 1000)
        metrics = [
            Metric(key, number, now, int(row["iteration"]))
            for row in rows[self.logged :]
            for key, value in row.items()
            if (number := _number(value)) is not None
        ]
        for i in range(0, len(metrics), 1000):
            self.store.client.log_batch(self.run_id, metrics=metrics[i : i + 1000])
        self.logged = len(rows)
        status = self.run.status()
        if status.get("perception_key"):
            self.store.client.set_tag(self.run_id, "perception_key", str(status["perception_key"]))
        self.store.set_state(self.run_id, str(status.get("state", RUNNING)))

    def _finish(self) -> None:
        self._sync()
        assert self.store is not None and self.run_id is not None
        client = self.store.client
        plots = self.run.root / "plots"
        if plots.is_dir() and any(plots.iterdir()):
            client.log_artifacts(self.run_id, str(plots), artifact_path="plots")
        policy = self.run.policy_path(self.run.last_completed())
        if policy.is_file():
            client.log_artifact(self.run_id, str(policy), artifact_path="policy")
        state = str(self.run.status().get("state", FAILED))
        client.set_terminated(self.run_id, status=_MLFLOW_STATUS.get(state, "FAILED"))


class SweepTracker:
    """The parent MLflow run of a sweep; its jobs find its id in the sweep folder."""

    def __init__(self, cfg: Any, sweep_dir: Path, args: list[str], jobs: int) -> None:
        self.sweep_dir = sweep_dir
        self.run_id: str | None = None
        self.store: _Store | None = None
        if enabled(cfg):
            uri = cfg.tracking.uri or _read_id(sweep_dir).get("uri") or default_uri(sweep_dir.parent)
            self.store = _Store(str(uri), cfg.tracking.experiment)
            self.store.guard("starting the sweep", lambda: self._open(args, jobs))

    def _open(self, args: list[str], jobs: int) -> None:
        assert self.store is not None
        self.sweep_dir.mkdir(parents=True, exist_ok=True)
        tags = {"git_commit": git_commit(), "sweep_dir": str(self.sweep_dir.resolve()), "state": RUNNING}
        self.run_id = self.store.open_run(self.sweep_dir, self.sweep_dir.name, tags)
        self.store.set_state(self.run_id, RUNNING)
        self.store.log_params(self.run_id, {"overrides": " ".join(args)[:_PARAM_CHARS], "jobs": str(jobs)})

    def finish(self, states: list[str]) -> None:
        """Close the parent run: done when every job is, else failed (the jobs carry their own state)."""
        if self.store is None or self.run_id is None:
            return
        run_id, store = self.run_id, self.store
        state = DONE if all(s == DONE for s in states) else FAILED

        def close() -> None:
            store.set_state(run_id, state)
            store.client.set_terminated(run_id, status=_MLFLOW_STATUS[state])

        store.guard("finishing the sweep", close)
