"""The beta schedule and pi_mix, with numbers."""

from __future__ import annotations

import numpy as np
import pytest

from imitcli.learn.mixed_policy import Envelope, Mixer, beta_schedule, check_beta0

EXPERT = (0.5, 0.6)
AGENT = (-0.5, 0.2)


def test_exponential_beta_sequence_for_beta0_07() -> None:
    beta = beta_schedule("exponential", 0.7)
    assert [round(beta(i), 6) for i in range(1, 6)] == [1.0, 0.7, 0.49, 0.343, 0.2401]


def test_linear_and_constant_schedules_start_with_the_expert() -> None:
    linear = beta_schedule("linear", 0.7)
    constant = beta_schedule("constant", 0.7)
    assert [round(linear(i), 6) for i in range(1, 6)] == [1.0, 0.7, 0.4, 0.1, 0.0]
    assert [constant(i) for i in range(1, 4)] == [1.0, 0.7, 0.7]


@pytest.mark.parametrize("beta0", [0.0, 1.0, 1.5, -0.1])
def test_forbidden_beta0_is_refused(beta0: float) -> None:
    with pytest.raises(ValueError, match=r"allowed \(0, 1\)"):
        check_beta0(beta0)


@pytest.mark.parametrize("mode", ["blend", "sample", "gated"])
def test_beta_one_executes_exactly_the_expert(mode: str) -> None:
    mixer = Mixer(mode, 1.0, np.random.default_rng(0), Envelope(0.1, 0.5))
    for lateral in (0.0, 0.3, -0.3):
        assert mixer(EXPERT, AGENT, lateral, 0.0) == (EXPERT, True)


def test_blend_is_the_weighted_sum() -> None:
    mixer = Mixer("blend", 0.7, np.random.default_rng(0))
    (steer, throttle), expert_in_control = mixer(EXPERT, AGENT)
    assert steer == pytest.approx(0.7 * 0.5 + 0.3 * -0.5)
    assert throttle == pytest.approx(0.7 * 0.6 + 0.3 * 0.2)
    assert not expert_in_control


def test_sample_picks_the_expert_with_probability_beta() -> None:
    mixer = Mixer("sample", 0.3, np.random.default_rng(1))
    picks = [mixer(EXPERT, AGENT) for _ in range(20000)]
    assert all(action in (EXPERT, AGENT) for action, _ in picks)
    assert all((action == EXPERT) == by_expert for action, by_expert in picks)
    share = np.mean([by_expert for _, by_expert in picks])
    assert share == pytest.approx(0.3, abs=0.01)


def test_gated_hands_over_outside_the_envelope_and_back_well_inside() -> None:
    mixer = Mixer("gated", 0.5, np.random.default_rng(0), Envelope(lateral_m=0.2, heading_rad=0.5))
    laterals = [0.0, 0.1, 0.25, 0.15, 0.09, 0.0, 0.21, 0.0]
    sources = [mixer(EXPERT, AGENT, lat, 0.0)[1] for lat in laterals]
    # outside at 0.25 -> expert until |lateral| <= 0.1 (half the threshold), then agent again
    assert sources == [False, False, True, True, False, False, True, False]
    assert mixer.takeovers == 2


def test_gated_also_watches_the_heading() -> None:
    mixer = Mixer("gated", 0.5, np.random.default_rng(0), Envelope(lateral_m=0.2, heading_rad=0.5))
    assert mixer(EXPERT, AGENT, 0.0, 0.6) == (EXPERT, True)
    assert mixer.takeovers == 1
