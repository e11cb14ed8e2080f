"""Learning module: the two heads, their training, the Agent and its self-contained policy file."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from imitcli.config import BackboneConfig, HeadConfig, PoolingConfig, compose
from imitcli.errors import UserError
from imitcli.learn.policy import Agent, Heads, head_weight_image, hidden_sizes, train_heads
from imitcli.perception import build_perception

torch.set_num_threads(1)


def _dataset(n: int = 2000, d: int = 1024, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.random((n, d), dtype=np.float32) * 2.0
    w = rng.normal(size=d) / np.sqrt(d)
    steer = np.tanh(3.0 * (X - 1.0) @ w).astype(np.float32)
    throttle = (1.0 / (1.0 + np.exp(-2.0 * (X - 1.0) @ w[::-1]))).astype(np.float32)
    return X, steer, throttle


@pytest.mark.parametrize(
    ("layout", "d", "count"),
    [
        ("linear", 1024, 2 * 1025),
        ("1024-8", 1024, 2 * (1024 * 8 + 8 + 9)),
        ("1024-512", 512, 2 * (512 * 256 + 256 + 257)),
        ("1024-1024", 2048, 2 * (2048 * 2048 + 2048 + 2049)),
    ],
)
def test_head_layouts_and_trainable_counts(layout: str, d: int, count: int) -> None:
    cfg = compose("describe", [f"head={layout}"]).head
    heads = Heads(d, cfg)
    assert heads.trainable_parameters == count
    s, t = heads(torch.rand(5, d))
    assert s.shape == t.shape == (5,)
    assert bool((s.abs() <= 1).all()) and bool(((t >= 0) & (t <= 1)).all())


def test_hidden_sizes_follow_the_hypervector() -> None:
    cfg = HeadConfig(layout="1024-8", hidden=[8])
    assert hidden_sizes(cfg, 1024) == [8]
    assert hidden_sizes(cfg, 512) == [4]
    assert hidden_sizes(cfg, 2048) == [16]
    assert hidden_sizes(HeadConfig(hidden=[8], scale_hidden=False), 2048) == [8]


def test_training_fits_and_is_deterministic_for_a_seed() -> None:
    X, steer, throttle = _dataset()
    a, b = Heads(1024, seed=1), Heads(1024, seed=1)
    stats = train_heads(a, X, steer, throttle, seed=5)
    train_heads(b, X, steer, throttle, seed=5)
    assert torch.equal(a.steer[0].weight, b.steer[0].weight)
    assert stats.rows == 2000
    assert stats.mae_steer < 0.05
    assert stats.mae_throttle < 0.05


def test_warm_start_continues_from_the_previous_policy() -> None:
    X, steer, throttle = _dataset()
    heads = Heads(1024)
    cold = train_heads(heads, X, steer, throttle)
    warm = train_heads(heads, X, steer, throttle)
    assert warm.iterations < cold.iterations / 4
    assert warm.loss_steer == pytest.approx(cold.loss_steer, rel=1e-4)
    reset = train_heads(heads, X, steer, throttle, warm_start=False)
    assert reset.iterations > warm.iterations


def test_hidden_layout_trains() -> None:
    X, steer, throttle = _dataset(n=500, d=64)
    heads = Heads(64, HeadConfig(layout="1024-8", hidden=[8], scale_hidden=False))
    stats = train_heads(heads, X, steer, throttle, seed=0, max_iter=200)
    assert stats.mae_steer < 0.1


def test_bad_shapes_are_refused() -> None:
    X, steer, throttle = _dataset(n=10)
    with pytest.raises(ValueError, match="do not fit the heads. input of 512"):
        train_heads(Heads(512), X, steer, throttle)


def test_head_weights_as_a_32x32_image() -> None:
    X, steer, throttle = _dataset()
    heads = Heads(1024)
    train_heads(heads, X, steer, throttle)
    image = head_weight_image(heads, "steer")
    assert image.shape == (32, 32)
    w = heads.steer[0].weight.detach().numpy()[0] / float(heads.x_scale)
    np.testing.assert_allclose(image.ravel(), w, rtol=1e-6)
    assert head_weight_image(Heads(512), "throttle").shape == (16, 32)


def test_wide_low_rank_hypervectors_without_l2_still_train() -> None:
    # 200 rows of a 2048-wide hypervector of rank 50 (InceptionV3-like): with l2 = 0 the float32
    # covariance of the whitening is indefinite by round-off, and the fit falls back to float64.
    rng = np.random.default_rng(0)
    base = rng.normal(size=(200, 50)) @ rng.normal(size=(50, 2048))
    X = (np.maximum(base, 0) + 1e-3 * rng.random((200, 2048))).astype(np.float32)
    steer, throttle = np.tanh(base[:, 0] / 10), 1 / (1 + np.exp(-base[:, 1] / 10))
    heads = Heads(2048, seed=0)
    stats = train_heads(heads, X, steer, throttle, l2=0.0)
    assert all(torch.isfinite(p).all() for p in heads.parameters())
    assert stats.mae_steer < 0.01 and stats.mae_throttle < 0.01


def _agent(input_size: int = 32, name: str = "mobilenet") -> Agent:
    perception = build_perception(BackboneConfig(name=name, input_size=input_size), PoolingConfig())
    heads = Heads(perception.hypervector_size, seed=2)
    return Agent(perception, heads, {"frame_shape": [40, 40]})


def test_save_load_gives_identical_actions(tmp_path) -> None:
    agent = _agent()
    frames = np.random.default_rng(0).integers(0, 256, (6, 40, 40, 3), dtype=np.uint8)
    X = agent.features(frames)
    train_heads(agent.heads, X, np.linspace(-1, 1, 6), np.linspace(0, 1, 6))
    path = agent.save(tmp_path / "policies" / "pi_1.pt")
    loaded = Agent.load(path, expected=agent.perception.manifest())
    s0, t0 = agent.act_batch(frames)
    s1, t1 = loaded.act_batch(frames)
    assert np.array_equal(s0, s1) and np.array_equal(t0, t1)
    assert loaded.act(frames[0]) == agent.act(frames[0])
    assert loaded.manifest["hypervector_size"] == 1024
    # The file loads without unpickling arbitrary objects.
    assert torch.load(path, weights_only=True)["format"] == "imitcli-policy/1"


@pytest.mark.parametrize(
    ("other", "needle"),
    [
        ({"input_size": 64}, "input_size=32"),
        ({"backbone": "vgg19"}, "backbone='mobilenet'"),
        ({"normalisation": "per_frame"}, "normalisation='fixed'"),
    ],
)
def test_manifest_mismatch_is_refused(tmp_path, other: dict, needle: str) -> None:
    agent = _agent()
    path = agent.save(tmp_path / "pi.pt")
    expected = {**agent.perception.manifest(), **other}
    with pytest.raises(UserError) as info:
        Agent.load(path, expected=expected)
    assert needle in str(info.value)
    assert "\n" not in str(info.value)


def test_frames_of_another_size_are_refused() -> None:
    agent = _agent()
    with pytest.raises(UserError, match="trained on 40x40"):
        agent.act(np.zeros((64, 64, 3), np.uint8))


def test_a_file_that_is_not_a_policy_is_refused(tmp_path) -> None:
    path = tmp_path / "x.pt"
    torch.save({"weights": torch.zeros(3)}, path)
    with pytest.raises(UserError, match="not an imitcli policy"):
        Agent.load(path)
    with pytest.raises(UserError, match="not found"):
        Agent.load(tmp_path / "missing.pt")


def test_the_whitened_linear_fit_reaches_the_optimum_plain_lbfgs_approaches() -> None:
    import imitcli.learn.policy as policy

    # Correlated features, as a CNN's are: a power-law spectrum (the k-th direction has scale 1/k),
    # and labels that depend on every direction.
    rng = np.random.default_rng(3)
    n, d = 3000, 1024
    rotation, _ = np.linalg.qr(rng.normal(size=(d, d)))
    X = ((rng.normal(size=(n, d)) / np.arange(1, d + 1)) @ rotation.T + 1.0).astype(np.float32)
    centred = X - X.mean(axis=0)
    a = centred @ rng.normal(size=d)
    steer = np.tanh(a / a.std()).astype(np.float32)
    throttle = (1 / (1 + np.exp(-(centred @ rng.normal(size=d)) / 3))).astype(np.float32)
    x, s01, u = torch.as_tensor(X), torch.as_tensor((steer + 1) / 2), torch.as_tensor(throttle)
    l2 = HeadConfig().l2

    def loss(heads: Heads) -> float:
        with torch.no_grad():
            a, b = policy._pre_activations(heads, x)
            penalty = sum(float(h[0].weight.pow(2).sum()) for h in (heads.steer, heads.throttle))
            return float(
                torch.nn.functional.binary_cross_entropy_with_logits(2 * a, s01)
                + torch.nn.functional.binary_cross_entropy_with_logits(b, u)
                + l2 * penalty
            )

    whitened = Heads(1024, HeadConfig(), seed=0)
    fit = train_heads(whitened, X, steer, throttle)  # max_iter 100, the default
    plain, reference = Heads(1024, HeadConfig(), seed=0), Heads(1024, HeadConfig(), seed=0)
    for heads in (plain, reference):  # the same input scaling and the same start
        for name in ("x_mean", "x_scale", "fitted"):
            getattr(heads, name).copy_(getattr(whitened, name))
    with torch.enable_grad():
        plain_calls = policy._fit_plain(plain, x, s01, u, l2, 100)
        policy._fit_plain(reference, x, s01, u, l2, 5000)
    gap_whitened, gap_plain = loss(whitened) - loss(reference), loss(plain) - loss(reference)
    # Within the same 100 iterations the whitened fit is at the optimum; plain L-BFGS is still on its way.
    assert gap_whitened < 1e-5
    assert gap_plain > 1e-4
    assert fit.iterations * 5 < plain_calls
    # Warm, after 300 new rows, it converges in a few evaluations.
    more = np.concatenate([X, X[:300] + 0.01])
    warm = train_heads(whitened, more, np.concatenate([steer, steer[:300]]), np.concatenate([throttle, throttle[:300]]))
    assert warm.iterations <= 15


def _rare_slowing(n: int = 3000, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """D as a track gives it: the expert cruises at 0.6 except in 2% of the frames, those with an
    obstacle close ahead (a few features of the hypervector higher), where it slows to 0.3 or stops."""
    rng = np.random.default_rng(seed)
    X = rng.random((n, 1024), dtype=np.float32)
    near = rng.random(n) < 0.02
    X[near, :8] += 0.5  # the obstacle
    throttle = np.where(near, rng.choice([0.0, 0.3], size=n), 0.6).astype(np.float32)
    return X, np.zeros(n, dtype=np.float32), throttle, near


@pytest.mark.parametrize("layout", ["linear", "1024-8"])
def test_slow_weight_teaches_the_throttle_head_the_rare_slowing_frames(layout: str) -> None:
    """head.slow_weight weighs the frames whose label slows in the throttle loss: on frames it never
    saw, the fitted head slows before an obstacle clearly more than with the plain loss (which the
    cruise frames outvote), and still cruises everywhere else."""
    X, steer, throttle, _ = _rare_slowing(seed=0)
    unseen, _, _, near = _rare_slowing(seed=1)
    out = {}
    for weight in (1.0, 20.0):
        cfg = compose("describe", [f"head={layout}", f"head.slow_weight={weight}"]).head
        heads = Heads(1024, cfg, seed=0)
        train_heads(heads, X, steer, throttle, seed=0)
        with torch.no_grad():
            out[weight] = heads(torch.as_tensor(unseen))[1].numpy()
    plain, weighted = out[1.0], out[20.0]
    assert weighted[near].mean() < plain[near].mean() - 0.05, (plain[near].mean(), weighted[near].mean())
    assert abs(weighted[~near].mean() - 0.6) < 0.05 and abs(plain[~near].mean() - 0.6) < 0.05


def test_slow_weight_1_is_the_plain_loss_and_ridge_refuses_another() -> None:
    from imitcli.errors import ConfigError
    from imitcli.learn.policy import slow_weights

    u = torch.tensor([0.6, 0.6, 0.3, 0.0, 0.6])
    assert slow_weights(u, 1.0) is None
    assert slow_weights(u, 5.0).tolist() == [1.0, 1.0, 5.0, 5.0, 1.0]
    with pytest.raises(ConfigError, match=r"^config error: head.slow_weight=5.0 weighs the cross-entropy"):
        compose("train", ["head=linear", "head.solver=ridge", "head.slow_weight=5"])
    with pytest.raises(ConfigError, match=r"head.slow_weight=0.5 is out of range"):
        compose("train", ["head.slow_weight=0.5"])


FIT_TWICE_IN_A_FRESH_PROCESS = """
import sys, numpy as np, torch
from imitcli.config import HeadConfig
from imitcli.learn.eager import _CACHE, _lazy_wraps
from imitcli.learn.policy import Heads, train_heads
torch.set_num_threads(1)
rng = np.random.default_rng(0)
X = rng.random((300, 64), dtype=np.float32)
w = rng.normal(size=64)
steer, throttle = np.tanh(X @ w - 0.5 * w.sum()), 1 / (1 + np.exp(-(X @ w[::-1]) + 0.5 * w.sum()))

