"""The paired statistics of `imitcli report` on simulated sweeps with known differences (numpy only).

A simulated sweep has S seeds x E evaluation episodes x I iterations per variant. Its AEF is a
learning curve + the start pose's difficulty (shared by every variant: the pairing removes it) + the
policy's training luck per (variant, seed) (shared by a seed's episodes: why the interval is a t
over seeds) + per-episode noise. The true difference between two variants is known exactly.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from imitcli.report.paired import (
    BETTER,
    CANT_TELL,
    EQUIVALENT,
    WORSE,
    Interval,
    area_under,
    band,
    best_with_confidence,
    normal_quantile,
    paired_differences,
    paired_interval,
    relative_to_floor,
    seeds_needed,
    t_quantile,
    variance_components,
)

S, E, N_IT = 5, 6, 10  # the paper-figure presets' seeds and episodes; iterations of the rerun
ITERATIONS = np.arange(1, N_IT + 1, dtype=float)
SD_START, SD_SEED, SD_EPISODE = 0.20, 0.03, 0.04  # start difficulty dwarfs the rest, as in the paper's runs


def sweep(rng: np.random.Generator, shift: float, seeds: int = S, episodes: int = E) -> tuple[np.ndarray, np.ndarray]:
    """Two variants' AEF (S, E, I) on the same starts; B's curve is A's + ``shift`` at every iteration."""
    start = np.abs(rng.normal(0.0, SD_START, (seeds, episodes, 1)))  # one difficulty per (seed, start pose)
    learning = 0.6 * np.exp(-ITERATIONS / 3.0)

    def variant(offset: float) -> np.ndarray:
        luck = rng.normal(0.0, SD_SEED, (seeds, 1, 1))
        noise = rng.normal(0.0, SD_EPISODE, (seeds, episodes, N_IT))
        return 0.1 + learning + offset + start + luck + noise

    return variant(0.0), variant(shift)


def test_quantiles_match_the_tables() -> None:
    assert t_quantile(0.975, 1) == pytest.approx(12.7062, abs=1e-4)
    assert t_quantile(0.975, 4) == pytest.approx(2.7764, abs=1e-4)
    assert t_quantile(0.8, 4) == pytest.approx(0.9410, abs=1e-4)
    assert t_quantile(0.025, 9) == pytest.approx(-2.2622, abs=1e-4)
    assert normal_quantile(0.975) == pytest.approx(1.95996, abs=1e-5)
    assert t_quantile(0.975, 5000) == pytest.approx(1.95996, abs=1e-5)


def test_interval_and_verdict_by_hand() -> None:
    d = np.array([[0.1, 0.3], [0.2, 0.2], [0.4, 0.2]])  # seed means 0.2, 0.2, 0.3
    iv = paired_interval(d)
    half = 4.303 * np.std([0.2, 0.2, 0.3], ddof=1) / math.sqrt(3)
    assert (iv.mean, iv.seeds, iv.episodes) == (pytest.approx(0.7 / 3), 3, 2)
    assert iv.lo == pytest.approx(0.7 / 3 - half, abs=1e-4) and iv.hi == pytest.approx(0.7 / 3 + half, abs=1e-4)
    assert iv.verdict == WORSE  # A's AEF is higher
    assert Interval(-0.2, -0.3, -0.1, 5, 6).verdict == BETTER
    assert Interval(0.0, -0.1, 0.1, 5, 6).verdict == CANT_TELL
    assert paired_interval(np.array([[0.1, 0.2]])).verdict == CANT_TELL  # one seed: no spread to go on


def test_units_pair_on_the_seeds_both_variants_have() -> None:
    a = {0: np.array([1.0, 2.0, 3.0]), 1: np.array([1.0, 1.0, 1.0]), 4: np.array([9.0])}
    b = {0: np.array([0.5, 1.0]), 1: np.array([0.0, 2.0]), 2: np.array([5.0, 5.0])}
    assert paired_differences(a, b).tolist() == [[0.5, 1.0], [1.0, -1.0]]
    assert area_under(np.array([[1.0, 3.0, 5.0]]), np.array([1.0, 2.0, 3.0])).tolist() == [6.0]


@pytest.mark.parametrize("metric", ["area", "final"])
def test_95_interval_covers_the_true_difference_in_93_to_97_percent_of_200_sweeps(metric: str) -> None:
    rng = np.random.default_rng(17)
    shift = 0.05
    truth = shift * (ITERATIONS[-1] - ITERATIONS[0]) if metric == "area" else shift
    covered = 0
    for _ in range(200):
        a, b = sweep(rng, shift)
        d = area_under(b, ITERATIONS) - area_under(a, ITERATIONS) if metric == "area" else b[..., -1] - a[..., -1]
        iv = paired_interval(d)
        covered += iv.lo <= truth <= iv.hi
    assert 0.93 <= covered / 200 <= 0.97, covered


