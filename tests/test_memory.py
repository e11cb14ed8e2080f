"""Heads with memory (``head.memory=k``): what they see, what they cost, and that every runtime agrees.

The heads' input of a frame is its hypervector and the k before it in the episode (newest first, the
first frame standing in before the start). Checked on real NatureCNN perceptions, a real rollout in a
pybullet world, the real ONNX export run by onnxruntime, and the numpy heads of the torch-free robot.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from imitcli.config import BackboneConfig, CameraConfig, HeadConfig, PoolingConfig
from imitcli.deploy.export import export_policy
from imitcli.deploy.numpy_heads import NumpyHeads
from imitcli.deploy.onnx_policy import OnnxPerception, OnnxPolicy
from imitcli.learn.dagger import Dataset
from imitcli.learn.mixed_policy import Mixer
from imitcli.learn.parts import OnlineAgent
from imitcli.learn.policy import Agent, Heads, train_heads
from imitcli.learn.rollout import rollout
from imitcli.memory import Recall, reach, stacked, with_memory
from imitcli.perception import build_perception
from imitcli.perception.checkpoint import save_perception
from imitcli.sim import Autopilot, SimWorld

torch.set_num_threads(1)
SMALL = CameraConfig(width=32, height=32)
NATURE = BackboneConfig(name="nature_cnn", input_size=40, normalisation="per_frame", mean=[0.5] * 3, std=[0.5] * 3)


def _frames(n: int = 12) -> np.ndarray:
    """n consecutive frames of the autopilot driving overtake."""
    with SimWorld("overtake", SMALL) as world:
        expert, out = Autopilot(), [world.reset()]
        for _ in range(n - 1):
            out.append(world.step(*expert.act(world)))
    return np.stack(out)


def _agent(memory: int, hidden: list[int] | None = None, seed: int = 0, stride: int = 1) -> Agent:
    """A NatureCNN agent whose heads (with memory) were fitted to steer by the frames' hypervectors."""
    perception = build_perception(NATURE, PoolingConfig("avg"), seed=seed)
    layout = HeadConfig(hidden=hidden or [], memory=memory, memory_stride=stride, l2=1e-4)
    heads = Heads(perception.hypervector_size, layout, seed=seed)
    agent = Agent(perception, heads, {"frame_shape": [SMALL.height, SMALL.width]})
    X = stacked(agent.features(_frames(40)), memory, stride)
    rng = np.random.default_rng(seed)
    w = rng.normal(size=X.shape[1]).astype(np.float32)
    z = (X - X.mean(0)) @ w
    train_heads(heads, X, np.tanh(z / z.std()), 1 / (1 + np.exp(-z / z.std())), seed=seed)
    return agent


def test_memory_changes_exactly_the_first_layers_inputs_and_the_manifest() -> None:
    D = 512
    for hidden in ([], [8]):
        plain, remembering = (Heads(D, HeadConfig(hidden=hidden, memory=m)) for m in (0, 3))
        first = hidden[0] * D // 1024 if hidden else 1  # hidden sizes scale with D; linear: one output
        assert remembering.trainable_parameters - plain.trainable_parameters == 2 * 3 * D * first
        assert remembering.input_size == 4 * D and plain.input_size == D
    agent = _agent(2)
    assert agent.manifest["head"]["memory"] == 2 and agent.memory == 2
    assert _agent(0).manifest["head"]["memory"] == 0
    # The stride picks which frames the memory holds, not how many: the parameters stay, the manifest says it.
    spaced = Heads(D, HeadConfig(hidden=[8], memory=3, memory_stride=8))
    assert spaced.trainable_parameters == remembering.trainable_parameters and spaced.input_size == 4 * D
    assert _agent(2, stride=8).manifest["head"]["memory_stride"] == 8 and agent.manifest["head"]["memory_stride"] == 1


def test_a_stride_spaces_the_memory_and_every_builder_agrees() -> None:
    H = np.arange(20, dtype=np.float32)[:, None] * np.ones((1, 2), np.float32)  # row t holds t
    X = stacked(H, 3, 4)
    assert X[13, ::2].tolist() == [13, 9, 5, 1]  # h_t, h_(t-4), h_(t-8), h_(t-12)
    assert X[5, ::2].tolist() == [5, 1, 0, 0]  # before the start: the episode's first frame
    assert X[0, ::2].tolist() == [0, 0, 0, 0]
    recall = Recall(3, 4)
    for t in range(20):  # a driving loop's memory (the robot, drive) and a rollout's agree with training's
        np.testing.assert_array_equal(with_memory(H[t], list(H[:t]), 3, 4), X[t])
        np.testing.assert_array_equal(with_memory(H[t], list(H[max(0, t - reach(3, 4)) : t]), 3, 4), X[t])
        np.testing.assert_array_equal(recall.push(H[t]), X[t])
    np.testing.assert_array_equal(stacked(H, 3, 1), stacked(H, 3))  # stride 1: the frames just before


