"""Algorithm 1 on the real simulator: what the iterations execute, D's growth, evaluation floors."""

from __future__ import annotations

import numpy as np
import pytest

from imitcli.config import BackboneConfig, CameraConfig, HeadConfig, PoolingConfig
from imitcli.learn.dagger import DaggerSettings, Dataset, IterationResult, dagger, rng_for, scene_task
from imitcli.learn.mixed_policy import Envelope, Mixer
from imitcli.learn.parts import OnlineAgent, StartPoseSampler
from imitcli.learn.policy import Agent, Heads
from imitcli.learn.rollout import rollout
from imitcli.perception import build_perception
from imitcli.sim import Autopilot, SimWorld, load_scene

F = 12  # frames per iteration


@pytest.fixture(scope="module")
def world():
    camera = CameraConfig(width=32, height=32)
    with SimWorld(load_scene("lane_keep"), camera, seed=0) as w:
        yield w


@pytest.fixture
def agent() -> OnlineAgent:
    perception = build_perception(BackboneConfig(input_size=32), PoolingConfig("avg"), seed=0)
    heads = Heads(perception.hypervector_size, HeadConfig(max_iter=5), seed=0)
    return OnlineAgent(Agent(perception, heads), max_iter=5)


def _run(world, agent, mixing: str, iterations: int) -> tuple[Dataset, list[IterationResult]]:
    settings = DaggerSettings(
        iterations=iterations,
        frames=F,
        beta0=0.7,
        mixing=mixing,
        envelope=Envelope(0.15, 0.6),
        eval_episodes=1,
        eval_frames=5,
    )
    results: list[IterationResult] = []
    poses = StartPoseSampler(world, 0.05, 0.1)
    D = dagger(settings, 3, [scene_task(world, poses, settings, 3)], Autopilot(), agent, Dataset(), 1, results.append)
    return D, results


def test_iteration_one_executes_exactly_the_expert_and_D_grows_by_f(world, agent) -> None:
    D, results = _run(world, agent, "blend", iterations=3)
    first = results[0].D_i
    assert results[0].beta == 1.0
    np.testing.assert_array_equal(first.executed, first.expert)
    assert first.expert_in_control.all()
    assert [r.frames_total for r in results] == [F, 2 * F, 3 * F]
    assert len(D) == 3 * F
    assert [round(r.beta, 6) for r in results] == [1.0, 0.7, 0.49]
    X, steer, throttle = D.arrays()
    assert X.shape == (3 * F, 1024) and steer.shape == throttle.shape == (3 * F,)


def test_blend_executes_the_weighted_sum_in_closed_loop(world, agent) -> None:
    _, results = _run(world, agent, "blend", iterations=2)
    second = results[1].D_i
    beta = results[1].beta
    np.testing.assert_allclose(second.executed, beta * second.expert + (1 - beta) * second.agent, atol=1e-12)


def test_sample_executes_either_the_expert_or_the_agent(world, agent) -> None:
    _, results = _run(world, agent, "sample", iterations=2)
    D_2 = results[1].D_i
    chosen = np.where(D_2.expert_in_control[:, None], D_2.expert, D_2.agent)
    np.testing.assert_array_equal(D_2.executed, chosen)
    # the same coin flips as a Mixer with the iteration's own generator
    mixer = Mixer("sample", results[1].beta, rng_for(3, 2, 2))
    flips = [mixer((1.0, 1.0), (0.0, 0.0))[1] for _ in range(F)]
    np.testing.assert_array_equal(D_2.expert_in_control, flips)


def test_gated_hands_control_to_the_expert_outside_the_envelope(world, agent) -> None:
    # An agent pushed off the road by a scripted hard-left steer: the expert must take over.
    pose = world.random_pose(np.random.default_rng(0), 0.0, 0.0)
    mixer = Mixer("gated", 0.5, np.random.default_rng(0), Envelope(0.1, 0.4))

    class LeftPuller:
        def hypervector(self, frame: np.ndarray) -> np.ndarray:
            return np.zeros(1, np.float32)

        def act_hypervector(self, h: np.ndarray) -> tuple[float, float]:
            return (-1.0, 0.6)

    ep = rollout(world, Autopilot(), LeftPuller(), mixer, 60, pose)
    assert ep.takeovers >= 1
    by_expert = ep.expert_in_control
    np.testing.assert_array_equal(ep.executed[by_expert], ep.expert[by_expert])
    np.testing.assert_array_equal(ep.executed[~by_expert], ep.agent[~by_expert])
    assert ep.errors[:, 2].max() < 0.5  # the expert kept it mostly on the road


