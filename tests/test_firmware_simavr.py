"""The compiled imitbot firmware on simavr (ATmega2560, 16 MHz, realtime), through the same BoardLink.

The firmware is built with ``make -C firmware`` when needed (Debian's gcc-avr + arduino-core-avr);
the board runner puts UART0 on a pty and feeds 300 Hz / 150 Hz square waves to the encoder pins.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from imitcli.deploy import protocol as p
from imitcli.deploy.link import BoardLink
from tests import board_checks as bc

REPO = Path(__file__).resolve().parent.parent
FIRMWARE = REPO / "firmware"
ELF = FIRMWARE / "build/imitbot.elf"
RUNNER = FIRMWARE / "build/board_runner"
ENCODER_HZ = (300.0, 150.0)
S = p.BoardState

pytestmark = pytest.mark.slow


def _toolchain_missing() -> str | None:
    tools = {"avr-gcc": "gcc-avr", "gcc": "gcc", "make": "make", "pkg-config": "pkg-config"}
    missing = [pkg for tool, pkg in tools.items() if shutil.which(tool) is None]
    headers = {
        "/usr/include/simavr/sim_avr.h": "libsimavr-dev",
        "/usr/share/arduino/hardware/arduino/avr": "arduino-core-avr",
    }
    missing += [pkg for path, pkg in headers.items() if not os.path.exists(path)]
    return " ".join(missing) or None


@pytest.fixture(scope="module")
def firmware_build() -> str:
    """Build the firmware and the runner; return make's output (with avr-size's figures)."""
    if _toolchain_missing() and os.geteuid() == 0:
        subprocess.run(["make", "-C", str(REPO), "apt"], check=True)
    missing = _toolchain_missing()
    if missing:
        pytest.skip(f"Debian packages missing and not root to install them: apt-get install {missing}")
    result = subprocess.run(["make", "-C", str(FIRMWARE), "all", "runner"], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result.stdout


@pytest.fixture(scope="module")
def stall_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Where the runner logs the host's stalls of the simulation."""
    return tmp_path_factory.mktemp("simavr") / "stalls.log"


