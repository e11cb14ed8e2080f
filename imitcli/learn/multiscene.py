"""Several scenes in one DAgger run (``dagger.scenes``), interleaved or one after another.

The steps of Algorithm 1 (:mod:`imitcli.learn.dagger`) with a world per scene:

- ``interleaved``: iteration i drives one training rollout in *every* scene with
  pi_mix = beta * expert + (1 - beta) * pi_i, beta = beta0 ** (i - 1); D = D union all of them;
  retrain; evaluate on every scene. N iterations in all.
- ``sequential`` (the paper's way): N iterations on scene 1, then N on scene 2, ...; beta restarts
  at 1 on each new scene (the expert drives first where the agent has never been); one D
  throughout. Global iteration g = (stage - 1) * N + k numbers the rows of metrics.csv.

After every retraining the pure agent drives the fixed evaluation starts of *every* scene, so a
row holds the AEF on each scene (the forgetting matrix reads the rows that end a stage). Every
random choice of iteration g in scene s comes from a generator seeded by (seed, g, stream, s), so a
resumed run repeats an uninterrupted one exactly. With world processes (a pool per scene), the
evaluation of pi_g on a scene and that scene's training rollout of iteration g + 1, which drives
with pi_g too, run in lock-step: the same results, faster.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from imitcli.learn.anchor import Anchor
from imitcli.learn.dagger import (
    _CONDITION,
    _MIX,
    _START,
    _TRAIN,
    DaggerSettings,
    Dataset,
    Evaluation,
    StartPoses,
    Trainable,
    drive,
    evaluation_episodes,
    rng_for,
)
from imitcli.learn.mixed_policy import Mixer, beta_schedule
from imitcli.learn.parallel import EpisodeSpec, WorldPool
from imitcli.learn.rollout import ExpertLike, Rollout, join
from imitcli.sim import Pose, SimWorld

ORDERS = ("interleaved", "sequential")
SCENE_META = "scene"  # the per-frame column of a block that says which scene (its index) a row was driven in


@dataclass
class SceneTask:
    """One scene of the run: its world, start poses, looks (``settings``) and fixed evaluation starts."""

    name: str
    world: SimWorld
    poses: StartPoses
    settings: DaggerSettings
    starts: list[Pose | None]
    pool: WorldPool | None = None


@dataclass(frozen=True)
class Step:
    """One iteration of the run: the metrics row ``i``, beta's exponent ``k``, the scenes it rolls out in."""

    i: int  # global iteration (the row of metrics.csv, the block and policy number)
    k: int  # the iteration within its stage: beta = beta0 ** (k - 1)
    stage: int  # sequential: the index of the scene trained; interleaved: 0
    scenes: tuple[int, ...]  # indices of the scenes whose training rollouts this iteration drives


def plan(order: str, scenes: int, iterations: int) -> list[Step]:
    """Every iteration of a run of ``scenes`` scenes, N = ``iterations`` (per scene when sequential)."""
    if order == "interleaved":
        return [Step(i, i, 0, tuple(range(scenes))) for i in range(1, iterations + 1)]
    if order == "sequential":
        return [Step(s * iterations + k, k, s, (s,)) for s in range(scenes) for k in range(1, iterations + 1)]
    raise ValueError(f"scene order {order!r}: pick one of {', '.join(ORDERS)}")


def stage_ends(order: str, scenes: int, iterations: int) -> list[int]:
    """The global iterations after which a stage (a scene of a sequential run) is finished."""
    return [s.i for s in plan(order, scenes, iterations) if order == "sequential" and s.k == iterations]


def merge(rollouts: list[Rollout], scenes: tuple[int, ...]) -> Rollout:
    """One block of D from an iteration's rollouts, in scene order, each row tagged with its scene index."""
    tags = np.concatenate([np.full(r.n, s, dtype=np.int16) for r, s in zip(rollouts, scenes, strict=True)])
    return join(rollouts, {SCENE_META: tags})


def training_condition(settings: DaggerSettings, seed: int, i: int, scene: int) -> str | None:
    """The look of iteration i's training rollout in ``scene``: drawn from the scene's conditions."""
    if not settings.conditions:
        return None
    return str(rng_for(seed, i, _CONDITION, scene).choice(settings.conditions))


def scene_rows(D: Dataset, scene: int) -> np.ndarray:
    """The hypervectors of D driven in scene ``scene``."""
    return np.concatenate([b.hypervectors[b.meta[SCENE_META] == scene] for b in D.blocks])


@dataclass
class MultiResult:
    """What iteration i produced: its block of D and the evaluation on every scene."""

    step: Step
    beta: float
    D_i: Rollout  # this iteration's training rollouts, one block (rows tagged by scene)
    rollouts: list[Rollout]  # the same rollouts one by one, in the order of step.scenes
    frames_total: int
    train_seconds: float
    evaluations: list[Evaluation]  # one per scene, in the order of dagger.scenes
    drive_fps: float


