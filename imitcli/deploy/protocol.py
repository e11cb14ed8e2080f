"""The imitbot serial protocol: messages, framing, CRC and sequence arithmetic.

Written down in ``docs/protocol.md``; the firmware implements the same bytes in
``firmware/imitbot/protocol.c`` and both are checked against ``tests/vectors/protocol.json``.

A frame on the wire is ``COBS(payload) 0x00`` with
``payload = [type u8][seq u16 LE][fields][CRC-16/CCITT-FALSE u16 LE over type..fields]``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum

from cobs import cobs
from crc import Calculator, Crc16

PROTOCOL_VERSION = 1
BAUDRATE = 115200
STEER_SCALE = 32767  # steer [-1, 1] <-> int16 [-32767, 32767]
THROTTLE_SCALE = 65535  # throttle [0, 1] <-> uint16 [0, 65535]
MAX_PAYLOAD = 32  # the longest payload (STATUS) is 28 bytes
MAX_FRAME = MAX_PAYLOAD + 2  # COBS adds at most one byte per 254, plus one; without the delimiter
BOARD_FIRMWARE = 1
BOARD_EMULATOR = 2

_CRC = Calculator(Crc16.IBM_3740.value, optimized=True)  # IBM-3740 is the catalogue name of CCITT-FALSE


class MsgType(IntEnum):
    """Message type byte. Host -> board below 0x80, board -> host from 0x80."""

    DRIVE = 0x01
    ESTOP = 0x02
    ARM = 0x03
    PING = 0x04
    HELLO = 0x81
    STATUS = 0x82


class BoardState(IntEnum):
    """The board's motor state as reported in STATUS."""

    IDLE = 0
    RUN = 1
    WATCHDOG = 2
    ESTOP = 3


class ProtocolError(ValueError):
    """A frame that is corrupt (COBS, CRC, length) or of an unknown type."""


def _q(value: float, low: float, high: float, scale: int) -> int:
    return round(max(low, min(high, value)) * scale)


@dataclass(frozen=True)
class Drive:
    """DRIVE: steer and throttle in fixed point (see ``STEER_SCALE``, ``THROTTLE_SCALE``)."""

    steer_q: int
    throttle_q: int

    @classmethod
    def from_float(cls, steer: float, throttle: float) -> Drive:
        """Quantise steer in [-1, 1] and throttle in [0, 1] (clamped) to the wire's fixed point."""
        return cls(_q(steer, -1.0, 1.0, STEER_SCALE), _q(throttle, 0.0, 1.0, THROTTLE_SCALE))

    @property
    def steer(self) -> float:
        """Steer as a float in [-1, 1]."""
        return self.steer_q / STEER_SCALE

    @property
    def throttle(self) -> float:
        """Throttle as a float in [0, 1]."""
        return self.throttle_q / THROTTLE_SCALE


@dataclass(frozen=True)
class Estop:
    """ESTOP: stop the motors and latch until ARM."""


@dataclass(frozen=True)
class Arm:
    """ARM: clear a latched e-stop. The board refuses it unless ``throttle_q`` is 0."""

    throttle_q: int = 0

    @classmethod
    def from_float(cls, throttle: float) -> Arm:
        """ARM announcing the throttle the host will resume with (must be 0 to be accepted)."""
        return cls(_q(throttle, 0.0, 1.0, THROTTLE_SCALE))


@dataclass(frozen=True)
class Ping:
    """PING: the board re-bases its sequence window on this seq and answers HELLO."""


@dataclass(frozen=True)
class Hello:
    """HELLO: protocol version, board kind (firmware or emulator) and firmware build id."""

    version: int
    board: int
    build: int


@dataclass(frozen=True)
class Status:
    """STATUS, sent at about 20 Hz and at once on every state change."""

    last_seq: int
    state: BoardState
    pwm_left: int
    pwm_right: int
    ticks_left: int
    ticks_right: int
    crc_errors: int
    stale: int
    refused: int
    uptime_ms: int


Message = Drive | Estop | Arm | Ping | Hello | Status

