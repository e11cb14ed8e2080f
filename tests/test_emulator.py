"""The Python board emulator on a pty, driven through BoardLink; and BoardLink's port handling."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from imitcli.deploy import protocol as p
from imitcli.deploy.emulator import BoardEmulator, BoardLogic
from imitcli.deploy.link import BoardLink, LinkLost
from imitcli.errors import UserError
from tests import board_checks as bc

S = p.BoardState


@pytest.fixture
def board() -> Iterator[BoardEmulator]:
    with BoardEmulator() as emulator:
        yield emulator


@pytest.fixture
def link(board: BoardEmulator) -> Iterator[BoardLink]:
    with BoardLink(board.port, boot_wait=0.0) as board_link:
        yield board_link


def test_hello_names_the_emulator(link: BoardLink) -> None:
    assert link.hello == p.Hello(p.PROTOCOL_VERSION, p.BOARD_EMULATOR, 0)


def test_drive_sets_the_outputs_through_the_mixing(link: BoardLink) -> None:
    rows = bc.drive_outputs(link)
    assert [got for _, _, got, _ in rows] == [(191, 64), (153, 255), (204, 204), (153, 0), (0, 0)]
    assert all(got == want for _, _, got, want in rows)


def test_encoder_ticks_follow_the_pwm(link: BoardLink) -> None:
    start = bc.settle(link)
    end_time = time.monotonic() + 0.6
    while time.monotonic() < end_time:  # keep the watchdog fed with DRIVE(0.5, 1.0): PWM 255 / 85
        link.drive(0.5, 1.0)
        time.sleep(0.05)
    end = bc.settle(link)
    # The wheels turn from the first DRIVE (just after `start`) until `end`, however long this
    # thread overslept: the span comes from the board's own clock, as in the simavr test.
    seconds = (end.uptime_ms - start.uptime_ms) / 1000
    left, right = end.ticks_left - start.ticks_left, end.ticks_right - start.ticks_right
    assert left == pytest.approx(600 * seconds, rel=0.15)
    assert left / right == pytest.approx(255 / 85, rel=0.05)


def test_flipped_bit_is_rejected_and_counted(link: BoardLink) -> None:
    before, after = bc.flipped_bit(link)
    assert after.crc_errors == before.crc_errors + 1
    assert (after.pwm_left, after.pwm_right) == (191, 64)
    assert after.last_seq == before.last_seq


def test_stale_and_duplicate_seq_are_ignored_with_wraparound(link: BoardLink) -> None:
    out = bc.stale_seq(link)
    assert (out["stale"].pwm_left, out["stale"].pwm_right) == (191, 64)
    assert out["stale"].last_seq == out["accepted"].last_seq
    assert out["wrapped"].pwm_left == round(0.6 * 255)  # seq 0 came after 65535 and was applied
    assert out["wrap_stale"].pwm_left == round(0.6 * 255)  # 65535 after 0 is stale
    assert out["wrap_stale"].stale == out["accepted"].stale + 3


@pytest.mark.alone
def test_watchdog_stops_the_motors_after_250_ms(link: BoardLink) -> None:
    trials = [bc.watchdog_trial(link) for _ in range(5)]
    wall, board = [w for _, w, _ in trials], [b for _, _, b in trials]
    print(f"emulator watchdog: wall {[round(w) for w in wall]} ms, board clock {board} ms")
    assert min(wall) >= 245 and min(board) >= 249  # never early
    assert 200 <= bc.median(wall) <= 300  # a busy host can delay one trial, not most


def test_estop_latches_and_arm_needs_zero_throttle(link: BoardLink) -> None:
    out = bc.estop_latch(link)
    assert out["run"].pwm_left > 0
    assert (out["estop"].pwm_left, out["estop"].pwm_right) == (0, 0)
    assert out["drive_while_latched"].state == S.ESTOP
    assert out["drive_while_latched"].pwm_left == 0
    assert out["arm_throttle"].state == S.ESTOP
    assert out["arm_after_throttle_drive"].state == S.ESTOP
    assert out["armed"].refused == out["drive_while_latched"].refused + 2
    assert (out["run_again"].pwm_left, out["run_again"].pwm_right) == (128, 128)


def test_board_logic_rules_without_a_clock() -> None:
    logic = BoardLogic(now=0.0)
    logic.handle(10, p.Drive.from_float(0.0, 1.0), now=0.0)
    assert (logic.state, logic.pwm) == (S.RUN, (255, 255))
    logic.handle(10, p.Drive.from_float(0.0, 0.2), now=0.1)  # duplicate
    assert (logic.stale, logic.pwm) == (1, (255, 255))
    logic.tick(now=0.249)
    assert logic.state == S.RUN
    logic.tick(now=0.25)
    assert (logic.state, logic.pwm) == (S.WATCHDOG, (0, 0))
    logic.handle(3, p.Estop(), now=0.3)  # stale seq, but ESTOP always acts
    assert logic.state == S.ESTOP and logic.last_seq == 10


def test_port_vanishes_and_comes_back(tmp_path: Path) -> None:
    port = str(tmp_path / "imitbot")
    events: list[str] = []
    first = BoardEmulator(link=port).start()
    link = BoardLink(port, boot_wait=0.0, on_event=events.append)
    try:
        link.open()
        seq_before = link.drive(0.0, 0.5)
        first.stop()  # the pty disappears, as a pulled USB cable
        deadline = time.monotonic() + 2.0
        while link.connected and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not link.connected and link.lost_count == 1
        with pytest.raises(LinkLost):
            link.drive(0.0, 0.5)
        with BoardEmulator(link=port) as second:
            deadline = time.monotonic() + 3.0
            while not link.connected and time.monotonic() < deadline:
                time.sleep(0.02)
            assert link.connected
            seq_after = link.drive(0.0, 0.5)
            _, status = link.wait_status(lambda s: s.last_seq == seq_after and s.state == S.RUN, 1.0)
            assert second.snapshot().pwm_left == 128
            assert p.seq_newer(seq_after, seq_before)  # the host kept its state
    finally:
        link.close()
    assert "lost" in events[0] and "is back" in events[1]
    assert all("\n" not in e for e in events)


def test_missing_port_is_one_line_listing_ports() -> None:
    with pytest.raises(UserError) as err:
        BoardLink("/dev/ttyIMITBOT_NOPE").open()
    message = str(err.value)
    assert "\n" not in message
    assert "/dev/ttyIMITBOT_NOPE not found" in message and "available ports:" in message


def test_busy_port_is_refused(board: BoardEmulator, link: BoardLink) -> None:
    with pytest.raises(UserError) as err:
        BoardLink(board.port, boot_wait=0.0).open()
    assert "busy" in str(err.value) and "\n" not in str(err.value)
    assert link.connected  # the first holder is untouched
    bc.settle(link)


def test_other_protocol_version_is_refused() -> None:
    with BoardEmulator(version=9) as old, pytest.raises(UserError) as err:
        BoardLink(old.port, boot_wait=0.0).open()
    assert "protocol version 9" in str(err.value) and "\n" not in str(err.value)


def test_silent_port_times_out_with_one_line() -> None:
    master, slave = os.openpty()
    try:
        with pytest.raises(UserError) as err:
            BoardLink(os.ttyname(slave), hello_timeout=0.5, boot_wait=0.1).open()
        assert "no HELLO" in str(err.value) and "\n" not in str(err.value)
    finally:
        os.close(master)
        os.close(slave)


def test_emulator_cli_prints_its_pty_and_serves(tmp_path: Path) -> None:
    port = tmp_path / "board"
    proc = subprocess.Popen(
        [sys.executable, "-m", "imitcli.deploy.emulator", "--link", str(port)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line == f"pty: {port}\n"
        with BoardLink(str(port), boot_wait=0.0) as link:
            assert link.hello is not None and link.hello.board == p.BOARD_EMULATOR
            seq = link.drive(-1.0, 1.0)
            _, status = link.wait_status(lambda s: s.last_seq == seq, 1.0)
            assert (status.pwm_left, status.pwm_right) == (0, 255)
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=5) == 0
    assert not port.exists()
