"""The parts of a simulated DAgger run, built from its config: world, expert, agent, plots.

:class:`OnlineAgent` adapts the :class:`imitcli.learn.policy.Agent` (frozen perception + heads) to what
Algorithm 1 needs: a hypervector per frame, an action per hypervector, and retraining of the
heads on D. The CNN runs once per visited frame; retraining never re-runs it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch

from imitcli.eval_log import read_paths
from imitcli.learn.dagger import SceneTask, StartPoseSampler, dagger_settings, scene_task
from imitcli.learn.mixed_policy import Action
from imitcli.learn.policy import Agent, Heads, head_weight_image, train_heads
from imitcli.learn.ridge_heads import RidgeHeads, is_linear
from imitcli.learn.scenes import run_conditions, run_scenes
from imitcli.perception import parameter_counts
from imitcli.report.run_plots import plot_aef, plot_head_images, plot_scene_aef
from imitcli.runs import RunDir
from imitcli.sim import Autopilot, SimWorld, load_scene
from imitcli.sim.topdown import plot_trajectories
from imitcli.threads import choose_threads


class OnlineAgent:
    """The learner of Algorithm 1: a frozen perception and two heads retrained on D."""

    def __init__(self, agent: Agent, max_iter: int | None = None, device: str = "cpu") -> None:
        self.agent = agent
        self.max_iter = max_iter
        self.device = device  # where the heads are fitted (a resolved device, imitcli.device)
        self.ridge = RidgeHeads()
        self.prior: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def memory(self) -> int:
        """How many hypervectors before a frame the heads also see (``head.memory``)."""
        return self.agent.memory

    @property
    def memory_stride(self) -> int:
        """Frames between the hypervectors of the heads' memory (``head.memory_stride``)."""
        return self.agent.memory_stride

    def hypervector(self, frame: np.ndarray) -> np.ndarray:
        """One frame -> its hypervector (D,)."""
        return self.agent.features(frame[None])[0]

    def act_hypervector(self, h: np.ndarray) -> Action:
        """A hypervector -> (steer, throttle) of the current heads."""
        s, t = self.agent.act_hypervectors(h[None])
        return float(s[0]), float(t[0])

    def hypervectors(self, frames: np.ndarray) -> np.ndarray:
        """Frames (N, H, W, 3) -> hypervectors (N, D), one CNN call."""
        return self.agent.features(frames)

    def act_hypervectors(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hypervectors (N, D) -> (steer (N,), throttle (N,)) of the current heads."""
        return self.agent.act_hypervectors(X)

    def fit(self, X: np.ndarray, steer: np.ndarray, throttle: np.ndarray, seed: int) -> None:
        """Retrain both heads on all of D (L-BFGS, or the closed-form incremental ridge solver).

        ``self.prior`` (the ridge solver only): a quadratic anchor (A, b) added to its normal
        equations (:mod:`imitcli.learn.anchor`).
        """
        heads = self.agent.heads
        if heads.config.solver == "lbfgs" or not is_linear(heads):
            if self.prior is not None:
                raise ValueError("an anchor needs the closed-form solver (head=linear head.solver=ridge)")
            train_heads(heads, X, steer, throttle, seed=seed, max_iter=self.max_iter, device=self.device)
        else:
            self.ridge.fit(heads, X, steer, throttle, l2=heads.config.l2, prior=self.prior)

    def save(self, path: Path) -> None:
        """Write the current policy (self-contained: perception + heads + manifest)."""
        self.agent.save(path)

    def load_heads(self, path: Path) -> None:
        """Continue from the heads of a saved policy (resume)."""
        saved = Agent.load(path, expected=self.agent.manifest)
        self.agent.heads.load_state_dict(saved.heads.state_dict())


def expert_distance(cfg: Any, frames: int) -> float:
    """Metres the autopilot covers in ``frames`` control steps at its cruise throttle on a clear road."""
    from imitcli.sim.robot import TOP_SPEED

    return frames / cfg.camera.rate_hz * TOP_SPEED * cfg.expert.cruise_throttle


@dataclass
class Parts:
    """Everything a simulated run needs, and what it reports about itself."""

    expert: Autopilot
    agent: OnlineAgent
    tasks: list[SceneTask]  # every scene of the run (one: the paper's), each in a SimWorld
    describe: dict[str, Any] = field(default_factory=dict)

    @property
    def worlds(self) -> list[SimWorld]:
        """Each scene's world (a simulated run's tasks drive SimWorlds)."""
        return [cast(SimWorld, task.world) for task in self.tasks]

    @property
    def world(self) -> SimWorld:
        """The first scene's world."""
        return self.worlds[0]

    @property
    def poses(self) -> StartPoseSampler:
        """The first scene's training start poses."""
        return cast(StartPoseSampler, self.tasks[0].poses)

    def close(self) -> None:
        """Close the worlds of the scenes after the first (the first is ``world``, closed with the process)."""
        for world in self.worlds[1:]:
            world.close()

    def plot(self, run: Any, rows: list[dict[str, Any]], expert_evals: list[Any], order: str) -> None:
        """aef.png, trajectories.png and head_weights.png of a run of one scene; aef.png per scene
        (and head_weights.png) of a run of several."""
        from imitcli.learn.dagger import evaluate

        plots = run.plots_dir()
        if len(self.tasks) > 1:
            names = [t.name for t in self.tasks]
            plot_scene_aef(rows, names, plots / "aef.png", f"{order}: AEF per scene")
            self._plot_heads(run, len(rows))
            return
        expert_eval, starts, settings = expert_evals[0], self.tasks[0].starts, self.tasks[0].settings
        if rows:
            plot_aef(rows, plots / "aef.png", f"{self.world.scene.name}: evaluation AEF per iteration")
        # Every evaluation episode: the expert's, pi_1's and the last policy's, from every start pose;
        # the policies' as their iterations drove them (eval_paths/), labelled with metrics.csv's numbers.
        current = {k: v.clone() for k, v in self.agent.agent.heads.state_dict().items()}
        lines: list[tuple[str, np.ndarray]] = []
        colours: list[str] = []

        def group(label: str, colour: str, paths: list[np.ndarray]) -> None:
            for k, xy in enumerate(paths):
                lines.append((label if k == 0 else f"_{label}", xy))
                colours.append(colour)

        group("expert", "0.35", [ep.poses[:, :2] for ep in expert_eval.episodes])
        for i, colour in sorted({1: "C1", len(rows): "C0"}.items()) if rows else []:
            paths = read_paths(run.root, i, len(starts))
            if paths is None:  # a run made before the paths were kept: drive pi_i again
                self.agent.load_heads(run.policy_path(i))
                paths = [
                    ep.poses[:, :2] for ep in evaluate(self.world, self.expert, self.agent, starts, settings).episodes
                ]
            row = rows[i - 1]
            group(f"pi_{i} (AEF {float(row['aef']):.3f}, {float(row['progress']):.1f} m)", colour, paths)
        self.agent.agent.heads.load_state_dict(current)
        title = f"Evaluation trajectories ({len(starts)} episodes each, dots: start poses)"
        plot_trajectories(self.world.scene, lines, plots / "trajectories.png", title, colours)
        self._plot_heads(run, len(rows))

    def _plot_heads(self, run: Any, last: int) -> None:
        """head_weights.png: both heads' weights at pi_0 and at the last policy."""
        before = Agent.load(run.policy_path(0)).heads
        heads = self.agent.agent.heads
        images = [
            ("steering head, pi_0", head_weight_image(before, "steer")),
            (f"steering head, pi_{last}", head_weight_image(heads, "steer")),
            ("throttle head, pi_0", head_weight_image(before, "throttle")),
            (f"throttle head, pi_{last}", head_weight_image(heads, "throttle")),
        ]
        plot_head_images(images, run.plots_dir() / "head_weights.png")


