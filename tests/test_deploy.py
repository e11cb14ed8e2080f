"""`imitcli deploy` against the Python board emulator on a pty, with a video from `imitcli drive`."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from imitcli.config import BackboneConfig, HeadConfig, PoolingConfig
from imitcli.deploy import protocol as p
from imitcli.deploy.emulator import BoardEmulator, pwm_of
from imitcli.deploy.loop import DeployOptions, run_deploy
from imitcli.errors import UserError
from imitcli.learn.policy import Agent, Heads
from imitcli.perception import build_perception

from .conftest import REPO, run_cli

FRAMES = 40


def drive_video(out: Path, frames: int) -> Path:
    """`imitcli drive` of lane_keep with the small camera into ``out``: its video's path."""
    result = run_cli("drive", "scene=lane_keep", "camera=small", f"drive.frames={frames}", f"hydra.run.dir={out}")
    assert result.returncode == 0, result.stderr[-1500:]
    return out / "drive.avi"


def random_policy(folder: Path) -> Path:
    """A seeded untrained policy for 32x32 frames, saved as ``folder/pi_0.pt``."""
    perception = build_perception(BackboneConfig(input_size=32), PoolingConfig("avg"), seed=0)
    heads = Heads(perception.hypervector_size, HeadConfig(), seed=0)
    return Agent(perception, heads, {"frame_shape": [32, 32]}).save(folder / "pi_0.pt")


@pytest.fixture(scope="module")
def video(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return drive_video(tmp_path_factory.mktemp("drive"), FRAMES)


@pytest.fixture(scope="module")
def policy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return random_policy(tmp_path_factory.mktemp("policy"))


@pytest.fixture
def board(tmp_path: Path):
    with BoardEmulator(link=str(tmp_path / "board")) as emulator:
        yield emulator


def test_deploy_runs_the_whole_video_and_ends_in_estop(video: Path, policy: Path, board, tmp_path: Path) -> None:
    record = tmp_path / "record"
    opts = DeployOptions(policy, str(video), port=board.port, rate=0, record=record, hello_timeout=2.0, boot_wait=0.0)
    report = run_deploy(opts)
    assert report.frames == FRAMES
    assert report.drives_sent == FRAMES and report.drives_skipped == 0
    assert "RUN" in report.states_seen
    assert report.final_state == "ESTOP"
    assert board.snapshot().state == p.BoardState.ESTOP
    assert board.snapshot().last_seq >= FRAMES
    # What the agent decided on the recorded frames is what the board was told to do.
    frames = np.load(record / "frames.npz")["frames"]
    assert frames.shape == (FRAMES, 32, 32, 3)
    steer, throttle = Agent.load(policy).act(frames[-1])
    rows = (record / "commands.csv").read_text().splitlines()
    assert len(rows) == FRAMES + 1
    last = rows[-1].split(",")
    assert float(last[2]) == pytest.approx(steer, abs=1e-5)
    assert float(last[3]) == pytest.approx(throttle, abs=1e-5)
    assert report.latency and max(report.latency) < 5.0


def test_the_board_outputs_follow_the_commands(video: Path, policy: Path, board) -> None:
    opts = DeployOptions(policy, str(video), port=board.port, rate=0, frames=10, hello_timeout=2.0, boot_wait=0.0)
    seen: list[p.Status] = []

    def watch() -> None:
        deadline = time.time() + 20
        while time.time() < deadline and not seen:
            status = board.snapshot()
            if status.state == p.BoardState.RUN:
                seen.append(status)
            time.sleep(0.005)

    watcher = threading.Thread(target=watch)
    watcher.start()
    run_deploy(opts)
    watcher.join()
    steer, throttle = Agent.load(policy).act(_first_frame(video))
    assert seen, "the board never reported RUN"
    assert (seen[0].pwm_left, seen[0].pwm_right) == pwm_of(p.Drive.from_float(steer, throttle))


def _first_frame(video: Path) -> np.ndarray:
    cap = cv2.VideoCapture(str(video))
    ok, bgr = cap.read()
    cap.release()
    assert ok
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def test_a_pulled_port_is_reported_and_the_link_comes_back(video: Path, policy: Path, tmp_path: Path) -> None:
    link = str(tmp_path / "board")
    emulator = BoardEmulator(link=link).start()

    def pull_and_replug() -> None:
        deadline = time.time() + 30
        while emulator.snapshot().state != p.BoardState.RUN and time.time() < deadline:
            time.sleep(0.01)
        time.sleep(0.3)
        emulator.stop()
        time.sleep(0.8)
        emulator.start()

    threading.Thread(target=pull_and_replug, daemon=True).start()
    opts = DeployOptions(policy, str(video), port=link, rate=FRAMES / 4.0, hello_timeout=2.0, boot_wait=0.0)
    try:
        report = run_deploy(opts)
    finally:
        emulator.stop()
    assert report.frames == FRAMES  # the host kept its state and went on with the video
    assert any("lost" in e for e in report.link_events)
    assert any("is back" in e for e in report.link_events)
    assert report.drives_skipped > 0 and report.drives_sent > 0
    assert report.drives_sent + report.drives_skipped == FRAMES
    assert report.final_state == "ESTOP"


@pytest.mark.alone
def test_the_board_stops_within_300_ms_when_the_host_dies(video: Path, policy: Path, board) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "imitcli", "deploy", "--policy", str(policy), "--camera", str(video)]
        + ["--port", board.port, "--rate", "10", "--boot-wait", "0"],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 60
    while time.time() < deadline and board.snapshot().state != p.BoardState.RUN:
        assert proc.poll() is None
        time.sleep(0.005)
    assert board.snapshot().state == p.BoardState.RUN
    os.kill(proc.pid, signal.SIGKILL)
    killed = time.monotonic()
    proc.wait()
    while board.snapshot().state == p.BoardState.RUN and time.monotonic() - killed < 2.0:
        time.sleep(0.002)
    with board.lock:  # when the board itself stopped, not when this thread noticed
        stopped = board.logic.state_since - killed
    status = board.snapshot()
    assert status.state == p.BoardState.WATCHDOG and (status.pwm_left, status.pwm_right) == (0, 0)
    assert stopped <= 0.3


