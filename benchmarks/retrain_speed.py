"""Head retraining time against |D| (target <= 0.1 s at 10k), and against fine-tuning the whole CNN.

The rows of D are real hypervectors and expert labels of autopilot frames, tiled to each size with
a little noise so no two rows are equal. The target is DAgger's own retraining after one
iteration's f = 300 new rows, warm: with the default L-BFGS and with the closed-form incremental
solver (`head.solver=ridge`, `imitcli/learn/ridge_heads.py`); L-BFGS from fresh weights is shown beside.
The baseline, as in Duckietown's and jetbot's imitation examples, fine-tunes every CNN layer plus
the heads for one epoch (Adam, batch 32); it is timed on a few batches of the same frames and
scaled to |D| rows.

Usage: python -m benchmarks.retrain_speed [--quick]
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from benchmarks.common import Section, Sizes, median, script_main

TARGET_SECONDS = 0.1
TARGET_ROWS = 10_000
NEW_ROWS = 300  # f, the rows one DAgger iteration adds (the default dagger.frames)
FINETUNE_BATCH = 32


def labelled_frames(sizes: Sizes) -> tuple[np.ndarray, np.ndarray]:
    """Real frames and the autopilot's (steer, throttle) of each."""
    from imitcli.config import CameraConfig
    from imitcli.sim import Autopilot, SimWorld

    rng = np.random.default_rng(1)
    expert = Autopilot()
    frames: list[np.ndarray] = []
    labels: list[tuple[float, float]] = []
    with SimWorld("overtake", CameraConfig(width=sizes.camera, height=sizes.camera), seed=1) as world:
        while len(frames) < sizes.real_rows:
            frame = world.reset(pose=world.random_pose(rng, 0.1, 0.3))
            for _ in range(20):
                action = expert.act(world)
                frames.append(frame)
                labels.append(action)
                stepped = world.step(*action)
                frame = stepped if stepped is not None else world.render()
    return np.stack(frames[: sizes.real_rows]), np.asarray(labels[: sizes.real_rows], dtype=np.float32)


