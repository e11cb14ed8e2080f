"""Writing files: one atomic path for every write, and a full or read-only disk as one line.

Every file is written to a temporary name beside its target (``.<name>.<pid>.tmp``) and renamed
over it once complete and synced, so a reader (or a run killed with kill -9) never sees half a
file; the temporary is removed on any error. A write that fails because the disk is full, the file
system is read-only or access is denied raises :class:`imitcli.errors.DiskError`: one line naming
the path, the free space and what to do. torch reports a full disk as a ``RuntimeError`` without
an errno (``basic_ios::clear``, ``unexpected pos ...``), so a failed write is also checked against
the free space left beside the temporary before it is removed.
"""

from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import shutil
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from imitcli.errors import DiskError

NO_SPACE = (errno.ENOSPC, errno.EDQUOT)
NOT_WRITABLE = (errno.EROFS, errno.EACCES, errno.EPERM)
# A write that failed with less than this left beside it failed because the disk is full.
NEARLY_FULL = 1 << 20


def size_text(n: float) -> str:
    """Bytes as a short human size: ``0 B``, ``812 kB``, ``2.0 MB``, ``64 GB``."""
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if n < 1000 or unit == "TB":
            return f"{n:.0f} {unit}" if unit in ("B", "kB") or n >= 100 else f"{n:.1f} {unit}"
        n /= 1000
    raise AssertionError("unreachable")


def _existing(path: Path) -> Path:
    """``path`` or its nearest existing parent (what disk_usage and access can look at)."""
    path = path.absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _usage(path: Path) -> tuple[int, int]:
    """(free, total) bytes of the file system that holds (or would hold) ``path``; -1s when unknown."""
    try:
        usage = shutil.disk_usage(_existing(path))
    except OSError:
        return -1, -1
    return usage.free, usage.total


def free_bytes(path: Path) -> int:
    """Free bytes on the file system that holds (or would hold) ``path``; -1 when unknown."""
    return _usage(path)[0]


def _errno(exc: BaseException) -> int | None:
    """The errno of the first OSError in ``exc``'s chain (causes and contexts), if any."""
    seen: set[int] = set()
    current: BaseException | None = exc
    while current is not None and id(current) not in seen:
        seen.add(id(current))
        if isinstance(current, OSError) and current.errno is not None:
            return current.errno
        current = current.__cause__ or current.__context__
    return None


def disk_error(path: Path, exc: BaseException, free: int | None = None, option: str = "") -> DiskError | None:
    """The one-line error for a write of ``path`` that raised ``exc``; None when the disk is not why.

    ``free``: the free bytes measured while the failed temporary still existed (default: now).
    ``option``: how to choose another place (``hydra.run.dir=DIR``), named in the advice.
    """
    elsewhere = f" ({option})" if option else ""
    code = _errno(exc)
    free = free_bytes(path) if free is None else free
    if code is None and isinstance(exc, RuntimeError) and 0 <= free < NEARLY_FULL:
        code = errno.ENOSPC  # torch's writer lost the errno
    if code in NO_SPACE:
        total = _usage(path)[1]
        of = f" of {size_text(total)}" if total > 0 else ""
        return DiskError(
            f"cannot write {path}: no space left on the device ({size_text(max(free, 0))} free{of}); "
            f"free some space there or write to another disk{elsewhere}"
        )
    if code == errno.EROFS:
        return DiskError(
            f"cannot write {path}: the file system is read-only; write to another folder{elsewhere} "
            "or remount it read-write"
        )
    if code in (errno.EACCES, errno.EPERM):
        return DiskError(
            f"cannot write {path}: permission denied; write to a folder you own{elsewhere} or fix its permissions"
        )
    return None


@contextlib.contextmanager
def disk_errors(path: Path) -> Iterator[None]:
    """Turn a full, read-only or forbidden disk met while writing ``path`` into :class:`DiskError`."""
    try:
        yield
    except DiskError:
        raise
    except (OSError, RuntimeError) as exc:
        error = disk_error(path, exc)
        if error is None:
            raise
        raise error from None


@contextlib.contextmanager
def atomic_path(path: Path, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success, sync it and rename it over ``path``.

    The temporary (``.<name>.<pid>.tmp``, then ``suffix`` for writers that pick a format by it)
    is removed whatever happens. Raises DiskError for a full, read-only or forbidden disk (the
    body's own error, torch's included, or the sync's or the rename's).
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp{suffix}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except (OSError, RuntimeError) as exc:
        error = disk_error(path, exc, free_bytes(tmp))  # measured before the temporary goes
        if error is None:
            raise
        raise error from None
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()


def write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON, atomically."""
    write_text(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


# What reading a missing, truncated or garbage ``.npz`` raises (np.load and its arrays).
NPZ_UNREADABLE = (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile)


def write_npz(path: Path, compressed: bool = False, **arrays: np.ndarray) -> None:
    """Write arrays to an ``.npz`` file atomically."""
    buffer = io.BytesIO()
    save = np.savez_compressed if compressed else np.savez
    save(buffer, **arrays)  # type: ignore[arg-type]
    write_bytes(path, buffer.getvalue())


def check_writable(folder: Path, option: str = "") -> None:
    """Refuse up front (DiskError) when ``folder`` cannot be written: a read-only or forbidden
    place, or a disk with less than a MB free. Makes nothing: a folder that does not exist yet is
    judged by its nearest existing parent, where it would be made.

    ``option`` says how to choose another place, for the advice (e.g. ``hydra.run.dir=DIR``).
    """
    where = _existing(folder)
    if not where.is_dir():
        other = f"choose another place {option}".strip()
        raise DiskError(f"cannot write {folder}: {where} is a file, not a folder; {other}")
    probe = where / f".imitcli-probe.{os.getpid()}.tmp"
    try:
        probe.write_bytes(b"")
    except OSError as exc:
        error = disk_error(folder, exc, option=option)
        if error is None:
            raise
        raise error from None
    finally:
        with contextlib.suppress(OSError):
            probe.unlink()
    free = free_bytes(folder)
    if 0 <= free < NEARLY_FULL:
        error = disk_error(folder, OSError(errno.ENOSPC, "no space"), free, option)
        assert error is not None
        raise error
