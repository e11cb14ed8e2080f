"""The closed-form incremental retraining of the linear heads."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from imitcli.config import HeadConfig, compose
from imitcli.errors import ConfigError
from imitcli.learn.policy import Heads
from imitcli.learn.ridge_heads import CHUNK, RidgeHeads


def _data(n: int, d: int = 64, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, d)).astype(np.float32)
    w, v = rng.normal(size=d) / np.sqrt(d), rng.normal(size=d) / np.sqrt(d)
    return X, np.tanh(X @ w).astype(np.float32), (1 / (1 + np.exp(-(X @ v)))).astype(np.float32)


def test_it_recovers_a_linear_policy() -> None:
    X, steer, throttle = _data(3000)
    heads = Heads(64, HeadConfig(l2=1e-6))
    stats = RidgeHeads().fit(heads, X, steer, throttle, l2=1e-6)
    with torch.no_grad():
        s_hat, u_hat = (t.numpy() for t in heads(torch.as_tensor(X)))
    assert np.abs(s_hat - steer).mean() < 0.01
    assert np.abs(u_hat - throttle).mean() < 0.01
    assert stats.rows == 3000 and stats.mae_steer < 0.01


def test_rows_arriving_one_iteration_at_a_time_give_the_heads_of_all_at_once() -> None:
    X, steer, throttle = _data(5 * 300 + 17)
    grown, solver = Heads(64), RidgeHeads()
    for end in (300, 600, 900, 1200, 1500, len(X)):  # DAgger appends each iteration's f rows
        solver.fit(grown, X[:end], steer[:end], throttle[:end], l2=1e-3)
    assert solver.chunks == len(X) // CHUNK
    resumed = Heads(64)
    resumed.load_state_dict(grown.state_dict())  # a resumed run: the saved heads, no statistics
    RidgeHeads().fit(resumed, X, steer, throttle, l2=1e-3)
    for a, b in zip(grown.state_dict().values(), resumed.state_dict().values(), strict=True):
        assert torch.equal(a, b)


def test_the_penalty_shrinks_the_weights_but_not_the_bias() -> None:
    X, steer, throttle = _data(500)
    small, large = Heads(64), Heads(64)
    RidgeHeads().fit(small, X, steer, throttle, l2=1e-4)
    RidgeHeads().fit(large, X, steer, throttle, l2=10.0)
    assert large.steer[0].weight.norm() < 0.1 * small.steer[0].weight.norm()
    # With the weights near zero, the throttle bias still fits the mean label.
    mean_logit = np.log(throttle.mean() / (1 - throttle.mean()))
    assert float(large.throttle[0].bias.detach()) == pytest.approx(mean_logit, abs=0.1)


def test_ridge_with_hidden_layers_is_refused() -> None:
    with pytest.raises(ConfigError, match="head.solver=ridge needs linear heads"):
        compose("train", ["head=1024-8", "head.solver=ridge"])
