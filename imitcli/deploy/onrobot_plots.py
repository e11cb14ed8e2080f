"""The plots of an on-robot (or sim-in-the-loop) run: Eq. 2 AEF, retrain time against |D|, heads, paths.

``plots/aef.png`` (Eq. 2 per iteration, as the paper's Fig. 11), ``plots/retrain.png`` (seconds
to retrain the heads against the size of D), ``plots/head_weights.png`` (pi_0 and the last
policy, Figs. 12-13) and, in the simulator, ``plots/trajectories.png`` (the iterations' paths).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from imitcli.report.run_plots import _save, plot_head_images, weight_image  # noqa: E402
from imitcli.runs import RunDir  # noqa: E402


def _col(rows: Sequence[dict[str, Any]], key: str) -> np.ndarray:
    return np.array([float(r[key]) for r in rows])


def plot_aef_eq2(rows: Sequence[dict[str, Any]], path: Any, title: str) -> None:
    """Eq. 2 AEF of pi_i on iteration i's frames, and beta, per iteration."""
    it = _col(rows, "iteration")
    fig, ax = plt.subplots(figsize=(6.5, 4))
    ax.plot(it, _col(rows, "aef"), "o-", color="C0", label=f"AEF, Eq. 2 (pi_i vs {rows[0]['aef_against']})")
    ax.plot(it, _col(rows, "beta"), ":", color="0.5", label="beta (expert share)")
    ax.set(xlabel="DAgger iteration i", ylabel="mean |steer_agent - steer_expert|", title=title)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, path)


def plot_retrain(rows: Sequence[dict[str, Any]], path: Any) -> None:
    """Seconds to retrain both heads on all of D, against |D|."""
    fig, ax = plt.subplots(figsize=(5.5, 4))
    ax.plot(_col(rows, "frames_total"), _col(rows, "train_seconds"), "o-", color="C2")
    ax.set(xlabel="|D| (frames)", ylabel="retrain time (s)", title="Head retraining between iterations")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    _save(fig, path)


def head_weights(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(steering, throttle) per-feature weights in hypervector units of a saved policy (.onnx or .pt)."""
    if path.suffix.lower() == ".onnx":
        from imitcli.deploy.numpy_heads import NumpyHeads
        from imitcli.deploy.onnx_policy import OnnxPolicy

        heads = NumpyHeads.from_onnx(OnnxPolicy(path).model, f"policy {path}")
        return heads.input_weights("steer"), heads.input_weights("throttle")
    from imitcli.learn.policy import Agent

    torch_heads = Agent.load(path).heads
    return torch_heads.input_weights("steer"), torch_heads.input_weights("throttle")


def plot_run(run: RunDir, rows: Sequence[dict[str, Any]], sim: Any | None) -> None:
    """All plots of the run into ``run/plots``; ``sim`` is the SimWorld of a rehearsal (None on a robot)."""
    if not rows:
        return
    plots = run.plots_dir()
    plot_aef_eq2(rows, plots / "aef.png", "On-robot DAgger: AEF per iteration")
    plot_retrain(rows, plots / "retrain.png")
    last = len(rows)
    before, after = head_weights(run.policy_path(0)), head_weights(run.policy_path(last))
    plot_head_images(
        [
            ("steering head, pi_0", weight_image(before[0])),
            (f"steering head, pi_{last}", weight_image(after[0])),
            ("throttle head, pi_0", weight_image(before[1])),
            (f"throttle head, pi_{last}", weight_image(after[1])),
        ],
        plots / "head_weights.png",
    )
    if sim is not None:
        from imitcli.learn.blocks import load_block
        from imitcli.sim.topdown import plot_trajectories

        chosen = sorted({1, max(1, last // 2), last})
        lines = [(f"iteration {i}", load_block(run.dataset_path(i)).poses[:, :2]) for i in chosen]
        plot_trajectories(sim.scene, lines, plots / "trajectories.png", "Paths driven by pi_mix")
