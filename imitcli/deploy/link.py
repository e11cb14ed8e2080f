"""``BoardLink``: the host end of the imitbot serial link, over pyserial.

Opening the port resets a Mega (DTR), so ``open`` waits for the boot HELLO, then PINGs (which
re-bases the board's sequence window on ours and is answered with HELLO), checks the protocol
version and flushes. A background reader keeps the latest STATUS. When the port vanishes the
link stops sending (sends raise ``LinkLost``), reports it, and reopens it when it comes back; the
board's own watchdog has stopped the motors meanwhile.
"""

from __future__ import annotations

import contextlib
import errno
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from types import TracebackType

import serial
import serial.tools.list_ports

from imitcli.deploy import protocol as p
from imitcli.errors import UserError

PING_INTERVAL_S = 0.3
RECONNECT_POLL_S = 0.2
READ_TIMEOUT_S = 0.02


class LinkLost(Exception):
    """The serial port vanished; nothing was sent. The link reconnects when the port returns."""


def available_ports() -> str:
    """The serial ports the system lists, as one comma-separated phrase."""
    ports = [f"{c.device} ({c.description})" for c in serial.tools.list_ports.comports()]
    return ", ".join(ports) if ports else "none (plug in the board, or run `python -m imitcli.deploy.emulator`)"


def open_serial(port: str, baudrate: int = p.BAUDRATE) -> serial.Serial:
    """Open ``port`` exclusively; a user's mistake (missing, busy, no permission) is one UserError line."""
    if "://" not in port and not os.path.exists(port):
        raise UserError(f"serial port {port} not found; available ports: {available_ports()}; pass one with --port")
    try:
        return serial.Serial(port, baudrate, timeout=READ_TIMEOUT_S, write_timeout=1.0, exclusive=True)
    except serial.SerialException as exc:
        code = exc.errno if isinstance(exc.errno, int) else None
        if code in (errno.EAGAIN, errno.EWOULDBLOCK) or "exclusively lock" in str(exc):
            raise UserError(
                f"serial port {port} is busy: another program holds it (a second deploy, a serial monitor); "
                "close it and retry"
            ) from None
        if code == errno.EACCES:
            raise UserError(
                f"no permission to open {port}; add yourself to the dialout group and log in again"
            ) from None
        if code == errno.ENOENT:
            raise UserError(f"serial port {port} not found; available ports: {available_ports()}") from None
        raise UserError(f"cannot open serial port {port}: {exc}") from None


