"""`imitcli deploy`: camera -> Agent -> DRIVE over the serial link, as a loop of small timed parts.

Each cycle runs four parts, each timed on its own (donkeycar's habit): ``camera`` (read and fit a
frame), ``cnn`` (frame -> hypervector), ``heads`` (hypervector -> steer, throttle) and
``serial`` (DRIVE bytes written). The latency of a cycle is from the frame in hand to the DRIVE
bytes written. Whatever ends the loop (end of video, Ctrl-C, an exception) sends ESTOP before the
port closes; a vanished port stops the sending and the link reconnects in the background, while
the board's own watchdog has stopped the motors.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from imitcli.deploy import protocol as p
from imitcli.deploy.camera import Camera
from imitcli.deploy.link import BoardLink, LinkLost
from imitcli.deploy.policy_file import Policy, is_onnx, load_policy
from imitcli.deploy.recording import Recorder, check_target
from imitcli.errors import UserError
from imitcli.memory import Recall, memory_stride
from imitcli.stopping import handled, raise_if_lost

PARTS = ("camera", "cnn", "heads", "serial")


@dataclass
class DeployOptions:
    """What `imitcli deploy` was asked to do."""

    policy: Path
    camera: str
    port: str | None = None
    rate: float = 10.0
    max_throttle: float = 1.0
    dry_run: bool = False
    record: Path | None = None
    frames: int = 0  # 0: until the video ends or Ctrl-C
    arm: bool = False
    hello_timeout: float = 5.0
    boot_wait: float = 1.5  # a Mega's bootloader after the DTR reset; 0 for a pty or a board that does not reset
    device: str = "auto"  # where the policy's CNN runs (imitcli.device): a CUDA GPU where there is one

    def check(self) -> None:
        """Refuse impossible options with one line."""
        if self.port is None and not self.dry_run:
            raise UserError("deploy needs --port PORT (or --dry-run to run without a board)")
        if not 0.0 <= self.max_throttle <= 1.0:
            raise UserError(f"--max-throttle {self.max_throttle} is out of range; allowed [0, 1]")
        if self.rate < 0:
            raise UserError(f"--rate {self.rate} must be >= 0 (0 runs as fast as the parts allow)")
        if self.record is not None:
            check_target(self.record)


@dataclass
class DeployReport:
    """What a deploy run measured."""

    frames: int = 0
    seconds: float = 0.0
    part_seconds: dict[str, list[float]] = field(default_factory=lambda: {k: [] for k in PARTS})
    latency: list[float] = field(default_factory=list)
    final_state: str = "none"
    states_seen: set[str] = field(default_factory=set)
    link_events: list[str] = field(default_factory=list)
    drives_sent: int = 0
    drives_skipped: int = 0
    last_run_status: p.Status | None = None  # the latest STATUS in RUN: the board's view of our commands

    @property
    def loop_hz(self) -> float:
        """Cycles per second of wall time."""
        return self.frames / self.seconds if self.seconds > 0 else 0.0

    def percentile_ms(self, values: list[float], q: float) -> float:
        """The q-th percentile of ``values`` in milliseconds."""
        return float(np.percentile(values, q) * 1000) if values else 0.0

    def summary(self) -> dict[str, float | int | str]:
        """The figures as a flat dict (for printing and the benchmark)."""
        out: dict[str, float | int | str] = {
            "frames": self.frames,
            "loop_hz": round(self.loop_hz, 2),
            "latency_p50_ms": round(self.percentile_ms(self.latency, 50), 3),
            "latency_p99_ms": round(self.percentile_ms(self.latency, 99), 3),
            "final_state": self.final_state,
            "drives_sent": self.drives_sent,
            "drives_skipped": self.drives_skipped,
        }
        for part in PARTS:
            out[f"{part}_p50_ms"] = round(self.percentile_ms(self.part_seconds[part], 50), 3)
        return out


def _state_name(status: p.Status | None) -> str:
    return status.state.name if status is not None else "none"


def _status_line(report: DeployReport, steer: float, throttle: float, status: p.Status | None) -> str:
    parts = "  ".join(f"{k} {report.percentile_ms(report.part_seconds[k][-50:], 50):.1f}ms" for k in PARTS)
    board = "no board" if status is None else f"board {status.state.name} pwm {status.pwm_left}/{status.pwm_right}"
    return f"loop {report.loop_hz:5.1f} Hz | {parts} | {board} | steer {steer:+.2f} throttle {throttle:.2f}"


def open_link(opts: DeployOptions, events: list[str]) -> BoardLink | None:
    """Open the board link (None for --dry-run) and make sure the board is not latched in ESTOP."""
    if opts.dry_run:
        return None

    def on_event(message: str) -> None:
        events.append(message)
        print(f"\n{message}", file=sys.stderr)

    assert opts.port is not None
    link = BoardLink(opts.port, hello_timeout=opts.hello_timeout, boot_wait=opts.boot_wait, on_event=on_event)
    link.open()
    try:
        _, status = link.wait_status(lambda s: True, timeout=1.0, after=0.0)
    except TimeoutError:
        link.close()
        raise UserError(f"board on {opts.port} sends no STATUS; check the firmware and the baud rate") from None
    if status.state == p.BoardState.ESTOP:
        if not opts.arm:
            link.close()
            raise UserError(f"board on {opts.port} is latched in ESTOP; pass --arm to clear it (throttle 0)")
        link.drive(0.0, 0.0)  # the board arms only after a zero-throttle command
        link.arm(0.0)
        link.wait_status(lambda s: s.state != p.BoardState.ESTOP, timeout=1.0)
    return link


def run_deploy(opts: DeployOptions, log: Callable[[str], None] = print) -> DeployReport:
    """Run the deploy loop until the video ends, ``opts.frames`` are done, or Ctrl-C."""
    opts.check()
    from imitcli.device import resolve_onnx_device, use_device

    if is_onnx(opts.policy):  # a .onnx runs on onnxruntime: the loop then never imports torch
        device = resolve_onnx_device(opts.device, "--device ")
    else:
        device = use_device(opts.device, "--device ")
    agent = load_policy(opts.policy, device=device)
    shape = agent.manifest.get("frame_shape")
    camera = Camera.open(opts.camera, tuple(shape) if shape else None)
    report = DeployReport()
    link: BoardLink | None = None
    recorder = Recorder(opts.record) if opts.record else None
    try:
        link = open_link(opts, report.link_events)
        _loop(opts, agent, camera, link, report, recorder)
    except KeyboardInterrupt:
        handled()
        log("\ninterrupted: ESTOP sent")
    finally:
        if link is not None:
            if link.connected:
                try:
                    link.estop()
                    _, last = link.wait_status(lambda s: s.state == p.BoardState.ESTOP, timeout=1.0)
                    report.states_seen.add(last.state.name)
                except (LinkLost, TimeoutError):
                    pass
            report.final_state = _state_name(link.status)
            link.close()
        camera.close()
        if recorder is not None:
            recorder.close()
    return report


def _loop(
    opts: DeployOptions,
    agent: Policy,
    camera: Camera,
    link: BoardLink | None,
    report: DeployReport,
    recorder: Recorder | None,
) -> None:
    recall = Recall(agent.memory, memory_stride(agent))  # the frames before this one, for heads with memory
    period = 1.0 / opts.rate if opts.rate > 0 else 0.0
    start = time.perf_counter()
    next_at = start
    last_line = start
    steer = throttle = 0.0
    while not opts.frames or report.frames < opts.frames:
        raise_if_lost()  # a Ctrl-C that Python swallowed still stops the robot (imitcli.stopping)
        t0 = time.perf_counter()
        frame = camera.read()
        t1 = time.perf_counter()
        if frame is None:
            break
        h = agent.features(frame[None])
        t2 = time.perf_counter()
        s, u = agent.act_hypervectors(recall.push(h[0])[None])
        steer, throttle = float(s[0]), min(float(u[0]), opts.max_throttle)
        t3 = time.perf_counter()
        sent = False
        if link is not None and link.connected:
            try:
                link.drive(steer, throttle)
                sent = True
            except LinkLost:
                pass
        t4 = time.perf_counter()
        report.drives_sent += int(sent)
        report.drives_skipped += int(link is not None and not sent)
        for part, dt in zip(PARTS, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
            report.part_seconds[part].append(dt)
        report.latency.append(t4 - t1)
        report.frames += 1
        report.seconds = t4 - start
        status = link.status if link is not None else None
        if status is not None:
            report.states_seen.add(status.state.name)
            if status.state == p.BoardState.RUN:
                report.last_run_status = status
        if recorder is not None:
            recorder.add(report.frames - 1, t1 - start, frame, steer, throttle, sent, _state_name(status))
        if t4 - last_line >= 1.0:
            # One line rewritten in place on a terminal, one line per second into a log file.
            end = "" if sys.stderr.isatty() else "\n"
            print("\r" + _status_line(report, steer, throttle, status), end=end, file=sys.stderr, flush=True)
            last_line = t4
        next_at += period
        delay = next_at - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        else:
            next_at = time.perf_counter()
    print("\r" + _status_line(report, steer, throttle, link.status if link else None), file=sys.stderr)
