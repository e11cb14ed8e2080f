"""A Python imitbot board on a pseudo-terminal: the firmware's rules, for fast tests and dry runs.

``BoardEmulator`` opens a pty pair and answers on the slave side exactly as the firmware does on
its UART (docs/protocol.md): HELLO on start and on PING, STATUS at 20 Hz and on every state
change, the 250 ms DRIVE watchdog, the e-stop latch that only ARM with zero throttle clears, and
CRC-error / stale-frame / refused counters. Encoder ticks are simulated from the PWM outputs.

Run ``python -m imitcli.deploy.emulator [--link PATH]``: it prints ``pty: /dev/pts/N`` and serves
until Ctrl-C.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import os
import select
import signal
import threading
import time
import tty
from collections.abc import Callable
from types import FrameType, TracebackType

from imitcli.deploy import protocol as p
from imitcli.mixing import mix

WATCHDOG_S = 0.25
STATUS_PERIOD_S = 0.05
TICKS_PER_S_AT_FULL_PWM = 600.0  # a 6 V gear motor with a 20-slot encoder wheel, roughly
PWM_MAX = 255


def pwm_of(drive: p.Drive) -> tuple[int, int]:
    """The PWM duties (0..255) a DRIVE asks for, through the shared mixing function."""
    left, right = mix(drive.steer, drive.throttle)
    return round(left * PWM_MAX), round(right * PWM_MAX)


class BoardLogic:
    """The board's state machine with time passed in, so it can be tested without a clock.

    Mirrors ``firmware/imitbot/imitbot.ino``: DRIVE and ARM obey the sequence window, ESTOP always
    acts, PING re-bases the window and is answered with HELLO.
    """

    def __init__(
        self, now: float, watchdog_s: float = WATCHDOG_S, build: int = 0, version: int = p.PROTOCOL_VERSION
    ) -> None:
        self.watchdog_s = watchdog_s
        self.build = build
        self.version = version
        self.start = now
        self.state = p.BoardState.IDLE
        self.state_since = now  # when the state last changed (board clock)
        self.have_seq = False
        self.last_seq = 0
        self.crc_errors = 0
        self.stale = 0
        self.refused = 0
        self.cmd_throttle = 0
        self.pwm = (0, 0)
        self.ticks = [0.0, 0.0]
        self.last_drive = now
        self.last_status = now
        self.last_tick = now

    def hello(self) -> p.Hello:
        """The HELLO this board sends."""
        return p.Hello(self.version, p.BOARD_EMULATOR, self.build)

    def status(self, now: float) -> p.Status:
        """A STATUS snapshot at time ``now`` (seconds, same clock as the other calls)."""
        return p.Status(
            last_seq=self.last_seq,
            state=self.state,
            pwm_left=self.pwm[0],
            pwm_right=self.pwm[1],
            ticks_left=int(self.ticks[0]) & 0xFFFFFFFF,
            ticks_right=int(self.ticks[1]) & 0xFFFFFFFF,
            crc_errors=min(self.crc_errors, 0xFFFF),
            stale=min(self.stale, 0xFFFF),
            refused=min(self.refused, 0xFFFF),
            uptime_ms=int((now - self.start) * 1000) & 0xFFFFFFFF,
        )

    def report(self, now: float) -> p.Status:
        """A STATUS to send now; the periodic timer restarts from here."""
        self.last_status = now
        return self.status(now)

    def _set_state(self, state: p.BoardState, now: float, out: list[p.Message]) -> None:
        if state != self.state:
            self.state, self.state_since = state, now
            out.append(self.report(now))

    def _accept(self, seq: int) -> bool:
        if self.have_seq and not p.seq_newer(seq, self.last_seq):
            self.stale += 1
            return False
        self.have_seq, self.last_seq = True, seq
        return True

    def corrupt(self) -> None:
        """Count a frame dropped as corrupt."""
        self.crc_errors += 1

    def handle(self, seq: int, msg: p.Message, now: float) -> list[p.Message]:
        """Apply one valid host frame; return the frames to send back."""
        self.advance(now)
        out: list[p.Message] = []
        if isinstance(msg, p.Estop):
            if not self.have_seq or p.seq_newer(seq, self.last_seq):
                self.have_seq, self.last_seq = True, seq
            self.pwm, self.cmd_throttle = (0, 0), 0
            self._set_state(p.BoardState.ESTOP, now, out)
        elif isinstance(msg, p.Ping):
            self.have_seq, self.last_seq = True, seq
            out.append(self.hello())
        elif isinstance(msg, p.Drive) and self._accept(seq):
            self.cmd_throttle = msg.throttle_q
            if self.state != p.BoardState.ESTOP:
                self.pwm = pwm_of(msg)
                self.last_drive = now
                self._set_state(p.BoardState.RUN, now, out)
        elif isinstance(msg, p.Arm) and self._accept(seq):
            if msg.throttle_q != 0 or self.cmd_throttle != 0:
                self.refused += 1
                out.append(self.report(now))
            elif self.state == p.BoardState.ESTOP:
                self._set_state(p.BoardState.IDLE, now, out)
        return out

    def advance(self, now: float) -> None:
        """Turn the simulated wheels from the last update to ``now``."""
        dt = max(0.0, now - self.last_tick)
        self.last_tick = now
        for i in (0, 1):
            self.ticks[i] += self.pwm[i] / PWM_MAX * TICKS_PER_S_AT_FULL_PWM * dt

    def tick(self, now: float) -> list[p.Message]:
        """Run the watchdog and the periodic STATUS; return the frames to send."""
        self.advance(now)
        out: list[p.Message] = []
        if self.state == p.BoardState.RUN and now - self.last_drive >= self.watchdog_s:
            self.pwm = (0, 0)
            self._set_state(p.BoardState.WATCHDOG, now, out)
        if now - self.last_status >= STATUS_PERIOD_S:
            out.append(self.report(now))
        return out


class BoardEmulator:
    """The board on a pty pair, served by a background thread. Use as a context manager.

    ``version`` lets a test play a board speaking another protocol version.

    Attributes:
        port: the slave path to open with pyserial (or ``link`` if given: a symlink to it).
        logic: the live ``BoardLogic``; read it under ``lock``.
    """

    def __init__(
        self,
        link: str | None = None,
        watchdog_s: float = WATCHDOG_S,
        clock: Callable[[], float] = time.monotonic,
        version: int = p.PROTOCOL_VERSION,
    ) -> None:
        self._clock = clock
        self._version = version
        self._link = link
        self._watchdog_s = watchdog_s
        self._master = -1
        self._slave = -1
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.lock = threading.Lock()
        self.logic = BoardLogic(clock(), watchdog_s, version=version)
        self.port = ""
        self.tty = ""
        self._board_seq = 0

    def start(self) -> BoardEmulator:
        """Open the pty, send HELLO and STATUS as a booting board does, and start serving."""
        self._master, self._slave = os.openpty()
        # Raw at once: a cooked slave would echo the board's own output back into its input.
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.tty = os.ttyname(self._slave)
        self.port = self.tty
        if self._link:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self._link)
            os.symlink(self.tty, self._link)
            self.port = self._link
        self._stop.clear()
        with self.lock:
            self.logic = BoardLogic(self._clock(), self._watchdog_s, version=self._version)
            now = self._clock()
            self._send([self.logic.hello(), self.logic.report(now)])
        self._thread = threading.Thread(target=self._serve, name="imitbot-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and close the pty: to the host the port vanishes, as on a pulled cable."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1
        if self._link:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self._link)

    def __enter__(self) -> BoardEmulator:
        return self.start()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()

    def snapshot(self) -> p.Status:
        """The board's state now, as a STATUS (without sending it)."""
        with self.lock:
            now = self._clock()
            self.logic.advance(now)
            return self.logic.status(now)

    def _send(self, msgs: list[p.Message]) -> None:
        for msg in msgs:
            frame = p.encode(msg, self._board_seq)
            self._board_seq = (self._board_seq + 1) & 0xFFFF
            try:
                os.write(self._master, frame)
            except BlockingIOError:
                pass  # nobody reads: a real UART's bytes would be lost on the wire too
            except OSError as exc:
                if exc.errno != errno.EIO:
                    raise

    def _serve(self) -> None:
        splitter = p.FrameSplitter()
        while not self._stop.is_set():
            readable, _, _ = select.select([self._master], [], [], 0.002)
            data = b""
            if readable:
                try:
                    data = os.read(self._master, 512)
                except (BlockingIOError, OSError):
                    data = b""
            with self.lock:
                out: list[p.Message] = []
                for frame in splitter.feed(data):
                    try:
                        seq, msg = p.decode(frame)
                    except p.ProtocolError:
                        self.logic.corrupt()
                        continue
                    out += self.logic.handle(seq, msg, self._clock())
                out += self.logic.tick(self._clock())
                self._send(out)


def main(argv: list[str] | None = None) -> None:
    """Serve an emulated board until Ctrl-C or SIGTERM, printing its pty path first."""
    parser = argparse.ArgumentParser(prog="python -m imitcli.deploy.emulator", description=__doc__.split("\n")[0])
    parser.add_argument("--link", help="also make this path a symlink to the pty (a stable port name)")
    parser.add_argument("--watchdog-ms", type=float, default=WATCHDOG_S * 1000, help="DRIVE watchdog period")
    args = parser.parse_args(argv)
    done = threading.Event()

    def _quit(signum: int, frame: FrameType | None) -> None:
        done.set()

    signal.signal(signal.SIGTERM, _quit)
    signal.signal(signal.SIGINT, _quit)
    with BoardEmulator(link=args.link, watchdog_s=args.watchdog_ms / 1000) as board:
        print(f"pty: {board.port}", flush=True)
        done.wait()


if __name__ == "__main__":
    main()
