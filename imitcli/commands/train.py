"""`imitcli train`: one DAgger run in its run directory, with progress, plots and resume.

The algorithm itself is in :mod:`imitcli.learn.dagger`; this module builds its parts from the config,
saves every iteration atomically (dataset block, policy, metrics row, episode rows, then status as the
commit point), and picks up after the last completed iteration when the run directory already holds
one. A run over several scenes (``dagger.scenes``) is the same run with more than one scene task:
metrics.csv then also holds, per scene, ``aef@<scene>``, ``expert_aef@<scene>``,
``progress@<scene>`` and ``aef_collision@<scene>``, plus ``stage`` and ``train_scene``; its one-scene
columns are the mean over every scene's evaluation episodes.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from imitcli.errors import RunDamaged
from imitcli.eval_log import episode_rows, read_episode_rows, write_episode_rows, write_paths
from imitcli.learn.anchor import Anchor
from imitcli.learn.blocks import save_block, starting_blocks
from imitcli.learn.dagger import (
    Dataset,
    Evaluation,
    IterationResult,
    SceneTask,
    dagger,
    dagger_settings,
    evaluate,
    plan,
    scene_rows,
    stage_ends,
)
from imitcli.learn.parallel import WorldPool
from imitcli.progress import CountedLearner, Progress, task
from imitcli.runs import METRIC_COLUMNS, RUNNING, RunDir, saved_config, supervise

PER_SCENE = ("aef", "expert_aef", "progress", "aef_collision")


def metric_columns(names: list[str]) -> list[str]:
    """metrics.csv's columns for a run over the scenes ``names`` (one scene: the paper's columns)."""
    if len(names) == 1:
        return list(METRIC_COLUMNS)
    return [*METRIC_COLUMNS, "stage", "train_scene", *(f"{k}@{n}" for n in names for k in PER_SCENE)]


def metrics_row(result: IterationResult, expert: list[Evaluation], names: list[str]) -> dict[str, Any]:
    """One row of ``metrics.csv`` for iteration i: the mean over every scene's evaluation episodes,
    then (several scenes) each scene's own."""
    ev = result.evaluation
    experts = Evaluation([e for x in expert for e in x.episodes])
    x1, x2, x3 = ev.components()
    row: dict[str, Any] = {
        "iteration": result.i,
        "beta": result.beta,
        "frames_total": result.frames_total,
        "aef": ev.aef(),
        "aef_collision": x1,
        "aef_other_lane": x2,
        "aef_offroad": x3,
        "aef_steer": ev.aef_steer(),
        "expert_aef": experts.aef(),
        "progress": ev.progress(),
        "expert_progress": experts.progress(),
        "train_condition": result.D_i.condition,
        "train_aef": result.D_i.aef(),
        "train_aef_steer": result.D_i.aef_steer(),
        "takeovers": result.D_i.takeovers,
        "train_seconds": result.train_seconds,
        "rollout_fps": result.drive_fps,
    }
    if len(names) > 1:
        row["stage"] = result.step.stage
        row["train_scene"] = ";".join(names[s] for s in result.step.scenes)
        for name, e, x in zip(names, result.evaluations, expert, strict=True):
            row[f"aef@{name}"] = e.aef()
            row[f"expert_aef@{name}"] = x.aef()
            row[f"progress@{name}"] = e.progress()
            row[f"aef_collision@{name}"] = float(e.components()[0])
    return row


def train_run(cfg: Any, out: Path) -> None:
    """Run (or resume, or skip when done) the DAgger run of ``cfg`` in ``out`` (tracked with
    ``tracking=mlflow``: the MLflow run opens once supervise has accepted the run directory)."""
    from imitcli.learn.parts import build_parts
    from imitcli.tracking import RunTracker

    run = RunDir(out)
    tracker = RunTracker(cfg, run, _sweep_dir())

    def body(first: int) -> None:
        tracker.sync()
        _train(cfg, run, build_parts(cfg, out), first, tracker.sync)

    try:
        supervise(run, body, f"imitcli train resume={out}", cfg)
    finally:
        tracker.finish()


