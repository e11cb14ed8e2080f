"""The forgetting matrix of sequential multi-scene runs, and their backward transfer.

A run with ``dagger.scene_order=sequential`` trains N iterations on scene 1, then N on scene 2, and
evaluates on every scene after every iteration (``aef@<scene>`` in metrics.csv). Its forgetting
matrix M has a row per training stage (the row of metrics.csv that ends it, iteration s * N) and a
column per evaluated scene: M[s, j] is the AEF on scene j after finishing scene s. Backward
transfer is how much a finished task got worse by the end (Lopez-Paz and Ranzato's BWT with the
sign flipped, because a lower AEF is better):

    BWT = mean over j < S of (M[S, j] - M[j, j])      (> 0: forgot; < 0: later scenes helped)

`imitcli report` writes ``forgetting.csv`` (one row per run, stage and scene), ``forgetting.md``
(each variant's mean matrix, every run's BWT, each variant's mean BWT with its 95% band) and
``forgetting.png`` (a heatmap of each variant's mean matrix).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from imitcli.report.summary import Run, _mean_ci
from imitcli.runs import atomic_path, write_text

PREFIX = "aef@"


@dataclass
class Forgetting:
    """One sequential run's forgetting matrix (stages x evaluated scenes) and its backward transfer."""

    run: Run
    scenes: list[str]
    matrix: np.ndarray

    @property
    def bwt(self) -> float:
        """Backward transfer: mean over finished scenes of (AEF at the end - AEF when it was finished)."""
        return backward_transfer(self.matrix)


def backward_transfer(M: np.ndarray) -> float:
    """mean_{j < S} (M[S-1, j] - M[j, j]) of a square forgetting matrix (nan for one scene)."""
    S = len(M)
    if S < 2:
        return float("nan")
    return float(np.mean([M[S - 1, j] - M[j, j] for j in range(S - 1)]))


def is_sequential(run: Run) -> bool:
    """A finished run over several scenes trained one after another."""
    scenes = run.config.get("dagger", {}).get("scenes") or []
    return run.complete and len(scenes) > 1 and run.config.dagger.get("scene_order") == "sequential"


def forgetting_matrix(metrics: pd.DataFrame, iterations: int) -> tuple[list[str], np.ndarray]:
    """(scene names, M) from a sequential run's metrics: row s is iteration (s + 1) * N."""
    scenes = [c[len(PREFIX) :] for c in metrics.columns if c.startswith(PREFIX)]
    values = metrics[[PREFIX + n for n in scenes]].to_numpy(dtype=float)  # one row per iteration
    index = list(metrics["iteration"])
    M = np.array([values[index.index((s + 1) * iterations)] for s in range(len(scenes))])
    return scenes, M


def collect(runs: Sequence[Run]) -> list[Forgetting]:
    """The forgetting matrix of every finished sequential run among ``runs``."""
    found = []
    for run in runs:
        if is_sequential(run):
            scenes, M = forgetting_matrix(run.metrics, int(run.config.dagger.iterations))
            found.append(Forgetting(run, scenes, M))
    return found


def table(found: Sequence[Forgetting]) -> pd.DataFrame:
    """``forgetting.csv``: one row per run, training stage and evaluated scene."""
    rows = []
    for f in found:
        for s, trained in enumerate(f.scenes):
            for j, evaluated in enumerate(f.scenes):
                rows.append(
                    {
                        "run": str(f.run.path),
                        "variant": f.run.variant,
                        "seed": f.run.value("seed"),
                        "stage": s + 1,
                        "trained": trained,
                        "evaluated": evaluated,
                        "aef": f.matrix[s, j],
                        "bwt": f.bwt,
                    }
                )
    return pd.DataFrame(rows)


def _matrix_md(scenes: list[str], M: np.ndarray) -> list[str]:
    lines = ["| after finishing \\ AEF on | " + " | ".join(scenes) + " |", "|---|" + "---:|" * len(scenes)]
    for s, name in enumerate(scenes):
        lines.append(f"| {s + 1}. {name} | " + " | ".join(f"{v:.3f}" for v in M[s]) + " |")
    return lines


def markdown(found: Sequence[Forgetting]) -> str:
    """``forgetting.md``: per variant the mean matrix, each run's BWT, the mean BWT and its 95% band."""
    lines = ["# Forgetting matrix (sequential multi-scene runs)", ""]
    lines.append("Rows: the training stage just finished; columns: the scene evaluated; cells: AEF (Eq. 1).")
    lines.append("BWT = mean over finished scenes of (AEF at the end - AEF when it was finished); > 0: forgot.")
    for variant in dict.fromkeys(f.run.variant for f in found):
        group = [f for f in found if f.run.variant == variant]
        mean, half = _mean_ci([f.bwt for f in group])
        lines += ["", f"## {variant} ({len(group)} runs)", ""]
        lines += _matrix_md(group[0].scenes, np.mean([f.matrix for f in group], axis=0))
        lines += ["", f"BWT {mean:+.4f} +- {half:.4f} (95% band over {len(group)} runs); per run:", ""]
        lines += [f"- run {_job(f.run)} (seed {f.run.value('seed')}): BWT {f.bwt:+.4f}" for f in group]
    return "\n".join(lines) + "\n"


def _job(run: Run) -> str:
    """A sweep job's number (the folder name's head), else the folder name."""
    head = run.path.name.split("_", 1)[0]
    return head if head.isdigit() else run.path.name


def plot(found: Sequence[Forgetting], path: Path) -> None:
    """Each variant's mean forgetting matrix as a heatmap (one panel each, one colour scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    variants = list(dict.fromkeys(f.run.variant for f in found))
    means = [np.mean([f.matrix for f in found if f.run.variant == v], axis=0) for v in variants]
    top = max(float(np.nanmax(m)) for m in means) or 1.0
    fig, axes = plt.subplots(1, len(variants), figsize=(4.2 * len(variants), 3.8), squeeze=False)
    image = None
    for ax, variant, M in zip(axes[0], variants, means, strict=True):
        scenes = next(f.scenes for f in found if f.run.variant == variant)
        image = ax.imshow(M, cmap="RdYlGn_r", vmin=0.0, vmax=top)
        for (r, k), value in np.ndenumerate(M):
            ax.text(k, r, f"{value:.3f}", ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(scenes)), scenes, rotation=40, ha="right", fontsize=8)
        first = ax is axes[0][0]  # the rows are the same stages in every panel: label them once
        ax.set_yticks(range(len(scenes)), [f"after {s}" for s in scenes] if first else [], fontsize=8)
        bwt, half = _mean_ci([f.bwt for f in found if f.run.variant == variant])
        ax.set_title(f"{variant}\nBWT {bwt:+.3f} +- {half:.3f}", fontsize=8)
    if image is not None:
        fig.colorbar(image, ax=axes[0].tolist(), shrink=0.8, label="AEF on the scene (Eq. 1)")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)


def write_forgetting(runs: Sequence[Run], out: Path) -> list[Path]:
    """forgetting.csv, .md and .png in ``out`` when ``runs`` hold a finished sequential run; else nothing."""
    found = collect(runs)
    if not found:
        return []
    write_text(out / "forgetting.csv", table(found).to_csv(index=False, float_format="%.6g"))
    write_text(out / "forgetting.md", markdown(found))
    plot(found, out / "forgetting.png")
    return [out / "forgetting.csv", out / "forgetting.md", out / "forgetting.png"]
