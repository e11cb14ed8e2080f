"""`tracking=mlflow`: runs and sweeps in a real MLflow store, read back with MlflowClient and
compared with each run's own files value by value; the MLflow UI in headless Chromium."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from imitcli.cli import app
from imitcli.commands.sweep import run_sweep
from imitcli.runs import DONE, INTERRUPTED, RunDir
from imitcli.tracking import ID_FILE, PARENT_TAG, flat_params

from .conftest import REPO, smoke_cache

mlflow = pytest.importorskip("mlflow", reason="the track extra (mlflow)")
pytestmark = pytest.mark.slow

SMOKE = ["+experiment=smoke", "tracking=mlflow"]


def _ctrl_c_as_at_a_terminal() -> None:
    # A shell starts background jobs with SIGINT ignored and children inherit it (a CI started with
    # `&` did: the run never saw the Ctrl-C and ended done); at a terminal Ctrl-C meets the default.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def client(uri: str) -> Any:
    from mlflow.tracking import MlflowClient

    return MlflowClient(tracking_uri=uri)


def db_uri(folder: Path) -> str:
    return f"sqlite:///{(folder / 'mlflow.db').resolve()}"


def train(*args: str) -> None:
    result = CliRunner().invoke(app, ["train", *args])
    assert result.exit_code == 0, result.output


@pytest.fixture(scope="module")
def cache(smoke_perception: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return smoke_cache(smoke_perception, tmp_path_factory.mktemp("perception_cache"))


def numeric_columns(run: Path) -> dict[str, list[tuple[int, float]]]:
    """metrics.csv as MLflow step metrics should hold it: column -> [(iteration, value)]."""
    rows = RunDir(run).read_metrics()
    out: dict[str, list[tuple[int, float]]] = {}
    for key in rows[0]:
        try:
            out[key] = [(int(r["iteration"]), float(r[key])) for r in rows]
        except ValueError:  # train_condition: a condition's name, not a number
            continue
    return out


def check_tracked(store: Any, run: Path) -> Any:
    """The MLflow run recorded in ``run``'s mlflow.json, checked against the run directory."""
    run_id = json.loads((run / ID_FILE).read_text())["run_id"]
    tracked = store.get_run(run_id)
    assert tracked.info.run_name == run.name
    columns = numeric_columns(run)
    assert sorted(tracked.data.metrics) == sorted(columns)
    assert "train_condition" not in columns and len(columns) == 16
    for key, expected in columns.items():  # every numeric column, every iteration, the very value
        history = sorted((m.step, m.value) for m in store.get_metric_history(run_id, key))
        assert history == expected, key
    status = RunDir(run).status()
    assert tracked.data.tags["state"] == status["state"]
    assert tracked.data.tags["perception_key"] == status["perception_key"]
    head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True)
    assert tracked.data.tags["git_commit"] == (head.stdout.strip() or "unknown")
    return tracked


@pytest.fixture(scope="module")
def tracked_run(tmp_path_factory: pytest.TempPathFactory, cache: Path) -> Path:
    run = tmp_path_factory.mktemp("runs") / "smoke_run"
    train(*SMOKE, f"perception.cache_dir={cache}", f"hydra.run.dir={run}")
    return run


def test_a_run_is_an_mlflow_run_with_the_numbers_of_its_metrics_csv(tracked_run: Path) -> None:
    uri = db_uri(tracked_run.parent)  # the default store: mlflow.db in the runs folder
    assert json.loads((tracked_run / ID_FILE).read_text())["uri"] == uri
    store = client(uri)
    tracked = check_tracked(store, tracked_run)
    assert tracked.info.status == "FINISHED"
    assert tracked.data.tags["state"] == DONE
    assert PARENT_TAG not in tracked.data.tags
    # the resolved config, flattened: every key, with the saved config's values
    from imitcli.config import SCHEMAS, validate
    from imitcli.runs import saved_config

    params = flat_params(validate(saved_config(tracked_run), SCHEMAS["train"]))
    assert tracked.data.params == params
    assert params["dagger.iterations"] == "4" and params["backbone.input_size"] == "40" and params["seed"] == "0"
    artifacts = {a.path for a in store.list_artifacts(tracked.info.run_id, "plots")}
    assert artifacts == {"plots/aef.png", "plots/head_weights.png", "plots/trajectories.png"}
    local = store.download_artifacts(tracked.info.run_id, "policy/pi_4.pt", str(tracked_run.parent / "dl"))
    assert Path(local).read_bytes() == RunDir(tracked_run).policy_path(4).read_bytes()


