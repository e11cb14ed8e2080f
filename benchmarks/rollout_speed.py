"""DAgger rollout frames/s against CNN-only batch-1 frames/s on the same frames (target ratio >= 0.8).

A rollout frame covers physics, rendering, CNN, heads, expert label, mixing and AEF. The two are
measured alternately, several times, and the ratio is the median of the per-repeat ratios, so
the load of a shared machine hits both alike.

Usage: python -m benchmarks.rollout_speed [--quick]
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from benchmarks.common import Section, Sizes, median, script_main

TARGET = 0.8


def _parts(sizes: Sizes, worlds: int) -> tuple[list[Any], Any, Any, list[Any]]:
    """Worlds, expert, online agent and evaluation start poses at the benchmark's sizes."""
    from imitcli.config import BackboneConfig, CameraConfig, HeadConfig, PoolingConfig
    from imitcli.dagger import evaluation_poses
    from imitcli.learner import OnlineAgent, StartPoseSampler
    from imitcli.perception import build_perception
    from imitcli.policy import Agent, Heads
    from imitcli.sim import Autopilot, SimWorld

    camera = CameraConfig(width=sizes.camera, height=sizes.camera)
    all_worlds = [SimWorld("overtake", camera, seed=0) for _ in range(worlds)]
    perception = build_perception(BackboneConfig(input_size=sizes.input_size), PoolingConfig("avg"), seed=0)
    agent = OnlineAgent(Agent(perception, Heads(perception.hypervector_size, HeadConfig(), seed=0)))
    starts = evaluation_poses(StartPoseSampler(all_worlds[0], 0.08, 0.17), 0, sizes.eval_episodes)
    return all_worlds, Autopilot(), agent, starts


def cnn_only_fps(agent: Any, frames: np.ndarray) -> float:
    """Batch-1 hypervector frames/s over ``frames`` (the rollout's own frames)."""
    t0 = time.perf_counter()
    for frame in frames:
        agent.hypervector(frame)
    return len(frames) / (time.perf_counter() - t0)


def run(sizes: Sizes) -> Section:
    """Measurement 2 of issue 8: sequential rollouts, and lock-step evaluation episodes when available."""
    from imitcli.dagger import rng_for
    from imitcli.mixed_policy import Mixer
    from imitcli.rollout import rollout

    section = Section("rollout")
    worlds, expert, agent, starts = _parts(sizes, sizes.eval_episodes)
    world = worlds[0]
    f = sizes.rollout_frames
    rollout(world, expert, agent, Mixer("blend", 0.0, rng_for(0, 4)), 3, starts[0])  # warm-up
    seq: list[dict[str, float]] = []
    for r in range(sizes.rollout_repeats):
        ep = rollout(
            world, expert, agent, Mixer("blend", 0.0, rng_for(0, 4)), f, starts[r % len(starts)], keep_frames=True
        )
        assert ep.frames is not None
        cnn = cnn_only_fps(agent, ep.frames)
        seq.append({"rollout_fps": ep.fps(), "cnn_fps": cnn, "ratio": ep.fps() / cnn})
    ratio = median([s["ratio"] for s in seq])
    section.details["sequential"] = seq
    section.add("CNN only, batch 1", median([s["cnn_fps"] for s in seq]), "frames/s")
    section.add("rollout, one episode", median([s["rollout_fps"] for s in seq]), "frames/s")
    section.add("ratio rollout / CNN", ratio, "x", f">= {TARGET}", ratio >= TARGET)
    if len(starts) > 1:
        _lockstep(section, worlds, expert, agent, starts, sizes)
    for w in worlds:
        w.close()
    return section


def _lockstep(section: Section, worlds: list[Any], expert: Any, agent: Any, starts: list[Any], sizes: Sizes) -> None:
    """E evaluation episodes: one after the other, and in lock-step (eager and traced CNN), vs CNN-only."""
    from imitcli.dagger import rng_for
    from imitcli.lockstep import rollouts_lockstep, traced_features
    from imitcli.mixed_policy import Mixer
    from imitcli.rollout import rollout

    f, n = sizes.rollout_frames, len(starts)
    mixers = lambda: [Mixer("blend", 0.0, rng_for(0, 4)) for _ in starts]  # noqa: E731
    first = rollout(worlds[0], expert, agent, mixers()[0], 2, starts[0], keep_frames=True)
    assert first.frames is not None
    traced = traced_features(agent.agent.perception, first.frames[0])
    runs: list[dict[str, float]] = []
    for _ in range(sizes.rollout_repeats):
        t0 = time.perf_counter()
        eps = [
            rollout(worlds[0], expert, agent, m, f, s, keep_frames=True) for m, s in zip(mixers(), starts, strict=True)
        ]
        seq = n * f / (time.perf_counter() - t0)
        frames = np.concatenate([e.frames for e in eps if e.frames is not None])
        t0 = time.perf_counter()
        rollouts_lockstep(worlds, expert, agent, mixers(), f, starts)
        eager = n * f / (time.perf_counter() - t0)
        t0 = time.perf_counter()
        rollouts_lockstep(worlds, expert, agent, mixers(), f, starts, features=traced)
        fast = n * f / (time.perf_counter() - t0)
        cnn = cnn_only_fps(agent, frames)
        runs.append({"sequential_fps": seq, "lockstep_fps": eager, "lockstep_traced_fps": fast, "cnn_fps": cnn})
    section.details["evaluation"] = {"episodes": n, "traced_identical": traced is not None, "runs": runs}
    for key, label in (
        ("sequential_fps", f"{n} eval episodes, one after another"),
        ("lockstep_fps", f"{n} eval episodes, lock-step"),
        ("lockstep_traced_fps", f"{n} eval episodes, lock-step + traced CNN"),
    ):
        ratio = median([r[key] / r["cnn_fps"] for r in runs])
        section.add(label, median([r[key] for r in runs]), "frames/s")
        section.add("  ratio to CNN only", ratio, "x", f">= {TARGET}", ratio >= TARGET)


def main() -> None:
    """Measure and print."""
    script_main(run, __doc__ or "")


if __name__ == "__main__":
    main()