# Field layouts (little endian, no padding) per type.
_FORMATS: dict[MsgType, struct.Struct] = {
    MsgType.DRIVE: struct.Struct("<hH"),
    MsgType.ESTOP: struct.Struct("<"),
    MsgType.ARM: struct.Struct("<H"),
    MsgType.PING: struct.Struct("<"),
    MsgType.HELLO: struct.Struct("<BBI"),
    MsgType.STATUS: struct.Struct("<HBBBIIHHHI"),
}
_TYPES: dict[type, MsgType] = {
    Drive: MsgType.DRIVE,
    Estop: MsgType.ESTOP,
    Arm: MsgType.ARM,
    Ping: MsgType.PING,
    Hello: MsgType.HELLO,
    Status: MsgType.STATUS,
}


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0); check value 0x29B1."""
    return int(_CRC.checksum(data))


def _fields(msg: Message) -> tuple[int, ...]:
    if isinstance(msg, Drive):
        return (msg.steer_q, msg.throttle_q)
    if isinstance(msg, Arm):
        return (msg.throttle_q,)
    if isinstance(msg, Hello):
        return (msg.version, msg.board, msg.build)
    if isinstance(msg, Status):
        return (
            msg.last_seq,
            int(msg.state),
            msg.pwm_left,
            msg.pwm_right,
            msg.ticks_left,
            msg.ticks_right,
            msg.crc_errors,
            msg.stale,
            msg.refused,
            msg.uptime_ms,
        )
    return ()


def encode_payload(msg: Message, seq: int) -> bytes:
    """The unframed payload of ``msg``: type, seq, fields and CRC."""
    kind = _TYPES[type(msg)]
    body = struct.pack("<BH", kind, seq & 0xFFFF) + _FORMATS[kind].pack(*_fields(msg))
    return body + struct.pack("<H", crc16(body))


def encode(msg: Message, seq: int) -> bytes:
    """The frame of ``msg`` as sent on the wire: COBS-encoded payload and the 0x00 delimiter."""
    return cobs.encode(encode_payload(msg, seq)) + b"\x00"


def decode_payload(payload: bytes) -> tuple[int, Message]:
    """Check and parse an unframed payload into ``(seq, message)``; raise ProtocolError if corrupt."""
    if len(payload) < 5:
        raise ProtocolError(f"payload of {len(payload)} bytes is shorter than the 5-byte minimum")
    body, (crc,) = payload[:-2], struct.unpack("<H", payload[-2:])
    if crc16(body) != crc:
        raise ProtocolError(f"CRC mismatch: frame says {crc:#06x}, computed {crc16(body):#06x}")
    try:
        kind = MsgType(body[0])
    except ValueError:
        raise ProtocolError(f"unknown message type {body[0]:#04x}") from None
    (seq,) = struct.unpack_from("<H", body, 1)
    fmt = _FORMATS[kind]
    if len(body) - 3 != fmt.size:
        raise ProtocolError(f"{kind.name} needs {fmt.size} field bytes, got {len(body) - 3}")
    f = fmt.unpack_from(body, 3)
    msg: Message
    if kind is MsgType.DRIVE:
        msg = Drive(f[0], f[1])
    elif kind is MsgType.ESTOP:
        msg = Estop()
    elif kind is MsgType.ARM:
        msg = Arm(f[0])
    elif kind is MsgType.PING:
        msg = Ping()
    elif kind is MsgType.HELLO:
        msg = Hello(f[0], f[1], f[2])
    else:
        if f[1] not in BoardState._value2member_map_:
            raise ProtocolError(f"STATUS has unknown state {f[1]}")
        msg = Status(f[0], BoardState(f[1]), *f[2:])
    return seq, msg


def decode(frame: bytes) -> tuple[int, Message]:
    """Decode one frame (with or without its trailing 0x00) into ``(seq, message)``."""
    data = frame[:-1] if frame.endswith(b"\x00") else frame
    if len(data) > MAX_FRAME:
        raise ProtocolError(f"frame of {len(data)} bytes is longer than the {MAX_FRAME}-byte maximum")
    try:
        payload = cobs.decode(data)
    except cobs.DecodeError as exc:
        raise ProtocolError(f"bad COBS: {exc}") from None
    return decode_payload(payload)


class FrameSplitter:
    """Cut a byte stream into frames at each 0x00; resynchronises after garbage.

    A frame longer than ``MAX_FRAME`` is cut short (its tail dropped up to the next delimiter) and
    still returned, one byte over the limit, so that ``decode`` rejects it and the caller counts it.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._overflow = False

    def feed(self, data: bytes) -> list[bytes]:
        """Add received bytes; return the complete frames (without delimiter) they finished."""
        frames: list[bytes] = []
        for byte in data:
            if byte == 0:
                if self._buf or self._overflow:
                    frames.append(bytes(self._buf) + (b"\xff" if self._overflow else b""))
                self._buf.clear()
                self._overflow = False
            elif len(self._buf) < MAX_FRAME:
                self._buf.append(byte)
            else:
                self._overflow = True
        return frames


def seq_newer(a: int, b: int) -> bool:
    """True when seq ``a`` comes after ``b`` in 16-bit serial-number arithmetic (RFC 1982)."""
    diff = (a - b) & 0xFFFF
    return 0 < diff < 0x8000