@pytest.fixture(scope="module")
def simavr_port(firmware_build: str, stall_log: Path) -> Iterator[str]:
    """A running simulated board in realtime mode; yields its pty path."""
    hz = ",".join(f"{h:g}" for h in ENCODER_HZ)
    proc = subprocess.Popen(
        [str(RUNNER), "--realtime", "--stall-log", str(stall_log), "--encoder-hz", hz, str(ELF)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    port = ""
    deadline = time.monotonic() + 10
    while not port and time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        if line.startswith("pty: "):
            port = line.split()[1]
    assert port, f"board_runner printed no pty: {proc.stderr.read() if proc.stderr else ''}"
    yield port
    proc.terminate()
    _, err = proc.communicate(timeout=10)
    print(err.strip())


@pytest.fixture
def link(simavr_port: str) -> Iterator[BoardLink]:
    with BoardLink(simavr_port, boot_wait=0.0) as board_link:
        yield board_link


def test_firmware_fits_the_mega(firmware_build: str) -> None:
    flash = re.search(r"Program:\s+(\d+) bytes", firmware_build)
    ram = re.search(r"Data:\s+(\d+) bytes", firmware_build)
    if flash is None or ram is None:  # already built: ask for the figures again
        out = subprocess.run(["make", "-s", "-C", str(FIRMWARE), "size"], capture_output=True, text=True).stdout
        flash, ram = re.search(r"Program:\s+(\d+) bytes", out), re.search(r"Data:\s+(\d+) bytes", out)
    assert flash is not None and ram is not None
    print(f"imitbot.elf: flash {flash.group(1)} bytes, static RAM {ram.group(1)} bytes")
    assert int(flash.group(1)) < 256 * 1024 - 8 * 1024  # below the 8 KiB bootloader section
    assert int(ram.group(1)) < 2048  # a quarter of the 8 KiB SRAM, the rest for the stack


def test_hello_names_the_firmware(link: BoardLink) -> None:
    assert link.hello is not None
    assert (link.hello.version, link.hello.board) == (p.PROTOCOL_VERSION, p.BOARD_FIRMWARE)


def test_drive_changes_the_motor_outputs(link: BoardLink) -> None:
    rows = bc.drive_outputs(link)
    print("firmware PWM:", [(s, t, got) for s, t, got, _ in rows])
    assert [got for _, _, got, _ in rows] == [(191, 64), (153, 255), (204, 204), (153, 0), (0, 0)]
    assert all(abs(g - w) <= 1 for _, _, got, want in rows for g, w in zip(got, want, strict=True))


def test_encoder_interrupts_count_ticks(link: BoardLink) -> None:
    first = bc.settle(link)
    time.sleep(0.5)
    second = bc.settle(link)
    seconds = (second.uptime_ms - first.uptime_ms) / 1000
    rate_left = (second.ticks_left - first.ticks_left) / seconds
    rate_right = (second.ticks_right - first.ticks_right) / seconds
    print(f"encoder rates over {seconds:.3f} s (board clock): {rate_left:.1f} Hz, {rate_right:.1f} Hz")
    assert rate_left == pytest.approx(ENCODER_HZ[0], rel=0.03)
    assert rate_right == pytest.approx(ENCODER_HZ[1], rel=0.03)


def test_flipped_bit_is_rejected_and_counted(link: BoardLink) -> None:
    before, after = bc.flipped_bit(link)
    assert after.crc_errors == before.crc_errors + 1
    assert (after.pwm_left, after.pwm_right) == (191, 64)
    assert after.last_seq == before.last_seq


def test_stale_seq_is_ignored(link: BoardLink) -> None:
    out = bc.stale_seq(link)
    assert (out["stale"].pwm_left, out["stale"].pwm_right) == (191, 64)
    assert out["stale"].last_seq == out["accepted"].last_seq
    assert out["wrapped"].pwm_left == round(0.6 * 255)
    assert out["wrap_stale"].pwm_left == round(0.6 * 255)
    assert out["wrap_stale"].stale == out["accepted"].stale + 3


def _stalls(path: Path, longer_than_s: float = 0.01) -> list[tuple[float, float]]:
    lines = path.read_text().split("\n") if path.exists() else []
    spans = [(float(a), float(b)) for a, b in (line.split() for line in lines if line.strip())]
    return [(a, b) for a, b in spans if b - a > longer_than_s]


@pytest.mark.alone
def test_watchdog_stops_the_motors_250_ms_after_the_last_drive(link: BoardLink, stall_log: Path) -> None:
    """Wall-clock latency in realtime mode. On a shared host the simulation can stall (it then slips
    rather than racing, so it is only ever late); a trial that overlaps a stall the runner logged
    is kept for the never-early check but not for the 250 +- 50 ms one."""
    clean: list[float] = []
    stalled: list[float] = []
    board: list[int] = []
    for _ in range(20):
        sent, wall_ms, board_ms = bc.watchdog_trial(link)
        board.append(board_ms)
        end = sent + wall_ms / 1000
        overlapped = any(a < end + 0.005 and b > sent - 0.005 for a, b in _stalls(stall_log))
        (stalled if overlapped else clean).append(wall_ms)
        if len(clean) == 5:
            break
    print(
        f"simavr watchdog, wall clock: {[round(w, 1) for w in clean]} ms "
        f"(+ {len(stalled)} trials overlapping a host stall: {[round(w) for w in stalled]}); board clock {board} ms"
    )
    assert len(clean) == 5, f"the host stalled the simulator in {len(stalled)} of {len(stalled) + len(clean)} trials"
    assert all(200 <= w <= 300 for w in clean)
    assert min(clean + stalled) >= 245  # never early, stalled or not
    assert all(250 <= b <= 252 for b in board)


def test_estop_latches_and_arm_with_throttle_is_refused(link: BoardLink) -> None:
    out = bc.estop_latch(link)
    assert out["run"].pwm_left > 0
    assert (out["estop"].state, out["estop"].pwm_left, out["estop"].pwm_right) == (S.ESTOP, 0, 0)
    assert (out["drive_while_latched"].state, out["drive_while_latched"].pwm_left) == (S.ESTOP, 0)
    assert out["arm_throttle"].state == S.ESTOP
    assert out["arm_after_throttle_drive"].state == S.ESTOP
    assert out["armed"].refused == out["drive_while_latched"].refused + 2
    assert (out["run_again"].pwm_left, out["run_again"].pwm_right) == (128, 128)


def test_status_comes_at_20_hz(link: BoardLink) -> None:
    bc.settle(link)
    time.sleep(1.2)
    log = [s for _, s in link.status_log()]
    last = log[-1].uptime_ms
    window = [s for s in log if last - 1000 < s.uptime_ms <= last]  # one second of the board's clock
    periods = [b.uptime_ms - a.uptime_ms for a, b in zip(window, window[1:], strict=False)]
    print(f"STATUS in the last board second: {len(window)}, periods {sorted(set(periods))} ms")
    assert len(window) in (19, 20)
    assert all(50 <= p_ms <= 51 for p_ms in periods)  # millis() steps by 2 now and then


def _start_runner(link_path: Path) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [str(RUNNER), "--realtime", "--link", str(link_path), str(ELF)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None and proc.stdout.readline()  # the runner is up once it talks
    deadline = time.monotonic() + 5
    while not link_path.exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    return proc


def test_killed_board_is_reported_and_reconnected(firmware_build: str, tmp_path: Path) -> None:
    port = tmp_path / "imitbot"
    events: list[str] = []
    proc = _start_runner(port)
    link = BoardLink(str(port), boot_wait=0.0, on_event=events.append)
    try:
        link.open()
        seq = link.drive(0.0, 0.5)
        link.wait_status(lambda s: s.last_seq == seq and s.state == S.RUN, 1.0)
        proc.kill()  # the board vanishes mid-run
        proc.wait()
        deadline = time.monotonic() + 2
        while link.connected and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not link.connected and "lost" in events[0]
        proc = _start_runner(port)  # a fresh board: it boots, sends HELLO, accepts the host's next seq
        deadline = time.monotonic() + 5
        while not link.connected and time.monotonic() < deadline:
            time.sleep(0.02)
        assert link.connected and "is back" in events[1]
        seq = link.drive(0.0, 0.5)
        _, status = link.wait_status(lambda s: s.last_seq == seq and s.state == S.RUN, 1.0)
        assert (status.pwm_left, status.pwm_right) == (128, 128)
    finally:
        link.close()
        proc.kill()
        proc.wait()


def test_deploy_drives_the_simulated_firmware_through_a_whole_video(
    simavr_port: str, tmp_path_factory: pytest.TempPathFactory
) -> None:
    """`imitcli deploy` end to end: video from `imitcli drive`, a saved policy, the firmware on simavr."""
    from imitcli.config import BackboneConfig, HeadConfig, PoolingConfig
    from imitcli.deploy.emulator import pwm_of
    from imitcli.deploy.loop import DeployOptions, run_deploy
    from imitcli.learn.policy import Agent, Heads
    from imitcli.perception import build_perception
    from tests.conftest import run_cli

    out = tmp_path_factory.mktemp("deploy")
    frames = 30
    drive = run_cli("drive", "scene=lane_keep", "camera=small", f"drive.frames={frames}", f"hydra.run.dir={out}")
    assert drive.returncode == 0, drive.stderr[-1500:]
    perception = build_perception(BackboneConfig(input_size=32), PoolingConfig("avg"), seed=0)
    agent = Agent(perception, Heads(perception.hypervector_size, HeadConfig(), seed=0), {"frame_shape": [32, 32]})
    policy = agent.save(out / "pi_0.pt")
    opts = DeployOptions(policy, str(out / "drive.avi"), port=simavr_port, rate=10, arm=True, boot_wait=0.0)
    report = run_deploy(opts)
    assert report.frames == frames and report.drives_sent == frames
    assert "RUN" in report.states_seen and report.final_state == "ESTOP"
    # Untrained heads give one command for every frame; the firmware reported its mixed outputs.
    steer, throttle = Agent.load(policy).act(np.zeros((32, 32, 3), np.uint8))
    run = report.last_run_status
    assert run is not None
    assert (run.pwm_left, run.pwm_right) == pwm_of(p.Drive.from_float(steer, throttle)) != (0, 0)
    with BoardLink(simavr_port, boot_wait=0.0, hello_timeout=3.0) as link:
        _, status = link.wait_status(lambda s: True, timeout=1.0)
        assert status.state == S.ESTOP and (status.pwm_left, status.pwm_right) == (0, 0)
