"""Board behaviour checks shared by the emulator and the simavr firmware tests.

Each check drives a board only through ``BoardLink`` (the code the robot uses) and returns the
numbers it measured, so a test can assert on them and print them.
"""

from __future__ import annotations

import statistics
import time

from imitcli.deploy import protocol as p
from imitcli.deploy.emulator import pwm_of
from imitcli.deploy.link import BoardLink

S = p.BoardState


def settle(link: BoardLink, timeout: float = 1.0) -> p.Status:
    """A STATUS that reflects everything sent so far: the first one showing a fresh PING's seq."""
    ping_seq = link.ping()
    _, status = link.wait_status(lambda s: s.last_seq == ping_seq, timeout)
    return status


def drive_outputs(link: BoardLink) -> list[tuple[float, float, tuple[int, int], tuple[int, int]]]:
    """DRIVE a few commands; return (steer, throttle, PWM reported, PWM the Python mixing expects)."""
    rows = []
    for steer, throttle in [(0.5, 0.5), (-0.25, 1.0), (0.0, 0.8), (1.0, 0.3), (0.0, 0.0)]:
        seq = link.drive(steer, throttle)
        _, status = link.wait_status(lambda s, q=seq: s.last_seq == q and s.state == S.RUN, 1.0)
        rows.append((steer, throttle, (status.pwm_left, status.pwm_right), pwm_of(p.Drive.from_float(steer, throttle))))
    return rows


def flipped_bit(link: BoardLink) -> tuple[p.Status, p.Status]:
    """DRIVE (0.5, 0.5), then a DRIVE (1, 1) with one bit flipped; return STATUS before and after."""
    seq = link.drive(0.5, 0.5)
    _, before = link.wait_status(lambda s: s.last_seq == seq and s.state == S.RUN, 1.0)
    frame = bytearray(p.encode(p.Drive.from_float(1.0, 1.0), (seq + 1) & 0xFFFF))
    bit = 0x01 if frame[-2] != 0x01 else 0x02  # flip a CRC bit without making a 0x00 delimiter
    frame[-2] ^= bit
    link.send_raw(bytes(frame))
    _, after = link.wait_status(lambda s: s.crc_errors == before.crc_errors + 1, 1.0)
    return before, after


def stale_seq(link: BoardLink) -> dict[str, p.Status]:
    """Accepted DRIVE, then a duplicate and an older seq, then a wrap 65535 -> 0 -> (65535 again)."""
    out: dict[str, p.Status] = {}
    seq = link.drive(0.5, 0.5)
    _, out["accepted"] = link.wait_status(lambda s: s.last_seq == seq and s.state == S.RUN, 1.0)
    link.send(p.Drive.from_float(1.0, 1.0), seq=seq)
    link.send(p.Drive.from_float(-1.0, 1.0), seq=seq - 100)
    _, out["stale"] = link.wait_status(lambda s: s.stale == out["accepted"].stale + 2, 1.0)
    link.send(p.Ping(), seq=0xFFFE)
    link.send(p.Drive.from_float(0.0, 0.4), seq=0xFFFF)
    link.send(p.Drive.from_float(0.0, 0.6), seq=0x0000)
    _, out["wrapped"] = link.wait_status(lambda s: s.last_seq == 0 and s.state == S.RUN, 1.0)
    link.send(p.Drive.from_float(0.0, 1.0), seq=0xFFFF)
    _, out["wrap_stale"] = link.wait_status(lambda s: s.stale == out["wrapped"].stale + 1, 1.0)
    link.ping()  # back onto the link's own counter
    return out


def watchdog_trial(link: BoardLink) -> tuple[float, float, int]:
    """One DRIVE, then silence. Returns (write time, ms from writing it to the WATCHDOG STATUS
    arriving on the wall clock, ms from the RUN STATUS to the WATCHDOG STATUS on the board's clock)."""
    settle(link)
    link.wait_status(lambda s: s.state != S.RUN, 1.0)  # the last DRIVE's watchdog has run out
    sent = time.monotonic()
    seq = link.drive(0.2, 0.7)
    _, run = link.wait_status(lambda s: s.last_seq == seq and s.state == S.RUN, 1.0, after=sent)
    at, stopped = link.wait_status(lambda s: s.state == S.WATCHDOG, 1.0, after=sent)
    assert (stopped.pwm_left, stopped.pwm_right) == (0, 0)
    return sent, (at - sent) * 1000, stopped.uptime_ms - run.uptime_ms


def estop_latch(link: BoardLink) -> dict[str, p.Status]:
    """ESTOP while running; DRIVE is ignored; ARM refused with throttle > 0; ARM(0) after DRIVE(0)."""
    out: dict[str, p.Status] = {}
    seq = link.drive(0.3, 0.6)
    _, out["run"] = link.wait_status(lambda s: s.last_seq == seq and s.state == S.RUN, 1.0)
    link.estop()
    _, out["estop"] = link.wait_status(lambda s: s.state == S.ESTOP, 1.0)
    seq = link.drive(0.0, 0.5)
    out["drive_while_latched"] = settle(link)
    refused0 = out["drive_while_latched"].refused
    link.arm(0.5)
    _, out["arm_throttle"] = link.wait_status(lambda s: s.refused == refused0 + 1, 1.0)
    link.arm(0.0)  # the last DRIVE still asked for throttle 0.5
    _, out["arm_after_throttle_drive"] = link.wait_status(lambda s: s.refused == refused0 + 2, 1.0)
    link.drive(0.0, 0.0)  # the stick back at zero: now ARM may clear the latch
    link.arm(0.0)
    _, out["armed"] = link.wait_status(lambda s: s.state == S.IDLE, 1.0)
    seq = link.drive(0.0, 0.5)
    _, out["run_again"] = link.wait_status(lambda s: s.last_seq == seq and s.state == S.RUN, 1.0)
    link.estop()
    link.wait_status(lambda s: s.state == S.ESTOP, 1.0)
    link.drive(0.0, 0.0)
    link.arm(0.0)
    link.wait_status(lambda s: s.state == S.IDLE, 1.0)
    return out


def median(values: list[float] | list[int]) -> float:
    """The median, for timing figures that one scheduler hiccup should not decide."""
    return float(statistics.median(values))
