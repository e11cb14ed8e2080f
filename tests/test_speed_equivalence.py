"""The speed-ups keep the closed loop: world processes (one batched CNN call per tick) against sequential rollouts.

Since the CNN runs on a batch of the pool's width, the heads' last bits may differ from batch-1
calls, so the two modes agree within a tolerance (the frames and hypervectors of the first steps
exactly, the actions within 1e-6, the AEF within 1e-3), and the batched mode is exact against
itself: the same episodes in the same company give the same bits (a resumed run drives its first
training rollout beside the evaluation it shared its ticks with the first time).
Frames the expert alone drives have their agent actions computed in batches at the end; that
changes nothing the loop executes.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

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


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """1 torch thread, whatever an earlier in-process test set: thread counts change batched calls' last bits."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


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
    """Bit for bit."""
    assert a.frames is not None and b.frames is not None
    np.testing.assert_array_equal(a.frames, b.frames)
    np.testing.assert_array_equal(a.hypervectors, b.hypervectors)
    np.testing.assert_array_equal(a.agent, b.agent)
    np.testing.assert_array_equal(a.expert, b.expert)
    np.testing.assert_array_equal(a.executed, b.executed)
    np.testing.assert_array_equal(a.errors, b.errors)
    np.testing.assert_array_equal(a.poses, b.poses)
    assert a.aef() == b.aef() and a.aef_steer() == b.aef_steer()


def _assert_close(a: Rollout, b: Rollout, steps: int = 3) -> None:
    """The first ``steps`` frames exactly, the rest within a tolerance."""
    assert a.frames is not None and b.frames is not None
    np.testing.assert_array_equal(a.frames[:steps], b.frames[:steps])
    np.testing.assert_array_equal(a.hypervectors[:steps], b.hypervectors[:steps])
    np.testing.assert_allclose(a.agent, b.agent, atol=1e-6)
    np.testing.assert_allclose(a.poses, b.poses, atol=1e-4)
    assert abs(a.aef() - b.aef()) < 1e-3 and abs(a.aef_steer() - b.aef_steer()) < 1e-4


def _specs(world, lengths, seed=5, keep=True, mixers=None):
    starts = evaluation_poses(StartPoseSampler(world, 0.1, 0.3), seed, len(lengths))
    mixers = mixers or _mixers()
    return [EpisodeSpec(m, f, s, keep_frames=keep) for m, f, s in zip(mixers, lengths, starts, strict=True)], starts


def test_episodes_in_world_processes_match_sequential_rollouts(world, pool, agent) -> None:
    expert = Autopilot()
    # Episodes of different lengths, as the evaluation (200 frames) beside a training rollout (300).
    lengths = [FRAMES, FRAMES - 4, FRAMES + 6]
    specs, starts = _specs(world, lengths)
    sequential = [
        rollout(world, expert, agent, m, f, s, keep_frames=True)
        for m, f, s in zip(_mixers(), lengths, starts, strict=True)
    ]
    # The episodes really differ from each other and the agent really acts (not the expert's copy).
    assert not np.array_equal(sequential[0].poses, sequential[1].poses)
    assert np.abs(sequential[0].executed - sequential[0].expert).max() > 1e-3
    parallel = pool.run(agent, specs)
    assert [e.n for e in parallel] == lengths
    for seq_ep, par_ep in zip(sequential, parallel, strict=True):
        _assert_close(seq_ep, par_ep)


def test_the_same_episodes_together_give_the_same_bits(world, pool, agent) -> None:
    """Deterministic: the same episodes in the same company (a resume replays the company, see dagger)."""
    lengths = [FRAMES, FRAMES - 4, FRAMES + 6]
    together = pool.run(agent, _specs(world, lengths)[0])
    again = pool.run(agent, _specs(world, lengths)[0])
    for a, b in zip(together, again, strict=True):
        _assert_same(a, b)
    alone = pool.run(agent, [_specs(world, lengths)[0][0]])[0]
    _assert_close(together[0], alone)