def run_threads(cfg: Any, out: Path | None = None) -> int:
    """torch threads of a train run's CNN: ``threads``, or the free cores (:mod:`imitcli.threads`).

    The world processes count as busy: measured here (2 cores, MobileNet at 96 px), with 4 world
    processes rendering, one torch thread drives 1.7x the frames/s of sequential rollouts and two
    threads are slower than sequential, because the second thread's spin-waits take the core the
    renderers need. A resumed run keeps the count its first part recorded (``torch_threads`` in
    status.json), because the CNN's last bits may depend on it and a resume repeats the run exactly.
    """
    if cfg.threads:
        return int(cfg.threads)
    if out is not None:
        with contextlib.suppress(Exception):  # a damaged status.json is the run check's to report
            status = RunDir(out).status()
            if status.get("last_completed") and status.get("torch_threads"):
                return int(status["torch_threads"])
    return choose_threads(0, cfg.dagger.eval_episodes + 1 if cfg.dagger.world_processes else 0)


def run_device(cfg: Any, out: Path | None = None) -> str:
    """The resolved device of a run (:mod:`imitcli.device`). A resumed run that ran on the CPU stays
    there with ``device=auto``, as it keeps its thread count: another device moves the last bits."""
    from imitcli.device import use_device

    if cfg.device == "auto" and out is not None:
        with contextlib.suppress(Exception):  # a damaged status.json is the run check's to report
            status = RunDir(out).status()
            if status.get("last_completed") and status.get("device") == "cpu":
                return use_device("cpu")
    return use_device(cfg.device)


