"""On-robot training end to end: a scripted person on SDL's virtual joystick, the simulator as the
world (or a video as the robot's camera), the Python board emulator as the board."""

from __future__ import annotations

import csv
import json
import math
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

from imitcli.config import BackboneConfig, PoolingConfig, compose
from imitcli.deploy import protocol as p
from imitcli.deploy.emulator import BoardEmulator, pwm_of
from imitcli.deploy.gamepad import LowPass
from imitcli.deploy.onrobot import train_onrobot
from imitcli.deploy.virtual_pad import VirtualGamepad
from imitcli.learn.blocks import load_block
from imitcli.perception import build_perception
from imitcli.perception.checkpoint import save_perception
from imitcli.sim import SimWorld

from .conftest import REPO, run_cli

pytestmark = pytest.mark.slow

RATE = 20.0
FRAMES = 25
BETA0 = 0.6
CUTOFF = 1.0
# Poll ticks of the scripted person: one at each reset, two per frame (the expert's label, the
# step), one per wait while held. Iteration 1: e-stop at frame 14's label, re-arm 6 ticks later;
# iteration 3 (ticks 108..) ends early at frame 10's label.
PRESSES = ["30:estop", "36:arm", "129:end"]


@pytest.fixture(scope="module")
def perception(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 32-pixel MobileNet perception without pretraining, as a checkpoint file."""
    built = build_perception(BackboneConfig(input_size=32), PoolingConfig("avg"), seed=0)
    return save_perception(built, tmp_path_factory.mktemp("perception") / "mobilenet-32.pt")


@pytest.fixture
def board(tmp_path: Path):
    with BoardEmulator(link=str(tmp_path / "board")) as emulator:
        yield emulator


def tiny(perception: Path) -> list[str]:
    return [
        "camera=small",
        "backbone=mobilenet",
        "backbone.input_size=32",
        f"perception.checkpoint={perception}",
        "scene=lane_keep",
        "head.max_iter=30",
        f"dagger.beta0={BETA0}",
        f"dagger.frames={FRAMES}",
        "dagger.iterations=4",
        f"onrobot.cutoff_hz={CUTOFF}",
    ]


def rows_of(run: Path) -> list[dict[str, str]]:
    with open(run / "metrics.csv", newline="") as fh:
        return list(csv.DictReader(fh))


class BoardWatch:
    """Polls the emulator's state every millisecond and remembers when it first saw ESTOP."""

    def __init__(self, board: BoardEmulator) -> None:
        self.board, self.first_estop = board, math.inf
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set() and self.first_estop == math.inf:
            if self.board.snapshot().state == p.BoardState.ESTOP:
                self.first_estop = time.monotonic()
            time.sleep(0.001)


def test_scripted_person_on_the_virtual_pad_drives_the_simulator_and_the_board(
    perception: Path, board: BoardEmulator, tmp_path: Path
) -> None:
    overrides = [
        *tiny(perception),
        "onrobot.world=sim",
        "onrobot.person=scripted",
        f"onrobot.port={board.port}",
        "onrobot.boot_wait=0",
        f"onrobot.rate={RATE}",
        f"person.presses=[{','.join(PRESSES)}]",
    ]
    cfg = compose("deploy_train", overrides)
    said: list[tuple[float, str]] = []
    watch = BoardWatch(board)
    out = tmp_path / "run"
    train_onrobot(cfg, out, log=lambda m: said.append((time.monotonic(), m)))
    watch.stop.set()

    rows = rows_of(out)
    # beta falls as beta0^(i-1)
    assert [float(r["beta"]) for r in rows] == pytest.approx([BETA0 ** (i - 1) for i in range(1, 5)], abs=1e-6)
    # iteration 3 ended at the button after 11 frames; the e-stop counted once, in iteration 1
    assert [int(r["iteration_frames"]) for r in rows] == [FRAMES, FRAMES, 11, FRAMES]
    assert [int(r["ended_early"]) for r in rows] == [0, 0, 1, 0]
    assert [int(r["estops"]) for r in rows] == [1, 0, 0, 0]
    assert [int(r["frames_total"]) for r in rows] == [25, 50, 61, 86]
    assert {r["aef_against"] for r in rows} == {"filtered_labels"}

    matched = 0
    for i, row in enumerate(rows, start=1):
        block = load_block(out / "dataset" / f"iter_{i:03d}.npz")
        m, beta = block.meta, BETA0 ** (i - 1)
        assert np.allclose(m["beta"], beta)
        # the label is the filtered stick; the executed command is the blend of label and agent
        assert np.allclose(block.expert, m["expert_filtered"])
        assert np.allclose(block.executed, beta * block.expert + (1 - beta) * block.agent)
        assert float(row["aef"]) == pytest.approx(np.abs(block.agent[:, 0] - block.expert[:, 0]).mean(), abs=1e-5)
        # what was sent is the executed command (the iteration's last frame, or an early end: 0)
        sent = m["sent"]
        assert np.allclose(sent[:-1], block.executed[:-1])
        if row["ended_early"] == "1":
            assert tuple(sent[-1]) == (0.0, 0.0)
        # filtered labels: the first-order low-pass of the raw ones, lagging by 1 / (2 pi fc)
        lp = LowPass(CUTOFF)
        refiltered = np.array([lp(x, dt) for x, dt in zip(m["expert_raw"], m["label_dt"], strict=True)])
        assert np.allclose(refiltered, m["expert_filtered"], atol=1e-12)
        assert float(row["label_lag_s"]) == pytest.approx(1 / (2 * math.pi * CUTOFF), rel=1e-3)
        assert np.allclose(m["label_dt"], 1 / 10.0)  # the simulator's frame time (camera.rate_hz)
        # the board's outputs follow the commands: a STATUS acknowledging frame k's DRIVE shows its PWM
        seq_of = {int(s): k for k, s in enumerate(m["drive_seq"]) if s >= 0}
        for k in range(block.n):
            acked = seq_of.get(int(m["board_last_seq"][k]))
            if acked is not None and m["board_state"][k] == p.BoardState.RUN:
                drive = p.Drive.from_float(*sent[acked])
                assert (m["board_pwm_left"][k], m["board_pwm_right"][k]) == pwm_of(drive)
                matched += 1
    assert matched >= 20

    # the e-stop button: ESTOP sent in the same poll, the board in ESTOP within a frame or two
    sent_at = next(t for t, m in said if m.startswith("ESTOP (e-stop button) sent"))
    # (the log line is written just after the send, so under load the board may see it a moment before)
    assert -0.05 <= watch.first_estop - sent_at < 2.0 / RATE
    assert any(m == "re-armed" for _, m in said)
    block1 = load_block(out / "dataset" / "iter_001.npz")
    gaps = np.diff(block1.meta["frame_time"])
    assert gaps.max() > 4 / RATE  # the robot held (no frames recorded) while e-stopped
    assert any(m.startswith("retrained on |D| = 86 frames in") for _, m in said)
    assert board.snapshot().state == p.BoardState.ESTOP  # and ESTOP on the way out
    for name in ("aef.png", "retrain.png", "head_weights.png", "trajectories.png"):
        assert (out / "plots" / name).read_bytes()[:4] == b"\x89PNG"


def test_robot_world_with_a_video_camera_and_aef_against_a_reference(
    perception: Path, board: BoardEmulator, tmp_path: Path
) -> None:
    video = tmp_path / "camera.avi"
    cfg = compose("deploy_train", ["camera=small", "onrobot.dry_run=true"])
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (32, 32))
    with SimWorld("lane_keep", cfg.camera) as sim:
        frame = sim.reset()
        for _ in range(40):
            writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
            frame = sim.step(0.1, 0.5)
    writer.release()
    from imitcli.learn.policy import Agent, Heads

    reference = tmp_path / "reference.pt"
    built = build_perception(BackboneConfig(input_size=32), PoolingConfig("avg"), seed=0)
    Agent(built, Heads(built.hypervector_size, cfg.head, seed=5), {"frame_shape": [32, 32]}).save(reference)
    overrides = [
        *tiny(perception),
        "dagger.iterations=2",
        "dagger.frames=12",
        f"onrobot.camera={video}",
        f"onrobot.port={board.port}",
        "onrobot.boot_wait=0",
        # 25 frames/s: the board has 40 ms a frame to answer, which a machine busy with other tests
        # once missed for all 12 frames of an iteration at full speed (no STATUS acknowledged a DRIVE)
        "onrobot.rate=25",
        f"onrobot.reference_policy={reference}",
        "gamepad=generic",
    ]
    out = tmp_path / "robot"
    with VirtualGamepad(axes=2, buttons=4) as hand:
        hand.set_axis(0, 0.5)  # steer right
        hand.set_axis(1, -0.6)  # generic: Y pushed forward is throttle
        train_onrobot(compose("deploy_train", overrides), out, log=lambda m: None)
    rows = rows_of(out)
    assert [r["aef_against"] for r in rows] == ["reference_policy"] * 2
    ref = Agent.load(reference)
    frames = []
    cap = cv2.VideoCapture(str(video))
    while len(frames) < 24:
        ok, bgr = cap.read()
        assert ok
        frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    for i, row in enumerate(rows, start=1):
        block = load_block(out / "dataset" / f"iter_{i:03d}.npz")
        want = ref.act_hypervectors(ref.features(np.stack(frames[12 * (i - 1) : 12 * i])))[0]
        assert np.allclose(block.meta["reference_steer"], want, atol=1e-5)
        assert float(row["aef"]) == pytest.approx(np.abs(block.agent[:, 0] - want).mean(), abs=1e-5)
        assert np.allclose(block.meta["expert_raw"], [(0.5 - 0.08) / 0.92, (0.6 - 0.08) / 0.92], atol=1e-4)
        assert not block.poses.any() and not block.errors.any()  # no ground truth on a robot
        assert math.isnan(float(row["aef_collision"]))
        # the board drove (RUN), or its watchdog stopped it when this loaded machine stalled; no ESTOP.
        # Only frames whose STATUS acknowledges one of this iteration's DRIVEs count: at rate=0 a frame
        # can come before the board's answer to the first DRIVE (its STATUS still says IDLE).
        m = block.meta
        ours = set(int(s) for s in m["drive_seq"] if s >= 0)
        acked = np.array([int(s) in ours for s in m["board_last_seq"]])
        states = set(m["board_state"][acked].tolist())
        assert p.BoardState.RUN in states and states <= {p.BoardState.RUN, p.BoardState.WATCHDOG}