def tiled(X: np.ndarray, y: np.ndarray, rows: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``rows`` rows tiled from (X, y), with 1% feature-scale noise on X."""
    idx = np.arange(rows) % len(X)
    noise = rng.normal(0.0, 0.01 * float(X.std()) + 1e-6, size=(rows, X.shape[1])).astype(np.float32)
    return X[idx] + noise, y[idx]


def head_seconds(X: np.ndarray, y: np.ndarray, repeats: int) -> dict[str, Any]:
    """Median wall seconds of a cold ``train_heads`` on (X, y), and its L-BFGS evaluations."""
    from imitcli.config import HeadConfig
    from imitcli.learn.policy import Heads, train_heads

    times, calls = [], 0
    for _ in range(repeats):
        heads = Heads(X.shape[1], HeadConfig(), seed=0)
        stats = train_heads(heads, X, y[:, 0], y[:, 1], seed=0)
        times.append(stats.seconds)
        calls = stats.iterations
    return {"seconds": median(times), "evaluations": calls}


def dagger_retrain_seconds(X: np.ndarray, y: np.ndarray, new_rows: int, solver: str, repeats: int) -> dict[str, Any]:
    """Median wall seconds of DAgger's retraining (warm, with ``solver``) after ``new_rows`` rows joined a D
    of ``len(X) - new_rows`` rows the heads were already trained on."""
    from imitcli.config import HeadConfig
    from imitcli.learn.policy import Heads, train_heads
    from imitcli.learn.ridge_heads import RidgeHeads

    times = []
    old = len(X) - new_rows
    for _ in range(repeats):
        heads, ridge = Heads(X.shape[1], HeadConfig(solver=solver), seed=0), RidgeHeads()
        if solver == "ridge":
            ridge.fit(heads, X[:old], y[:old, 0], y[:old, 1], l2=heads.config.l2)
            times.append(ridge.fit(heads, X, y[:, 0], y[:, 1], l2=heads.config.l2).seconds)
        else:
            train_heads(heads, X[:old], y[:old, 0], y[:old, 1], seed=0)
            times.append(train_heads(heads, X, y[:, 0], y[:, 1], seed=0).seconds)
    return {"seconds": median(times), "new_rows": new_rows, "solver": solver}


def finetune_seconds_per_row(perception: Any, frames: np.ndarray, y: np.ndarray) -> float:
    """Wall seconds per row of one epoch of fine-tuning the whole CNN and linear heads."""
    import torch

    from imitcli.config import HeadConfig
    from imitcli.learn.policy import Heads

    model = perception.train().requires_grad_(True)
    heads = Heads(perception.hypervector_size, HeadConfig(), seed=0)
    opt = torch.optim.Adam([*model.parameters(), *heads.parameters()], lr=1e-4)
    target = torch.as_tensor(y)

    def step(i: int) -> None:
        x = model.preprocess(frames[i : i + FINETUNE_BATCH])
        s, t = heads(model(x))
        loss = torch.nn.functional.mse_loss(s, target[i : i + FINETUNE_BATCH, 0]) + torch.nn.functional.mse_loss(
            t, target[i : i + FINETUNE_BATCH, 1]
        )
        opt.zero_grad()
        loss.backward()
        opt.step()

    with torch.enable_grad():
        step(0)  # warm-up: allocations and kernel choice
        t0 = time.perf_counter()
        for i in range(0, len(frames), FINETUNE_BATCH):
            step(i)
        seconds = time.perf_counter() - t0
    perception.freeze()
    return seconds / len(frames)


def run(sizes: Sizes) -> Section:
    """The retraining measurement."""
    from imitcli.config import BackboneConfig, PoolingConfig
    from imitcli.perception import build_perception

    section = Section("retraining")
    frames, y = labelled_frames(sizes)
    perception = build_perception(BackboneConfig(input_size=sizes.input_size), PoolingConfig("avg"), seed=0).freeze()
    X = perception.features(frames)
    rng = np.random.default_rng(0)
    heads: dict[int, dict[str, Any]] = {}
    dagger: dict[str, dict[int, dict[str, Any]]] = {"lbfgs": {}, "ridge": {}}
    for rows in sizes.retrain_rows:
        Xr, yr = tiled(X, y, rows, rng)
        repeats = 1 if rows >= 100_000 else 3
        new = min(NEW_ROWS, rows // 2)
        for solver, label in (("lbfgs", "L-BFGS, the default"), ("ridge", "head.solver=ridge")):
            result = dagger_retrain_seconds(Xr, yr, new, solver, repeats)
            dagger[solver][rows] = result
            target = f"<= {TARGET_SECONDS} s" if rows == TARGET_ROWS else ""
            met = result["seconds"] <= TARGET_SECONDS if rows == TARGET_ROWS else None
            section.add(f"heads, |D| = {rows:,} (+{new} rows), {label}", result["seconds"], "s", target, met, "warm")
        heads[rows] = head_seconds(Xr, yr, repeats)
        section.add(f"heads, |D| = {rows:,}, L-BFGS from fresh weights", heads[rows]["seconds"], "s")
    ft_frames = np.resize(frames, (max(sizes.finetune_frames, FINETUNE_BATCH), *frames.shape[1:]))
    ft_y = np.resize(y, (len(ft_frames), 2))
    per_row = finetune_seconds_per_row(perception, ft_frames, ft_y)
    ref = TARGET_ROWS if TARGET_ROWS in heads else max(heads)
    epoch = per_row * ref
    section.add(f"fine-tune CNN, 1 epoch of {ref:,}", epoch, "s", note=f"timed on {len(ft_frames)} frames, scaled")
    section.add("speed-up heads vs fine-tune", epoch / heads[ref]["seconds"], "x")
    section.details = {
        "heads_lbfgs_cold": {str(k): v for k, v in heads.items()},
        "heads_dagger_warm": {solver: {str(k): v for k, v in d.items()} for solver, d in dagger.items()},
        "finetune_seconds_per_row": per_row,
        "finetune_timed_rows": len(ft_frames),
        "input_size": sizes.input_size,
    }
    return section


def main() -> None:
    """Measure and print."""
    script_main(run, __doc__ or "")


if __name__ == "__main__":
    main()