def evaluate_all(tasks: list[SceneTask], expert: ExpertLike, learner: Trainable | None) -> list[Evaluation]:
    """The pure agent (or the expert, ``learner`` None) from the fixed evaluation starts of every scene."""
    return [
        Evaluation(drive(t.world, expert, learner, evaluation_episodes(learner, t.starts, t.settings), t.pool))
        for t in tasks
    ]


def multiscene_dagger(
    settings: DaggerSettings,
    order: str,
    seed: int,
    tasks: list[SceneTask],
    expert: ExpertLike,
    agent: Trainable,
    D: Dataset,
    first: int = 1,
    on_iteration: Callable[[MultiResult], None] | None = None,
    anchor: Anchor | None = None,
) -> Dataset:
    """Run iterations ``first`` .. of :func:`plan` over ``tasks`` and return the aggregated dataset D.

    ``D`` and ``agent`` hold the state after iteration ``first - 1`` (and ``anchor`` every stage
    finished by then). ``anchor`` (sequential): at the end of each stage the heads are anchored to
    the scene just finished (:mod:`imitcli.learn.anchor`) before the next scene's first retraining.
    """
    beta_of = beta_schedule(settings.schedule, settings.beta0)
    steps = plan(order, len(tasks), settings.iterations)
    ends = set(stage_ends(order, len(tasks), settings.iterations))

    def training_episode(step: Step, s: int) -> EpisodeSpec:
        task = tasks[s]
        pi_mix = Mixer(settings.mixing, beta_of(step.k), rng_for(seed, step.i, _MIX, s), settings.envelope)
        start = task.poses.random_pose(rng_for(seed, step.i, _START, s))
        condition = training_condition(task.settings, seed, step.i, s)
        return EpisodeSpec(pi_mix, settings.frames, start, settings.constant_throttle, settings.keep_frames, condition)

    ahead: dict[int, Rollout] = {}  # scene -> this iteration's rollout, driven beside the last evaluation
    if first > 1:
        # A resumed run drives its first rollouts beside the last evaluation again, as the
        # uninterrupted run did: the same episodes share the same CNN batches, so the same bits.
        for s in steps[first - 1].scenes:
            task = tasks[s]
            if task.pool is not None and task.settings.eval_episodes:
                episodes = evaluation_episodes(agent, task.starts, task.settings)
                episodes.append(training_episode(steps[first - 1], s))
                ahead[s] = drive(task.world, expert, agent, episodes, task.pool)[task.settings.eval_episodes]
    for n in range(first - 1, len(steps)):
        step = steps[n]
        driving, frames = 0.0, 0
        t0 = time.perf_counter()
        rollouts = []
        for s in step.scenes:
            if s in ahead:
                rollouts.append(ahead.pop(s))
            else:
                rollouts.append(drive(tasks[s].world, expert, agent, [training_episode(step, s)], tasks[s].pool)[0])
                frames += rollouts[-1].n
        driving += time.perf_counter() - t0
        D_i = merge(list(rollouts), step.scenes)
        D.add(D_i)
        t0 = time.perf_counter()
        agent.fit(*D.arrays(getattr(agent, "memory", 0)), seed=int(rng_for(seed, step.i, _TRAIN).integers(2**31)))
        train_seconds = time.perf_counter() - t0
        following = steps[n + 1] if n + 1 < len(steps) else None
        evaluations = []
        t0 = time.perf_counter()
        for s, task in enumerate(tasks):
            episodes = evaluation_episodes(agent, task.starts, task.settings)
            # The next iteration's rollout in this scene drives with pi_i too: beside the evaluation.
            if task.pool is not None and following is not None and s in following.scenes:
                episodes.append(training_episode(following, s))
            driven = drive(task.world, expert, agent, episodes, task.pool)
            frames += sum(r.n for r in driven)
            evaluations.append(Evaluation(driven[: task.settings.eval_episodes]))
            if len(driven) > task.settings.eval_episodes:
                ahead[s] = driven[task.settings.eval_episodes]
        driving += time.perf_counter() - t0
        if anchor is not None and step.i in ends:
            anchor.finish(tasks[step.stage].name, agent_heads(agent), scene_rows(D, step.stage))
            set_prior(agent, anchor)
        if on_iteration is not None:
            fps = frames / driving if driving > 0 else 0.0
            on_iteration(MultiResult(step, beta_of(step.k), D_i, rollouts, len(D), train_seconds, evaluations, fps))
    return D


def agent_heads(agent: Trainable) -> Any:
    """The heads of an :class:`imitcli.learn.parts.OnlineAgent` (what the anchor reads)."""
    return agent.agent.heads  # type: ignore[attr-defined]


def set_prior(agent: Trainable, anchor: Anchor) -> None:
    """Hand the anchor's (A, b) to the agent's ridge solver."""
    agent.prior = anchor.prior  # type: ignore[attr-defined]
