"""DAgger rollout frames/s against CNN-only batch-1 frames/s on the same frames (target ratio >= 0.8).

Both run the default pipeline's perception and heads (``imitcli train``'s composed config: the
backbone, its input size, the pooling and the head layout), not a dataclass default.

A rollout frame covers physics, rendering, CNN, heads, expert label, mixing and AEF. The two are
measured alternately, several times, and the ratio is the median of the per-repeat ratios, so
the load of a shared machine hits both alike.

Two loops are measured. One training episode alone is a closed loop in which rendering and the
CNN take turns, so it cannot pass CNN / (CNN + render). One DAgger iteration's driving (the E
evaluation episodes of pi_i and the training rollout of iteration i + 1, as `imitcli train` runs
it) overlaps them: world processes render while this process runs the CNN
(:mod:`imitcli.learn.parallel`), on the torch threads `imitcli train` gives it (``run_threads``).

Usage: python -m benchmarks.rollout_speed [--quick]
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from benchmarks.common import Section, Sizes, median, script_main

TARGET = 1.0


def pipeline(sizes: Sizes) -> Any:
    """The config `imitcli train` runs by default (backbone, pooling, heads, camera), at the benchmark's sizes.

    The full sizes are the defaults themselves; the quick ones shrink the camera and the network
    input to the backbone's smallest.
    """
    from imitcli.config import compose
    from imitcli.perception.backbones import MIN_INPUT

    cfg = compose("train", [])
    if not sizes.quick:
        return cfg
    side = max(sizes.input_size, MIN_INPUT[cfg.backbone.name])
    return compose(
        "train", [f"camera.width={sizes.camera}", f"camera.height={sizes.camera}", f"backbone.input_size={side}"]
    )


def _parts(sizes: Sizes, worlds: int) -> tuple[list[Any], Any, Any, list[Any]]:
    """Worlds, expert, online agent and evaluation start poses of the default pipeline.

    The perception is the default backbone and pooling with seeded random weights: the default
    pipeline's pretrained checkpoint computes the same operations, so it takes the same time.
    """
    from imitcli.learn.dagger import evaluation_poses
    from imitcli.learn.parts import OnlineAgent, StartPoseSampler
    from imitcli.learn.policy import Agent, Heads
    from imitcli.perception import build_perception
    from imitcli.sim import Autopilot, SimWorld

    cfg = pipeline(sizes)
    all_worlds = [SimWorld("overtake", cfg.camera, seed=0) for _ in range(worlds)]
    perception = build_perception(cfg.backbone, cfg.pooling, seed=0)
    agent = OnlineAgent(Agent(perception, Heads(perception.hypervector_size, cfg.head, seed=0)))
    starts = evaluation_poses(StartPoseSampler(all_worlds[0], 0.08, 0.17), 0, sizes.eval_episodes)
    return all_worlds, Autopilot(), agent, starts


def cnn_only_fps(agent: Any, frames: np.ndarray) -> float:
    """Batch-1 hypervector frames/s over ``frames`` (the rollout's own frames)."""
    t0 = time.perf_counter()
    for frame in frames:
        agent.hypervector(frame)
    return len(frames) / (time.perf_counter() - t0)


def run(sizes: Sizes) -> Section:
    """The rollout measurement: one sequential episode, and one iteration's driving in world processes."""
    from imitcli.learn.dagger import rng_for
    from imitcli.learn.mixed_policy import Mixer
    from imitcli.learn.rollout import rollout

    section = Section("rollout")
    cfg = pipeline(sizes)
    section.details["pipeline"] = {"backbone": cfg.backbone.name, "input_size": cfg.backbone.input_size,
                                   "pooling": cfg.pooling.kind, "head": cfg.head.layout,
                                   "camera": [cfg.camera.width, cfg.camera.height]}  # fmt: skip
    worlds, expert, agent, starts = _parts(sizes, 1)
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
    net = f"{cfg.backbone.name} {cfg.backbone.input_size}px"  # the default pipeline's, as `make train` runs
    section.add(f"CNN only ({net}), batch 1", median([s["cnn_fps"] for s in seq]), "frames/s")
    section.add("rollout, one episode", median([s["rollout_fps"] for s in seq]), "frames/s")
    section.add("ratio one episode / CNN", ratio, "x", note="closed loop: render and CNN take turns")
    _iteration(section, world, expert, agent, starts, sizes)
    world.close()
    return section


def _iteration(section: Section, world: Any, expert: Any, agent: Any, starts: list[Any], sizes: Sizes) -> None:
    """One iteration's driving (E evaluation episodes + the next training rollout): sequential vs world processes."""
    import torch

    from imitcli.learn.dagger import drive, rng_for
    from imitcli.learn.mixed_policy import Mixer
    from imitcli.learn.parallel import EpisodeSpec, WorldPool
    from imitcli.threads import choose_threads

    train_frames, eval_frames = sizes.iteration_frames
    default_threads = torch.get_num_threads()
    threads = choose_threads(0, len(starts) + 1)  # as imitcli.learn.parts.run_threads

    def episodes(keep: bool) -> list[EpisodeSpec]:
        evaluation = [EpisodeSpec(Mixer("blend", 0.0, rng_for(0, 4)), eval_frames, s, keep_frames=keep) for s in starts]
        return [*evaluation, EpisodeSpec(Mixer("blend", 0.49, rng_for(0, 3, 2)), train_frames, starts[0], None, keep)]

    runs: list[dict[str, float]] = []
    with WorldPool(world, expert, len(starts) + 1) as pool:
        torch.set_num_threads(threads)
        try:
            pool.run(agent, [EpisodeSpec(Mixer("blend", 0.0, rng_for(0, 4)), 3, starts[0])])  # warm-up
            for _ in range(sizes.rollout_repeats):
                t0 = time.perf_counter()
                plain = drive(world, expert, agent, episodes(keep=True))
                seq = sum(e.n for e in plain) / (time.perf_counter() - t0)
                t0 = time.perf_counter()
                fast = pool.run(agent, episodes(keep=False))
                par = sum(e.n for e in fast) / (time.perf_counter() - t0)
                t0 = time.perf_counter()  # the same episodes without the CNN: the render's own limit
                alone = pool.run(None, episodes(keep=False), render=True)
                render = sum(e.n for e in alone) / (time.perf_counter() - t0)
                # batched CNN calls change the heads' last bits: the same AEF within a tolerance
                same = all(abs(a.aef() - b.aef()) < 1e-3 for a, b in zip(plain, fast, strict=True))
                frames = np.concatenate([e.frames for e in plain if e.frames is not None])
                cnn = cnn_only_fps(agent, frames)
                torch.set_num_threads(default_threads)
                cnn_default = cnn_only_fps(agent, frames)
                torch.set_num_threads(threads)
                runs.append(
                    {
                        "sequential_fps": seq,
                        "world_processes_fps": par,
                        "render_only_fps": render,
                        "cnn_fps": cnn,
                        "cnn_default_fps": cnn_default,
                        "identical": float(same),
                    }
                )
        finally:
            torch.set_num_threads(default_threads)
    n = len(starts)
    section.details["iteration"] = {
        "episodes": f"{n} x {eval_frames} evaluation + 1 x {train_frames} training frames",
        "torch_threads": threads,
        "default_threads": default_threads,
        "runs": runs,
    }
    label = f"iteration: {n}x{eval_frames} eval + {train_frames} train"
    section.add(
        f"{label}, sequential",
        median([r["sequential_fps"] for r in runs]),
        "frames/s",
        note=f"{threads} torch thread(s)",
    )
    section.add(
        f"{label}, world processes",
        median([r["world_processes_fps"] for r in runs]),
        "frames/s",
        note="AEF as sequential (1e-3)" if all(r["identical"] for r in runs) else "AEF DIFFERS from sequential",
    )
    section.add(
        f"{label}, render only (no CNN)",
        median([r["render_only_fps"] for r in runs]),
        "frames/s",
        note=f"the limit: {n + 1} world processes, expert driving",
    )
    section.add(f"CNN only, batch 1, {threads} thread(s)", median([r["cnn_fps"] for r in runs]), "frames/s")
    ratio = median([r["world_processes_fps"] / r["cnn_fps"] for r in runs])
    section.add("ratio iteration / CNN (same threads)", ratio, "x", f">= {TARGET}", ratio >= TARGET)
    ratio_default = median([r["world_processes_fps"] / r["cnn_default_fps"] for r in runs])
    section.add(
        f"ratio iteration / CNN ({default_threads} threads)",
        ratio_default,
        "x",
        note="the CNN alone may use every core",
    )


def main() -> None:
    """Measure and print."""
    script_main(run, __doc__ or "")


if __name__ == "__main__":
    main()
