"""`imitcli train`: one DAgger run in its run directory, with progress, plots and resume.

The algorithm itself is in :mod:`imitcli.learn.dagger`; this module builds its parts from the config,
saves every iteration atomically (dataset block, policy, metrics row, then status as the commit
point), and picks up after the last completed iteration when the run directory already holds one.
"""

from __future__ import annotations

import contextlib
import math
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from imitcli.errors import RunDamaged
from imitcli.eval_log import episode_rows, read_episode_rows, write_episode_rows
from imitcli.learn.dagger import (
    DaggerSettings,
    Dataset,
    Evaluation,
    IterationResult,
    dagger,
    evaluate,
    evaluation_poses,
)
from imitcli.learn.mixed_policy import Envelope
from imitcli.learn.parallel import WorldPool
from imitcli.learn.rollout import Rollout
from imitcli.progress import Bar, echo, task
from imitcli.runs import RUNNING, RunDir, saved_config, supervise, write_npz

_BLOCK_KEYS = ("hypervectors", "expert", "agent", "executed", "errors", "poses", "expert_in_control")
_META = "meta_"  # prefix of the extra per-frame columns (the on-robot log) in a block


def dagger_settings(cfg: Any, conditions: bool = True) -> DaggerSettings:
    """The algorithm's numbers from the validated ``dagger`` config section.

    ``conditions=False``: no rollout or evaluation conditions (a robot has the one look it sees).
    """
    d = cfg.dagger
    return DaggerSettings(
        iterations=d.iterations,
        frames=d.frames,
        rollouts=d.rollouts,
        beta0=d.beta0,
        schedule=d.schedule,
        mixing=d.mixing,
        envelope=Envelope(d.gate_lateral_m, math.radians(d.gate_heading_deg)),
        eval_episodes=d.eval_episodes,
        eval_frames=d.eval_frames,
        constant_throttle=d.constant_throttle if d.throttle == "constant" else None,
        keep_frames=d.keep_frames,
        **(_conditions(cfg) if conditions else {}),
    )


def _conditions(cfg: Any) -> dict[str, Any]:
    """``conditions`` and ``eval_conditions`` of a simulated run (none for the robot, which has one look)."""
    if getattr(cfg, "scene", None) is None or getattr(cfg, "perception", None) is None:
        return {}
    from imitcli.learn.parts import run_conditions

    conditions, eval_conditions = run_conditions(cfg)
    return {"conditions": conditions, "eval_conditions": eval_conditions}


def save_block(path: Path, D_i: Rollout) -> None:
    """Write one iteration's block of D (hypervectors, labels, per-frame metadata)."""
    arrays = {k: getattr(D_i, k) for k in _BLOCK_KEYS}
    if D_i.frames is not None:
        arrays["frames"] = D_i.frames
    arrays.update({f"{_META}{k}": v for k, v in D_i.meta.items()})
    write_npz(path, **arrays)


def _load_block(path: Path) -> Rollout:
    """:func:`load_block` for a resume: a missing or unreadable block is one line."""
    try:
        return load_block(path)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise RunDamaged(
            f"{path} is damaged or missing ({type(exc).__name__}); this run cannot be continued; "
            "start a new one in another folder"
        ) from None


def load_block(path: Path) -> Rollout:
    """Read a block written by :func:`save_block`."""
    with np.load(path) as data:
        fields = {k: data[k] for k in _BLOCK_KEYS}
        frames = data["frames"] if "frames" in data.files else None
        meta = {k[len(_META) :]: data[k] for k in data.files if k.startswith(_META)}
    return Rollout(**fields, seconds=0.0, frames=frames, meta=meta)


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


@dataclass
class Progress:
    """A rich line per iteration: beta, frames, AEF so far."""

    total: int

    def show(self, row: dict[str, Any]) -> None:
        echo(
            f"[bold]iteration {row['iteration']}/{self.total}[/]  beta={float(row['beta']):.3f}  "
            f"|D|={row['frames_total']}  AEF={float(row['aef']):.4f} (expert {float(row['expert_aef']):.4f})  "
            f"Eq.2={float(row['aef_steer']):.3f}  retrain {float(row['train_seconds']):.2f} s  "
            f"rollout {float(row['rollout_fps']):.0f} fps"
        )


class CountedLearner:
    """A learner whose every frame advances a progress bar (the frames within an iteration, on a terminal).

    Every frame an agent drives passes through ``hypervector`` or ``hypervectors`` once.
    """

    def __init__(self, learner: Any, bar: Bar) -> None:
        self.learner, self.bar = learner, bar

    @property
    def memory(self) -> int:
        """The learner's heads' memory."""
        return int(self.learner.memory)

    def hypervector(self, frame: np.ndarray) -> np.ndarray:
        """The learner's hypervector of ``frame``; one frame done."""
        self.bar.advance()
        return self.learner.hypervector(frame)

    def act_hypervector(self, h: np.ndarray) -> tuple[float, float]:
        """The learner's action."""
        return self.learner.act_hypervector(h)

    def hypervectors(self, frames: np.ndarray) -> np.ndarray:
        """The learner's hypervectors of a batch (one CNN call); its real frames done.

        A lock-step tick's batch has a row per world process, and the rows of finished or
        expert-driven episodes are zeros, which no render is; they are not counted.
        """
        self.bar.advance(int(frames.reshape(len(frames), -1).any(axis=1).sum()))
        return self.learner.hypervectors(frames)

    def act_hypervectors(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The learner's actions of a batch."""
        return self.learner.act_hypervectors(X)

    def fit(self, X: np.ndarray, steer: np.ndarray, throttle: np.ndarray, seed: int) -> None:
        """Retrain the learner's heads on D."""
        self.learner.fit(X, steer, throttle, seed)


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
    D = Dataset([_load_block(run.dataset_path(i)) for i in range(1, first)])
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
            run.set_status(RUNNING, last_completed=result.i)
            progress.show(rows[-1])
            bar.update(description=f"iteration {min(result.i + 1, settings.iterations)}/{settings.iterations}")
            on_saved()

        learner = CountedLearner(agent, bar)
        dagger(settings, cfg.seed, world, parts.poses, parts.expert, learner, D, first, on_iteration, pool=pool)
    # From metrics.csv as written: a resumed run (its first rows read back) plots what an
    # uninterrupted one does, to the byte.
    with task("plots: evaluation trajectories of the first and last policy"):
        parts.plot(run, run.read_metrics(), expert_eval, starts, settings)


def resume_config(run_dir: Path) -> Any:
    """The saved config of a run directory, for `imitcli train resume=DIR`."""
    return saved_config(run_dir, "resume=")