def _hypervector_fps(agent: Agent, frame: np.ndarray, n: int = 20) -> float:
    agent.features(frame[None])
    t0 = time.perf_counter()
    for _ in range(n):
        agent.features(frame[None])
    return n / (time.perf_counter() - t0)


def build_parts(cfg: Any, out: Path) -> Parts:
    """World, expert, agent (perception found or pretrained by content key) of a train config."""
    from imitcli.device import describe_device
    from imitcli.perception import load_or_pretrain

    device = run_device(cfg, out)
    torch.set_num_threads(choose_threads(cfg.threads))  # pretraining, if it runs, has the free cores
    # Before this process renders: pretraining then forks its render processes even with
    # camera.renderer=egl (a process that holds an EGL context renders them itself, more slowly).
    perception = load_or_pretrain(cfg, device=device)
    specs = run_scenes(cfg)
    scene = load_scene(specs[0])
    world = SimWorld(scene, cfg.camera, condition=cfg.scene.condition, seed=cfg.seed)
    torch.set_num_threads(run_threads(cfg, out))
    heads = Heads(perception.hypervector_size, cfg.head, seed=cfg.seed)
    if getattr(cfg, "init", None):  # a driving prior: its heads are pi_0 (checked to fit before any folder was made)
        heads.load_state_dict(Agent.load(Path(cfg.init).expanduser()).heads.state_dict())
    frame = world.reset(start=cfg.scene.start)
    agent = Agent(perception, heads, {"frame_shape": list(frame.shape[:2]), "scene": scene.name})
    if cfg.perception.runtime == "onnx":
        agent.run_perception_in_onnx(torch.get_num_threads(), device)
    else:
        agent.to(device)
    counts = parameter_counts(perception.trunk)
    describe = {
        "trainable_parameters": heads.trainable_parameters,
        "conv_parameters": counts["parameters"],
        "hypervector_size": perception.hypervector_size,
        "hypervector_fps": round(_hypervector_fps(agent, frame), 1),
        "torch_threads": torch.get_num_threads(),
        "device": describe_device(device),
        "perception_runtime": cfg.perception.runtime,
        "perception_key": perception.key,
    }
    tasks = scene_tasks(cfg, specs, world)
    online = OnlineAgent(agent, device=device)
    return Parts(Autopilot(cfg.expert), online, tasks, describe)


def start_poses(cfg: Any, world: SimWorld) -> StartPoseSampler:
    """The training start poses of a scene, with the config's perturbation (``dagger.start_*``)."""
    return StartPoseSampler(
        world,
        cfg.dagger.start_lateral_m,
        math.radians(cfg.dagger.start_heading_deg),
        expert_distance(cfg, cfg.dagger.eval_frames),
        cfg.dagger.start_near_obstacles,
    )


def scene_tasks(cfg: Any, specs: list[str], world: SimWorld) -> list[SceneTask]:
    """A task per scene of ``specs``: its world (``world`` is the first scene's), start poses, looks and
    evaluation starts."""
    base = dagger_settings(cfg)
    tasks = []
    for k, spec in enumerate(specs):
        if k:
            world = SimWorld(load_scene(spec), cfg.camera, cfg.scene.condition, cfg.seed)
        conditions, eval_conditions = run_conditions(cfg, spec)
        settings = dataclasses.replace(base, conditions=conditions, eval_conditions=eval_conditions)
        tasks.append(scene_task(world, start_poses(cfg, world), settings, cfg.seed, world.scene.name))
    return tasks