def test_a_resumed_run_continues_its_mlflow_run(tmp_path: Path, cache: Path) -> None:
    run = tmp_path / "interrupted"
    args = [*SMOKE, "dagger.iterations=8", f"perception.cache_dir={cache}", f"hydra.run.dir={run}"]
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "imitcli", "train", *args],
        env=env,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_ctrl_c_as_at_a_terminal,
    )
    try:
        end = time.monotonic() + 240
        while not (run / "status.json").exists() or RunDir(run).last_completed() < 1:
            assert proc.poll() is None and time.monotonic() < end, "the run did not reach iteration 1"
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)  # Ctrl-C
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert RunDir(run).status()["state"] == INTERRUPTED
    kept = RunDir(run).last_completed()
    assert kept < 8
    store = client(db_uri(tmp_path))
    first = check_tracked(store, run)
    assert (first.info.status, first.data.tags["state"]) == ("KILLED", INTERRUPTED)

    train(f"resume={run}")
    again = check_tracked(store, run)
    assert again.info.run_id == first.info.run_id  # the same MLflow run, continued
    assert (again.info.status, again.data.tags["state"]) == ("FINISHED", DONE)
    assert [m.step for m in store.get_metric_history(again.info.run_id, "aef")] == list(range(1, 9))
    experiment = store.get_experiment_by_name("imitcli").experiment_id
    assert len(store.search_runs([experiment])) == 1


@pytest.fixture(scope="module")
def tracked_sweep(tmp_path_factory: pytest.TempPathFactory, cache: Path) -> Path:
    root = tmp_path_factory.mktemp("sweeps") / "sweep_smoke"
    outcomes = run_sweep([*SMOKE, "seed=0,1", f"perception.cache_dir={cache}", f"hydra.sweep.dir={root}"])
    assert [o.state for o in outcomes] == [DONE, DONE]
    return root


def test_a_sweep_is_a_parent_run_with_one_child_per_job(tracked_sweep: Path) -> None:
    store = client(db_uri(tracked_sweep.parent))
    parent = store.get_run(json.loads((tracked_sweep / ID_FILE).read_text())["run_id"])
    assert parent.info.run_name == tracked_sweep.name
    assert (parent.info.status, parent.data.tags["state"], parent.data.params["jobs"]) == ("FINISHED", DONE, "2")
    jobs = sorted(p for p in tracked_sweep.iterdir() if (p / ".hydra").is_dir())
    children = [check_tracked(store, job) for job in jobs]
    assert [c.data.tags[PARENT_TAG] for c in children] == [parent.info.run_id] * 2
    assert [c.data.params["seed"] for c in children] == ["0", "1"]
    experiment = parent.info.experiment_id
    assert len(store.search_runs([experiment])) == 3  # the parent and its two children, nothing else


def test_an_unreachable_store_is_one_warning_and_the_run_finishes(tmp_path: Path, cache: Path) -> None:
    with socket.socket() as sock:  # a port nothing listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    run = tmp_path / "run"
    args = [*SMOKE, f"tracking.uri=http://127.0.0.1:{port}", f"perception.cache_dir={cache}", f"hydra.run.dir={run}"]
    result = CliRunner().invoke(app, ["train", *args])
    assert result.exit_code == 0, result.output
    warnings = [line for line in result.output.splitlines() if line.startswith("warning: MLflow tracking")]
    assert len(warnings) == 1 and f"http://127.0.0.1:{port}" in warnings[0], result.output
    assert RunDir(run).status()["state"] == DONE
    assert len(RunDir(run).read_metrics()) == 4


def test_imitcli_imports_without_mlflow() -> None:
    code = "import sys, imitcli.cli, imitcli.commands.train, imitcli.commands.sweep; print('mlflow' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert done.stdout.strip() == "False", done.stderr


