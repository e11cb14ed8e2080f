"""Independent episodes in lock-step: one world each, the CNN of one overlapping the rendering of another.

A closed loop cannot render frame j+1 before the agent has acted on frame j, so within one
episode the CNN and the renderer take turns. Evaluation episodes are independent of each other
(the same frozen policy from different start poses), so while the CNN runs on episode k's frame,
a worker thread advances episode k-1: expert label, mixing, AEF, kinematics and rendering. Every
episode sees exactly the operations of :func:`imitcli.rollout.rollout` in the same order on its
own world, so frames, actions and AEF are identical to running them one after the other.

pybullet holds the GIL while it renders; an eager CNN needs the GIL between its layers and would
stall, so the CNN runs as a traced module (TorchScript runs its graph without the GIL), which
gives bit-identical hypervectors (checked on construction).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import numpy as np
import torch

from imitcli.mixed_policy import Mixer
from imitcli.rollout import Episode, ExpertLike, Learner, Rollout
from imitcli.sim import Pose, SimWorld

Features = Callable[[np.ndarray], np.ndarray]


def traced_features(perception: Any, frame: np.ndarray) -> Features | None:
    """frame -> hypervector through a traced copy of ``perception``; None if it is not bit-identical."""
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        x = perception.preprocess(frame[None])
        traced = torch.jit.trace(perception, x, check_trace=False)
        # The first calls profile and optimise the graph; compare what the later calls give.
        for _ in range(3):
            out = traced(x)
        if not torch.equal(out, perception(x)):
            return None

    def features(f: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return traced(perception.preprocess(f[None]))[0].numpy().astype(np.float32, copy=False)

    return features


def rollouts_lockstep(
    worlds: Sequence[SimWorld],
    expert: ExpertLike,
    learner: Learner,
    mixers: Sequence[Mixer],
    frames: int,
    starts: Sequence[Pose | None],
    constant_throttle: float | None = None,
    features: Features | None = None,
    keep_frames: bool = False,
) -> list[Rollout]:
    """One episode per start pose, episode k on ``worlds[k]``, advanced in lock-step.

    Args:
        worlds: at least ``len(starts)`` distinct worlds of the same scene, camera and condition.
        expert: labels every visited state (a pure function of the world's state).
        learner: the agent: a hypervector per frame, an action per hypervector.
        mixers: pi_mix of each episode.
        frames: f, frames per episode.
        starts: start pose of each episode.
        constant_throttle: as in :func:`imitcli.rollout.rollout`.
        features: frame -> hypervector to use instead of ``learner.hypervector`` (a traced CNN).
        keep_frames: keep the RGB frames in the results.

    Raises:
        ValueError: fewer worlds or mixers than start poses, or a world used twice.
    """
    n = len(starts)
    if len(worlds) < n or len(mixers) < n or len({id(w) for w in worlds[:n]}) < n:
        raise ValueError(f"{n} episodes need {n} distinct worlds and mixers, got {len(worlds)} and {len(mixers)}")
    hypervector = features or learner.hypervector
    episodes = [
        Episode(worlds[k], expert, mixers[k], frames, starts[k], constant_throttle, keep_frames) for k in range(n)
    ]
    pending: list[Future[None] | None] = [None] * n
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="imitcli-lockstep") as pool:
        for _ in range(frames):
            for k, episode in enumerate(episodes):
                step = pending[k]
                if step is not None:
                    step.result()  # episode k's previous step has rendered its current frame
                h = hypervector(episode.frame)
                pending[k] = pool.submit(episode.advance, h, learner.act_hypervector(h))
        for step in pending:
            if step is not None:
                step.result()
    return [e.result() for e in episodes]
