"""`imitcli train` end to end: the run directory, bad input, kill -9 and resume."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from imitcli.eval_log import read_paths
from imitcli.runs import METRIC_COLUMNS, TIMING_COLUMNS

from .conftest import REPO, copy_run, run_cli, smoke_cache

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def cache(smoke_perception: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The module's perception cache, holding the session's smoke perception."""
    return smoke_cache(smoke_perception, tmp_path_factory.mktemp("perception_cache"))


def smoke_args(cache: Path, out: Path) -> list[str]:
    # One torch thread however many cores: thread counts change the CNN's last bits.
    return ["+experiment=smoke", f"perception.cache_dir={cache}", f"hydra.run.dir={out}", "threads=1"]


def deterministic_rows(run: Path) -> list[dict[str, str]]:
    with open(run / "metrics.csv", newline="") as fh:
        return [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in csv.DictReader(fh)]


def _ctrl_c_as_at_a_terminal() -> None:
    # A shell starts background jobs with SIGINT ignored, and children inherit that (so does
    # Python, which then installs no KeyboardInterrupt handler): restore the terminal's default.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_smoke_run(cache: Path, out: Path, stderr: int) -> subprocess.Popen[str]:
    """`imitcli train +experiment=smoke` in the background, taking Ctrl-C as a terminal's job would."""
    return subprocess.Popen(
        [sys.executable, "-m", "imitcli", "train", *smoke_args(cache, out)],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=stderr,
        text=True,
        env=dict(os.environ),
        preexec_fn=_ctrl_c_as_at_a_terminal,
    )


def stop_after(proc: subprocess.Popen[str], out: Path, iteration: int) -> dict[str, object]:
    """Poll status.json until ``iteration`` is completed, then freeze the run with SIGSTOP.

    Returns the status read while the process is stopped, so the test knows exactly where the run
    is when it signals it, however long this process was descheduled. Send SIGCONT after.
    """
    status = out / "status.json"
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if status.exists() and json.loads(status.read_text()).get("last_completed", 0) >= iteration:
            os.kill(proc.pid, signal.SIGSTOP)
            return dict(json.loads(status.read_text()))
        time.sleep(0.02)
    raise AssertionError(f"the run ended (rc {proc.poll()}) before iteration {iteration} was completed")


@pytest.fixture(scope="module")
def full_run(smoke_run: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return copy_run(smoke_run, tmp_path_factory.mktemp("runs") / "full")


def test_smoke_run_writes_the_whole_run_directory(full_run: Path) -> None:
    status = json.loads((full_run / "status.json").read_text())
    assert status["state"] == "done" and status["last_completed"] == 4
    assert status["trainable_parameters"] == 4114  # 1024-8 heads on the NatureCNN's 512-d hypervector
    assert status["conv_parameters"] == 601408
    rows = deterministic_rows(full_run)
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3, 4]
    assert [round(float(r["beta"]), 4) for r in rows] == [1.0, 0.7, 0.49, 0.343]
    assert [int(r["frames_total"]) for r in rows] == [30, 60, 90, 120]
    with open(full_run / "metrics.csv") as fh:
        assert tuple(fh.readline().strip().split(",")) == METRIC_COLUMNS
    for i in range(5):
        assert (full_run / "policies" / f"pi_{i}.pt").stat().st_size > 1000
    for i in range(1, 5):
        assert (full_run / "dataset" / f"iter_{i:03d}.npz").is_file()
    for name in ("aef.png", "trajectories.png", "head_weights.png"):
        assert (full_run / "plots" / name).read_bytes()[:4] == b"\x89PNG"
    assert (full_run / ".hydra" / "config.yaml").is_file()


def test_the_evaluation_episodes_paths_are_kept_for_the_trajectory_plot(full_run: Path, tmp_path: Path) -> None:
    """eval_paths/iter_<i>.npz: each evaluation episode's path, from the start pose eval_episodes.csv
    records, one point per frame; trajectories.png is drawn from these (no policy is driven again)."""
    with open(full_run / "eval_episodes.csv", newline="") as fh:
        starts = {
            (int(r["iteration"]), int(r["episode"])): (float(r["start_x"]), float(r["start_y"]))
            for r in csv.DictReader(fh)
        }
    for i in range(1, 5):
        paths = read_paths(full_run, i, 2)
        assert paths is not None and [p.shape for p in paths] == [(20, 2), (20, 2)]
        for k, xy in enumerate(paths):
            assert np.allclose(xy[0], starts[i, k], atol=1e-5)
            assert np.hypot(*(xy[-1] - xy[0])) > 0.05  # it drove
    assert read_paths(full_run, 1, 3) is None  # another episode count
    (tmp_path / "eval_paths").mkdir()
    (tmp_path / "eval_paths" / "iter_001.npz").write_bytes(b"PK\x03\x04 damaged")
    assert read_paths(tmp_path, 1, 2) is None and read_paths(tmp_path, 2, 2) is None  # damaged, missing: drive again


