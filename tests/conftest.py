"""Shared test helpers."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


def _absl_logs_to_the_real_stderr() -> None:
    """absl's log handler (keras imports it) keeps the ``sys.stderr`` of its import, under pytest the
    capture file, and closes that stream when logging is reconfigured while ``sys.stderr`` is another
    one (the dictConfig of an in-process Hydra run inside CliRunner): every later test on that pytest
    process then fails in pytest's own capture ("I/O operation on closed file"). absl never closes
    ``sys.__stderr__``."""
    try:
        from absl import logging as absl_logging
    except ImportError:  # no keras, no absl
        return
    absl_logging.get_absl_handler().python_handler.stream = sys.__stderr__


_absl_logs_to_the_real_stderr()


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    """Run `imitcli ARGS` in a subprocess, as a user would, and capture its output."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run(
        [sys.executable, "-m", "imitcli", *args],
        cwd=cwd or REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


def egl_unavailable() -> str | None:
    """Why pybullet's EGL plugin cannot render here, or None when it can."""
    import ctypes.util
    import pkgutil

    if pkgutil.get_loader("eglRenderer") is None:
        return "pybullet has no eglRenderer plugin"
    if ctypes.util.find_library("EGL") is None:
        return "no libEGL on this machine (Debian: libegl1 and libgl1-mesa-dri for Mesa's llvmpipe)"
    return None


@pytest.fixture
def cli():
    """The `run_cli` helper as a fixture."""
    return run_cli
