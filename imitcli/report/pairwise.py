"""The paired part of `imitcli report`: per-unit data of the runs, pairwise verdicts, warnings, power.

A *unit* is one (seed, evaluation episode): the same start pose for every variant of a sweep. The
units come from each run's ``eval_episodes.csv`` (:mod:`imitcli.eval_log`); a run written before that
file existed gives one unit per seed, its episode mean from ``metrics.csv``, which yields the same
paired t over seeds (:mod:`imitcli.report.paired`) but no split of the spread into seeds and
episodes for ``--power``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from imitcli.eval_log import EPISODES_FILE
from imitcli.report.paired import (
    CANT_TELL,
    EQUIVALENT,
    Interval,
    area_under,
    best_with_confidence,
    paired_differences,
    paired_interval,
    seeds_needed,
    variance_components,
)

if TYPE_CHECKING:  # summary imports this module inside write_report: no import circle at run time
    from imitcli.report.summary import Run

METRICS = ("area under AEF", "final AEF")
POWER_EPISODES = (6, 10, 20)
PAIRWISE_COLUMNS = ["a", "b", "metric", "difference", "lo95", "hi95", "seeds", "episodes", "margin", "verdict"]


@dataclass
class Units:
    """One variant's evaluation on its paired units: AEF per seed, episode and iteration."""

    variant: str
    iterations: np.ndarray  # (I,)
    agent: dict[int, np.ndarray]  # seed -> (E, I) agent AEF
    expert: dict[int, np.ndarray]  # seed -> (E,) the expert's AEF from the same starts
    per_episode: bool  # False: one unit per seed (the episode mean), from metrics.csv


def _run_units(run: Run) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """(iterations, agent (E, I), expert (E,), per_episode) of one finished run."""
    metrics = run.metrics.sort_values("iteration")
    iterations = metrics["iteration"].to_numpy(dtype=int)
    path = run.path / EPISODES_FILE
    if path.exists():
        try:
            table = pd.read_csv(path)
            agent = table.pivot(index="episode", columns="iteration", values="aef")
            if list(agent.columns) == list(iterations) and not agent.isna().any().any():
                expert = table[table["iteration"] == iterations[0]].sort_values("episode")["expert_aef"]
                return iterations, agent.to_numpy(dtype=float), expert.to_numpy(dtype=float), True
        except (ValueError, KeyError):  # a damaged record: fall back to the episode means
            pass
    agent_mean = metrics["aef"].to_numpy(dtype=float)[None, :]
    return iterations, agent_mean, metrics["expert_aef"].to_numpy(dtype=float)[:1], False


def variant_units(runs: Sequence[Run], variant: str) -> Units:
    """The units of one variant's finished runs, keyed by seed (the first run of a seed counts)."""
    agent: dict[int, np.ndarray] = {}
    expert: dict[int, np.ndarray] = {}
    iterations = np.empty(0, dtype=int)
    per_episode = True
    for run in runs:
        if not run.complete or run.variant != variant:
            continue
        seed = int(float(run.value("seed"))) if run.value("seed") != "(default)" else 0
        if seed in agent:
            continue
        its, a, e, full = _run_units(run)
        iterations = its if iterations.size == 0 or its.size < iterations.size else iterations
        agent[seed], expert[seed], per_episode = a, e, per_episode and full
    return Units(variant, iterations, agent, expert, per_episode)


def _common(a: Units, b: Units) -> np.ndarray:
    return np.intersect1d(a.iterations, b.iterations)


def _metric(u: Units, iterations: np.ndarray, metric: str, collapse: bool) -> dict[int, np.ndarray]:
    """Per seed and episode: the area under AEF over ``iterations``, or the AEF at the last of them.

    ``collapse``: one unit per seed (the episode mean), to pair with a run that kept no episodes.
    """
    out = {}
    for seed, a in u.agent.items():
        cols = np.searchsorted(u.iterations, iterations)
        y = a[:, cols].mean(axis=0, keepdims=True) if collapse else a[:, cols]
        out[seed] = area_under(y, iterations) if metric == METRICS[0] else y[:, -1]
    return out