def test_rollouts_split_the_f_frames_over_start_poses_and_world_processes_change_nothing(world, agent) -> None:
    """dagger.rollouts=3: each iteration's f frames come from three episodes from three start poses,
    tagged in D; driven in world processes (beside the evaluation) they are the same rollouts."""
    from imitcli.learn.parallel import WorldPool
    from imitcli.learn.rollout import EPISODE_META, episodes_of

    settings = DaggerSettings(iterations=2, frames=3 * F + 1, beta0=0.7, eval_episodes=1, eval_frames=5, rollouts=3)
    assert settings.rollout_frames() == [F + 1, F, F]
    poses = StartPoseSampler(world, 0.05, 0.1)
    fresh = lambda: OnlineAgent(Agent(agent.agent.perception, Heads(1024, HeadConfig(max_iter=5), seed=0)), 5)  # noqa: E731
    alone: list[IterationResult] = []
    dagger(settings, 3, [scene_task(world, poses, settings, 3)], Autopilot(), fresh(), Dataset(), 1, alone.append)
    block = alone[0].D_i
    assert block.n == 3 * F + 1 and [s.stop - s.start for s in episodes_of(block)] == [F + 1, F, F]
    assert list(np.unique(block.meta[EPISODE_META])) == [0, 1, 2]
    firsts = [block.poses[s.start] for s in episodes_of(block)]
    assert min(np.linalg.norm(a[:2] - b[:2]) for k, a in enumerate(firsts) for b in firsts[k + 1 :]) > 0.05
    pooled: list[IterationResult] = []
    with WorldPool(world, Autopilot(), settings.eval_episodes + settings.rollouts) as pool:
        tasks = [scene_task(world, poses, settings, 3, pool=pool)]
        dagger(settings, 3, tasks, Autopilot(), fresh(), Dataset(), 1, pooled.append)
    np.testing.assert_array_equal(alone[0].D_i.poses, pooled[0].D_i.poses)  # beta = 1: the expert drives
    for a, b in zip(alone, pooled, strict=True):
        starts = [s.start for s in episodes_of(a.D_i)]
        np.testing.assert_array_equal(a.D_i.poses[starts], b.D_i.poses[starts])  # the same three starts
        assert a.D_i.aef() == pytest.approx(b.D_i.aef(), abs=1e-3)


def test_two_scenes_with_two_rollouts_each_tag_every_row_with_its_scene_and_episode(world, agent) -> None:
    """A run over two scenes, dagger.rollouts=2: each iteration's block holds both scenes' two
    rollouts, scene after scene, each row tagged with its scene and its episode."""
    from imitcli.learn.rollout import EPISODE_META, SCENE_META, episodes_of

    settings = DaggerSettings(iterations=2, frames=2 * F, beta0=0.7, eval_episodes=1, eval_frames=5, rollouts=2)
    with SimWorld(load_scene("brake_wall"), CameraConfig(width=32, height=32), seed=0) as other:
        tasks = [scene_task(w, StartPoseSampler(w, 0.05, 0.1), settings, 3, w.scene.name) for w in (world, other)]
        results: list[IterationResult] = []
        D = dagger(settings, 3, tasks, Autopilot(), agent, Dataset(), 1, results.append)
        # each scene's starts come from its own stream: (seed, i, start stream, scene index)
        starts = [tasks[s].poses.random_pose(rng_for(3, 1, 1, s)) for s in (0, 1)]
    assert len(D) == 2 * 2 * 2 * F
    for r in results:
        block = r.D_i
        assert list(block.meta[SCENE_META]) == [0] * 2 * F + [1] * 2 * F
        assert [s.stop - s.start for s in episodes_of(block)] == [F] * 4
        assert list(np.unique(block.meta[EPISODE_META])) == [0, 1, 2, 3]
        assert [len(ev.episodes) for ev in r.evaluations] == [1, 1] and len(r.evaluation.episodes) == 2
    firsts = [e.start for e in episodes_of(results[0].D_i)][::2]  # each scene's first rollout
    for first, start in zip(firsts, starts, strict=True):
        np.testing.assert_allclose(results[0].D_i.poses[first], [start.x, start.y, start.yaw], atol=1e-9)
