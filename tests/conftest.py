"""Shared test helpers."""

from __future__ import annotations

import fcntl
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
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


def train_each(root: Path, key: str, values: tuple[str, ...], *common: str) -> dict[str, Path]:
    """`imitcli train *common key=<value>` once per value, each into ``root/<value>``; the run folders."""
    runs = {}
    for value in values:
        out = root / value
        result = run_cli("train", *common, f"{key}={value}", f"hydra.run.dir={out}")
        assert result.returncode == 0, result.stderr[-2000:]
        runs[value] = out
    return runs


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


def once_per_session(tmp_path_factory: pytest.TempPathFactory, name: str, make: Callable[[Path, Path], None]) -> Path:
    """``root/<name>``, made by ``make(target, root)`` once per test session: the pytest-xdist
    workers share it through a lock and a done-marker in their common temporary folder ``root``."""
    base = tmp_path_factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    target, done = root / name, root / f"{name}.done"
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            shutil.rmtree(target, ignore_errors=True)
            make(target, root)
            done.touch()
    return target


@pytest.fixture(scope="session")
def smoke_perception(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A perception cache holding the smoke preset's perception (``imitcli pretrain +experiment=smoke
    threads=1``), pretrained once per test session (:func:`once_per_session`). Copy it
    (:func:`smoke_cache`) rather than write into it."""

    def pretrain(cache: Path, root: Path) -> None:
        out = root / "smoke_perception_run"
        args = ["pretrain", "+experiment=smoke", f"perception.cache_dir={cache}", f"hydra.run.dir={out}", "threads=1"]
        result = run_cli(*args)
        assert result.returncode == 0, result.stderr[-2000:]
        assert len(list(cache.glob("*.pt"))) == 1, sorted(cache.iterdir())

    return once_per_session(tmp_path_factory, "smoke_perception", pretrain)


@pytest.fixture(scope="session")
def smoke_run(smoke_perception: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished ``imitcli train +experiment=smoke threads=1`` run on the smoke perception, trained
    once per test session (:func:`once_per_session`). The preset is deterministic, so it is the run
    every module's own smoke run would be: copy it (:func:`copy_run`) rather than train again or
    write into it."""

    def train(out: Path, root: Path) -> None:
        cache = smoke_cache(smoke_perception, root / "smoke_run_cache")
        args = ["+experiment=smoke", f"perception.cache_dir={cache}", f"hydra.run.dir={out}", "threads=1"]
        result = run_cli("train", *args)
        assert result.returncode == 0, result.stderr[-2000:]

    return once_per_session(tmp_path_factory, "smoke_run", train)


def copy_run(run: Path, folder: Path) -> Path:
    """A copy of a finished run in ``folder`` (made; it must not exist yet)."""
    shutil.copytree(run, folder)
    return folder


def smoke_cache(smoke_perception: Path, folder: Path) -> Path:
    """A perception cache of one's own in ``folder`` (made), holding a copy of the smoke perception."""
    shutil.copytree(smoke_perception, folder, dirs_exist_ok=True)
    return folder
