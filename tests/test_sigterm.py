"""SIGTERM (scancel, timeout, systemd, docker stop) stops a command as Ctrl-C does.

Real processes: `imitcli train +experiment=smoke` is started, caught while its render workers
(pretraining, an empty perception cache) or its world processes (DAgger) are alive, and sent
SIGTERM. Within 5 s no process of it is left in the process table, status.json says
``interrupted`` with the resume line, and the resumed run ends with the uninterrupted metrics.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from .conftest import REPO, copy_run, run_cli, smoke_cache
from .test_train_run import deterministic_rows, smoke_args

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process table in /proc")


def children(pid: int) -> set[int]:
    """Every live descendant of ``pid``, from /proc (zombies left out)."""
    parents: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        state, ppid = stat.rsplit(")", 1)[1].split()[:2]
        if state != "Z":
            parents.setdefault(int(ppid), []).append(int(entry.name))
    found: set[int] = set()
    todo = [pid]
    while todo:
        for child in parents.get(todo.pop(), []):
            found.add(child)
            todo.append(child)
    return found


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def start(*args: str) -> subprocess.Popen[str]:
    # SIGTERM at its default, as a service manager starts a process.
    return subprocess.Popen(
        [sys.executable, "-m", "imitcli", *args],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )


def freeze_when(proc: subprocess.Popen[str], ready: Callable[[set[int]], bool]) -> set[int]:
    """Poll until ``ready(descendants)``, then SIGSTOP the command; its descendants at that moment."""
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        kids = children(proc.pid)
        if ready(kids):
            os.kill(proc.pid, signal.SIGSTOP)
            return children(proc.pid) | kids
        time.sleep(0.01)
    raise AssertionError(f"the command ended (rc {proc.poll()}) before the moment to signal it came")


def terminate(proc: subprocess.Popen[str], kids: set[int]) -> str:
    """SIGTERM (the command is stopped: it takes it on waking), then: ``kids`` gone within 5 s, it within 15 s."""
    proc.send_signal(signal.SIGTERM)
    os.kill(proc.pid, signal.SIGCONT)
    started = time.time()
    _, stderr = proc.communicate(timeout=60)
    deadline = started + 5.0
    while time.time() < deadline and any(alive(k) for k in kids):
        time.sleep(0.05)
    left = sorted(k for k in kids if alive(k))
    assert not left, f"still alive {time.time() - started:.1f} s after SIGTERM: {left}"
    # the children within 5 s (they were the orphans); the command itself writes its status and
    # exits within 15 s (alone about 2 s; beside another test worker on 2 cores it once took 6.8 s)
    assert time.time() - started <= 15.0, f"took {time.time() - started:.1f} s to end"
    assert proc.returncode == 143, stderr[-2000:]
    assert "Traceback" not in stderr, stderr[-2000:]
    return stderr


@pytest.fixture(scope="module")
def cache(smoke_perception: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The module's perception cache, holding the session's smoke perception."""
    return smoke_cache(smoke_perception, tmp_path_factory.mktemp("perception_cache"))