def test_a_finished_run_is_skipped(full_run: Path, cache: Path) -> None:
    before = (full_run / "metrics.csv").read_bytes()
    result = run_cli("train", "resume=" + str(full_run))
    assert result.returncode == 0
    assert "already done" in result.stdout
    assert (full_run / "metrics.csv").read_bytes() == before


@pytest.mark.parametrize("beta0", ["0", "1", "1.5", "-0.1"])
def test_forbidden_beta0_is_refused_before_any_output(tmp_path: Path, beta0: str) -> None:
    out = tmp_path / "never"
    result = run_cli("train", f"dagger.beta0={beta0}", f"hydra.run.dir={out}")
    assert result.returncode == 2
    assert "dagger.beta0" in result.stderr and "allowed (0, 1)" in result.stderr
    assert "Traceback" not in result.stderr and result.stderr.strip().count("\n") == 0
    assert not out.exists()


def test_world_processes_change_nothing_but_the_speed(full_run: Path, cache: Path, tmp_path: Path) -> None:
    # full_run drove the evaluation and the next training rollout in lock-step in world processes,
    # one batched CNN call per tick. The heads' last bits differ from batch-1 calls, the heads
    # retrain on those hypervectors, and a closed loop carries any difference on: measured, the
    # blocks of iterations 2 and 3 agree to 1e-7 m, iteration 4's poses lie 2 cm apart, and its
    # steering gap 22% (up to 3x once), while progress stays within 0.004 m of 0.47. On an
    # AVX-512 CPU the float path differs, and iteration 3's block (driven by pi_2, which retrained
    # on iteration 2's hypervectors) parts by up to 0.6 mm from its 24th frame on.
    out = tmp_path / "sequential"
    result = run_cli("train", *smoke_args(cache, out), "dagger.world_processes=false")
    assert result.returncode == 0, result.stderr[-2000:]
    sequential, parallel = deterministic_rows(out), deterministic_rows(full_run)
    assert [r["iteration"] for r in sequential] == [r["iteration"] for r in parallel] == ["1", "2", "3", "4"]
    # Iteration 1's rollout is the expert's alone (beta = 1): its block is the same, to the bit.
    first = [np.load(run / "dataset" / "iter_001.npz") for run in (out, full_run)]
    assert first[0].files == first[1].files
    for key in first[0].files:
        assert np.array_equal(first[0][key], first[1][key]), key
    for i, tolerance in ((2, 1e-5), (3, 2e-3)):  # pi_1 and pi_2 drive them: the same path to 10 um / 2 mm
        a, b = (np.load(run / "dataset" / f"iter_{i:03d}.npz")["poses"] for run in (out, full_run))
        np.testing.assert_allclose(a, b, atol=tolerance, err_msg=f"iteration {i}")
    for a, b in zip(sequential, parallel, strict=True):
        for key in ("aef", "aef_collision", "aef_other_lane", "aef_offroad", "expert_aef"):
            assert abs(float(a[key]) - float(b[key])) <= 2e-3, (a["iteration"], key, a[key], b[key])
        assert abs(float(a["progress"]) - float(b["progress"])) <= 0.01, a["iteration"]  # measured <= 0.004
        if a["iteration"] in ("1", "2"):  # measured 0.3% and 0.01%; later the retrained heads drift apart
            assert float(a["aef_steer"]) == pytest.approx(float(b["aef_steer"]), rel=0.01)
        if a["iteration"] in ("1", "2", "3"):  # the training rollouts whose paths agree (above)
            assert abs(float(a["train_aef"]) - float(b["train_aef"])) <= 1e-4, a["iteration"]
    # What is compared is not all zeros: a training rollout with errors (measured 0.093 at
    # iteration 3), steering gaps of a few hundredths and the robot moving.
    assert max(float(r["train_aef"]) for r in parallel) > 0.05
    assert min(float(r["aef_steer"]) for r in parallel) > 0.01
    assert min(float(r["progress"]) for r in parallel) > 0.3
    assert json.loads((full_run / "status.json").read_text())["torch_threads"] == 1


