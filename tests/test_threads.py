"""The thread rule of every command (imitcli.threads): free cores, and drive keeping its speed beside a CPU hog."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.threads_speed import busy_loops as cpu_hog
from imitcli.config import BackboneConfig, PoolingConfig
from imitcli.learn.policy import Agent, Heads
from imitcli.perception import build_perception
from imitcli.threads import busy_cores, choose_threads, free_cores, usable_cores

REPO = Path(__file__).resolve().parent.parent


def test_an_explicit_count_wins_then_omp_num_threads(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    assert choose_threads(5) == 5
    assert choose_threads(0) == 3
    monkeypatch.delenv("OMP_NUM_THREADS")
    assert 1 <= choose_threads(0) <= usable_cores()


def test_free_cores_leave_out_world_processes_and_busy_cores() -> None:
    n = usable_cores()
    assert free_cores(0, busy=0.0) == n
    assert free_cores(1, busy=0.0) == max(1, n - 1)
    assert free_cores(0, busy=0.6) == max(1, n - 1)  # a core more than half used counts as taken
    assert free_cores(0, busy=0.4) == n
    assert free_cores(n + 3, busy=float(n)) == 1  # never fewer than one


def test_a_cpu_hog_is_seen_as_busy_cores() -> None:
    hogs = usable_cores()
    with cpu_hog(hogs):
        busy = busy_cores(0.3)
        assert busy >= 0.7 * hogs, busy
        assert free_cores(0) == 1


@pytest.fixture(scope="module")
def policy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A policy of the default NatureCNN (untrained) for the default 128x128 camera."""
    perception = build_perception(BackboneConfig(), PoolingConfig())
    agent = Agent(perception, Heads(perception.hypervector_size, seed=0), {"frame_shape": [128, 128]})
    path = tmp_path_factory.mktemp("threads") / "pi_1.pt"
    agent.save(path)
    return path


def _drive_fps(policy: Path, out: Path, *extra: str) -> tuple[float, int]:
    env = {k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS"}  # the rule, not the test runner's cap
    args = [f"drive.policy={policy}", "drive.frames=120", "drive.video=false", f"hydra.run.dir={out}", *extra]
    done = subprocess.run(
        [sys.executable, "-m", "imitcli", "drive", *args],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    return float(summary["frames_per_s"]), int(summary["threads"])


@pytest.mark.alone
@pytest.mark.slow
def test_drive_with_a_policy_beside_a_cpu_hog_takes_one_thread_and_outruns_a_thread_per_core(
    policy: Path, tmp_path: Path
) -> None:
    """Beside one busy loop per core, drive picks one thread and runs >= 1.5x the frames/s it makes
    with a thread per core (torch's default, whose threads spin-wait on the busy cores).

    Both figures are taken beside the same busy loops, so a machine that other programs load as
    well changes both alike: no idle machine is needed, and the test never skips on a busy one.
    Measured (2 cores, drive 1500 frames): the rule kept 0.63x of its idle speed beside two busy
    loops (31.7 s idle, 50.3 s beside them); torch's default kept 0.15x. Here, beside two busy
    loops and another program's training: 16.3 frames/s on 1 thread, 2.2 on 2 (7.4x).
    """
    cores = usable_cores()
    if cores < 2:
        pytest.skip("one usable core: a thread per core is the rule's one thread, nothing to compare")
    with cpu_hog(cores):
        rule_fps, rule_threads = _drive_fps(policy, tmp_path / "rule")
        every_fps, every_threads = _drive_fps(policy, tmp_path / "every", f"threads={cores}")
    print(f"beside {cores} busy loops: {rule_fps:.1f} frames/s on {rule_threads} thread, {every_fps:.1f} on {cores}")
    assert (rule_threads, every_threads) == (1, cores)
    assert rule_fps >= 1.5 * every_fps, (rule_fps, every_fps)
