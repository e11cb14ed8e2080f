"""Pretraining's big arrays on disk: the rendered frames and the network inputs, written once in
blocks of rows and read back per batch.

A process holds only the batch it reads; the operating system's page cache keeps the rest while
memory is free and gives it back when it is not. The file's blocks are reserved when it is made
(``posix_fallocate``), so a full disk is one clear error before anything is rendered, never a
crash halfway through.
"""

from __future__ import annotations

import contextlib
import mmap
import os
import shutil
import tempfile
import weakref
from pathlib import Path
from typing import Any

import numpy as np

from imitcli.errors import DiskError
from imitcli.runlock import pid_alive

WORK_PREFIX = "pretrain-"


class NoRoom(DiskError):
    """The disk under a row file has not the room to reserve it."""


class RowFile:
    """An ``(N, ...)`` array of ``dtype`` in the file ``path``, its space reserved when made.

    Rows are written with :meth:`write` (from any process: the object pickles as its path, shape and
    dtype) and read with ``file[index]`` (a slice, an int array, a boolean mask, a torch index
    tensor), always as a fresh in-memory copy. ``np.asarray(file)`` reads every row.
    """

    def __init__(self, path: Path, shape: tuple[int, ...], dtype: Any, create: bool = True) -> None:
        self.path, self.shape, self.dtype = Path(path), tuple(int(s) for s in shape), np.dtype(dtype)
        self.row_bytes = int(np.prod(self.shape[1:], dtype=np.int64)) * self.dtype.itemsize
        self._finalizer: Any = None
        if create:
            reserve(self.path, self.nbytes)

    @property
    def nbytes(self) -> int:
        """Bytes of the whole array."""
        return self.row_bytes * self.shape[0]

    def __len__(self) -> int:
        return self.shape[0]

    def __getstate__(self) -> dict[str, Any]:
        return {"path": self.path, "shape": self.shape, "dtype": self.dtype.str}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["path"], state["shape"], state["dtype"], create=False)  # type: ignore[misc]

    def remove_with(self, owner: object, folder: Path) -> None:
        """Remove ``folder`` (this file's own) once ``owner`` is garbage-collected."""
        self._finalizer = weakref.finalize(owner, shutil.rmtree, folder, True)

    def write(self, start: int, rows: np.ndarray) -> None:
        """Rows ``start, start + len(rows)``: written straight into the reserved blocks."""
        rows = np.ascontiguousarray(rows, dtype=self.dtype)
        if rows.shape[1:] != self.shape[1:] or not 0 <= start <= start + len(rows) <= len(self):
            raise ValueError(f"rows {rows.shape} at {start} do not fit {self.shape}")
        data = memoryview(rows.reshape(-1).view(np.uint8))  # type: ignore[arg-type]
        fd = os.open(self.path, os.O_WRONLY)
        try:
            offset, done = start * self.row_bytes, 0
            while done < len(data):
                done += os.pwrite(fd, data[done:], offset + done)
        finally:
            os.close(fd)

    def __getitem__(self, index: Any) -> np.ndarray:
        if hasattr(index, "numpy"):  # a torch index tensor
            index = index.numpy()
        if not self.nbytes:
            return np.empty(self.shape, self.dtype)[index]
        with open(self.path, "rb") as f:
            mm = mmap.mmap(f.fileno(), self.nbytes, access=mmap.ACCESS_READ)
        try:
            return np.array(np.frombuffer(mm, self.dtype).reshape(self.shape)[index])  # a copy: nothing stays mapped
        finally:
            with contextlib.suppress(BufferError):  # a failed index may still point into it: then it closes when freed
                mm.close()

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        out = self[:]
        return out if dtype is None else out.astype(dtype)


def reserve(path: Path, nbytes: int) -> None:
    """Make ``path`` with ``nbytes`` of disk reserved.

    Raises:
        NoRoom: one line naming the folder, the room it needs and the fix; nothing is left behind.
    """
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        if nbytes:
            os.posix_fallocate(fd, 0, nbytes)
    except OSError as exc:
        os.close(fd)
        path.unlink(missing_ok=True)
        raise NoRoom(
            f"no room for pretraining's images: {path.parent} needs {nbytes / 1e9:.2f} GB more free "
            f"({exc.strerror}); free some space or set perception.cache_dir to a larger disk"
        ) from None
    os.close(fd)


def work_folder(parent: Path) -> Path:
    """A fresh folder for one pretraining's row files under ``parent``; the folders of pretrainings
    whose process is gone (a kill -9, a power cut) are removed first."""
    parent.mkdir(parents=True, exist_ok=True)
    for old in parent.glob(f"{WORK_PREFIX}*"):
        pid = old.name[len(WORK_PREFIX) :].split("-")[0]
        if pid.isdigit() and not pid_alive(int(pid)):
            shutil.rmtree(old, ignore_errors=True)
    return Path(tempfile.mkdtemp(prefix=f"{WORK_PREFIX}{os.getpid()}-", dir=parent))