def compare(a: Units, b: Units, metric: str) -> tuple[Interval, np.ndarray]:
    """The paired interval of A - B for ``metric`` and the unit differences it rests on."""
    its, collapse = _common(a, b), not (a.per_episode and b.per_episode)
    d = paired_differences(_metric(a, its, metric, collapse), _metric(b, its, metric, collapse))
    return paired_interval(d), d


def metric_scale(metric: str, iterations: np.ndarray) -> float:
    """What a difference in final AEF is multiplied by for ``metric``: 1, or for the area under AEF
    the span of the iterations (a difference at every iteration adds up over it)."""
    return float(iterations[-1] - iterations[0]) if metric == METRICS[0] and iterations.size > 1 else 1.0


def metric_margin(margin: float | None, metric: str, iterations: np.ndarray) -> float:
    """The equivalence margin of ``metric``: ``margin`` in final AEF, ``margin`` per iteration for the
    area under AEF (as ``--power``'s difference); NaN when no margin is given."""
    return math.nan if margin is None else margin * metric_scale(metric, iterations)


def pairwise(units: Sequence[Units], margin: float | None = None) -> pd.DataFrame:
    """One row per pair of variants (grid order) and metric: A - B, its 95% interval, the verdict.

    With ``margin`` (a difference in final AEF that matters), a pair whose interval lies within
    plus or minus it (per iteration for the area) is ``equivalent``.
    """
    rows = []
    for i, a in enumerate(units):
        for b in units[i + 1 :]:
            for metric in METRICS:
                iv, _ = compare(a, b, metric)
                m = metric_margin(margin, metric, _common(a, b))
                rows.append(
                    {
                        "a": a.variant,
                        "b": b.variant,
                        "metric": metric,
                        "difference": iv.mean,
                        "lo95": iv.lo,
                        "hi95": iv.hi,
                        "seeds": iv.seeds,
                        "episodes": iv.episodes,
                        "margin": m,
                        "verdict": iv.verdict_within(None if math.isnan(m) else m),
                    }
                )
    return pd.DataFrame(rows, columns=PAIRWISE_COLUMNS)


def best(table: pd.DataFrame, variants: Sequence[str], metric: str = METRICS[0]) -> str | None:
    """The variant better than every other in ``metric`` at 95%, or None."""
    verdicts: dict[tuple[str, str], str] = {}
    flip = {"better": "worse", "worse": "better", CANT_TELL: CANT_TELL, EQUIVALENT: EQUIVALENT}
    for row in table[table["metric"] == metric].to_dict("records"):
        verdicts[(row["a"], row["b"])] = row["verdict"]
        verdicts[(row["b"], row["a"])] = flip[row["verdict"]]
    return best_with_confidence(verdicts, variants)


def wide_intervals(table: pd.DataFrame) -> list[str]:
    """A warning per metric whose intervals reach further from their mean, on each side, than the
    largest difference between the variants: the runs cannot resolve effects of the size they show."""
    lines = []
    for metric in METRICS:
        rows = table[(table["metric"] == metric) & np.isfinite(table["lo95"]) & np.isfinite(table["hi95"])]
        if rows.empty:
            continue
        largest = float(rows["difference"].abs().max())
        # Half-width beyond the largest difference: even an effect that large would be "can't tell".
        wide = rows[(rows["hi95"] - rows["lo95"]) / 2 > largest]
        if len(wide):
            lines.append(
                f"Warning ({metric}): {len(wide)} of {len(rows)} intervals are wider than the largest difference "
                f"between variants ({largest:.3g}) on each side: these runs cannot tell effects of that size apart; "
                "`imitcli report --power DELTA` says how many seeds and episodes would"
            )
    unpaired = table[~(np.isfinite(table["lo95"]) & np.isfinite(table["hi95"]))]
    if len(unpaired):
        lines.append(f"Warning: {len(unpaired) // len(METRICS)} pairs share fewer than 2 seeds: no interval")
    return lines