def test_training_rows_stack_within_an_episode_never_across() -> None:
    H = [np.arange(6, dtype=np.float32).reshape(3, 2) + 100 * b for b in range(2)]
    D = Dataset()
    for block in H:
        D.add(_block(block))
    X, _, _ = D.arrays(memory=2)
    assert X.shape == (6, 6)
    np.testing.assert_array_equal(X[3], [100, 101, 100, 101, 100, 101])  # the second episode's first row
    np.testing.assert_array_equal(X[5], [104, 105, 102, 103, 100, 101])
    np.testing.assert_array_equal(D.arrays(memory=0)[0], np.concatenate(H))


def _block(H: np.ndarray):  # noqa: ANN202
    from imitcli.learn.rollout import Rollout

    n = len(H)
    return Rollout(H, np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 3)), np.zeros((n, 3)),
                   np.zeros(n, bool), 0.0)  # fmt: skip


@pytest.mark.parametrize("stride", [1, 3])
def test_a_rollout_feeds_the_heads_each_frame_with_the_frames_before_it(stride: int) -> None:
    agent = _agent(2, hidden=[8], stride=stride)
    with SimWorld("overtake", SMALL) as world:
        episode = rollout(
            world, Autopilot(), OnlineAgent(agent), Mixer("blend", 0.5, np.random.default_rng(0)), 25, None
        )
    X = stacked(episode.hypervectors, 2, stride)
    steer, throttle = agent.act_hypervectors(X)
    np.testing.assert_allclose(episode.agent[:, 0], steer, atol=1e-6)
    np.testing.assert_allclose(episode.agent[:, 1], throttle, atol=1e-6)
    # Without the memory the same heads would have acted otherwise: the frames before counted.
    alone, _ = agent.act_hypervectors(np.tile(episode.hypervectors, (1, 3)))
    assert np.abs(alone[2:] - steer[2:]).max() > 1e-3


@pytest.mark.parametrize("stride", [1, 2])
def test_pt_onnx_and_numpy_runtime_agree_on_the_same_frames(tmp_path: Path, stride: int) -> None:
    agent = _agent(3, stride=stride)  # linear heads: the numpy heads of the torch-free robot read them from the graph
    policy = agent.save(tmp_path / "pi_1.pt")
    frames = _frames(10)
    torch_actions = [agent.act(f) for f in frames]
    onnx_policy = OnnxPolicy(export_policy(policy, "onnx"))
    assert onnx_policy.memory == 3 and [i.name for i in onnx_policy.model.graph.input] == ["frames", "memory"]
    onnx_actions = [onnx_policy.act(f) for f in frames]
    # The numpy runtime: the ONNX perception, numpy heads read from the policy graph, memory kept by Recall.
    checkpoint = save_perception(agent.perception, tmp_path / "perception.pt")
    perception = OnnxPerception(export_policy(checkpoint, "onnx", frame_shape=(32, 32)))
    heads = NumpyHeads.from_onnx(onnx_policy.model, "policy")
    assert heads.memory == 3 and heads.size == 4 * perception.hypervector_size
    assert heads.memory_stride == onnx_policy.memory_stride == stride
    recall = Recall(3, heads.memory_stride)
    numpy_actions = [heads.act(recall.push(perception.features(f[None])[0])[None]) for f in frames]
    numpy_actions = [(float(s[0]), float(t[0])) for s, t in numpy_actions]
    np.testing.assert_allclose(onnx_actions, torch_actions, atol=1e-4)
    np.testing.assert_allclose(numpy_actions, torch_actions, atol=1e-4)
    assert np.ptp(np.array(torch_actions)[:, 0]) > 0.05  # the steering moves: the agreement is not of constants
    onnx_policy.reset()  # a new episode forgets the last one's frames
    assert onnx_policy.act(frames[5]) == pytest.approx(_fresh_act(agent, frames[5]), abs=1e-4)


def _fresh_act(agent: Agent, frame: np.ndarray) -> tuple[float, float]:
    agent.reset()
    return agent.act(frame)


def test_the_stride_is_a_key_of_every_head_layout_and_is_checked() -> None:
    from imitcli.config import ConfigError, compose

    for layout in ("linear", "1024-8", "1024-512", "1024-1024"):
        cfg = compose("train", [f"head={layout}", "head.memory=4", "head.memory_stride=8"])
        assert (cfg.head.memory, cfg.head.memory_stride) == (4, 8)
        assert compose("train", [f"head={layout}"]).head.memory_stride == 1
    with pytest.raises(ConfigError, match="head.memory_stride"):
        compose("train", ["head.memory_stride=0"])
