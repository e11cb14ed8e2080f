"""Progress bars: drawn on a real terminal (a pty), absent from piped output, one place deciding."""

from __future__ import annotations

import fcntl
import os
import pty
import re
import select
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path

import pytest

from imitcli import progress

from .conftest import REPO

pytestmark = pytest.mark.slow

BAR = "━".encode()  # rich's bar glyph
CONTROL = (b"\x1b[", b"\r")  # cursor and colour codes, carriage returns redrawing a line


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("IMITCLI_PROGRESS")}
    return {**env, "TERM": "xterm-256color", "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"}


def on_a_terminal(*args: str, timeout: float = 300) -> tuple[int, bytes]:
    """Run `imitcli ARGS` with stdin, stdout and stderr on a pseudo-terminal 160 columns wide."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 160, 0, 0))
    proc = subprocess.Popen(
        [sys.executable, "-m", "imitcli", *args], stdin=slave, stdout=slave, stderr=slave, cwd=REPO, env=_env()
    )
    os.close(slave)
    out = bytearray()
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            if not select.select([master], [], [], 1.0)[0]:
                if proc.poll() is not None:
                    break
                continue
            try:
                chunk = os.read(master, 65536)
            except OSError:  # EIO: the child closed the terminal
                break
            if not chunk:
                break
            out += chunk
        else:
            proc.kill()
            pytest.fail(f"imitcli {' '.join(args)} ran past {timeout} s on the pty")
    finally:
        os.close(master)
    return proc.wait(timeout=30), bytes(out)


def plain(shown: bytes) -> bytes:
    """What the terminal showed without its colour and cursor codes."""
    return re.sub(rb"\x1b\[[0-9;?]*[A-Za-z]", b"", shown)


def piped(*args: str) -> subprocess.CompletedProcess[bytes]:
    return subprocess.run(
        [sys.executable, "-m", "imitcli", *args], cwd=REPO, env=_env(), capture_output=True, timeout=300
    )


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, bytes]:
    """A smoke perception pretrained on a terminal: (its cache folder, what the terminal showed)."""
    folder = tmp_path_factory.mktemp("perception")
    code, shown = on_a_terminal(
        "pretrain", "+experiment=smoke", f"perception.cache_dir={folder}", f"hydra.run.dir={folder / 'run'}"
    )
    assert code == 0, shown[-3000:]
    return folder, shown


def test_pretraining_on_a_terminal_shows_a_bar_for_every_step(cache: tuple[Path, bytes]) -> None:
    _, raw = cache
    assert BAR in raw and b"\x1b[2K" in raw  # drawn and redrawn in place
    shown = plain(raw)
    # The start-up (torch, pybullet, the checks) has its bar too, before the first step's.
    assert b"starting: importing torch, pybullet" in shown
    assert shown.index(b"starting: importing torch, pybullet") < shown.index(b"rendering scene images")
    # 12 conditions x 8 images, counted as the render processes finish them; then the other steps.
    assert b"rendering scene images (2 processes)" in shown or b"rendering scene images (1 processes)" in shown
    assert b"/96 images" in shown and b"96/96 images" in shown
    # (no "caching frozen activations": every NatureCNN layer trains, so the frames are the cache)
    steps = (b"rendering held-out scenes", b"re-estimating BatchNorm", b"R^2 report")
    for step in steps:
        assert step in shown, step
    assert b"training epoch 1/2" in shown and b"training epoch 2/2" in shown and b"eta" in shown
    # The log lines are still there, whole.
    assert b"rendered 96 scene images (12 conditions) in" in shown
    assert b"epoch 2/2: train loss" in shown


def test_train_on_a_terminal_counts_the_frames_of_each_iteration(cache: tuple[Path, bytes], tmp_path: Path) -> None:
    folder, _ = cache
    code, raw = on_a_terminal(
        "train",
        "+experiment=smoke",
        "dagger.iterations=2",
        f"perception.cache_dir={folder}",
        f"hydra.run.dir={tmp_path}",
    )
    assert code == 0, raw[-3000:]
    shown = plain(raw)
    assert b"starting: importing torch, pybullet" in shown
    # 2 iterations x (f = 30 training frames + 2 x 20 evaluation frames) = 140 frames.
    assert b"iteration 1/2" in shown and b"/140 frames" in shown and b"140/140 frames" in shown
    assert b"expert's floor" in shown
    for i in (1, 2):
        assert f"\r\x1b[2K\x1b[1miteration {i}/2\x1b[0m  beta=".encode() in raw  # its line, above the bar


def test_train_off_a_terminal_prints_its_lines_and_no_bar(cache: tuple[Path, bytes], tmp_path: Path) -> None:
    folder, _ = cache
    result = piped(
        "train",
        "+experiment=smoke",
        "dagger.iterations=2",
        f"perception.cache_dir={folder}",
        f"hydra.run.dir={tmp_path}",
    )
    assert result.returncode == 0, result.stderr[-3000:]
    text = result.stdout + result.stderr
    assert BAR not in text and not any(code in text for code in CONTROL)
    lines = text.decode().splitlines()
    iterations = [line for line in lines if line.startswith("iteration ")]
    assert [line.split("  ")[0] for line in iterations] == ["iteration 1/2", "iteration 2/2"]
    assert all("beta=" in line and "rollout" in line for line in iterations)


def test_pretraining_off_a_terminal_has_no_bar(tmp_path: Path) -> None:
    result = piped(
        "pretrain", "+experiment=smoke", f"perception.cache_dir={tmp_path}", f"hydra.run.dir={tmp_path / 'r'}"
    )
    assert result.returncode == 0, result.stderr[-3000:]
    text = result.stdout + result.stderr
    assert BAR not in text and not any(code in text for code in CONTROL)
    assert b"rendered 96 scene images (12 conditions) in" in text and b"epoch 2/2: train loss" in text


def test_bars_are_off_when_asked_or_when_a_parent_draws(monkeypatch: pytest.MonkeyPatch) -> None:
    class Terminal:
        def isatty(self) -> bool:
            return True

    monkeypatch.setattr(sys, "stderr", Terminal())
    monkeypatch.setenv("TERM", "xterm")
    monkeypatch.delenv("IMITCLI_PROGRESS", raising=False)
    monkeypatch.delenv("IMITCLI_PROGRESS_OWNER", raising=False)
    assert progress.enabled()
    monkeypatch.setenv("IMITCLI_PROGRESS", "0")
    assert not progress.enabled()
    monkeypatch.delenv("IMITCLI_PROGRESS")
    monkeypatch.setenv("IMITCLI_PROGRESS_OWNER", str(os.getpid() + 1))  # a parent is drawing
    assert not progress.enabled()
    monkeypatch.setenv("IMITCLI_PROGRESS_OWNER", str(os.getpid()))
    assert progress.enabled()
    monkeypatch.setenv("TERM", "dumb")
    assert not progress.enabled()