def test_expert_driven_frames_get_their_agent_actions_afterwards(world, pool, agent) -> None:
    """beta = 1 and ``sample``'s expert frames: the loop executes the expert; the agent's actions are recorded."""
    expert = Autopilot()
    for mode, beta in (("blend", 1.0), ("sample", 0.5)):
        mixers = [Mixer(mode, beta, rng_for(3, k)) for k in range(2)]
        specs, starts = _specs(world, [FRAMES, FRAMES], seed=2, mixers=mixers)
        sequential = [
            rollout(world, expert, agent, Mixer(mode, beta, rng_for(3, k)), FRAMES, s, keep_frames=True)
            for k, s in enumerate(starts)
        ]
        parallel = pool.run(agent, specs)
        for seq_ep, par_ep in zip(sequential, parallel, strict=True):
            by_expert = seq_ep.expert_in_control
            assert by_expert.any()
            np.testing.assert_array_equal(seq_ep.executed[by_expert], seq_ep.expert[by_expert])
            # the agent's recorded action of every frame is the one its hypervector gives
            s, t = agent.act_hypervectors(seq_ep.hypervectors)
            np.testing.assert_allclose(seq_ep.agent, np.stack([s, t], axis=1), atol=1e-6)
            assert np.abs(seq_ep.agent).sum() > 0
            _assert_close(seq_ep, par_ep)


def test_evaluate_with_world_processes_gives_the_sequential_evaluation(world, pool, agent) -> None:
    settings = DaggerSettings(iterations=1, frames=5, beta0=0.7, eval_episodes=EPISODES, eval_frames=FRAMES)
    starts = evaluation_poses(StartPoseSampler(world, 0.1, 0.3), 9, EPISODES)
    for learner in (agent, None):  # the agent's evaluation, and the expert's floor (no CNN)
        plain = evaluate(world, Autopilot(), learner, starts, settings)
        fast = evaluate(world, Autopilot(), learner, starts, settings, pool=pool)
        assert abs(fast.aef() - plain.aef()) < 1e-3 and abs(fast.aef_steer() - plain.aef_steer()) < 1e-4
        for a, b in zip(plain.episodes, fast.episodes, strict=True):
            np.testing.assert_allclose(a.agent, b.agent, atol=1e-6)
            np.testing.assert_allclose(a.errors, b.errors, atol=1e-3)
            np.testing.assert_allclose(a.hypervectors, b.hypervectors, atol=1e-5)


def test_heads_with_spaced_memory_see_the_same_frames_in_world_processes(world, pool) -> None:
    """``head.memory=2 head.memory_stride=3``: each frame's heads input in the world-process loop and in
    the sequential rollout reaches six frames back in its own episode, as training's rows do."""
    from imitcli.memory import stacked

    perception = build_perception(BackboneConfig(input_size=32), PoolingConfig("avg"), seed=0)
    heads = Heads(perception.hypervector_size, HeadConfig(memory=2, memory_stride=3), seed=1)
    expert, frames = Autopilot(), [world.reset()]
    for _ in range(40):  # fitted on a real drive's rows, to a steer that the frames six back move
        frames.append(world.step(*expert.act(world)))
    X = stacked(perception.features(np.stack(frames)), 2, 3)
    z = (X - X.mean(0)) @ np.random.default_rng(0).normal(size=X.shape[1]).astype(np.float32)
    train_heads(heads, X, np.tanh(z / z.std()), 1 / (1 + np.exp(-z / z.std())), seed=0, max_iter=50)
    remembering = OnlineAgent(Agent(perception, heads))
    lengths = [FRAMES, FRAMES + 6]
    specs, starts = _specs(world, lengths, mixers=_mixers()[:2])
    sequential = [
        rollout(world, Autopilot(), remembering, m, f, s, keep_frames=True)
        for m, f, s in zip(_mixers()[:2], lengths, starts, strict=True)
    ]
    parallel = pool.run(remembering, specs)
    # A steer this sharp carries the batched CNN's last bits into the closed loop, so the two loops'
    # paths part; each must have fed its heads its own episode's rows, spaced 3 apart.
    for episode in [*sequential, *parallel]:
        steer, _ = remembering.agent.act_hypervectors(stacked(episode.hypervectors, 2, 3))
        np.testing.assert_allclose(episode.agent[:, 0], steer, atol=1e-5)
        one_frame_back, _ = remembering.agent.act_hypervectors(stacked(episode.hypervectors, 2, 1))
        assert np.abs(one_frame_back[2:] - episode.agent[2:, 0]).max() > 0.05  # the stride counted
    np.testing.assert_array_equal(sequential[0].agent[:2], parallel[0].agent[:2])
