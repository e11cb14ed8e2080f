"""Paired comparisons of variants over (seed, episode) units: intervals, verdicts and power.

Every variant of a sweep draws its evaluation start poses from the seed alone, so episode ``k`` of
seed ``s`` starts from the same pose for all of them and the expert's floor on it is shared. Two
variants are compared on the differences ``d[s, k] = A[s, k] - B[s, k]`` of these paired units,
which removes the start poses' difficulty (most of the spread of unpaired bands) from the comparison.

The interval is a **paired t over seeds**: each seed's episodes are averaged first, and the mean of
the S seed means gets a Student-t interval with S - 1 degrees of freedom. Why not a t (or a
bootstrap) over all S x E units as if independent: the E episodes of one seed are driven by one
trained policy per variant, so they share its training luck and are correlated; treating them as
independent would make the interval too narrow whenever that shared part is not zero. Why not a
bootstrap over the seeds: with 5 clusters a percentile bootstrap under-covers (its intervals are
about sqrt((S-1)/S) too narrow and miss the t's heavy tails). The t's assumption is that the seed
means of the differences are roughly normal; they are means of E episodes each, and the t is robust
to moderate skew at 95%. Lower AEF is better: a difference whose interval lies below 0 is
``better``, above 0 ``worse``, otherwise ``can't tell``. Given an equivalence margin m (the smallest
difference that matters), an interval inside (-m, m) is ``equivalent``: both one-sided tests of
"the difference is at least m" reject at 2.5% (two one-sided tests, TOST, on the 95% interval, so
more conservative than TOST's usual 90%). Two variants that do differ by m or more are called
equivalent in at most 2.5% of sweeps.

Pure functions on numpy arrays: ``(S, E)`` arrays of per-unit values, NaN where a unit is missing.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

LEVEL = 0.95
POWER = 0.8
BETTER, WORSE, CANT_TELL, EQUIVALENT = "better", "worse", "can't tell", "equivalent"
EXPERT_FLOOR = 0.01  # a ratio's denominator is at least this (as `imitcli evaluate`): an expert at AEF 0


# ------------------------------------------------------------------------------------ quantiles
def normal_quantile(p: float) -> float:
    """The standard normal quantile of ``p`` (bisection on erf; 1e-12 accurate)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"p={p}: a probability strictly between 0 and 1")
    lo, hi = -40.0, 40.0
    for _ in range(200):
        mid = (lo + hi) / 2
        if 0.5 * (1 + math.erf(mid / math.sqrt(2))) < p:
            lo = mid
        else:
            hi = mid
    return (lo + hi) / 2


def _t_cdf(t: float, df: int) -> float:
    """Student's t CDF at ``t >= 0`` by Simpson's rule on the density (1e-9 accurate for t < 1e3)."""
    n = 4000
    x = np.linspace(0.0, t, n + 1)
    log_c = math.lgamma((df + 1) / 2) - math.lgamma(df / 2) - 0.5 * math.log(df * math.pi)
    pdf = np.exp(log_c - (df + 1) / 2 * np.log1p(x * x / df))
    w = np.ones(n + 1)
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0
    return 0.5 + float(np.dot(w, pdf)) * (t / n) / 3


@functools.lru_cache(maxsize=4096)
def t_quantile(p: float, df: int) -> float:
    """Student's t quantile of ``p`` with ``df`` degrees of freedom (normal for df > 1000)."""
    if df < 1:
        raise ValueError(f"df={df}: degrees of freedom >= 1")
    if p < 0.5:
        return -t_quantile(1 - p, df)
    if df > 1000:
        return normal_quantile(p)
    lo, hi = 0.0, 1.0
    while _t_cdf(hi, df) < p:
        lo, hi = hi, hi * 2
    for _ in range(60):
        mid = (lo + hi) / 2
        if _t_cdf(mid, df) < p:
            lo = mid
        else:
            hi = mid
    return (lo + hi) / 2


# ------------------------------------------------------------------------------------ intervals
@dataclass(frozen=True)
class Interval:
    """A mean difference (A - B) with its two-sided interval over ``seeds`` x ``episodes`` paired units."""

    mean: float
    lo: float
    hi: float
    seeds: int
    episodes: int

    @property
    def width(self) -> float:
        return self.hi - self.lo

    @property
    def verdict(self) -> str:
        """``better`` (A's AEF lower), ``worse`` (higher) or ``can't tell`` (the interval holds 0)."""
        if self.hi < 0:
            return BETTER
        if self.lo > 0:
            return WORSE
        return CANT_TELL

    def verdict_within(self, margin: float | None) -> str:
        """:attr:`verdict`; a ``can't tell`` whose interval lies inside ``(-margin, margin)`` is
        ``equivalent`` (a direction, when there is one, says more)."""
        verdict = self.verdict
        if verdict == CANT_TELL and margin is not None and margin > 0 and -margin < self.lo and self.hi < margin:
            return EQUIVALENT
        return verdict


def seed_means(d: np.ndarray) -> np.ndarray:
    """Each seed's mean over its episodes (rows of ``d``); seeds without a unit are dropped."""
    d = np.atleast_2d(np.asarray(d, dtype=float))
    keep = ~np.all(np.isnan(d), axis=1)
    return np.nanmean(d[keep], axis=1) if keep.any() else np.empty(0)


def paired_interval(d: np.ndarray, level: float = LEVEL) -> Interval:
    """The paired t interval over seeds of the per-unit differences ``d`` (S seeds x E episodes).

    With fewer than two seeds there is no spread to go on: the interval is infinite (``can't tell``).
    """
    d = np.atleast_2d(np.asarray(d, dtype=float))
    m = seed_means(d)
    episodes = int(np.max(np.sum(~np.isnan(d), axis=1))) if d.size else 0
    if m.size == 0:
        return Interval(math.nan, -math.inf, math.inf, 0, episodes)
    mean = float(m.mean())
    if m.size < 2:
        return Interval(mean, -math.inf, math.inf, 1, episodes)
    half = t_quantile(0.5 + level / 2, m.size - 1) * float(m.std(ddof=1)) / math.sqrt(m.size)
    return Interval(mean, mean - half, mean + half, int(m.size), episodes)


