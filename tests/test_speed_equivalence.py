"""The speed-ups keep the closed loop exact: lock-step episodes equal sequential rollouts, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from imitcli.config import BackboneConfig, CameraConfig, HeadConfig, PoolingConfig
from imitcli.dagger import DaggerSettings, evaluate, evaluation_poses, rng_for
from imitcli.learner import OnlineAgent, StartPoseSampler
from imitcli.lockstep import rollouts_lockstep, traced_features
from imitcli.mixed_policy import Mixer
from imitcli.perception import build_perception
from imitcli.policy import Agent, Heads, train_heads
from imitcli.rollout import Rollout, rollout
from imitcli.sim import Autopilot, SimWorld, load_scene

FRAMES = 15
EPISODES = 3


@pytest.fixture(scope="module")
def worlds():
    camera = CameraConfig(width=32, height=32)
    scene = load_scene("overtake")
    ws = [SimWorld(scene, camera, seed=0) for _ in range(EPISODES)]
    yield ws
    for w in ws:
        w.close()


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


@pytest.mark.parametrize("traced", [False, True])
def test_lockstep_episodes_equal_sequential_rollouts(worlds, agent, traced: bool) -> None:
    expert = Autopilot()
    starts = evaluation_poses(StartPoseSampler(worlds[0], 0.1, 0.3), 5, EPISODES)
    sequential = [
        rollout(worlds[0], expert, agent, m, FRAMES, s, keep_frames=True)
        for m, s in zip(_mixers(), starts, strict=True)
    ]
    # The episodes really differ from each other and the agent really acts (not the expert's copy).
    assert not np.array_equal(sequential[0].poses, sequential[1].poses)
    assert np.abs(sequential[0].executed - sequential[0].expert).max() > 1e-3
    features = traced_features(agent.agent.perception, sequential[0].frames[0]) if traced else None
    if traced:
        assert features is not None
    lock = rollouts_lockstep(worlds, expert, agent, _mixers(), FRAMES, starts, features=features, keep_frames=True)
    for seq_ep, lock_ep in zip(sequential, lock, strict=True):
        _assert_same(seq_ep, lock_ep)


def test_evaluate_with_worlds_gives_the_sequential_evaluation(worlds, agent) -> None:
    settings = DaggerSettings(iterations=1, frames=5, beta0=0.7, eval_episodes=EPISODES, eval_frames=FRAMES)
    starts = evaluation_poses(StartPoseSampler(worlds[0], 0.1, 0.3), 9, EPISODES)
    plain = evaluate(worlds[0], Autopilot(), agent, starts, settings)
    fast = evaluate(worlds[0], Autopilot(), agent, starts, settings, worlds=worlds)
    assert fast.aef() == plain.aef() and fast.aef_steer() == plain.aef_steer()
    for a, b in zip(plain.episodes, fast.episodes, strict=True):
        np.testing.assert_array_equal(a.agent, b.agent)
        np.testing.assert_array_equal(a.errors, b.errors)
        np.testing.assert_array_equal(a.hypervectors, b.hypervectors)


def test_lockstep_refuses_a_world_shared_by_two_episodes(worlds, agent) -> None:
    starts = [worlds[0].start_pose(0)] * 2
    with pytest.raises(ValueError, match="distinct worlds"):
        rollouts_lockstep([worlds[0], worlds[0]], Autopilot(), agent, _mixers(), 3, starts)
