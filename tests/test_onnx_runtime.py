"""perception.runtime=onnx: the frozen perception runs as the exported graph deploy runs, in onnxruntime."""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import numpy as np
import torch

from imitcli.config import compose
from imitcli.learn.blocks import load_block
from imitcli.learn.policy import Agent, Heads
from imitcli.perception import load_or_pretrain
from imitcli.sim import SimWorld, load_scene

from .conftest import smoke_cache, train_each


def _frames(n: int) -> np.ndarray:
    cfg = compose("train", [])
    world = SimWorld(load_scene("overtake"), cfg.camera, condition="dusk", seed=3)
    try:
        rng = np.random.default_rng(0)
        return np.stack([world.reset(pose=world.random_pose(rng, 0.08, 0.3)) for _ in range(n)])
    finally:
        world.close()


def test_the_onnx_graph_gives_the_default_perceptions_hypervectors_and_steering() -> None:
    """The shipped default perception, 24 scene frames: hypervectors and the heads' steering agree,
    at batch 24 and at batch 1; and at batch 1 on one thread the graph is faster."""
    cfg = compose("train", [])
    perception = load_or_pretrain(cfg, log=str)
    frames = _frames(24)
    torch_agent = Agent(perception, Heads(perception.hypervector_size, cfg.head, seed=1), {"frame_shape": [128, 128]})
    onnx_agent = Agent(perception, torch_agent.heads, {"frame_shape": [128, 128]})
    onnx_agent.run_perception_in_onnx(1)
    a, b = torch_agent.features(frames), onnx_agent.features(frames)
    assert b.shape == a.shape == (24, 512) and b.dtype == np.float32
    assert np.abs(a - b).max() < 1e-4 * np.abs(a).max()
    assert np.allclose(onnx_agent.features(frames[3]), a[3], atol=1e-4 * np.abs(a).max())
    s_torch, _ = torch_agent.act_hypervectors(a)
    s_onnx, _ = onnx_agent.act_hypervectors(b)
    assert np.abs(s_torch - s_onnx).max() < 1e-5
    # side by side, batch 1, one thread (the loop's case): a ratio, not a timing
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        seconds = {}
        for name, agent in (("torch", torch_agent), ("onnx", onnx_agent)):
            agent.features(frames[0])
            t0 = time.perf_counter()
            for frame in frames:
                agent.features(frame)
            seconds[name] = time.perf_counter() - t0
    finally:
        torch.set_num_threads(threads)
    print("perception at batch 1, 1 thread: torch / onnxruntime =", round(seconds["torch"] / seconds["onnx"], 2))
    assert seconds["onnx"] < seconds["torch"]


def test_a_run_with_the_onnx_runtime_drives_the_same_frames_as_torch(
    tmp_path: Path, smoke_perception: Path, smoke_run: Path
) -> None:
    """The session's smoke run is the torch run (its first two iterations are a two-iteration run's:
    every iteration draws from its own seeded streams)."""
    cache = smoke_cache(smoke_perception, tmp_path / "cache")
    common = ["+experiment=smoke", f"perception.cache_dir={cache}", "threads=1", "dagger.iterations=2"]
    runs = {"torch": smoke_run, **train_each(tmp_path, "perception.runtime", ("onnx",), *common)}
    status = {r: json.loads((runs[r] / "status.json").read_text()) for r in runs}
    assert status["onnx"]["perception_runtime"] == "onnx" and status["torch"]["perception_runtime"] == "torch"
    # iteration 1 is the expert's (beta = 1): the same frames, so the hypervectors differ by the runtime alone
    a, b = (load_block(runs[r] / "dataset" / "iter_001.npz").hypervectors for r in ("torch", "onnx"))
    assert a.shape == b.shape and np.abs(a - b).max() < 1e-4 * np.abs(a).max()
    rows = {r: list(csv.DictReader((runs[r] / "metrics.csv").open())) for r in runs}
    assert [row["iteration"] for row in rows["onnx"]] == ["1", "2"]
    assert abs(float(rows["onnx"][0]["aef"]) - float(rows["torch"][0]["aef"])) < 0.02
