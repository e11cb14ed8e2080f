"""`imitcli train`: one DAgger run in its run directory, with progress, plots and resume.

The algorithm itself is in :mod:`imitcli.learn.dagger`; this module builds its parts from the config,
saves every iteration atomically (dataset block, policy, metrics row, then status as the commit
point), and picks up after the last completed iteration when the run directory already holds one.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from imitcli.errors import RunDamaged
from imitcli.eval_log import episode_rows, read_episode_rows, write_episode_rows, write_paths
from imitcli.learn.blocks import save_block, starting_blocks
from imitcli.learn.dagger import (
    Dataset,
    Evaluation,
    IterationResult,
    dagger,
    dagger_settings,
    evaluate,
    evaluation_poses,
)
from imitcli.learn.parallel import WorldPool
from imitcli.progress import CountedLearner, Progress, task
from imitcli.runs import RUNNING, RunDir, saved_config, supervise


def metrics_row(result: IterationResult, expert: Evaluation) -> dict[str, Any]:
    """One row of ``metrics.csv`` for iteration i."""
    ev = result.evaluation
    x1, x2, x3 = ev.components()
    return {
        "iteration": result.i,
        "beta": result.beta,
        "frames_total": result.frames_total,
        "aef": ev.aef(),
        "aef_collision": x1,
        "aef_other_lane": x2,
        "aef_offroad": x3,
        "aef_steer": ev.aef_steer(),
        "expert_aef": expert.aef(),
        "progress": ev.progress(),
        "expert_progress": expert.progress(),
        "train_condition": result.D_i.condition,
        "train_aef": result.D_i.aef(),
        "train_aef_steer": result.D_i.aef_steer(),
        "takeovers": result.D_i.takeovers,
        "train_seconds": result.train_seconds,
        "rollout_fps": result.drive_fps,
    }


def train_run(cfg: Any, out: Path) -> None:
    """Run (or resume, or skip when done) the DAgger run of ``cfg`` in ``out`` (tracked with
    ``tracking=mlflow``: the MLflow run opens once supervise has accepted the run directory)."""
    from imitcli.commands.train_scenes import first_scene_config, is_multiscene, train_scenes
    from imitcli.learn.parts import build_parts
    from imitcli.tracking import RunTracker

    run = RunDir(out)
    tracker = RunTracker(cfg, run, _sweep_dir())

    def body(first: int) -> None:
        tracker.sync()
        if is_multiscene(cfg):  # dagger.scenes: several scenes in one run (imitcli.learn.multiscene)
            train_scenes(cfg, run, build_parts(first_scene_config(cfg), out), first)
        else:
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
    world, agent = parts.world, parts.agent
    rows: list[dict[str, Any]] = list(run.read_metrics()[: first - 1])
    if len(rows) < first - 1:
        raise RunDamaged(
            f"{run.metrics_path} is damaged ({len(rows)} rows, but status.json says iteration {first - 1} "
            "was completed); this run cannot be continued; start a new one in another folder"
        )
    episodes: list[dict[str, Any]] = list(read_episode_rows(run.root, first, settings.eval_episodes))
    D = Dataset(starting_blocks(cfg, run, first))
    if first > 1:
        agent.load_heads(run.policy_path(first - 1))
    else:
        agent.save(run.policy_path(0))
    starts = evaluation_poses(parts.poses, cfg.seed, settings.eval_episodes)
    with contextlib.ExitStack() as stack:
        pool = None
        if cfg.dagger.world_processes:
            pool = stack.enter_context(WorldPool(world, parts.expert, settings.eval_episodes + settings.rollouts))
        with task("expert's floor: evaluation episodes"):
            expert_eval = evaluate(world, parts.expert, None, starts, settings, pool)
        progress = Progress(settings.iterations)
        run.set_status(RUNNING, **parts.describe)
        # Every iteration drives f training frames and E evaluation episodes with the agent.
        per_iteration = settings.frames + settings.eval_episodes * settings.eval_frames
        frames = (settings.iterations - first + 1) * per_iteration
        bar = stack.enter_context(task(f"iteration {first}/{settings.iterations}", frames, "frames"))

        def on_iteration(result: IterationResult) -> None:
            save_block(run.dataset_path(result.i), result.D_i)
            agent.save(run.policy_path(result.i))
            rows.append(metrics_row(result, expert_eval))
            run.write_metrics(rows)
            if settings.eval_episodes:
                episodes.extend(episode_rows(result.i, result.evaluation.episodes, expert_eval.episodes, starts))
                write_episode_rows(run.root, episodes)
                write_paths(run.root, result.i, result.evaluation.episodes)
            run.set_status(RUNNING, last_completed=result.i)
            progress.show(rows[-1])
            bar.update(description=f"iteration {min(result.i + 1, settings.iterations)}/{settings.iterations}")
            on_saved()

        learner = CountedLearner(agent, bar)
        dagger(settings, cfg.seed, world, parts.poses, parts.expert, learner, D, first, on_iteration, pool=pool)
    # From metrics.csv as written: a resumed run (its first rows read back) plots what an
    # uninterrupted one does, to the byte.
    with task("plots: AEF, evaluation trajectories and head weights"):
        parts.plot(run, run.read_metrics(), expert_eval, starts, settings)


def resume_config(run_dir: Path) -> Any:
    """The saved config of a run directory, for `imitcli train resume=DIR`."""
    return saved_config(run_dir, "resume=")