class BoardLink:
    """The host side of the link to one board. Thread-safe; use as a context manager.

    Args:
        port: the serial device (``/dev/ttyACM0``, a pty path, or a symlink to one).
        baudrate: UART speed; the firmware uses ``protocol.BAUDRATE``.
        hello_timeout: seconds to wait for the board's HELLO when opening.
        boot_wait: seconds to listen for the boot HELLO before sending PING (a Mega's bootloader
            runs for about a second after the DTR reset and must not be fed bytes).
        reconnect: reopen the port in the background after it vanishes.
        on_event: called with a one-line message when the port is lost or comes back (from the
            reader thread, before ``connected`` changes; keep it short).
    """

    def __init__(
        self,
        port: str,
        *,
        baudrate: int = p.BAUDRATE,
        hello_timeout: float = 5.0,
        boot_wait: float = 1.5,
        reconnect: bool = True,
        on_event: Callable[[str], None] | None = None,
    ) -> None:
        self.port = port
        self.baudrate = baudrate
        self.hello_timeout = hello_timeout
        self.boot_wait = boot_wait
        self.reconnect = reconnect
        self.on_event = on_event
        self.hello: p.Hello | None = None
        self.lost_count = 0
        self.corrupt_received = 0
        self._ser: serial.Serial | None = None
        self._seq = 0
        # Re-entrant: on_event runs under it and may read the link's state.
        self._cond = threading.Condition(threading.RLock())
        self._status: p.Status | None = None
        self._status_at = 0.0
        self._log: deque[tuple[float, p.Status]] = deque(maxlen=2000)
        self._closing = threading.Event()
        self._reader: threading.Thread | None = None

    # ---- opening and closing ----
    def open(self) -> p.Hello:
        """Open the port, wait for HELLO, check the protocol version, flush, start the reader."""
        ser = open_serial(self.port, self.baudrate)
        try:
            hello = self._handshake(ser)
        except BaseException:
            ser.close()
            raise
        with self._cond:
            self._ser, self.hello = ser, hello
        self._closing.clear()
        self._reader = threading.Thread(target=self._read_loop, name=f"boardlink:{self.port}", daemon=True)
        self._reader.start()
        return hello

    def close(self) -> None:
        """Stop the reader and close the port (the board's watchdog stops the motors)."""
        self._closing.set()
        if self._reader is not None and self._reader is not threading.current_thread():
            self._reader.join(timeout=2.0)
        self._reader = None
        with self._cond:
            ser, self._ser = self._ser, None
        if ser is not None:
            ser.close()

    def __enter__(self) -> BoardLink:
        self.open()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def _handshake(self, ser: serial.Serial) -> p.Hello:
        """Wait for HELLO; PING after ``boot_wait`` (or at once after a boot HELLO); flush after."""
        splitter = p.FrameSplitter()
        now = time.monotonic()
        deadline = now + self.hello_timeout
        next_ping = now + self.boot_wait
        pinged = False
        while now < deadline:
            if now >= next_ping:
                with self._cond:
                    seq = self._take_seq()
                ser.write(p.encode(p.Ping(), seq))
                pinged, next_ping = True, now + PING_INTERVAL_S
            for frame in splitter.feed(ser.read(ser.in_waiting or 1)):
                try:
                    _, msg = p.decode(frame)
                except p.ProtocolError:
                    continue
                if not isinstance(msg, p.Hello):
                    continue
                if msg.version != p.PROTOCOL_VERSION:
                    raise UserError(
                        f"the board on {self.port} speaks protocol version {msg.version}, this imitcli "
                        f"speaks {p.PROTOCOL_VERSION}; flash firmware/imitbot (make firmware) and retry"
                    )
                if pinged:
                    # After our PING the board's sequence window starts at our seq (or it just
                    # booted and accepts any); what it sent before this is stale.
                    ser.reset_input_buffer()
                    return msg
                next_ping = time.monotonic()  # a boot HELLO: the board is up, PING it now
            now = time.monotonic()
        raise UserError(
            f"no HELLO from a board on {self.port} within {self.hello_timeout:.1f} s; is it running the imitbot "
            f"firmware at {self.baudrate} baud?"
        )

    # ---- sending ----
    def _take_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFFFF
        return self._seq

    def send(self, msg: p.Message, seq: int | None = None) -> int:
        """Send one message with the next seq (or ``seq``, for tests); return the seq used."""
        with self._cond:
            used = self._take_seq() if seq is None else seq & 0xFFFF
            self._write(p.encode(msg, used))
        return used

    def send_raw(self, frame: bytes) -> None:
        """Write bytes as they are (tests use it for corrupted frames)."""
        with self._cond:
            self._write(frame)

    def _write(self, data: bytes) -> None:
        if self._ser is None:
            raise LinkLost(f"serial port {self.port} is gone; waiting for it to come back")
        try:
            self._ser.write(data)
        except (serial.SerialException, OSError) as exc:
            self._lost(str(exc))
            raise LinkLost(f"serial port {self.port} is gone: {exc}") from None

    def drive(self, steer: float, throttle: float) -> int:
        """DRIVE with steer in [-1, 1] and throttle in [0, 1] (clamped); return its seq."""
        return self.send(p.Drive.from_float(steer, throttle))

    def estop(self) -> int:
        """ESTOP: stop the motors and latch until ARM."""
        return self.send(p.Estop())

    def arm(self, throttle: float = 0.0) -> int:
        """ARM: clear a latched e-stop; the board refuses it unless throttle (and the last DRIVE's) is 0."""
        return self.send(p.Arm.from_float(throttle))

    def ping(self) -> int:
        """PING: the board answers with HELLO."""
        return self.send(p.Ping())

    # ---- receiving ----
    @property
    def connected(self) -> bool:
        """True while the port is open."""
        return self._ser is not None

    @property
    def status(self) -> p.Status | None:
        """The latest STATUS, or None before the first."""
        with self._cond:
            return self._status

    @property
    def status_age(self) -> float:
        """Seconds since the latest STATUS arrived (inf before the first)."""
        with self._cond:
            return time.monotonic() - self._status_at if self._status is not None else float("inf")

    def status_log(self) -> list[tuple[float, p.Status]]:
        """The recent STATUS frames with their arrival times (``time.monotonic``)."""
        with self._cond:
            return list(self._log)

    def wait_status(
        self, predicate: Callable[[p.Status], bool], timeout: float = 1.0, after: float | None = None
    ) -> tuple[float, p.Status]:
        """The first STATUS (arrived after ``after``, default now) that satisfies ``predicate``.

        Raises:
            TimeoutError: none arrived within ``timeout`` seconds.
        """
        since = time.monotonic() if after is None else after
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for at, status in self._log:
                    if at >= since and predicate(status):
                        return at, status
                left = deadline - time.monotonic()
                if left <= 0:
                    last = self._status
                    raise TimeoutError(f"no matching STATUS from {self.port} within {timeout:.2f} s; last: {last}")
                since = max(since, self._log[-1][0] + 1e-9) if self._log else since
                self._cond.wait(left)

    def _read_loop(self) -> None:
        splitter = p.FrameSplitter()
        while not self._closing.is_set():
            ser = self._ser
            if ser is None:
                if not self.reconnect or not self._try_reopen():
                    self._closing.wait(RECONNECT_POLL_S)
                splitter = p.FrameSplitter()
                continue
            try:
                data = ser.read(ser.in_waiting or 1)
            except (serial.SerialException, OSError, TypeError) as exc:
                # TypeError: pyserial reading a port closed under it by another thread.
                if not self._closing.is_set():
                    self._lost(str(exc))
                continue
            for frame in splitter.feed(data):
                self._receive(frame)

    def _receive(self, frame: bytes) -> None:
        try:
            _, msg = p.decode(frame)
        except p.ProtocolError:
            self.corrupt_received += 1
            return
        with self._cond:
            if isinstance(msg, p.Status):
                self._status, self._status_at = msg, time.monotonic()
                self._log.append((self._status_at, msg))
                self._cond.notify_all()
            elif isinstance(msg, p.Hello):
                self.hello = msg

    def _lost(self, why: str) -> None:
        with self._cond:
            ser = self._ser
            if ser is None:
                return
            self.lost_count += 1
            # Reported before `connected` turns False, so whoever sees it False has the report.
            self._event(f"serial port {self.port} lost ({why}); stopped sending, waiting for it to return")
            self._ser = None
        with contextlib.suppress(serial.SerialException, OSError):
            ser.close()

    def _try_reopen(self) -> bool:
        if not os.path.exists(self.port):
            return False
        try:
            ser = open_serial(self.port, self.baudrate)
        except UserError:
            return False
        try:
            hello = self._handshake(ser)
        except (UserError, serial.SerialException, OSError):
            ser.close()
            return False
        with self._cond:
            self._event(f"serial port {self.port} is back (protocol {hello.version}, build {hello.build:#x})")
            self._ser, self.hello = ser, hello
        return True

    def _event(self, message: str) -> None:
        if self.on_event is not None:
            self.on_event(message)
