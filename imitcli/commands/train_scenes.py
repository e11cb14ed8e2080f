"""`imitcli train dagger.scenes=[...]`: one DAgger run over several scenes (:mod:`imitcli.learn.multiscene`).

Saved like a one-scene run (:mod:`imitcli.commands.train`): per iteration one block of D (the
rollouts of all scenes it drove, each row tagged with its scene), the policy, the metrics row, then
status as the commit point. metrics.csv holds the one-scene columns (the mean over every scene's
evaluation episodes) and, per scene, ``aef@<scene>``, ``expert_aef@<scene>``, ``progress@<scene>``
and ``aef_collision@<scene>``, plus ``stage`` and ``train_scene``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from typing import Any

import numpy as np

from imitcli.errors import ConfigError, RunDamaged
from imitcli.learn.anchor import Anchor
from imitcli.learn.blocks import save_block, starting_blocks
from imitcli.learn.dagger import Dataset, Evaluation, dagger_settings, evaluation_poses
from imitcli.learn.multiscene import (
    MultiResult,
    SceneTask,
    evaluate_all,
    multiscene_dagger,
    scene_rows,
    set_prior,
    stage_ends,
)
from imitcli.learn.parallel import WorldPool
from imitcli.progress import Progress
from imitcli.runs import METRIC_COLUMNS, RUNNING, RunDir

PER_SCENE = ("aef", "expert_aef", "progress", "aef_collision")


def scene_names(cfg: Any) -> list[str]:
    """The names (from the scene files) of ``dagger.scenes``, checked: each loads, none twice.

    Raises:
        SceneError: a scene that is not shipped and not a file (one line naming it).
        ConfigError: a scene named twice, or an anchor where it cannot work.
    """
    from imitcli.learn.parts import run_conditions
    from imitcli.sim import load_scene

    d = cfg.dagger
    if d.rollouts > 1:
        raise ConfigError(
            "config error: dagger.rollouts: a run over dagger.scenes drives one rollout per scene per iteration; "
            "leave dagger.rollouts=1"
        )
    specs = dagger_scenes(cfg)
    names = [load_scene(s).name for s in specs]
    twice = [n for n in names if names.count(n) > 1]
    if twice:
        raise ConfigError(f"config error: dagger.scenes names {twice[0]} twice; list each scene once")
    for s in specs:
        run_conditions(cfg, s)
    if d.anchor > 0:
        if d.scene_order != "sequential":
            raise ConfigError(
                "config error: dagger.anchor anchors finished scenes: it needs dagger.scene_order=sequential"
            )
        if cfg.head.hidden or cfg.head.solver != "ridge":
            raise ConfigError(
                "config error: dagger.anchor needs the closed-form linear heads: head=linear head.solver=ridge"
            )
    return names


def dagger_scenes(cfg: Any) -> list[str]:
    """``dagger.scenes`` with ``procedural:train:N`` (N training layouts) spelt out as ``layout:<seed>`` names."""
    from imitcli.sim.procedural import expand_scene_names

    try:
        return expand_scene_names(list(cfg.dagger.scenes))
    except ValueError as exc:
        raise ConfigError(f"config error: dagger.scenes: {exc}") from None


def metric_columns(names: list[str]) -> list[str]:
    """metrics.csv's columns for a run over ``names``."""
    return [*METRIC_COLUMNS, "stage", "train_scene", *(f"{k}@{n}" for n in names for k in PER_SCENE)]


def multi_row(result: MultiResult, expert: list[Evaluation], names: list[str]) -> dict[str, Any]:
    """One row of metrics.csv: the mean over every scene's evaluation episodes, then each scene's own."""
    step = result.step
    every = Evaluation([e for ev in result.evaluations for e in ev.episodes])
    experts = Evaluation([e for ev in expert for e in ev.episodes])
    x1, x2, x3 = every.components()
    row: dict[str, Any] = {
        "iteration": step.i,
        "beta": result.beta,
        "frames_total": result.frames_total,
        "aef": every.aef(),
        "aef_collision": x1,
        "aef_other_lane": x2,
        "aef_offroad": x3,
        "aef_steer": every.aef_steer(),
        "expert_aef": experts.aef(),
        "progress": every.progress(),
        "expert_progress": experts.progress(),
        "train_condition": result.D_i.condition,
        "train_aef": float(np.mean([r.aef() for r in result.rollouts])),
        "train_aef_steer": float(np.mean([r.aef_steer() for r in result.rollouts])),
        "takeovers": result.D_i.takeovers,
        "train_seconds": result.train_seconds,
        "rollout_fps": result.drive_fps,
        "stage": step.stage,
        "train_scene": ";".join(names[s] for s in step.scenes),
    }
    for name, ev, ex in zip(names, result.evaluations, expert, strict=True):
        row[f"aef@{name}"] = ev.aef()
        row[f"expert_aef@{name}"] = ex.aef()
        row[f"progress@{name}"] = ev.progress()
        row[f"aef_collision@{name}"] = float(ev.components()[0])
    return row


