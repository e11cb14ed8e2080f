"""Generate the shared test vectors once; the committed JSON is what Python and the C tests read.

Run ``.venv/bin/python tests/vectors/make_vectors.py`` only when the
protocol or the mixing changes on purpose, and commit the result with that change.
"""

from __future__ import annotations

import json
from pathlib import Path

from cobs import cobs

from imitcli.deploy import protocol as p
from imitcli.mixing import TURN_GAIN, mix

HERE = Path(__file__).resolve().parent
PWM_MAX = 255
# (a, b) pairs around the 16-bit wrap and the ambiguous half-way distance 32768.
SEQ_PAIRS = [(1, 0), (0, 1), (5, 5), (0, 65535), (65535, 0), (100, 65500), (32767, 0), (32768, 0), (32769, 0)]


def _fields(msg: p.Message) -> list[int]:
    return list(p._fields(msg))


def protocol_vectors() -> dict[str, object]:
    """Frames of every message type, corrupt frames, COBS and CRC cases, seq comparisons."""
    messages: list[tuple[str, p.Message, int]] = [
        ("drive_zero", p.Drive(0, 0), 1),
        ("drive_half_right", p.Drive.from_float(0.5, 0.25), 7),
        ("drive_full_left", p.Drive.from_float(-1.0, 1.0), 0x1234),
        ("drive_seq_wrap", p.Drive(-1, 0x0100), 0xFFFF),
        ("drive_zero_bytes", p.Drive(0x0100, 0x0001), 0x0000),
        ("estop", p.Estop(), 42),
        ("arm_zero", p.Arm(0), 43),
        ("arm_throttle", p.Arm.from_float(0.5), 44),
        ("ping", p.Ping(), 0),
        ("hello", p.Hello(p.PROTOCOL_VERSION, p.BOARD_FIRMWARE, 0x20240101), 0),
        ("hello_emulator", p.Hello(p.PROTOCOL_VERSION, p.BOARD_EMULATOR, 0), 1),
        ("status_idle", p.Status(0, p.BoardState.IDLE, 0, 0, 0, 0, 0, 0, 0, 12), 3),
        (
            "status_run",
            p.Status(0x0102, p.BoardState.RUN, 255, 128, 123456, 0xFFFFFFFF, 2, 65535, 1, 0x01020304),
            0xABCD,
        ),
        ("status_estop", p.Status(9, p.BoardState.ESTOP, 0, 0, 10, 20, 0, 0, 3, 99999), 77),
    ]
    frames = []
    for name, msg, seq in messages:
        frames.append(
            {
                "name": name,
                "type": int(p._TYPES[type(msg)]),
                "seq": seq,
                "fields": _fields(msg),
                "payload": p.encode_payload(msg, seq).hex(),
                "frame": p.encode(msg, seq).hex(),
            }
        )
    good = bytearray(p.encode(p.Drive.from_float(0.5, 0.25), 7)[:-1])
    flipped = bytearray(good)
    flipped[4] ^= 0x10
    bad_crc_payload = bytearray(p.encode_payload(p.Estop(), 5))
    bad_crc_payload[-1] ^= 0x01
    unknown = bytes([0x55, 0x01, 0x00])
    unknown += p.crc16(unknown).to_bytes(2, "little")
    short_drive = bytes([0x01, 0x02, 0x00, 0x10])
    short_drive += p.crc16(short_drive).to_bytes(2, "little")
    corrupt = [
        {"name": "flipped_bit", "frame": bytes(flipped).hex()},
        {"name": "bad_crc", "frame": cobs.encode(bytes(bad_crc_payload)).hex()},
        {"name": "bad_cobs_code", "frame": "05010203"},
        {"name": "too_short", "frame": cobs.encode(b"\x01\x02\x03").hex()},
        {"name": "unknown_type", "frame": cobs.encode(unknown).hex()},
        {"name": "wrong_length", "frame": cobs.encode(short_drive).hex()},
    ]
    for case in corrupt:
        try:
            p.decode(bytes.fromhex(str(case["frame"])))
        except p.ProtocolError:
            continue
        raise AssertionError(f"corrupt vector {case['name']} decodes")
    raws = [b"", b"\x00", b"\x00\x00", b"\x11\x22\x00\x33", bytes(range(1, 255)), bytes(range(1, 256))]
    raws.append(bytes((i % 255) + 1 for i in range(300)))
    raws.append(b"\x00" + bytes(range(1, 255)) + b"\x00")
    return {
        "protocol_version": p.PROTOCOL_VERSION,
        "crc": [
            {"data": b"123456789".hex(), "crc": 0x29B1},
            {"data": "", "crc": p.crc16(b"")},
            {"data": "00", "crc": p.crc16(b"\x00")},
            {"data": "ff" * 8, "crc": p.crc16(b"\xff" * 8)},
        ],
        "cobs": [{"raw": r.hex(), "encoded": cobs.encode(r).hex()} for r in raws],
        "frames": frames,
        "corrupt": corrupt,
        "seq": [{"a": a, "b": b, "newer": p.seq_newer(a, b)} for a, b in SEQ_PAIRS],
    }


def mixing_vectors() -> dict[str, object]:
    """Python's float mixing on the quantised inputs the board receives, as wheel speeds and PWM."""
    steers = [-1.0, -0.75, -0.5, -0.25, -0.1, 0.0, 0.1, 0.25, 0.5, 0.75, 1.0, 0.33, -0.66]
    throttles = [0.0, 0.05, 0.25, 0.5, 0.75, 0.9, 1.0]
    cases = []
    for s in steers:
        for t in throttles:
            d = p.Drive.from_float(s, t)
            left, right = mix(d.steer, d.throttle)
            cases.append(
                {
                    "steer_q": d.steer_q,
                    "throttle_q": d.throttle_q,
                    "left": left,
                    "right": right,
                    "pwm_left": round(left * PWM_MAX),
                    "pwm_right": round(right * PWM_MAX),
                }
            )
    return {
        "turn_gain": TURN_GAIN,
        "steer_scale": p.STEER_SCALE,
        "throttle_scale": p.THROTTLE_SCALE,
        "pwm_max": PWM_MAX,
        "pwm_tolerance": 1,
        "cases": cases,
    }


def main() -> None:
    """Write protocol.json and mixing.json beside this file."""
    for name, data in (("protocol.json", protocol_vectors()), ("mixing.json", mixing_vectors())):
        (HERE / name).write_text(json.dumps(data, indent=1) + "\n")
        print(f"wrote {HERE / name}")


if __name__ == "__main__":
    main()
