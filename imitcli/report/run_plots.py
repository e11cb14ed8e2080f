"""The plots of one training run: AEF per iteration and head weights (trajectories: imitcli.sim.topdown)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from imitcli.runs import atomic_path  # noqa: E402


def _save(fig: Any, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)


def plot_aef(rows: Sequence[dict[str, Any]], path: Path, title: str) -> None:
    """AEF (Eq. 1) of the evaluation per iteration, its components, the expert floor and Eq. 2."""
    it = np.array([int(r["iteration"]) for r in rows])
    text = ("iteration", "train_condition")
    col = {k: np.array([float(r[k]) for r in rows]) for k in rows[0] if k not in text}
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    ax1.plot(it, col["aef"], "o-", color="C0", label="agent (evaluation)")
    ax1.plot(it, col["train_aef"], ".--", color="C1", alpha=0.7, label="pi_mix (training rollout)")
    ax1.plot(it, col["expert_aef"], "-", color="k", lw=1, label="expert (floor)")
    ax1.stackplot(
        it,
        col["aef_collision"],
        col["aef_other_lane"],
        col["aef_offroad"],
        colors=("C3", "C2", "C4"),
        alpha=0.2,
        labels=("x1 collision", "x2 other lane", "x3 off road"),
    )
    ax1.set(xlabel="DAgger iteration i", ylabel="AEF, Eq. 1 (errors per frame)", title=title)
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3)
    ax2.plot(it, col["aef_steer"], "o-", color="C0", label="agent (evaluation)")
    ax2.plot(it, col["train_aef_steer"], ".--", color="C1", alpha=0.7, label="pi_i on training states")
    ax2.set(xlabel="DAgger iteration i", ylabel="AEF, Eq. 2 (mean |steer - expert|)", title="Steering gap")
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    _save(fig, path)


def plot_head_images(images: Sequence[tuple[str, np.ndarray]], path: Path) -> None:
    """Head weights as images (the paper's Figs. 12-13), one panel per (label, 2-D array)."""
    fig, axes = plt.subplots(1, len(images), figsize=(3.2 * len(images), 3.4), squeeze=False)
    for ax, (label, img) in zip(axes[0], images, strict=True):
        lim = float(np.abs(img).max()) or 1.0
        shown = ax.imshow(img, cmap="coolwarm", vmin=-lim, vmax=lim)
        ax.set_title(label, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
        fig.colorbar(shown, ax=ax, fraction=0.046)
    _save(fig, path)


def weight_image(weights: np.ndarray) -> np.ndarray:
    """Lay D head weights out as an image (32x32 for D = 1024; the squarest factorisation otherwise)."""
    w = np.asarray(weights, dtype=np.float32).ravel()
    rows = int(np.sqrt(len(w)))
    while len(w) % rows:
        rows -= 1
    return w.reshape(rows, len(w) // rows)


def plot_scene_aef(rows: Sequence[dict[str, Any]], names: Sequence[str], path: Path, title: str) -> None:
    """A multi-scene run: the evaluation AEF on each scene per iteration (one line each), experts dashed."""
    it = np.array([int(r["iteration"]) for r in rows])
    fig, ax = plt.subplots(figsize=(7, 4))
    for k, name in enumerate(names):
        colour = f"C{k % 10}"
        ax.plot(it, [float(r[f"aef@{name}"]) for r in rows], "o-", ms=3, color=colour, label=name)
        ax.plot(it, [float(r[f"expert_aef@{name}"]) for r in rows], "--", lw=1, color=colour, alpha=0.7)
    ax.plot(it, [float(r["aef"]) for r in rows], "-", color="k", lw=1.5, label="mean over scenes")
    stages = sorted({int(r["stage"]) for r in rows})
    for s in stages[1:]:
        start = min(int(r["iteration"]) for r in rows if int(r["stage"]) == s)
        ax.axvline(start - 0.5, color="0.6", lw=0.8)
    ax.set(xlabel="DAgger iteration (dashed: the expert from the same starts)", ylabel="AEF, Eq. 1", title=title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    _save(fig, path)
