"""Progress bars on a terminal for the long steps; nothing extra anywhere else.

One decision, made here: bars are drawn only when stderr is a terminal (and ``TERM`` is not
``dumb`` and ``IMITCLI_PROGRESS`` is not ``0``). Elsewhere :func:`task` hands out a bar whose calls
do nothing, so CI logs keep exactly the line-per-step messages the commands print anyway. Tasks
nest in one live display (a sweep's jobs above a run's frames above pretraining's epochs); the
lines a command prints meanwhile scroll above the bars, and a finished task's bar goes away.

A process started by one that is drawing bars draws none (the terminal is the parent's): the
owner's pid travels to children in ``IMITCLI_PROGRESS_OWNER``.
"""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

from imitcli.memory import memory_stride

if TYPE_CHECKING:
    import numpy as np

T = TypeVar("T")
_OWNER = "IMITCLI_PROGRESS_OWNER"
_lock = threading.RLock()
_live: Any = None  # the rich Progress while any task is open
_open = 0
_starting: Any = None  # the task id of a command's start-up bar, hidden by its first own task


def enabled() -> bool:
    """Whether bars are drawn in this process: stderr is a terminal and no parent is drawing."""
    if os.environ.get("IMITCLI_PROGRESS", "").strip().lower() in ("0", "off", "false", "no"):
        return False
    owner = os.environ.get(_OWNER)
    if owner and owner != str(os.getpid()):
        return False
    return sys.stderr.isatty() and os.environ.get("TERM", "") != "dumb"


class Bar:
    """One task's bar. Without a display (not a terminal) every call does nothing."""

    def __init__(self, progress: Any = None, task_id: Any = None) -> None:
        self._progress, self._id = progress, task_id

    def advance(self, n: float = 1) -> None:
        """n more units done."""
        if self._progress is not None:
            self._progress.advance(self._id, n)

    def update(self, *, completed: float | None = None, total: float | None = None, description: str | None = None):
        """Set what is done, the total (ETA follows it) or the label."""
        if self._progress is not None:
            fields: dict[str, Any] = {"completed": completed, "total": total, "description": description}
            self._progress.update(self._id, **{k: v for k, v in fields.items() if v is not None})
            if description is not None:
                self._progress.refresh()  # a new step is drawn at once, however short it is


def echo(markup: str, width: int = 200) -> None:
    """Print one rich-markup line to stderr: above the bars while they are drawn (another rich Console
    would write past them onto the bar's line), else as a plain line of at most ``width`` columns."""
    from rich.console import Console

    with _lock:
        console = _live.console if _live is not None else Console(stderr=True, width=width)
        console.print(markup, highlight=False)


def _display() -> Any:
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[unit]}"),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=True,
        refresh_per_second=5,
    )


@contextmanager
def task(description: str, total: float | None = None, unit: str = "") -> Iterator[Bar]:
    """A bar for one long step (``total`` None: unknown until :meth:`Bar.update` sets it)."""
    global _live, _open
    if not enabled():
        yield Bar()
        return
    with _lock:
        if _live is None:
            _live = _display()
            _live.start()
            os.environ[_OWNER] = str(os.getpid())
        progress = _live
        if _starting is not None:  # its task holds this display open, so the id is this display's
            progress.update(_starting, visible=False)  # the command's own steps have begun
        task_id = progress.add_task(description, total=total, unit=unit)
        _open += 1
    try:
        yield Bar(progress, task_id)
    finally:
        with _lock:
            progress.refresh()  # the final count is drawn once, however fast the last steps went
            progress.remove_task(task_id)
            _open -= 1
            if _open == 0:
                progress.stop()
                _live = None
                os.environ.pop(_OWNER, None)


@contextmanager
def starting(description: str) -> Iterator[None]:
    """A bar for a command's start-up (imports, checks, building its worlds) that stays until the
    command's first own task begins, so that no start-up step is a silent wait."""
    global _starting
    with task(description) as bar:
        _starting = bar._id
        try:
            yield
        finally:
            _starting = None


def track(items: Iterable[T], description: str, total: int | None = None, unit: str = "") -> Iterator[T]:
    """The items of ``items``, advancing a bar by one per item."""
    with task(description, total, unit) as bar:
        for item in items:
            yield item
            bar.advance()


@contextmanager
def polled(update: Callable[[], None], every_s: float) -> Iterator[None]:
    """Call ``update`` every ``every_s`` seconds from a thread while the block runs, and once at its end."""
    stop = threading.Event()

    def watch() -> None:
        while not stop.wait(every_s):
            update()

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        yield
    finally:
        stop.set()
        watcher.join()
        update()


@dataclass
class Progress:
    """A rich line per iteration: beta, frames, AEF so far."""

    total: int

    def show(self, row: dict[str, Any]) -> None:
        echo(
            f"[bold]iteration {row['iteration']}/{self.total}[/]  beta={float(row['beta']):.3f}  "
            f"|D|={row['frames_total']}  AEF={float(row['aef']):.4f} (expert {float(row['expert_aef']):.4f})  "
            f"Eq.2={float(row['aef_steer']):.3f}  retrain {float(row['train_seconds']):.2f} s  "
            f"rollout {float(row['rollout_fps']):.0f} fps"
        )


class CountedLearner:
    """A learner whose every frame advances a progress bar (the frames within an iteration, on a terminal).

    Every frame an agent drives passes through ``hypervector`` or ``hypervectors`` once.
    """

    def __init__(self, learner: Any, bar: Bar) -> None:
        self.learner, self.bar = learner, bar

    @property
    def memory(self) -> int:
        """The learner's heads' memory."""
        return int(self.learner.memory)

    @property
    def memory_stride(self) -> int:
        """Frames between the hypervectors of the heads' memory (``head.memory_stride``)."""
        return memory_stride(self.learner)

    def hypervector(self, frame: np.ndarray) -> np.ndarray:
        """The learner's hypervector of ``frame``; one frame done."""
        self.bar.advance()
        return self.learner.hypervector(frame)

    def act_hypervector(self, h: np.ndarray) -> tuple[float, float]:
        """The learner's action."""
        return self.learner.act_hypervector(h)

    def hypervectors(self, frames: np.ndarray) -> np.ndarray:
        """The learner's hypervectors of a batch (one CNN call); its real frames done.

        A lock-step tick's batch has a row per world process, and the rows of finished or
        expert-driven episodes are zeros, which no render is; they are not counted.
        """
        self.bar.advance(int(frames.reshape(len(frames), -1).any(axis=1).sum()))
        return self.learner.hypervectors(frames)

    def act_hypervectors(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The learner's actions of a batch."""
        return self.learner.act_hypervectors(X)

    def fit(self, X: np.ndarray, steer: np.ndarray, throttle: np.ndarray, seed: int) -> None:
        """Retrain the learner's heads on D."""
        self.learner.fit(X, steer, throttle, seed)
