"""`imitcli sweep hydra/launcher=slurm` against a real SLURM cluster on this machine.

The cluster (tests/slurm_cluster.py) is Debian's slurmctld + slurmd + munged, started as root for
this module and stopped at its end. The sweeps run as `python -m imitcli sweep ...` subprocesses
with ``SLURM_CONF`` pointing at the cluster and ``PYTHONPATH`` at this checkout: sbatch passes the
environment on to the job, so each array task imports the code under test.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from imitcli.runs import DONE, INTERRUPTED, TIMING_COLUMNS, RunDir

from .conftest import REPO, smoke_cache
from .slurm_cluster import SlurmCluster, missing_reason, slurm_cluster

pytestmark = [pytest.mark.slow, pytest.mark.skipif(bool(missing_reason()), reason=missing_reason() or "-")]
pytest.importorskip("hydra_plugins.hydra_submitit_launcher", reason="the sweep extra (hydra-submitit-launcher)")

# slurmd gives a cancelled job's processes at least 5 s after SIGTERM (which submitit ignores)
# before SIGKILL: 16 short iterations (~0.5 s each here) leave a job cancelled after its first
# one still unfinished when it is killed.
ITERATIONS, FRAMES = 16, 30
RUN = ["+experiment=smoke", f"dagger.iterations={ITERATIONS}", f"dagger.frames={FRAMES}"]
SWEEP_TIMEOUT = 150
RECORD_TIMEOUT = 60  # a finished task's process to its jobcomp record; ~0.1-2 s here


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SlurmCluster]:
    with slurm_cluster(tmp_path_factory.mktemp("slurm")) as running:
        yield running


@pytest.fixture(scope="module")
def cache(smoke_perception: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The smoke perception, there before the sweeps so that the array tasks only read it."""
    return smoke_cache(smoke_perception, tmp_path_factory.mktemp("perception_cache"))


def _imitcli(*args: str) -> subprocess.CompletedProcess[str]:
    """`imitcli ARGS` in a subprocess: in-process, Hydra's logging would keep a stream that is closed later."""
    command = [sys.executable, "-m", "imitcli", *args]
    return subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=600)


def sweep_command(cluster: SlurmCluster, cache: Path, root: Path) -> list[str]:
    """`imitcli sweep` of two seeds as a SLURM array job (1 core and 1 GB a task on this small node)."""
    return [
        sys.executable, "-m", "imitcli", "sweep", *RUN, "seed=0,1",
        "hydra/launcher=slurm", f"hydra.launcher.partition={cluster.partition}",
        "hydra.launcher.cpus_per_task=1", "hydra.launcher.mem_gb=1",
        f"perception.cache_dir={cache}", f"hydra.sweep.dir={root}",
    ]  # fmt: skip


