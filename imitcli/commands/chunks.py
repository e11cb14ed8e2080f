"""`imitcli sweep ... --chunk K/N`: one of N consecutive parts of a sweep's grid, run into the sweep's own
folder, so that a sweep of days is run a part at a time, on one machine or several.

Chunk K of N holds jobs ``(K - 1) * J // N`` to ``K * J // N - 1`` of the J jobs, in the grid's own
order, with the job numbers and run directories the whole sweep gives them. So the chunks of a
sweep, in any order and on any machines writing to one folder, leave the folder that the whole
sweep leaves, and `imitcli report` reads whatever part of it has finished.

The grid is Hydra's, and so is the sweep: Hydra's basic sweeper goes through the whole grid, and
its launcher (basic, joblib, local cluster, SLURM) is handed only the jobs of the chunk, with their
numbers in the whole grid (:func:`launching_only`).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from imitcli.errors import ConfigError


@dataclass(frozen=True)
class Chunk:
    """Part ``k`` (1-based) of ``n`` consecutive parts of a grid."""

    k: int
    n: int

    def jobs(self, total: int) -> range:
        """The job numbers (0-based, in the grid's order) of this part of a grid of ``total`` jobs."""
        return range((self.k - 1) * total // self.n, self.k * total // self.n)

    def __str__(self) -> str:
        return f"{self.k}/{self.n}"


def parse_chunk(text: str) -> Chunk:
    """``K/N`` as a :class:`Chunk`.

    Raises:
        ConfigError: not two whole numbers with 1 <= K <= N (one line naming the fix).
    """
    head, _, tail = text.partition("/")
    try:
        k, n = int(head), int(tail)
    except ValueError:
        k = n = 0
    if not (1 <= k <= n):
        raise ConfigError(
            f"config error: --chunk {text}: give K/N with 1 <= K <= N, e.g. --chunk 3/8 for the third of eight parts"
        )
    return Chunk(k, n)


@contextmanager
def launching_only(wanted: range) -> Iterator[None]:
    """Within it, every launcher Hydra makes (the sweeper makes one) launches only the jobs whose
    numbers in the whole grid are in ``wanted``, each with that number."""
    from hydra.core.plugins import Plugins

    made = Plugins.instantiate_launcher

    def instantiate_launcher(self: Plugins, *args: Any, **kwargs: Any) -> Any:
        return _ChunkLauncher(made(self, *args, **kwargs), wanted)

    Plugins.instantiate_launcher = instantiate_launcher  # type: ignore[method-assign]
    try:
        yield
    finally:
        Plugins.instantiate_launcher = made  # type: ignore[method-assign]


class _ChunkLauncher:
    """A launcher that passes on only the jobs of a batch whose numbers are in ``wanted``."""

    def __init__(self, launcher: Any, wanted: range) -> None:
        self.launcher, self.wanted = launcher, wanted

    def launch(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> Sequence[Any]:
        """Launch the batch's jobs that are in the chunk: a batch is consecutive, so is its part."""
        first = max(initial_job_idx, self.wanted.start)
        last = min(initial_job_idx + len(job_overrides), self.wanted.stop)
        if first >= last:
            return []
        return list(self.launcher.launch(job_overrides[first - initial_job_idx : last - initial_job_idx], first))
