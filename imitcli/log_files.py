"""Hydra's own log files (``<run>/hydra_app.log``) on a full or read-only disk.

Hydra's job logging appends every record of the root logger to a file in the job's folder through
a ``logging.FileHandler``. When a write of it fails, logging prints ``--- Logging error ---`` and a
traceback for each record and lets the program go on (73 of them in a smoke run with
``hydra.verbose=true`` on a full disk, exit 0). The log holds no result of a run, so
:func:`guard_log_files` makes each of these handlers stop at its first write that the disk
refuses, with one ``warning:`` line naming the file and the cause; the command goes on. When the
full disk is the run's own, its next write of a result fails in one line and the status says
failed, as for any full disk (:mod:`imitcli.storage`); should the log have taken the last bytes
that the status needs, the run empties its own log to make room (:func:`empty_logs_under`): a
run's status outranks its log. Other logging errors are left to logging.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from pathlib import Path

from imitcli.storage import disk_error


def _loggers() -> list[logging.Logger]:
    return [
        logging.getLogger(),
        *(v for v in logging.Logger.manager.loggerDict.values() if isinstance(v, logging.Logger)),
    ]


def _stop_on_disk_error(handler: logging.FileHandler) -> None:
    default = handler.handleError

    def handle_error(record: logging.LogRecord) -> None:
        exc = sys.exc_info()[1]
        error = disk_error(Path(handler.baseFilename), exc) if exc is not None else None
        if error is None:
            default(record)
            return
        handler.addFilter(lambda _: False)  # no more records (a closed FileHandler would reopen its file)
        with contextlib.suppress(OSError, ValueError):  # what is still buffered cannot be written either
            handler.close()
        print(f"warning: {error}; the log stops here, the command goes on", file=sys.stderr)

    handler.handleError = handle_error  # type: ignore[method-assign]


def guard_log_files() -> list[Path]:
    """Make every file handler of the logging tree stop with one warning line at a failed write.

    Returns the files guarded. Called at the start of each Hydra job (Hydra configures its job
    logging afresh for every job of a sweep)."""
    guarded: list[Path] = []
    for logger in _loggers():
        for handler in logger.handlers:
            if isinstance(handler, logging.FileHandler) and not getattr(handler, "_imitcli_guarded", False):
                _stop_on_disk_error(handler)
                handler._imitcli_guarded = True  # type: ignore[attr-defined]
                guarded.append(Path(handler.baseFilename))
    return guarded


def empty_logs_under(folder: Path) -> list[Path]:
    """Stop every log file handler writing inside ``folder`` and empty its file (room on a full disk).

    Returns the files emptied."""
    root = folder.resolve()
    emptied: list[Path] = []
    for logger in _loggers():
        for handler in logger.handlers:
            if not isinstance(handler, logging.FileHandler):
                continue
            path = Path(handler.baseFilename)
            if root not in path.resolve().parents or path in emptied:
                continue
            handler.addFilter(lambda _: False)
            with contextlib.suppress(OSError, ValueError):
                handler.close()
            with contextlib.suppress(OSError):
                os.truncate(path, 0)
                emptied.append(path)
    return emptied