def client_env(cluster: SlurmCluster) -> dict[str, str]:
    return cluster.env(PYTHONPATH=str(REPO), OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")


def run_dirs(root: Path) -> list[Path]:
    return sorted(p for p in root.iterdir() if (p / ".hydra").is_dir())


def array_tasks(root: Path) -> list[str]:
    """The SLURM ids (``<array job>_<task>``) submitit gave the jobs of the sweep in ``root``."""
    names = [p.name for p in (root / ".submitit").iterdir() if re.fullmatch(r"\d+_\d+", p.name)]
    return sorted(names, key=lambda name: tuple(int(n) for n in name.split("_")))


def results(run: Path) -> list[dict[str, str]]:
    """metrics.csv without the wall-clock columns."""
    return [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in RunDir(run).read_metrics()]


@pytest.fixture(scope="module")
def done_sweep(cluster: SlurmCluster, cache: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Both seeds run to the end as one array job."""
    root = tmp_path_factory.mktemp("sweep_slurm")
    done = subprocess.run(
        sweep_command(cluster, cache, root), env=client_env(cluster), capture_output=True, text=True,
        timeout=SWEEP_TIMEOUT, cwd=root.parent,
    )  # fmt: skip
    returned = time.monotonic()
    assert done.returncode == 0, done.stdout + done.stderr + cluster.logs()
    assert "sweep: 2 of 2 runs done" in done.stdout
    # submitit calls a task done once its result file is written, and the sweep returns then; the
    # task's process (interpreter shutdown) and its SLURM job end a moment later, and slurmctld writes
    # the job's record only then. Under load that moment is seconds: wait for both records.
    (array,) = {task.split("_")[0] for task in array_tasks(root)}
    at_return = len(array_records(cluster, array))
    cluster.wait(
        f"slurmctld's record of both tasks of array job {array}",
        lambda: len(array_records(cluster, array)) == 2,
        RECORD_TIMEOUT,
    )
    waited = time.monotonic() - returned
    print(f"\nslurm: {at_return} of 2 tasks recorded when the sweep returned, both {waited:.1f} s later")
    return root


def array_records(cluster: SlurmCluster, array: str) -> list[dict[str, str]]:
    """slurmctld's records of the finished tasks of array job ``array``."""
    return [r for r in cluster.completed() if r.get("ArrayJobId") == array]


def test_a_sweep_is_one_array_job_with_the_local_numbers(
    done_sweep: Path, cluster: SlurmCluster, cache: Path, tmp_path: Path
) -> None:
    tasks = array_tasks(done_sweep)
    array = tasks[0].split("_")[0]
    assert tasks == [f"{array}_0", f"{array}_1"]
    # slurmctld's own record: two tasks of that one array job, both completed, on this node
    records = array_records(cluster, array)
    assert sorted(r["ArrayTaskId"] for r in records) == ["0", "1"]
    assert {(r["JobState"], r["NodeList"], r["Partition"]) for r in records} == {
        ("COMPLETED", cluster.node, cluster.partition)
    }
    for task in tasks:  # each task ran under SLURM, in its own job environment
        assert (
            f"JobEnvironment(job_id={task}, hostname={cluster.node}"
            in (done_sweep / ".submitit" / task / f"{task}_0_log.out").read_text()
        )
    submitted = (done_sweep / ".submitit" / array / f"{array}_submission.sh").stat().st_mtime
    finished = max((done_sweep / ".submitit" / t / f"{t}_0_result.pkl").stat().st_mtime for t in tasks)
    print(f"\nslurm: sbatch to both runs done in {finished - submitted:.1f} s")
    runs = run_dirs(done_sweep)
    assert [RunDir(r).status()["state"] for r in runs] == [DONE, DONE]
    for run in runs:
        rows = results(run)
        assert [int(r["iteration"]) for r in rows] == list(range(1, ITERATIONS + 1))
        assert [int(r["frames_total"]) for r in rows] == [FRAMES * i for i in range(1, ITERATIONS + 1)]
    assert results(runs[0]) != results(runs[1])  # two seeds, two runs
    # seed 0 trained here, without SLURM, gives the same numbers, value by value
    local = tmp_path / "local"
    args = ["train", *RUN, "seed=0", f"perception.cache_dir={cache}", f"hydra.run.dir={local}"]
    result = _imitcli(*args)
    assert result.returncode == 0, result.stdout + result.stderr
    assert results(local) == results(runs[0])


def _stored(run: Path) -> dict[str, object]:
    path = RunDir(run).status_path
    return json.loads(path.read_text()) if path.exists() else {}


def _wait(what: str, ready: object, timeout: float, proc: subprocess.Popen[str] | None = None) -> None:
    end = time.monotonic() + timeout
    while not ready():  # type: ignore[operator]
        assert time.monotonic() < end, f"{what} not within {timeout} s"
        assert proc is None or proc.poll() is None, f"the sweep exited ({proc.returncode}) before {what}"
        time.sleep(0.05)


def test_a_job_cancelled_with_scancel_is_interrupted_and_the_same_command_resumes_it(
    done_sweep: Path, cluster: SlurmCluster, cache: Path, tmp_path: Path
) -> None:
    root = tmp_path / "sweep"
    command = sweep_command(cluster, cache, root)
    log = tmp_path / "first.log"
    with open(log, "w") as out:
        first = subprocess.Popen(command, env=client_env(cluster), stdout=out, stderr=subprocess.STDOUT, text=True)
    try:
        _wait("job 1 submitted", lambda: root.is_dir() and len(run_dirs(root)) == 2, 60, first)
        job1 = run_dirs(root)[1]
        _wait("job 1's first iteration", lambda: int(_stored(job1).get("last_completed", 0)) >= 1, 60, first)
        task = array_tasks(root)[1]
        cluster.client("scancel", task)
        _wait(f"{task} gone from the queue", lambda: task not in cluster.queue(), 30)
        _wait("job 1's writer gone", lambda: RunDir(job1).status()["state"] != "running", 30)
        _wait("job 0 done", lambda: _stored(run_dirs(root)[0]).get("state") == DONE, 60, first)
    finally:
        # Without an accounting database (no slurmdbd here) sacct answers nothing, so submitit
        # cannot tell a cancelled task from a pending one and the sweep would wait for it: stop it
        # as a user would. With slurmdbd, submitit sees CANCELLED and the sweep exits 1 by itself.
        if first.poll() is None:
            first.send_signal(signal.SIGTERM)
        first.wait(timeout=30)
    status = RunDir(job1).status()
    assert status["state"] == INTERRUPTED, log.read_text()
    kept = int(status["last_completed"])
    assert 1 <= kept < ITERATIONS
    record = [r for r in cluster.completed() if f"{r.get('ArrayJobId')}_{r.get('ArrayTaskId')}" == task]
    assert [r["JobState"] for r in record] == ["CANCELLED"]
    before = RunDir(job1).metrics_path.read_text()

    again = subprocess.run(command, env=client_env(cluster), capture_output=True, text=True, timeout=SWEEP_TIMEOUT)
    assert again.returncode == 0, again.stdout + again.stderr
    assert "sweep: 2 of 2 runs done" in again.stdout
    resumed = [t for t in array_tasks(root) if t.split("_")[0] != task.split("_")[0]]
    assert len(resumed) == 2  # the second command's own array job
    assert "already done, skipped" in (root / ".submitit" / resumed[0] / f"{resumed[0]}_0_log.out").read_text()
    assert RunDir(job1).status()["state"] == DONE
    after = RunDir(job1).metrics_path.read_text()
    assert after.startswith("".join(before.splitlines(keepends=True)[: kept + 1]))  # kept rows untouched
    # the resumed run is the uninterrupted one of the first sweep, value by value
    assert results(job1) == results(run_dirs(done_sweep)[1])
    assert results(run_dirs(root)[0]) == results(run_dirs(done_sweep)[0])