def fits():
    found = []
    for layout in ([], [8]):
        heads = Heads(64, HeadConfig(hidden=layout))
        train_heads(heads, X, steer, throttle, seed=1)
        found += [p.detach().numpy().tobytes() for p in heads.parameters()]
    return found

eager = fits()
print("dynamo imported", "torch._dynamo" in sys.modules)
import torch._dynamo
for inner in _lazy_wraps():  # torch's own path: its lazy decorator wraps each method with torch._dynamo.disable
    delattr(inner, _CACHE)
print("same bits", fits() == eager)
"""


def test_fitting_the_heads_does_not_import_torch_dynamo_and_gives_the_same_bits() -> None:
    """L-BFGS needs no torch._dynamo (about 2 s of every training process's start); the fit of both
    head layouts is the same to the bit as with torch's own wrap of the optimiser's methods."""
    import subprocess
    import sys

    from imitcli.learn.eager import _lazy_wraps

    assert len(_lazy_wraps()) >= 1  # torch still wraps them the way imitcli.learn.eager expects
    script = [sys.executable, "-c", FIT_TWICE_IN_A_FRESH_PROCESS]
    lines = subprocess.run(script, capture_output=True, text=True, check=True).stdout.splitlines()
    assert lines == ["dynamo imported False", "same bits True"]