def first_scene_config(cfg: Any) -> Any:
    """``cfg`` with ``scene.name`` the first of ``dagger.scenes`` (the parts are built in it)."""
    return dataclasses.replace(cfg, scene=dataclasses.replace(cfg.scene, name=dagger_scenes(cfg)[0]))


def build_tasks(cfg: Any, parts: Any, names: list[str]) -> list[SceneTask]:
    """A world, start poses, looks and evaluation starts per scene (the first scene's world is ``parts``')."""
    from imitcli.learn.parts import StartPoseSampler, expert_distance, run_conditions
    from imitcli.sim import SimWorld, load_scene

    base = dagger_settings(cfg)
    tasks = []
    for k, (spec, name) in enumerate(zip(dagger_scenes(cfg), names, strict=True)):
        world = parts.world if k == 0 else SimWorld(load_scene(spec), cfg.camera, cfg.scene.condition, cfg.seed)
        conditions, eval_conditions = run_conditions(cfg, spec)
        settings = dataclasses.replace(base, conditions=conditions, eval_conditions=eval_conditions)
        poses = StartPoseSampler(
            world,
            cfg.dagger.start_lateral_m,
            math.radians(cfg.dagger.start_heading_deg),
            expert_distance(cfg, cfg.dagger.eval_frames),
            cfg.dagger.start_near_obstacles,
        )
        tasks.append(SceneTask(name, world, poses, settings, evaluation_poses(poses, cfg.seed, base.eval_episodes)))
    return tasks


def _anchor(cfg: Any, run: RunDir, parts: Any, tasks: list[SceneTask], D: Dataset, first: int) -> Anchor | None:
    """The anchor of a sequential run, with every stage finished before iteration ``first`` (resume)."""
    if cfg.dagger.anchor <= 0:
        return None
    from imitcli.learn.policy import Agent

    anchor = Anchor(cfg.dagger.anchor)
    ends = stage_ends(cfg.dagger.scene_order, len(tasks), cfg.dagger.iterations)
    for stage, i in enumerate(e for e in ends if e < first):
        heads = Agent.load(run.policy_path(i)).heads
        anchor.finish(tasks[stage].name, heads, scene_rows(D, stage))
    set_prior(parts.agent, anchor)
    return anchor


def train_scenes(cfg: Any, run: RunDir, parts: Any, first: int) -> None:
    """Run (or resume) the multi-scene DAgger run of ``cfg`` in ``run``."""
    from imitcli.report.run_plots import plot_scene_aef

    names = scene_names(cfg)
    settings = dagger_settings(cfg)
    tasks = build_tasks(cfg, parts, names)
    columns = metric_columns(names)
    rows: list[dict[str, Any]] = list(run.read_metrics()[: first - 1])
    if len(rows) < first - 1:
        raise RunDamaged(
            f"{run.metrics_path} is damaged ({len(rows)} rows, but status.json says iteration {first - 1} "
            "was completed); this run cannot be continued; start a new one in another folder"
        )
    D = Dataset(starting_blocks(cfg, run, first))
    agent = parts.agent
    if first > 1:
        agent.load_heads(run.policy_path(first - 1))
    else:
        agent.save(run.policy_path(0))
    anchor = _anchor(cfg, run, parts, tasks, D, first)
    total = settings.iterations * (len(tasks) if cfg.dagger.scene_order == "sequential" else 1)
    with contextlib.ExitStack() as stack:
        for t in tasks[1:]:
            stack.callback(t.world.close)
        if cfg.dagger.world_processes:
            for t in tasks:
                t.pool = stack.enter_context(WorldPool(t.world, parts.expert, settings.eval_episodes + 1))
        expert_evals = evaluate_all(tasks, parts.expert, None)
        progress = Progress(total)
        run.set_status(RUNNING, scenes=names, **parts.describe)

        def on_iteration(result: MultiResult) -> None:
            save_block(run.dataset_path(result.step.i), result.D_i)
            agent.save(run.policy_path(result.step.i))
            rows.append(multi_row(result, expert_evals, names))
            run.write_metrics(rows, columns)
            run.set_status(RUNNING, last_completed=result.step.i)
            progress.show(rows[-1])

        multiscene_dagger(
            settings, cfg.dagger.scene_order, cfg.seed, tasks, parts.expert, agent, D, first, on_iteration, anchor
        )
    plot_scene_aef(run.read_metrics(), names, run.plots_dir() / "aef.png", f"{cfg.dagger.scene_order}: AEF per scene")


def scene_run_dir_check(cfg: Any) -> None:
    """Before anything is written: a multi-scene config's scenes and options are valid (no-op without)."""
    if cfg.dagger.scenes:
        scene_names(cfg)


def is_multiscene(cfg: Any) -> bool:
    """Whether ``cfg`` trains over ``dagger.scenes`` (else the one scene.name)."""
    return bool(getattr(getattr(cfg, "dagger", None), "scenes", None))
