"""The comparison figures of `imitcli report`: AEF per iteration, one line per variant, mean and
95% band over seeds, with the expert's level drawn; and the same relative to the expert's AEF on
the same (seed, episode) starts (``floor.png``: difference and ratio), which takes the start poses'
difficulty out of the bands.

Colours follow the variants' order in the sweep (the grid order), so the same variant has the same
colour in the Eq. 1 and Eq. 2 figures, and a variant keeps its colour as long as the grid keeps it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib
import numpy as np

if TYPE_CHECKING:
    from imitcli.report.pairwise import Units

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from imitcli.report.paired import band, relative_to_floor  # noqa: E402
from imitcli.report.summary import Run, curve  # noqa: E402
from imitcli.runs import atomic_path  # noqa: E402

YLABEL = {
    "aef": "AEF, Eq. (1): collision + other lane + off road, per frame",
    "aef_steer": "AEF, Eq. (2): |steer − expert steer|, per frame",
}
AEF_MAX = 2.0  # x1 + x2 + x3 <= 2 per frame (Eq. 1); |steer difference| <= 2 (Eq. 2)
FLOOR_LABEL = {"aef": "expert (floor)", "aef_steer": "expert (0 by definition)"}


def plot_floor_relative(units: Sequence[Units], variants: Sequence[str], path: Path, title: str) -> None:
    """Each variant's AEF against the expert's on the same (seed, episode) starts: the difference
    (left) and the ratio (right), mean and 95% band over seeds of the per-seed episode means."""
    palette = colours(variants)
    fig, axes = plt.subplots(1, 2, figsize=(10.0, 4.0))
    for u in units:
        seeds = sorted(u.agent)
        if not seeds:
            continue
        e = min(u.agent[s].shape[0] for s in seeds)
        agent = np.stack([u.agent[s][:e, : u.iterations.size] for s in seeds])
        expert = np.stack([u.expert[s][:e] for s in seeds])
        x = u.iterations.astype(float)
        for ax, per_seed, floor in zip(axes, relative_to_floor(agent, expert), (-AEF_MAX, 0.0), strict=True):
            mean, lo, hi = band(per_seed)
            lo = np.maximum(lo, floor)  # neither can go below its floor: a few seeds' t band would
            label = f"{u.variant} ({len(seeds)} seeds x {e} episodes)"
            ax.plot(x, mean, "o-", ms=3, lw=1.5, color=palette.get(u.variant, "k"), label=label)
            ax.fill_between(x, lo, hi, color=palette.get(u.variant, "k"), alpha=0.18, lw=0)
    for ax, level, ylabel in zip(
        axes, (0.0, 1.0), ("AEF − expert AEF, same starts", "AEF / expert AEF, same starts"), strict=True
    ):
        ax.axhline(level, ls="--", color="k", lw=1.2, label="expert (floor)")
        ax.set_xlabel("DAgger iteration i")
        ax.set_ylabel(ylabel, fontsize=8)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)


def colours(variants: Sequence[str]) -> dict[str, str]:
    """A fixed colour per variant, by its position in the grid (matplotlib's tab10 cycle)."""
    return {v: f"C{i % 10}" for i, v in enumerate(variants)}


def plot_metric(runs: Sequence[Run], variants: Sequence[str], metric: str, path: Path, title: str) -> None:
    """Write one figure of ``metric`` per iteration for every variant of ``runs`` (finished runs only)."""
    done = [r for r in runs if r.complete]
    palette = colours(variants)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for variant in variants:
        group = [r for r in done if r.variant == variant]
        if not group:
            continue
        c = curve(group, metric)
        x = c.index.to_numpy(dtype=float)
        ax.plot(x, c["mean"], "o-", ms=3, lw=1.5, color=palette[variant], label=f"{variant} (n={len(group)})")
        if len(group) > 1:
            # Both AEFs lie in [0, 2]; a band of two seeds (t = 12.7) would otherwise dwarf the means.
            lo, hi = c["lo"].clip(0.0, AEF_MAX), c["hi"].clip(0.0, AEF_MAX)
            ax.fill_between(x, lo, hi, color=palette[variant], alpha=0.18, lw=0)
    if done:
        if metric == "aef":
            floor = curve(done, "expert_aef")["mean"]
            ax.plot(floor.index, floor, "--", color="k", lw=1.2, label=FLOOR_LABEL[metric])
        else:
            ax.axhline(0.0, ls="--", color="k", lw=1.2, label=FLOOR_LABEL[metric])
    ax.set_xlabel("DAgger iteration i")
    ax.set_ylabel(YLABEL[metric], fontsize=8)
    ax.set_title(title, fontsize=9)
    ax.set_ylim(bottom=0.0)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)
