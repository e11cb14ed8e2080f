"""The lock of a run directory: one process at a time writes a run.

The writer holds ``<run>/.lock`` (its pid, host and start time) with ``flock`` while it writes and
removes it at the end. The kernel drops a flock when its holder dies, so a lock left by kill -9 is
taken over; a second live writer is refused in one line naming the holder (RunBusy).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from imitcli.errors import RunBusy

LOCK_FILE = ".lock"

# --------------------------------------------------------------------------------------- the lock
# Locks this process holds: resolved run directory -> [file descriptor, depth]. Re-entrant, so
# the preflight of a command and the `supervise` inside it share one lock.
_HELD: dict[Path, list[int]] = {}


def _holder(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _alive(holder: dict[str, Any]) -> bool:
    """Whether the holder may still be running (a process on another host always may)."""
    pid = holder.get("pid")
    if holder.get("host") != socket.gethostname() or not isinstance(pid, int):
        return True
    return pid_alive(pid)


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` of this host may still be running (one of another user's counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _busy_message(root: Path, holder: dict[str, Any]) -> str:
    since = f", since {holder['since']}" if holder.get("since") else ""
    return (
        f"{root}: another process is writing this run (pid {holder.get('pid', '?')} on "
        f"{holder.get('host', '?')}{since}); wait for it to end, or use another folder"
    )


def _acquire(root: Path) -> int:
    """Take the lock file of ``root`` (made if needed) with flock; return its descriptor.

    The kernel drops a flock when its holder dies (kill -9 included), so a lock left by a dead
    process is simply taken. A lock still flocked although its recorded pid is dead on this host
    (orphaned children of a killed writer keep the descriptor) is taken over too.
    """
    root.mkdir(parents=True, exist_ok=True)
    path = root / LOCK_FILE
    for _ in range(20):
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            holder = _holder(path)
            if _alive(holder):
                raise RunBusy(_busy_message(root, holder)) from None
            with contextlib.suppress(FileNotFoundError):
                path.unlink()  # stale: its writer is dead; a fresh file (a new inode) is locked next
            continue
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if not same:  # the file was unlinked (released or taken over) between open and flock
            os.close(fd)
            continue
        info = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.strftime("%Y-%m-%dT%H:%M:%S")}
        os.ftruncate(fd, 0)
        os.write(fd, (json.dumps(info) + "\n").encode())
        return fd
    raise RunBusy(_busy_message(root, _holder(path)))


@contextlib.contextmanager
def locked(root: Path) -> Iterator[None]:
    """Hold the run directory's lock (``root/.lock``: pid, host, since) while the body runs.

    Re-entrant within a process. The lock file is removed on the way out.

    Raises:
        RunBusy: another live process holds it; one line naming its pid and host.
    """
    key = root.resolve()
    if key in _HELD:
        _HELD[key][1] += 1
        try:
            yield
        finally:
            _HELD[key][1] -= 1
        return
    fd = _acquire(root)
    _HELD[key] = [fd, 1]
    try:
        yield
    finally:
        del _HELD[key]
        path = root / LOCK_FILE
        with contextlib.suppress(OSError):
            if os.fstat(fd).st_ino == os.stat(path).st_ino:
                path.unlink()
        os.close(fd)


def holds_lock(root: Path) -> bool:
    """Whether this process holds ``root``'s lock."""
    return root.resolve() in _HELD


def writer_alive(root: Path) -> bool:
    """Whether a live process (this one included) holds ``root``'s lock, i.e. is writing the run."""
    try:
        check_unlocked(root)
    except RunBusy:
        return True
    return root.resolve() in _HELD


def check_unlocked(root: Path) -> None:
    """Refuse (RunBusy) when another live process holds ``root``'s lock; take and hold nothing."""
    path = root / LOCK_FILE
    if root.resolve() in _HELD or not path.exists():
        return
    try:
        fd = os.open(path, os.O_RDWR)
    except FileNotFoundError:
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        holder = _holder(path)
        if _alive(holder):
            raise RunBusy(_busy_message(root, holder)) from None
    finally:
        os.close(fd)  # closing drops a flock this probe took