@pytest.fixture(scope="module")
def reference(smoke_run: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return copy_run(smoke_run, tmp_path_factory.mktemp("runs") / "reference")


def assert_interrupted(out: Path, stderr: str) -> None:
    status = json.loads((out / "status.json").read_text())
    hint = f"imitcli train resume={out}"
    assert status["state"] == "interrupted", status
    assert status["error"] == f"interrupted by SIGTERM; resume with {hint}"
    assert f"interrupted by SIGTERM; resume with: {hint}" in stderr


def test_sigterm_while_the_perception_renders_ends_the_render_workers(tmp_path: Path) -> None:
    out, empty_cache = tmp_path / "run", tmp_path / "cache"
    # Enough images that the render outlasts the 5 s (a worker that finishes its tasks first proves nothing).
    proc = start("train", *smoke_args(empty_cache, out), "perception.images_per_condition=2000")
    # Two conditions or more, two cores: the render workers are the children before any policy exists.
    kids = freeze_when(proc, lambda kids: len(kids) >= 2 and not (out / "policies").exists())
    assert not list(empty_cache.rglob("*.pt")), "the perception was already made"
    stderr = terminate(proc, kids)
    assert_interrupted(out, stderr)
    assert json.loads((out / "status.json").read_text())["last_completed"] == 0


def test_sigterm_to_pretrain_ends_the_render_workers_and_leaves_no_checkpoint(tmp_path: Path) -> None:
    empty_cache, out = tmp_path / "cache", tmp_path / "pretrain"
    args = ["+experiment=smoke", f"perception.cache_dir={empty_cache}", f"hydra.run.dir={out}", "threads=1"]
    proc = start("pretrain", *args, "perception.images_per_condition=2000")
    kids = freeze_when(proc, lambda kids: len(kids) >= 2)
    stderr = terminate(proc, kids)
    assert stderr.strip().splitlines()[-1] == "terminated (SIGTERM)"
    assert not [p for p in empty_cache.rglob("*") if p.is_file()]  # nothing half-made is cached


def test_sigterm_during_dagger_ends_the_world_processes_and_the_run_resumes_identically(
    reference: Path, cache: Path, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    proc = start("train", *smoke_args(cache, out))
    status = out / "status.json"

    def in_dagger(kids: set[int]) -> bool:
        done = json.loads(status.read_text() or "{}").get("last_completed", 0) if status.exists() else 0
        return len(kids) >= 2 and done >= 1

    kids = freeze_when(proc, in_dagger)
    stderr = terminate(proc, kids)
    assert_interrupted(out, stderr)
    assert run_cli("train", f"resume={out}").returncode == 0
    assert deterministic_rows(out) == deterministic_rows(reference)


def test_sigterm_during_evaluate_ends_its_world_processes(reference: Path, tmp_path: Path) -> None:
    out = f"evaluate.out={tmp_path / 'eval'}"
    proc = start("evaluate", str(reference), "camera=small", "evaluate.world_processes=true", out)
    kids = freeze_when(proc, lambda kids: len(kids) >= 2)
    stderr = terminate(proc, kids)
    assert stderr.strip().splitlines()[-1] == "terminated (SIGTERM)"


def test_sigterm_during_a_sweep_ends_its_job_and_marks_it_interrupted(cache: Path, tmp_path: Path) -> None:
    root = tmp_path / "sweep"
    args = ["+experiment=smoke", "seed=0,1", f"perception.cache_dir={cache}", f"hydra.sweep.dir={root}", "threads=1"]
    proc = start("sweep", *args)

    def in_first_job(kids: set[int]) -> bool:
        status = next(root.glob("0_*/status.json"), None)
        done = json.loads(status.read_text() or "{}").get("last_completed", 0) if status else 0
        return len(kids) >= 2 and done >= 1

    kids = freeze_when(proc, in_first_job)
    stderr = terminate(proc, kids)
    first = next(root.glob("0_*"))
    status = json.loads((first / "status.json").read_text())
    assert status["state"] == "interrupted" and "by SIGTERM" in status["error"], status
    assert not list(root.glob("1_*/status.json")), "the second job started after the SIGTERM"
    assert "interrupted by SIGTERM; resume with:" in stderr


@pytest.mark.slow
def test_sigterm_to_a_parallel_sweep_ends_the_joblib_workers_and_marks_each_job(cache: Path, tmp_path: Path) -> None:
    # The jobs run in joblib's worker processes, which the launcher kills: the sweep marks them.
    root = tmp_path / "sweep"
    args = ["+experiment=smoke", "seed=0,1", f"perception.cache_dir={cache}", f"hydra.sweep.dir={root}", "threads=1"]
    proc = start("sweep", *args, "hydra/launcher=parallel")

    def both_jobs_in_dagger(kids: set[int]) -> bool:
        done = [json.loads(p.read_text() or "{}").get("last_completed", 0) for p in root.glob("*/status.json")]
        return len(done) == 2 and min(done) >= 1

    kids = freeze_when(proc, both_jobs_in_dagger)
    stderr = terminate(proc, kids)
    assert stderr.strip().splitlines()[-1] == "terminated (SIGTERM)"
    for status in sorted(root.glob("*/status.json")):
        data = json.loads(status.read_text())
        assert data["state"] == "interrupted", data
        assert data["error"] == f"interrupted by SIGTERM; resume with imitcli sweep --resume {root}"


FORK_SIGTERM = """
import multiprocessing as mp, os, signal, time
from concurrent.futures import ProcessPoolExecutor
from imitcli.stopping import Terminated, in_child_process, killed_on_error, map_interruptible, sigterm_as_interrupt

def slow(k):
    time.sleep(20)
    return k

sent = []
def after_fork_in_parent():
    if not sent:
        sent.append(1)
        os.kill(os.getpid(), signal.SIGTERM)

sigterm_as_interrupt()
os.register_at_fork(after_in_parent=after_fork_in_parent)
t0 = time.time()
try:
    pool = ProcessPoolExecutor(2, mp_context=mp.get_context("fork"), initializer=in_child_process)
    with killed_on_error(pool):
        list(map_interruptible(pool, slow, range(2)))
    print("finished", time.time() - t0)
except Terminated:
    print("terminated", time.time() - t0)
"""


def test_a_sigterm_while_a_pool_forks_its_workers_is_not_lost() -> None:
    """SIGTERM in the parent's at-fork handler (the moment the render pool forks a worker): the
    interpreter ignores an exception raised there, so the renders went on to the end (a loaded CI
    run's pretraining outlived the test's 60 s). map_interruptible holds it back until the forks
    are done, then it ends the pool at once."""
    result = subprocess.run([sys.executable, "-c", FORK_SIGTERM], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    word, seconds = result.stdout.split()
    assert word == "terminated" and float(seconds) < 10, result.stdout + result.stderr[-2000:]
    assert "Exception ignored" not in result.stderr, result.stderr[-2000:]


LOST_CTRL_C = """
import signal, sys, weakref
import imitcli.learn.parts as parts
from imitcli.__main__ import run_as_module
from imitcli.cli import main

fit, fits = parts.train_heads, []

class Module:
    pass

def train_heads(*args, **kwargs):  # iteration 2's fit: the Ctrl-C lands in a weakref callback, as in an import
    fits.append(1)
    if len(fits) == 2:
        module = Module()
        lock = weakref.ref(module, lambda _: signal.raise_signal(signal.SIGINT))
        del module  # the callback runs: Python prints "Exception ignored" and goes on
        print("fit went on after the Ctrl-C", file=sys.stderr)
    return fit(*args, **kwargs)

parts.train_heads = train_heads
sys.argv = ["imitcli", "train", *sys.argv[1:]]
run_as_module(main)
"""


def test_a_ctrl_c_that_python_swallows_still_stops_the_run_at_the_next_frame(
    reference: Path, cache: Path, tmp_path: Path
) -> None:
    """A KeyboardInterrupt raised in a weakref callback (importlib's module locks: a Ctrl-C during
    an import) is printed as "Exception ignored" and lost: the run drove on to its end and exited 0
    (a loaded suite, Ctrl-C after iteration 1 of 8). The noted signal stops it at the next frame:
    interrupted within iteration 2, exit 130, and the resume gives the uninterrupted metrics."""
    out = tmp_path / "run"
    script = [sys.executable, "-c", LOST_CTRL_C, *smoke_args(cache, out)]
    # SIGINT at its default, as at a terminal (a pytest-xdist worker's children inherit it ignored)
    at_a_terminal = lambda: signal.signal(signal.SIGINT, signal.SIG_DFL)  # noqa: E731
    done = subprocess.run(script, capture_output=True, text=True, timeout=240, cwd=REPO, preexec_fn=at_a_terminal)
    assert "Exception ignored" in done.stderr and "fit went on after the Ctrl-C" in done.stderr, done.stderr[-2000:]
    assert done.returncode == 130, done.stderr[-2000:]
    status = json.loads((out / "status.json").read_text())
    assert status["state"] == "interrupted" and status["last_completed"] == 1, status
    assert f"resume with: imitcli train resume={out}" in done.stderr
    assert run_cli("train", f"resume={out}").returncode == 0
    assert deterministic_rows(out) == deterministic_rows(reference)