def test_tracking_without_mlflow_installed_is_refused_in_one_line(tmp_path: Path) -> None:
    run = tmp_path / "run"
    # sys.modules["mlflow"] = None: this interpreter cannot import mlflow, as if it were not installed
    code = (
        "import sys; sys.modules['mlflow'] = None; from imitcli.cli import app; "
        f"app(['train', '+experiment=smoke', 'tracking=mlflow', 'hydra.run.dir={run}'])"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert done.returncode != 0
    lines = (done.stdout + done.stderr).strip().splitlines()
    assert lines[-1].endswith(
        "tracking=mlflow needs MLflow, which is not installed; pip install 'imitcli[track]' "
        "(make setup installs it), or drop tracking=mlflow"
    ), done.stderr
    assert "Traceback" not in done.stderr
    assert not run.exists()  # nothing was made


# --------------------------------------------------------------------------- the UI in a browser
CHROMIUM = shutil.which("chromium")


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@pytest.fixture
def mlflow_ui(tracked_sweep: Path, tmp_path: Path) -> Iterator[str]:
    """`mlflow ui` on 127.0.0.1 on the sweep's store; yields its base URL; stopped by PID."""
    port = _free_port()
    ui = shutil.which("mlflow", path=str(Path(sys.executable).parent)) or "mlflow"
    log = open(tmp_path / "mlflow_ui.log", "wb")  # noqa: SIM115 (the server keeps it)
    server = subprocess.Popen(
        [ui, "ui", "--backend-store-uri", db_uri(tracked_sweep.parent), "--host", "127.0.0.1", "--port", str(port),
         "--workers", "1"],
        stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
    )  # fmt: skip
    log.close()
    url = f"http://127.0.0.1:{port}"
    try:
        end = time.monotonic() + 120
        while True:
            try:
                with urllib.request.urlopen(f"{url}/health", timeout=2) as answer:
                    if answer.status == 200:
                        break
            except OSError:
                pass
            assert server.poll() is None, (tmp_path / "mlflow_ui.log").read_text()
            assert time.monotonic() < end, "mlflow ui did not answer /health"
            time.sleep(0.3)
        yield url
    finally:
        os.killpg(server.pid, signal.SIGTERM)  # its session: the server and its workers
        try:
            server.wait(timeout=5)  # uvicorn drains connections that headless Chromium left open
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
            server.wait(timeout=20)


def chromium(*args: str, timeout: float = 120) -> str:
    base = [CHROMIUM or "chromium", "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"]
    done = subprocess.run([*base, *args], capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (make setup as root installs it)")
def test_the_mlflow_ui_shows_the_runs(tracked_sweep: Path, mlflow_ui: str, tmp_path: Path) -> None:
    store = client(db_uri(tracked_sweep.parent))
    parent_id = json.loads((tracked_sweep / ID_FILE).read_text())["run_id"]
    experiment = store.get_run(parent_id).info.experiment_id
    jobs = sorted(p for p in tracked_sweep.iterdir() if (p / ".hydra").is_dir())
    # The UI is a JS app: the DOM after Chromium has run it (virtual time lets its fetches finish).
    # The runs table lists the sweep's parent run (its children are folded under it) ...
    dom = chromium("--virtual-time-budget=30000", "--dump-dom", f"{mlflow_ui}/#/experiments/{experiment}/runs")
    assert f">{tracked_sweep.name}</span></a>" in dom, "the sweep's run is not in the experiment page"
    # ... and the compare view of the two children names both, with their params and metrics.
    children = [json.loads((job / ID_FILE).read_text())["run_id"] for job in jobs]
    compare = f"{mlflow_ui}/#/compare-runs?runs={json.dumps(children)}&experiments={json.dumps([experiment])}"
    # The picture in the README (docs/mlflow_compare.png) is this screenshot, taken by the same run.
    shot = tmp_path / "mlflow_compare.png"
    window = ["--hide-scrollbars", "--window-size=1400,1800", f"--screenshot={shot}"]
    dom = chromium("--virtual-time-budget=30000", *window, "--dump-dom", compare)
    missing = [name for name in (*(job.name for job in jobs), "dagger.beta0", "aef_steer") if name not in dom]
    assert not missing, f"not in the compare page: {missing}"
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    print(f"\nmlflow compare view: {shot}")