def test_identical_variants_are_cant_tell_in_at_least_93_percent_of_200_sweeps() -> None:
    rng = np.random.default_rng(1)
    verdicts = []
    for _ in range(200):
        a, b = sweep(rng, 0.0)
        verdicts.append(paired_interval(area_under(a, ITERATIONS) - area_under(b, ITERATIONS)).verdict)
    assert verdicts.count(CANT_TELL) / 200 >= 0.93, verdicts.count(CANT_TELL)


def test_equivalence_margin_by_hand() -> None:
    assert Interval(0.01, -0.02, 0.03, 12, 6).verdict_within(0.05) == EQUIVALENT
    assert Interval(0.01, -0.02, 0.03, 12, 6).verdict_within(0.025) == CANT_TELL  # reaches past +0.025
    assert Interval(0.01, -0.02, 0.03, 12, 6).verdict_within(None) == CANT_TELL
    assert Interval(-0.02, -0.03, -0.01, 12, 6).verdict_within(0.05) == BETTER  # a direction says more


def test_equivalent_at_most_2_5_percent_when_the_difference_is_the_margin() -> None:
    """Variants 0.05 apart in final AEF are never called equivalent within 0.05 beyond the test's
    2.5%; identical variants are, once there are enough seeds for the interval to fit inside."""
    rng = np.random.default_rng(21)
    margin = 0.05
    at_margin = [paired_interval(np.subtract(*sweep(rng, margin)[::-1])[..., -1]).verdict_within(margin)
                 for _ in range(200)]  # fmt: skip
    assert at_margin.count(EQUIVALENT) / 200 <= 0.035, at_margin.count(EQUIVALENT)
    same = [paired_interval(np.subtract(*sweep(rng, 0.0, seeds=24))[..., -1]).verdict_within(margin)
            for _ in range(200)]  # fmt: skip
    assert same.count(EQUIVALENT) / 200 >= 0.9, same.count(EQUIVALENT)


def test_pairing_removes_the_start_difficulty_from_the_interval() -> None:
    rng = np.random.default_rng(2)
    a, b = sweep(rng, 0.1)
    paired = paired_interval(b[..., -1] - a[..., -1])
    # Unpaired: each variant's own band over its seed means, as the AEF plot draws it.
    _, lo_a, hi_a = band(a[..., -1].mean(axis=1)[:, None])
    _, lo_b, hi_b = band(b[..., -1].mean(axis=1)[:, None])
    assert paired.width < 0.3 * min(hi_a[0] - lo_a[0], hi_b[0] - lo_b[0])
    assert lo_b[0] < hi_a[0]  # the unpaired bands overlap ...
    assert paired.verdict == WORSE  # ... but B is 0.1 worse: told apart because the starts are paired


def test_variance_components_recover_the_simulated_spread() -> None:
    rng = np.random.default_rng(3)
    seed_part = rng.normal(0.0, 0.05, (400, 1))
    d = seed_part + rng.normal(0.0, 0.1, (400, 6))
    between, within = variance_components(d)
    assert math.sqrt(between) == pytest.approx(0.05, rel=0.15)
    assert math.sqrt(within) == pytest.approx(0.1, rel=0.05)


def test_seeds_needed_gives_the_promised_power_in_simulation() -> None:
    delta, sd_seed, sd_episode = 0.05, 0.04, 0.08
    n = seeds_needed(delta, sd_seed**2, sd_episode**2, E)
    assert 5 <= n <= 20
    assert seeds_needed(delta, sd_seed**2, sd_episode**2, 20) <= n  # more episodes never need more seeds
    assert seeds_needed(delta / 2, sd_seed**2, sd_episode**2, E) > 3 * n  # half the effect: about 4x the seeds
    rng = np.random.default_rng(4)
    detected = 0
    for _ in range(200):
        d = delta + rng.normal(0.0, sd_seed, (n, 1)) + rng.normal(0.0, sd_episode, (n, E))
        detected += paired_interval(d).verdict == WORSE
    assert 0.74 <= detected / 200 <= 0.92, detected  # 80% asked for; n rounds up, so a little more


def test_best_with_confidence_needs_a_win_over_every_other_variant() -> None:
    verdicts = {("a", "b"): BETTER, ("a", "c"): BETTER, ("b", "c"): CANT_TELL}
    assert best_with_confidence(verdicts, ["a", "b", "c"]) == "a"
    verdicts[("a", "c")] = CANT_TELL
    assert best_with_confidence(verdicts, ["a", "b", "c"]) is None


def test_floor_relative_curves() -> None:
    agent = np.array([[[0.2, 0.1], [0.4, 0.1]], [[0.3, 0.2], [0.3, 0.2]]])  # (S=2, E=2, I=2)
    expert = np.array([[0.1, 0.1], [0.0, 0.0]])
    difference, ratio = relative_to_floor(agent, expert)
    np.testing.assert_allclose(difference, [[0.2, 0.0], [0.3, 0.2]])
    np.testing.assert_allclose(ratio, [[3.0, 1.0], [30.0, 20.0]])  # the second seed's floor: 0.01