def _sweep_dir() -> Path | None:
    """The sweep folder when this run is a job of a sweep (Hydra multirun), else None."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    if not HydraConfig.initialized():
        return None
    hydra = HydraConfig.get()
    return Path(str(hydra.sweep.dir)) if hydra.mode == RunMode.MULTIRUN else None


def _train(cfg: Any, run: RunDir, parts: Any, first: int, on_saved: Callable[[], None] = lambda: None) -> None:
    settings = dagger_settings(cfg)
    tasks: list[SceneTask] = parts.tasks
    names = [t.name for t in tasks]
    order = cfg.dagger.scene_order
    columns = metric_columns(names)
    agent = parts.agent
    rows: list[dict[str, Any]] = list(run.read_metrics()[: first - 1])
    if len(rows) < first - 1:
        raise RunDamaged(
            f"{run.metrics_path} is damaged ({len(rows)} rows, but status.json says iteration {first - 1} "
            "was completed); this run cannot be continued; start a new one in another folder"
        )
    per_iteration = sum(t.settings.eval_episodes for t in tasks)
    episodes: list[dict[str, Any]] = list(read_episode_rows(run.root, first, per_iteration))
    D = Dataset(starting_blocks(cfg, run, first))
    if first > 1:
        agent.load_heads(run.policy_path(first - 1))
    else:
        agent.save(run.policy_path(0))
    anchor = _anchor(cfg, run, parts, D, first)
    steps = plan(order, len(tasks), settings.iterations)
    with contextlib.ExitStack() as stack:
        stack.callback(parts.close)
        worlds = parts.worlds
        if cfg.dagger.world_processes:
            for t, world in zip(tasks, worlds, strict=True):
                t.pool = stack.enter_context(
                    WorldPool(world, parts.expert, t.settings.eval_episodes + settings.rollouts)
                )
        with task("expert's floor: evaluation episodes"):
            expert_evals = [
                evaluate(world, parts.expert, None, t.starts, t.settings, t.pool)
                for t, world in zip(tasks, worlds, strict=True)
            ]
        progress = Progress(len(steps))
        run.set_status(RUNNING, scenes=names, **parts.describe)
        # Every iteration drives f training frames in each scene it trains on and E evaluation
        # episodes in every scene with the agent.
        evaluation = sum(t.settings.eval_episodes * t.settings.eval_frames for t in tasks)
        frames = sum(settings.frames * len(s.scenes) + evaluation for s in steps[first - 1 :])
        bar = stack.enter_context(task(f"iteration {first}/{len(steps)}", frames, "frames"))
        ends = set(stage_ends(order, len(tasks), settings.iterations)) if anchor is not None else set()

        def on_iteration(result: IterationResult) -> None:
            if result.i in ends:  # the anchor holds the scene just finished before the next scene's first fit
                assert anchor is not None
                anchor.finish(tasks[result.step.stage].name, agent.agent.heads, scene_rows(D, result.step.stage))
                agent.prior = anchor.prior
            save_block(run.dataset_path(result.i), result.D_i)
            agent.save(run.policy_path(result.i))
            rows.append(metrics_row(result, expert_evals, names))
            run.write_metrics(rows, columns)
            if per_iteration:
                k = 0
                for t, ev, ex in zip(tasks, result.evaluations, expert_evals, strict=True):
                    episodes.extend(episode_rows(result.i, ev.episodes, ex.episodes, t.starts, t.name, first=k))
                    k += len(t.starts)
                write_episode_rows(run.root, episodes)
                write_paths(run.root, result.i, result.evaluation.episodes)
            run.set_status(RUNNING, last_completed=result.i)
            progress.show(rows[-1])
            bar.update(description=f"iteration {min(result.i + 1, len(steps))}/{len(steps)}")
            on_saved()

        learner = CountedLearner(agent, bar)
        dagger(settings, cfg.seed, tasks, parts.expert, learner, D, first, on_iteration, order)
    # From metrics.csv as written: a resumed run (its first rows read back) plots what an
    # uninterrupted one does, to the byte.
    with task("plots: AEF, evaluation trajectories and head weights"):
        parts.plot(run, run.read_metrics(), expert_evals, order)


def _anchor(cfg: Any, run: RunDir, parts: Any, D: Dataset, first: int) -> Anchor | None:
    """The anchor of a sequential run, holding every stage finished before iteration ``first`` (resume)."""
    if cfg.dagger.anchor <= 0:
        return None
    from imitcli.learn.policy import Agent

    anchor = Anchor(cfg.dagger.anchor)
    ends = stage_ends(cfg.dagger.scene_order, len(parts.tasks), cfg.dagger.iterations)
    for stage, i in enumerate(e for e in ends if e < first):
        heads = Agent.load(run.policy_path(i)).heads
        anchor.finish(parts.tasks[stage].name, heads, scene_rows(D, stage))
    parts.agent.prior = anchor.prior
    return anchor


def resume_config(run_dir: Path) -> Any:
    """The saved config of a run directory, for `imitcli train resume=DIR`."""
    return saved_config(run_dir, "resume=")
