"""The sim-in-the-loop figure (the paper's Fig. 11) from a run with the scripted person (docs/robot).

    python docs/onrobot_figure.py runs/fig11_siminloop fig11.png

Left: Eq. 2 AEF per iteration, pi_i on iteration i's frames, against the person's filtered labels
(what `deploy --train` logs without a reference policy) and against the noiseless autopilot on
the same states (recomputed from the logged poses; only the simulator can), with the person's
own gap to the autopilot as the floor. Right: retrain time of both heads against |D|, as the run
measured it between iterations, and re-measured here (best of 3, warm start as in the run, and
cold from fresh heads) on the first k blocks of D. Writes the PNG and a JSON of the numbers.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

from imitcli.config import SCHEMAS, validate  # noqa: E402
from imitcli.learn.blocks import load_block  # noqa: E402
from imitcli.learn.policy import Agent, Heads, train_heads  # noqa: E402
from imitcli.runs import RunDir  # noqa: E402
from imitcli.sim import Autopilot, Pose, load_scene  # noqa: E402


def autopilot_steer(poses: np.ndarray, scene, autopilot: Autopilot) -> np.ndarray:
    """The noiseless autopilot's steer at each logged pose."""
    return np.array([autopilot.act(SimpleNamespace(scene=scene, pose=Pose(*p)))[0] for p in poses])


def fit_seconds(heads: Heads, X: np.ndarray, steer: np.ndarray, throttle: np.ndarray, max_iter: int) -> float:
    t0 = time.perf_counter()
    train_heads(heads, X, steer, throttle, seed=0, max_iter=max_iter)
    return time.perf_counter() - t0


def main(run_dir: Path, png: Path) -> None:
    torch.set_num_threads(1)
    run = RunDir(run_dir)
    cfg = validate(OmegaConf.load(run.config_path), SCHEMAS["deploy_train"])
    rows = run.read_metrics()
    n = len(rows)
    scene, autopilot = load_scene(cfg.scene.name), Autopilot(cfg.expert)
    blocks = [load_block(run.dataset_path(i)) for i in range(1, n + 1)]
    vs_labels, vs_autopilot, person_floor = [], [], []
    for b in blocks:
        clean = autopilot_steer(b.poses, scene, autopilot)
        vs_labels.append(float(np.abs(b.agent[:, 0] - b.expert[:, 0]).mean()))
        vs_autopilot.append(float(np.abs(b.agent[:, 0] - clean).mean()))
        person_floor.append(float(np.abs(b.expert[:, 0] - clean).mean()))

    sizes, warm, cold = [], [], []
    for k in range(1, n + 1):
        X = np.concatenate([b.hypervectors for b in blocks[:k]])
        y = np.concatenate([b.expert for b in blocks[:k]]).astype(np.float32)
        w = min(
            fit_seconds(Agent.load(run.policy_path(k - 1)).heads, X, y[:, 0], y[:, 1], cfg.head.max_iter)
            for _ in range(3)
        )
        c = min(
            fit_seconds(Heads(X.shape[1], cfg.head, seed=r), X, y[:, 0], y[:, 1], cfg.head.max_iter) for r in range(3)
        )
        sizes.append(len(X))
        warm.append(w)
        cold.append(c)

    it = np.arange(1, n + 1)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    ax1.plot(it, vs_labels, "o-", label="pi_i vs filtered labels (deploy --train)")
    ax1.plot(it, vs_autopilot, "s-", label="pi_i vs noiseless autopilot")
    ax1.plot(it, person_floor, ":", color="k", label="scripted person vs autopilot (floor)")
    ax1.set(
        xlabel="DAgger iteration i", ylabel="AEF, Eq. 2", title=f"Sim-in-the-loop, {cfg.scene.name}: AEF per iteration"
    )
    ax1.set_ylim(bottom=0)
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=8)
    run_seconds = [float(r["train_seconds"]) for r in rows]
    ax2.plot(sizes, run_seconds, "o-", label="in the run (warm start)")
    ax2.plot(sizes, warm, "s--", label="re-measured, warm start (best of 3)")
    ax2.plot(sizes, cold, "^--", label="re-measured, fresh heads (best of 3)")
    ax2.set(xlabel="|D| (frames)", ylabel="retrain time of both heads (s)", title="Retraining between iterations")
    ax2.set_ylim(bottom=0)
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8)
    fig.savefig(png, dpi=80, bbox_inches="tight")
    numbers = {
        "run": str(run_dir),
        "iteration": it.tolist(),
        "frames_total": sizes,
        "aef_eq2_vs_filtered_labels": vs_labels,
        "aef_eq2_vs_autopilot": vs_autopilot,
        "person_vs_autopilot": person_floor,
        "retrain_seconds_in_run": run_seconds,
        "retrain_seconds_warm_best3": warm,
        "retrain_seconds_cold_best3": cold,
    }
    png.with_suffix(".json").write_text(json.dumps(numbers, indent=1) + "\n")
    for k in range(n):
        print(
            f"{k + 1:2d}  |D|={sizes[k]:5d}  Eq2 vs labels {vs_labels[k]:.4f}  vs autopilot {vs_autopilot[k]:.4f}  "
            f"floor {person_floor[k]:.4f}  retrain: run {run_seconds[k]:.3f} s, warm {warm[k]:.3f} s, "
            f"cold {cold[k]:.3f} s"
        )


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