def paired_differences(a: Mapping[int, np.ndarray], b: Mapping[int, np.ndarray]) -> np.ndarray:
    """``A - B`` on the units both have: the seeds in both, the first min(E_A, E_B) episodes of each.

    ``a`` and ``b`` map a seed to its per-episode values (the same start poses for the same seed).
    """
    seeds = sorted(set(a) & set(b))
    if not seeds:
        return np.empty((0, 0))
    e = min(min(len(a[s]), len(b[s])) for s in seeds)
    return np.array([np.asarray(a[s][:e], float) - np.asarray(b[s][:e], float) for s in seeds])


def area_under(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Trapezoidal area under curves over the last axis of ``y`` (iterations ``x``)."""
    y = np.asarray(y, dtype=float)
    x = np.asarray(x, dtype=float)
    if x.size < 2:
        return y.sum(axis=-1)
    return np.sum((y[..., 1:] + y[..., :-1]) / 2 * np.diff(x), axis=-1)


def relative_to_floor(agent: np.ndarray, expert: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per seed: (agent - expert) and agent / expert, each averaged over the seed's episodes.

    ``agent`` is (S, E, I): AEF per seed, episode, iteration; ``expert`` is (S, E): the expert's AEF
    from the same starts. The ratio is of the episode means (a single episode's expert AEF is often
    0), with the denominator at least :data:`EXPERT_FLOOR`. Returns two (S, I) arrays.
    """
    agent = np.asarray(agent, dtype=float)
    expert = np.asarray(expert, dtype=float)[..., None]
    difference = np.nanmean(agent - expert, axis=1)
    ratio = np.nanmean(agent, axis=1) / np.maximum(np.nanmean(expert, axis=1), EXPERT_FLOOR)
    return difference, ratio


def band(per_seed: np.ndarray, level: float = LEVEL) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and t interval over seeds (rows) of each column: (mean, lo, hi); lo = hi = mean for one seed."""
    per_seed = np.atleast_2d(np.asarray(per_seed, dtype=float))
    mean = np.nanmean(per_seed, axis=0)
    n = np.sum(~np.isnan(per_seed), axis=0)
    if per_seed.shape[0] < 2:
        return mean, mean, mean
    sd = np.nanstd(per_seed, axis=0, ddof=1)
    t = np.array([t_quantile(0.5 + level / 2, int(k) - 1) if k >= 2 else 0.0 for k in n])
    half = t * np.nan_to_num(sd) / np.sqrt(np.maximum(n, 1))
    return mean, mean - half, mean + half


# ---------------------------------------------------------------------------------------- best
def best_with_confidence(verdicts: Mapping[tuple[str, str], str], variants: Sequence[str]) -> str | None:
    """The variant that is ``better`` than every other one, or None.

    No multiplicity correction is needed: the claim "A is best" is wrong only if some true
    difference A - B is >= 0, and then that one interval excludes it with probability <= 2.5%
    (an intersection-union test).
    """
    for a in variants:
        others = [b for b in variants if b != a]
        if others and all(verdicts.get((a, b)) == BETTER for b in others):
            return a
    return None


# --------------------------------------------------------------------------------------- power
def variance_components(d: np.ndarray) -> tuple[float, float]:
    """(between-seed, within-seed) variance of the units ``d`` (S x E), one-way ANOVA estimates.

    The between part (the policy's training luck, shared by a seed's episodes) is clipped at 0.
    With one episode per seed the two cannot be told apart: all of it is called between.
    """
    d = np.atleast_2d(np.asarray(d, dtype=float))
    d = d[~np.all(np.isnan(d), axis=1)]
    e = np.sum(~np.isnan(d), axis=1)
    if d.shape[0] < 2:
        return math.nan, math.nan
    m = np.nanmean(d, axis=1)
    if e.min() < 2:
        return float(m.var(ddof=1)), 0.0
    within = float(np.nansum((d - m[:, None]) ** 2) / np.sum(e - 1))
    between = max(float(m.var(ddof=1)) - within / float(np.mean(e)), 0.0)
    return between, within


def seeds_needed(
    delta: float,
    between: float,
    within: float,
    episodes: int,
    level: float = LEVEL,
    power: float = POWER,
    most: int = 10_000,
) -> int:
    """The fewest seeds for which a true difference ``delta`` is detected with ``power`` at ``level``.

    A seed's mean over ``episodes`` episodes has variance ``between + within / episodes``; the
    paired t over S seeds detects ``delta`` when (t_{1-a/2,S-1} + t_{power,S-1}) * sqrt(var / S)
    <= |delta|. Returns ``most + 1`` when even ``most`` seeds are not enough (or ``delta`` is 0).
    """
    if delta == 0 or math.isnan(between) or math.isnan(within):
        return most + 1
    var = between + within / max(episodes, 1)
    if var <= 0:
        return 2

    def enough(s: int) -> bool:  # monotone in s: the factor falls and so does var / s
        factor = t_quantile(0.5 + level / 2, s - 1) + t_quantile(power, s - 1)
        return factor * math.sqrt(var / s) <= abs(delta)

    if not enough(most):
        return most + 1
    lo, hi = 1, 2  # enough(lo) is False (or lo = 1), enough(hi) is True
    while not enough(hi):
        lo, hi = hi, min(hi * 2, most)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if enough(mid) else (mid, hi)
    return hi
