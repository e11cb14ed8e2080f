"""The protocol's bytes: Python against the shared vectors, and the firmware's C codec against the same."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from imitcli.deploy import protocol as p
from imitcli.mixing import TURN_GAIN, mix

REPO = Path(__file__).resolve().parent.parent
VECTORS = json.loads((REPO / "tests/vectors/protocol.json").read_text())
MIXING = json.loads((REPO / "tests/vectors/mixing.json").read_text())


def test_crc_is_ccitt_false_with_the_published_check_value() -> None:
    assert p.crc16(b"123456789") == 0x29B1
    for case in VECTORS["crc"]:
        assert p.crc16(bytes.fromhex(case["data"])) == case["crc"]


@pytest.mark.parametrize("case", VECTORS["frames"], ids=lambda c: c["name"])
def test_frames_match_the_vectors(case: dict) -> None:
    frame = bytes.fromhex(case["frame"])
    seq, msg = p.decode(frame)
    assert seq == case["seq"] and int(p._TYPES[type(msg)]) == case["type"]
    assert list(p._fields(msg)) == case["fields"]
    assert p.encode(msg, seq) == frame
    assert p.encode_payload(msg, seq).hex() == case["payload"]
    assert frame.count(0) == 1 and frame[-1] == 0


@pytest.mark.parametrize("case", VECTORS["corrupt"], ids=lambda c: c["name"])
def test_corrupt_frames_are_rejected(case: dict) -> None:
    with pytest.raises(p.ProtocolError):
        p.decode(bytes.fromhex(case["frame"]))


def test_seq_comparison_wraps_around() -> None:
    for case in VECTORS["seq"]:
        assert p.seq_newer(case["a"], case["b"]) is case["newer"], case
    assert p.seq_newer(0, 0xFFFF) and not p.seq_newer(0xFFFF, 0)


def test_fixed_point_scales() -> None:
    assert p.Drive.from_float(1.0, 1.0) == p.Drive(32767, 65535)
    assert p.Drive.from_float(-1.0, 0.0) == p.Drive(-32767, 0)
    assert p.Drive.from_float(-3.0, 2.0) == p.Drive(-32767, 65535)  # clamped, never -32768
    assert p.Drive.from_float(0.25, 0.5).throttle == pytest.approx(0.5, abs=1 / 65535)
    assert p.Arm.from_float(0.5).throttle_q == 32768


def test_splitter_resynchronises_after_garbage_and_overlong_frames() -> None:
    drive = p.encode(p.Drive.from_float(0.1, 0.2), 5)
    splitter = p.FrameSplitter()
    frames = splitter.feed(b"\x42\x17\x00" + drive[:4]) + splitter.feed(drive[4:] + b"\x00")
    frames += splitter.feed(b"\x55" * 100 + b"\x00" + drive)
    assert len(frames) == 4  # back-to-back delimiters carry no frame
    with pytest.raises(p.ProtocolError):
        p.decode(frames[0])  # the garbage before the first delimiter
    assert p.decode(frames[1]) == (5, p.Drive.from_float(0.1, 0.2))
    assert len(frames[2]) == p.MAX_FRAME + 1
    with pytest.raises(p.ProtocolError, match="longer"):
        p.decode(frames[2])
    assert p.decode(frames[3])[0] == 5


def test_python_mixing_matches_the_vectors() -> None:
    assert TURN_GAIN == MIXING["turn_gain"] == 1.0  # mixing.h hard-codes gain 1
    for case in MIXING["cases"]:
        left, right = mix(case["steer_q"] / p.STEER_SCALE, case["throttle_q"] / p.THROTTLE_SCALE)
        assert (left, right) == pytest.approx((case["left"], case["right"]), abs=1e-12)
        assert (round(left * 255), round(right * 255)) == (case["pwm_left"], case["pwm_right"])


def test_firmware_codec_and_mixing_match_the_same_vectors() -> None:
    if shutil.which("gcc") is None or shutil.which("make") is None:
        pytest.skip("gcc and make are needed for the firmware's host test (apt-get install gcc make)")
    result = subprocess.run(["make", "-s", "-C", str(REPO / "firmware"), "test"], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    counts = re.search(r"protocol: (\d+) crc, (\d+) cobs, (\d+) frames, (\d+) corrupt, (\d+) seq", result.stdout)
    assert counts is not None, result.stdout
    expected = [len(VECTORS[k]) for k in ("crc", "cobs", "frames", "corrupt", "seq")]
    assert [int(n) for n in counts.groups()] == expected
    mixing = re.search(r"mixing: (\d+) cases checked, max \|pwm - python\| = (\d+)", result.stdout)
    assert mixing is not None and int(mixing.group(1)) == len(MIXING["cases"])
    assert int(mixing.group(2)) <= MIXING["pwm_tolerance"]