def test_kill_9_in_iteration_3_then_resume(perception: Path, board: BoardEmulator, tmp_path: Path) -> None:
    out = tmp_path / "killed"
    args = [
        "deploy", "--train", "--sim", "--scripted", "--port", board.port, "--boot-wait", "0", "--rate", str(RATE),
        *tiny(perception), f"hydra.run.dir={out}",
    ]  # fmt: skip
    proc = subprocess.Popen(
        [sys.executable, "-m", "imitcli", *args], cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    status = out / "status.json"
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if status.exists() and json.loads(status.read_text()).get("last_completed") == 2:
            break
        time.sleep(0.02)
    time.sleep(0.4)  # iteration 3 is under way: its 25 frames take 1.25 s at 20 Hz
    assert proc.poll() is None, "the run ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    killed = json.loads(status.read_text())
    assert killed["state"] == "running" and killed["last_completed"] == 2
    assert not (out / "policies" / "pi_3.pt").exists() and not list(out.rglob("*.tmp"))
    kept = {i: (out / "dataset" / f"iter_{i:03d}.npz").read_bytes() for i in (1, 2)}
    time.sleep(0.3)  # nobody sends DRIVE any more: the board's watchdog has stopped the motors
    assert board.snapshot().state == p.BoardState.WATCHDOG and board.snapshot().pwm_left == 0

    result = run_cli("deploy", "--train", "--resume", str(out), "--port", board.port)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "resuming after iteration 2: |D| = 50 frames" in result.stderr
    assert json.loads(status.read_text())["state"] == "done"
    rows = rows_of(out)
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3, 4]
    assert [float(r["beta"]) for r in rows] == pytest.approx([1.0, 0.6, 0.36, 0.216], abs=1e-6)
    assert [int(r["frames_total"]) for r in rows] == [25, 50, 75, 100]
    assert all((out / "dataset" / f"iter_{i:03d}.npz").read_bytes() == kept[i] for i in (1, 2))
    assert (out / "policies" / "pi_4.pt").is_file() and (out / ".hydra" / "config.yaml").is_file()
    assert board.snapshot().state == p.BoardState.ESTOP


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--train"], "onrobot.port: a robot run needs --port PORT"),
        (["--train", "--resume", "/nonexistent/run"], "--resume /nonexistent/run: no run there"),
        (["--train", "--scripted", "--dry-run"], "onrobot.person=scripted needs the simulator (--sim)"),
        (["--reference-policy", "x.pt"], "--reference-policy belongs to on-robot training; add --train"),
    ],
)
def test_user_mistakes_are_one_line(args: list[str], needle: str) -> None:
    result = run_cli("deploy", *args)
    assert result.returncode == 2, result.stderr[-1000:]
    assert needle in result.stderr and "Traceback" not in result.stderr
    assert result.stderr.strip().count("\n") == 0