def test_kill_9_in_iteration_3_then_resume_gives_the_uninterrupted_metrics(
    full_run: Path, cache: Path, tmp_path: Path
) -> None:
    out = tmp_path / "killed"
    proc = start_smoke_run(cache, out, stderr=subprocess.DEVNULL)
    stop_after(proc, out, 2)
    os.kill(proc.pid, signal.SIGCONT)
    time.sleep(0.1)  # iteration 3 is under way: its 30-frame rollout alone takes longer than this
    os.kill(proc.pid, signal.SIGSTOP)
    killed = json.loads((out / "status.json").read_text())
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert killed["state"] == "running", "the run ended before it could be killed"
    k = killed["last_completed"]
    assert k >= 2
    assert (out / "policies" / f"pi_{k}.pt").exists() and not (out / "policies" / f"pi_{k + 1}.pt").exists()

    result = run_cli("train", f"resume={out}")
    assert result.returncode == 0, result.stderr[-2000:]
    assert json.loads((out / "status.json").read_text())["state"] == "done"
    assert not list(out.rglob("*.tmp"))
    assert deterministic_rows(out) == deterministic_rows(full_run)
    # the per-episode record of the completed iterations is read back and kept, to the byte
    assert (out / "eval_episodes.csv").read_bytes() == (full_run / "eval_episodes.csv").read_bytes()


def test_resume_of_a_missing_run_is_one_line(tmp_path: Path) -> None:
    result = run_cli("train", f"resume={tmp_path / 'nothing'}")
    assert result.returncode == 2
    assert "resume=" in result.stderr and "Traceback" not in result.stderr


def test_drive_watches_a_trained_policy_with_the_expert_beside_it(full_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "watch"
    policy = full_run / "policies" / "pi_4.pt"
    result = run_cli(
        "drive", "scene=lane_keep", "camera=small", "drive.frames=25", f"drive.policy={policy}", f"hydra.run.dir={out}"
    )
    assert result.returncode == 0, result.stderr[-1500:]
    with open(out / "frames.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 25
    # The agent drove; the expert's label of every visited state is logged beside its action.
    assert any(abs(float(r["steer"]) - float(r["expert_steer"])) > 1e-4 for r in rows)
    assert all(0.0 <= float(r["throttle"]) <= 1.0 for r in rows)
    assert (out / "trajectory.png").read_bytes()[:4] == b"\x89PNG"


PROBE = """
import sys
from imitcli.__main__ import run_as_module

def interrupted_inside_an_eval_then_handled() -> None:
    try:
        eval("(_ for _ in ()).throw(KeyboardInterrupt)")  # as a Ctrl-C landing in a dataclass's exec
    except KeyboardInterrupt:
        raise SystemExit(130) from None  # as supervise does

if sys.argv[1] == "kept":
    run_as_module(interrupted_inside_an_eval_then_handled)
else:
    interrupted_inside_an_eval_then_handled()
"""


def test_a_ctrl_c_handled_after_landing_in_an_eval_still_exits_130_under_python_m(tmp_path: Path) -> None:
    # CI once saw `python -m imitcli train` print "interrupted; resume with" and end by SIGINT (-2).
    (tmp_path / "probe.py").write_text(PROBE)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), str(REPO)]))

    def status(how: str) -> int:
        probe = [sys.executable, "-m", "probe", how]
        return subprocess.run(probe, cwd=tmp_path, env=env, capture_output=True, timeout=120).returncode

    assert status("bare") == -signal.SIGINT  # the interpreter's own behaviour, which this guards against
    assert status("kept") == 130


def test_ctrl_c_marks_the_run_interrupted_and_it_resumes(full_run: Path, cache: Path, tmp_path: Path) -> None:
    out = tmp_path / "interrupted"
    proc = start_smoke_run(cache, out, stderr=subprocess.PIPE)
    frozen = stop_after(proc, out, 1)
    # Frozen while still inside the run (not yet `done`), Ctrl-C is certain to land mid-run.
    assert frozen["state"] == "running", "the run finished before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    os.kill(proc.pid, signal.SIGCONT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr[-2000:]
    assert "resume with: imitcli train resume=" in stderr and "Traceback" not in stderr
    state = json.loads((out / "status.json").read_text())
    assert state["state"] == "interrupted" and state["last_completed"] >= 1
    assert run_cli("train", f"resume={out}").returncode == 0
    assert deterministic_rows(out) == deterministic_rows(full_run)