def markdown(table: pd.DataFrame, winner: str | None, warnings: Sequence[str]) -> str:
    """The pairwise verdicts as a Markdown section for summary.md."""
    lines = [
        "## Pairwise verdicts (A − B; lower AEF is better)",
        "",
        "Differences on paired (seed, evaluation episode) units: the same start poses for every variant. "
        "95% interval: paired t over seeds (each seed's episodes averaged first; its episodes share one "
        "trained policy). `better`: A's AEF is lower with 95% confidence."
        + (
            " `equivalent`: the interval lies within ± the margin (`report --margin`), so the two differ by "
            "less than it with 95% confidence."
            if table["margin"].notna().any()
            else ""
        ),
        "",
        "| A | B | metric | A − B | 95% interval | seeds × episodes | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in table.to_dict("records"):
        interval = f"[{r['lo95']:.3f}, {r['hi95']:.3f}]" if math.isfinite(r["lo95"]) else "–"
        lines.append(
            f"| `{r['a']}` | `{r['b']}` | {r['metric']} | {r['difference']:.3f} | {interval} "
            f"| {r['seeds']} × {r['episodes']} | {r['verdict']} |"
        )
    lines += ["", f"Best with 95% confidence (area under AEF): `{winner}` ★" if winner else
              "Best with 95% confidence (area under AEF): none (no variant is better than all others)"]  # fmt: skip
    lines += ["", *warnings] if warnings else []
    return "\n".join(lines) + "\n"


def power(units: Sequence[Units], delta: float) -> pd.DataFrame:
    """Seeds needed to detect ``delta`` (80% power, 95%), per metric, from the spread of all pairs.

    ``delta`` is a difference in final AEF; for the area under AEF it is ``delta`` per iteration
    (``delta`` times the span of iterations). The between-seed and within-seed variances are the
    mean over the pairs of their one-way ANOVA estimates.
    """
    rows = []
    for metric in METRICS:
        parts, span, episodes = [], 1.0, 1
        for i, a in enumerate(units):
            for b in units[i + 1 :]:
                _, d = compare(a, b, metric)
                if d.size:
                    parts.append(variance_components(d))
                    episodes = d.shape[1]
                    its = _common(a, b)
                    span = metric_scale(metric, its)
        if not parts:
            continue
        between, within = (float(np.nanmean([p[k] for p in parts])) for k in (0, 1))
        target = delta * span
        row = {"metric": metric, "delta": target, "sd_between_seeds": math.sqrt(between),
               "sd_within_seed": math.sqrt(within), "episodes_now": episodes}  # fmt: skip
        for e in dict.fromkeys((episodes, *POWER_EPISODES)):
            row[f"seeds_at_{e}_episodes"] = seeds_needed(target, between, within, e)
        rows.append(row)
    return pd.DataFrame(rows)


def power_markdown(table: pd.DataFrame, delta: float, per_episode: bool) -> str:
    """The ``--power`` answer as Markdown (also printed)."""
    lines = [
        f"## Seeds needed to detect a difference of {delta:g} in AEF (80% power, 95% paired t)",
        "",
    ]
    if not per_episode:
        lines += ["Some runs have no eval_episodes.csv: the spread is not split into seeds and episodes, "
                  "so more episodes are assumed not to help.", ""]  # fmt: skip
    for r in table.to_dict("records"):
        if math.isnan(r["sd_between_seeds"]):
            lines.append(f"- {r['metric']}: fewer than 2 paired seeds, so the spread is unknown; run at least 2")
            continue
        counts = ", ".join(
            f"{k.split('_')[2]} episodes: {'> 10000' if v > 10_000 else v}"
            for k, v in ((str(k), v) for k, v in r.items())
            if k.startswith("seeds_at_")
        )
        lines.append(
            f"- {r['metric']} (difference {r['delta']:.3g}; spread between seeds {r['sd_between_seeds']:.3g}, "
            f"within a seed {r['sd_within_seed']:.3g}; now {r['episodes_now']} episodes): seeds needed with {counts}"
        )
    return "\n".join(lines) + "\n"