def test_bad_input_is_one_line(video: Path, policy: Path, tmp_path: Path) -> None:
    missing = run_cli("deploy", "--policy", str(policy), "--camera", str(video), "--port", "/dev/ttyNOPE9")
    assert missing.returncode == 2 and "available ports" in missing.stderr
    not_policy = tmp_path / "evil.pt"
    not_policy.write_bytes(b"\x80\x04cos\nsystem\n(S'echo pwned'\ntR.")
    bad = run_cli("deploy", "--policy", str(not_policy), "--camera", str(video), "--dry-run")
    assert bad.returncode == 2 and "cannot read policy" in bad.stderr
    for result in (missing, bad):
        assert "Traceback" not in result.stderr and result.stderr.strip().count("\n") == 0


def test_device_cuda_without_a_gpu_is_one_line_in_the_flags_spelling(video: Path, policy: Path) -> None:
    result = run_cli("deploy", "--policy", str(policy), "--camera", str(video), "--dry-run", "--device", "cuda")
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stderr.strip().count("\n") == 0
    assert result.stderr.startswith("error: --device cuda: ") and "use --device auto or --device cpu" in result.stderr
    report = run_deploy(DeployOptions(policy, str(video), dry_run=True, rate=0, device="cpu"))
    assert report.frames == FRAMES


def test_a_camera_of_another_aspect_ratio_is_refused(policy: Path, tmp_path: Path) -> None:
    wide = tmp_path / "wide.avi"
    writer = cv2.VideoWriter(str(wide), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 32))
    for _ in range(3):
        writer.write(np.zeros((32, 64, 3), np.uint8))
    writer.release()
    with pytest.raises(UserError, match="64x32 frames but the policy was trained on 32x32"):
        run_deploy(DeployOptions(policy, str(wide), dry_run=True))


def test_dry_run_needs_no_board(video: Path, policy: Path) -> None:
    report = run_deploy(DeployOptions(policy, str(video), dry_run=True, rate=0))
    assert report.frames == FRAMES and report.drives_sent == 0 and report.final_state == "none"


def test_a_ctrl_c_that_python_swallows_still_stops_the_robot(
    video: Path, policy: Path, board, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A Ctrl-C whose KeyboardInterrupt lands where Python ignores exceptions (a weakref callback,
    as in an import) is printed as "Exception ignored" and lost; the loop still ends at the next
    frame and the board is left in ESTOP, as after any Ctrl-C."""
    import weakref

    from imitcli import stopping

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # as at a terminal
    restore = stopping.sigterm_as_interrupt()  # what every command installs first
    features, calls = Agent.features, []

    class Module:
        pass

    def features_then_ctrl_c(self: Agent, frames: np.ndarray) -> np.ndarray:
        calls.append(1)
        if len(calls) == 5:
            module = Module()
            lock = weakref.ref(module, lambda _: signal.raise_signal(signal.SIGINT))
            del module  # the callback raises KeyboardInterrupt: printed and ignored by Python
            assert lock() is None
        return features(self, frames)

    monkeypatch.setattr(Agent, "features", features_then_ctrl_c)
    ignored: list[type[BaseException] | None] = []  # what Python ignored ("Exception ignored in ...")
    monkeypatch.setattr(sys, "unraisablehook", lambda unraisable: ignored.append(unraisable.exc_type))
    lines: list[str] = []
    opts = DeployOptions(policy, str(video), port=board.port, rate=0, hello_timeout=2.0, boot_wait=0.0)
    try:
        report = run_deploy(opts, log=lines.append)
    finally:
        restore()
        signal.signal(signal.SIGINT, previous)
    assert ignored == [KeyboardInterrupt]
    assert report.frames == 5 and lines[-1] == "\ninterrupted: ESTOP sent"
    assert report.final_state == "ESTOP" and board.snapshot().state == p.BoardState.ESTOP
