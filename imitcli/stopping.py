"""How a command stops: SIGTERM as Ctrl-C, and child processes that end with their parent.

SIGTERM is what ``scancel``, ``timeout``, systemd and ``docker stop`` send. Python's default
action for it ends the process at once: no ``finally`` runs, so a run stays ``running`` in its
status.json and forked children (render workers, world processes) live on. Here SIGTERM raises
:class:`Terminated`, a KeyboardInterrupt, in the main thread, so everything that handles Ctrl-C
(the run marked ``interrupted`` with its resume line, world processes and render workers closed)
handles SIGTERM the same way. Children ignore both signals (their parent ends them) and have the
kernel kill them when their parent dies, even by SIGKILL (Linux' PR_SET_PDEATHSIG).

A signal's KeyboardInterrupt can be lost: Python prints "Exception ignored ..." and goes on when it
is raised inside a weakref callback (importlib's module locks, as a module is imported), a
``__del__`` or an at-fork handler, and the run then drove to its end and exited 0. So both signals
are also noted, and :func:`raise_if_lost` (each frame the loop drives, each wait on a worker)
raises a noted one again until the command has handled it (:func:`handled`).
"""

from __future__ import annotations

import contextlib
import ctypes
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Executor, ProcessPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from types import FrameType
from typing import Any, TypeVar

T = TypeVar("T")
POLL_S = 0.2  # how long the main thread waits in one go on a worker: the delay before it acts on a signal
EXIT_TERMINATED = 128 + signal.SIGTERM  # what a shell reports for a process ended by SIGTERM
_PR_SET_PDEATHSIG = 1  # prctl(2)


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived: handled wherever Ctrl-C is, and reported as ``terminated (SIGTERM)``."""


_noted: list[int] = []  # Ctrl-C and SIGTERM that arrived and the command has not handled yet


def _raise_terminated(signum: int, _frame: FrameType | None) -> None:
    # One SIGTERM is enough: `timeout` sends it to the process and to its group, so a second one
    # often follows at once, and it must not break into the clean-up the first one started.
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _noted.append(signum)
    raise Terminated


def _raise_interrupt(signum: int, _frame: FrameType | None) -> None:
    _noted.append(signum)
    raise KeyboardInterrupt


def raise_if_lost() -> None:
    """Raise again a Ctrl-C or SIGTERM that arrived and was not handled: its KeyboardInterrupt was
    lost where Python ignores exceptions (see the module). A cheap check for every loop's step."""
    if _noted:
        raise Terminated if signal.SIGTERM in _noted else KeyboardInterrupt


def handled() -> None:
    """The command has handled the Ctrl-C or SIGTERM it was stopped by (:func:`raise_if_lost` is quiet again)."""
    _noted.clear()


def sigterm_as_interrupt() -> Callable[[], None]:
    """From now on SIGTERM raises :class:`Terminated` in the main thread, and both it and Ctrl-C are
    noted for :func:`raise_if_lost` (a no-op in another thread).

    Returns what puts the previous handlers back (for a command run inside another program, as
    the tests' CliRunner does: that program's own signal handling comes back afterwards).
    """
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    previous_int = signal.getsignal(signal.SIGINT)
    if previous_int is signal.default_int_handler:  # a command's start: not when nested, nor where Ctrl-C is ignored
        handled()  # a signal another command in this process handled is not this one's
        signal.signal(signal.SIGINT, _raise_interrupt)

    def restore() -> None:
        # Once fired, SIGTERM stays ignored: the clean-up it started goes on to the exit.
        if signal.getsignal(signal.SIGTERM) is _raise_terminated:
            signal.signal(signal.SIGTERM, previous)
        if signal.getsignal(signal.SIGINT) is _raise_interrupt and previous_int is signal.default_int_handler:
            signal.signal(signal.SIGINT, previous_int)

    return restore


@contextlib.contextmanager
def sigterm_interrupts() -> Iterator[None]:
    """:func:`sigterm_as_interrupt` for the block, the previous handler put back after it."""
    restore = sigterm_as_interrupt()
    try:
        yield
    finally:
        restore()


def stop_reason(exc: BaseException) -> str:
    """How the user stopped the command, for status.json and the message: Ctrl-C or SIGTERM."""
    return "SIGTERM" if isinstance(exc, Terminated) else "the user (Ctrl-C)"


def stop_note(exc: BaseException) -> str:
    """What the ``interrupted`` line adds after a SIGTERM (nothing after a Ctrl-C, which the user saw)."""
    return " by SIGTERM" if isinstance(exc, Terminated) else ""


def exit_status(exc: BaseException) -> int:
    """130 after Ctrl-C, 143 after SIGTERM, as a shell reports a process ended by either."""
    return EXIT_TERMINATED if isinstance(exc, Terminated) else 130


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """Hold Ctrl-C and SIGTERM back while children are forked, and deliver them once they are.

    A KeyboardInterrupt raised inside the interpreter's at-fork handlers (logging's lock release)
    is printed as "Exception ignored ..." and lost: the run went on to the end, exit 0. Here the
    signals are only noted while forking (a forked child inherits the note-taking handler until it
    calls :func:`in_child_process`) and raised again afterwards, under the previous handlers.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    kinds = (signal.SIGINT, signal.SIGTERM)
    previous = {s: signal.signal(s, lambda signum, _frame: caught.append(signum)) for s in kinds}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        for signum in dict.fromkeys(caught):
            signal.raise_signal(signum)


def in_child_process() -> None:
    """In a forked child: Ctrl-C and SIGTERM are the parent's to handle, and the child dies with it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)


@contextlib.contextmanager
def killed_on_error(pool: ProcessPoolExecutor) -> Iterator[ProcessPoolExecutor]:
    """``pool`` shut down on the way out; on an error (Ctrl-C, SIGTERM) its workers are killed first.

    A plain ``with pool`` waits for every task already handed out to finish: a Ctrl-C during
    rendering waited for the workers to render everything. Python has no public way to end the
    workers before 3.14's ``terminate_workers()``, so this reaches into the pool: a worker killed
    while it sends its frames leaves half a message in the result pipe, and the pool's reader
    thread (which shutdown and the interpreter's exit both join) would wait for the rest forever,
    since this process holds the pipe's write end too. That end is closed first: the half message
    then reads as end-of-file, the pool counts itself broken and its threads end.
    """
    try:
        yield pool
    except BaseException:
        result_queue = getattr(pool, "_result_queue", None)
        if result_queue is not None:
            result_queue._writer.close()
        for proc in list((getattr(pool, "_processes", None) or {}).values()):
            with contextlib.suppress(OSError):
                proc.kill()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def map_interruptible(pool: Executor, fn: Callable[..., T], *iterables: Iterable[Any]) -> Iterator[T]:
    """``pool.map(fn, *iterables)``, whose waits a signal can break into within :data:`POLL_S`.

    Python runs a signal's handler in the main thread, and the kernel may deliver the signal to
    any thread: when the pool's own threads take it, a main thread blocked without a timeout on a
    result (as ``pool.map``'s is) only acts on it once that result comes, seconds later.
    """
    # A process pool forks its workers in the first submits: a signal that came during a fork would
    # be lost in the interpreter's at-fork handlers (see signals_deferred), and the renders go on.
    with signals_deferred():
        futures = [pool.submit(fn, *args) for args in zip(*iterables, strict=True)]
    try:
        for future in futures:
            while True:
                raise_if_lost()
                try:
                    yield future.result(timeout=POLL_S)
                    break
                except FutureTimeout:
                    continue
    finally:
        for future in futures:
            future.cancel()
