"""The speed-ups keep the closed loop exact: episodes in world processes equal sequential rollouts, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from imitcli.config import BackboneConfig, CameraConfig, HeadConfig, PoolingConfig
from imitcli.learn.dagger import DaggerSettings, evaluate, evaluation_poses, rng_for
from imitcli.learn.mixed_policy import Mixer
from imitcli.learn.parallel import EpisodeSpec, WorldPool
from imitcli.learn.parts import OnlineAgent, StartPoseSampler
from imitcli.learn.policy import Agent, Heads, train_heads
from imitcli.learn.rollout import Rollout, rollout
from imitcli.perception import build_perception
from imitcli.sim import Autopilot, SimWorld, load_scene

FRAMES = 15
EPISODES = 3


@pytest.fixture(scope="module")
def world():
    w = SimWorld(load_scene("overtake"), CameraConfig(width=32, height=32), seed=0)
    yield w
    w.close()


@pytest.fixture(scope="module")
def pool(world):
    with WorldPool(world, Autopilot(), EPISODES + 1) as p:
        yield p


@pytest.fixture(scope="module")
def agent() -> OnlineAgent:
    perception = build_perception(BackboneConfig(input_size=32), PoolingConfig("avg"), seed=0)
    heads = Heads(perception.hypervector_size, HeadConfig(), seed=1)
    # Non-zero heads, so the agent's actions steer the closed loop away from the expert's.
    rng = np.random.default_rng(0)
    X = rng.normal(size=(64, perception.hypervector_size)).astype(np.float32)
    train_heads(heads, X, np.tanh(X[:, 0]), 1 / (1 + np.exp(-X[:, 1])), seed=0, max_iter=5)
    return OnlineAgent(Agent(perception, heads))


def _mixers() -> list[Mixer]:
    return [Mixer("blend", 0.3, rng_for(7, k)) for k in range(EPISODES)]


def _assert_same(a: Rollout, b: Rollout) -> None:
    assert a.frames is not None and b.frames is not None
    np.testing.assert_array_equal(a.frames, b.frames)
    np.testing.assert_array_equal(a.hypervectors, b.hypervectors)
    np.testing.assert_array_equal(a.agent, b.agent)
    np.testing.assert_array_equal(a.expert, b.expert)
    np.testing.assert_array_equal(a.executed, b.executed)
    np.testing.assert_array_equal(a.errors, b.errors)
    np.testing.assert_array_equal(a.poses, b.poses)
    assert a.aef() == b.aef() and a.aef_steer() == b.aef_steer()


def test_episodes_in_world_processes_equal_sequential_rollouts(world, pool, agent) -> None:
    expert = Autopilot()
    starts = evaluation_poses(StartPoseSampler(world, 0.1, 0.3), 5, EPISODES)
    # Episodes of different lengths, as the evaluation (200 frames) beside a training rollout (300).
    lengths = [FRAMES, FRAMES - 4, FRAMES + 6]
    sequential = [
        rollout(world, expert, agent, m, f, s, keep_frames=True)
        for m, f, s in zip(_mixers(), lengths, starts, strict=True)
    ]
    # The episodes really differ from each other and the agent really acts (not the expert's copy).
    assert not np.array_equal(sequential[0].poses, sequential[1].poses)
    assert np.abs(sequential[0].executed - sequential[0].expert).max() > 1e-3
    specs = [EpisodeSpec(m, f, s, keep_frames=True) for m, f, s in zip(_mixers(), lengths, starts, strict=True)]
    parallel = pool.run(agent, specs)
    assert [e.n for e in parallel] == lengths
    for seq_ep, par_ep in zip(sequential, parallel, strict=True):
        _assert_same(seq_ep, par_ep)


def test_evaluate_with_world_processes_gives_the_sequential_evaluation(world, pool, agent) -> None:
    settings = DaggerSettings(iterations=1, frames=5, beta0=0.7, eval_episodes=EPISODES, eval_frames=FRAMES)
    starts = evaluation_poses(StartPoseSampler(world, 0.1, 0.3), 9, EPISODES)
    for learner in (agent, None):  # the agent's evaluation, and the expert's floor (no CNN)
        plain = evaluate(world, Autopilot(), learner, starts, settings)
        fast = evaluate(world, Autopilot(), learner, starts, settings, pool=pool)
        assert fast.aef() == plain.aef() and fast.aef_steer() == plain.aef_steer()
        for a, b in zip(plain.episodes, fast.episodes, strict=True):
            np.testing.assert_array_equal(a.agent, b.agent)
            np.testing.assert_array_equal(a.errors, b.errors)
            np.testing.assert_array_equal(a.hypervectors, b.hypervectors)
