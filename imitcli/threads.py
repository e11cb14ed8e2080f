"""How many torch threads a command's CNN gets: one rule for every command.

torch starts one thread per core and its threads spin-wait between calls. Beside other busy
processes that is the worst choice: the spinning threads take the cores the renderers (and the
other programs) need, and a 2-thread CNN on two busy cores ran ``imitcli drive`` at 0.15x its idle
speed, where one thread keeps about 0.6x. So a command uses the cores that are free: those this
process may run on (``os.sched_getaffinity``), less the world processes it starts itself, less the
cores other programs keep busy now (measured over a tenth of a second from ``/proc/stat``), at
least one. ``threads=N`` (N > 0) overrides the rule, and so does ``OMP_NUM_THREADS`` when it is set
(a launcher that already divided the cores, such as ``hydra/launcher=parallel``).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

SAMPLE_S = 0.1
# A core counts as busy when other programs used more than this share of it during the sample.
_BUSY_SHARE = 0.5


def usable_cores() -> int:
    """Cores this process may run on (its affinity mask; all cores where that is unknown)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _cpu_times() -> tuple[float, float] | None:
    """(busy, total) jiffies of all cores from /proc/stat; None where there is none."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
    except OSError:
        return None
    values = [float(v) for v in fields[:8]]
    idle = values[3] + (values[4] if len(values) > 4 else 0.0)  # idle + iowait
    return sum(values) - idle, sum(values)


def _own_jiffies() -> float:
    """CPU time of this process so far, in jiffies (to leave it out of the busy count)."""
    times = os.times()
    return (times.user + times.system) * os.sysconf("SC_CLK_TCK")


def busy_cores(sample_s: float = SAMPLE_S) -> float:
    """How many cores other programs keep busy now: /proc/stat over ``sample_s``, else the load average."""
    first, own = _cpu_times(), _own_jiffies()
    if first is None:
        try:
            return max(0.0, os.getloadavg()[0])
        except OSError:
            return 0.0
    time.sleep(sample_s)
    second, own = _cpu_times(), _own_jiffies() - own
    assert second is not None
    busy, total = second[0] - first[0] - own, second[1] - first[1]
    if total <= 0:
        return 0.0
    return max(0.0, busy / total * (os.cpu_count() or 1))


def free_cores(world_processes: int = 0, busy: float | None = None) -> int:
    """Cores left for this process's CNN: usable ones less ``world_processes`` and the busy ones, at least 1."""
    if busy is None:
        busy = busy_cores()
    taken = int(busy + (1.0 - _BUSY_SHARE))  # a core counts once another program uses half of it
    return max(1, usable_cores() - world_processes - taken)


def choose_threads(requested: int = 0, world_processes: int = 0) -> int:
    """torch threads for a command: ``requested`` if > 0, else OMP_NUM_THREADS if set, else the free cores."""
    if requested > 0:
        return int(requested)
    env = os.environ.get("OMP_NUM_THREADS", "").strip()
    if env.isdigit() and int(env) > 0:
        return int(env)
    return free_cores(world_processes)


def apply_threads(requested: int = 0, world_processes: int = 0) -> int:
    """Set torch's thread count by :func:`choose_threads` and return it (imports torch)."""
    import torch

    n = choose_threads(requested, world_processes)
    torch.set_num_threads(n)
    return n
