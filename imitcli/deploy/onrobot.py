"""`imitcli deploy --train`: Algorithm 1 on the robot, a person on a gamepad as the expert.

The same :func:`imitcli.learn.dagger.dagger` as a simulated run drives a :class:`LoopWorld` (camera
and board, or the simulator for the sim-in-the-loop rehearsal) with the :class:`GamepadExpert`.
Each frame executes the mix of the person's (filtered) command and the agent's; the heads
retrain on all of D between iterations while the robot stands. There are no evaluation episodes:
the iteration's AEF is Eq. 2 over its own frames, the agent pi_i's steering against
``onrobot.reference_policy``'s steering on the same frames (as the paper did), or against the
filtered human labels; the ``aef_against`` column says which.

The run directory has the layout of a simulated run (``dataset/iter_<i>.npz`` with the per-frame
log as ``meta_*`` columns, ``policies/pi_<i>.pt``, ``metrics.csv``, ``plots/``, ``status.json``),
and resumes the same way: a crash or a dropped link loses at most the current iteration.

The learner is the torch :class:`~imitcli.learn.parts.OnlineAgent`, or, with an ONNX perception
(``perception.checkpoint=<perception>.onnx``), the torch-free
:class:`~imitcli.deploy.onnx_learner.NumpyLearner` whose policies are ``policies/pi_<i>.onnx``.
Nothing here imports torch at the top: the torch parts load only for a torch perception.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Callable
from contextlib import ExitStack, suppress
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from imitcli.config import DeployTrainApp
from imitcli.deploy.gamepad import Gamepad, GamepadExpert
from imitcli.deploy.onnx_learner import NumpyLearner, is_onnx_perception
from imitcli.deploy.policy_file import load_policy
from imitcli.deploy.robot_world import CameraSource, LoopWorld, Operator, StandStill
from imitcli.errors import UserError
from imitcli.learn.blocks import load_block, save_block
from imitcli.learn.dagger import (
    Dataset,
    IterationResult,
    StartPoseSampler,
    Trainable,
    dagger,
    dagger_settings,
    scene_task,
)
from imitcli.learn.mixed_policy import Action
from imitcli.learn.rollout import Rollout, World
from imitcli.memory import memory_stride, stacked
from imitcli.runs import METRIC_COLUMNS, RUNNING, RunDir, supervise
from imitcli.threads import apply_threads

if TYPE_CHECKING:
    from imitcli.learn.policy import Agent

EXTRA_COLUMNS = ("aef_against", "iteration_frames", "ended_early", "estops", "label_lag_s")
COLUMNS = (*METRIC_COLUMNS, *EXTRA_COLUMNS)
ADAPTED_PERCEPTION = "perception_adapted.pt"  # --adapt-frames: the run's AdaBN perception (and its .json)
ADAPT_SEED = 0xADA  # the poses of the simulated camera's adaptation frames: (seed, ADAPT_SEED)
Log = Callable[[str], None]


def _stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


class Learner(Trainable, Protocol):
    """What the on-robot run asks of its learner (the torch OnlineAgent or the numpy one)."""

    def save(self, path: Path) -> None: ...
    def load_heads(self, path: Path) -> None: ...


class RetrainingAgent:
    """The learner that tells the person it is retraining, and how long it took."""

    def __init__(self, learner: Learner, log: Log) -> None:
        self.learner, self.log = learner, log

    @property
    def memory(self) -> int:
        """The learner's heads' memory."""
        return int(self.learner.memory)

    @property
    def memory_stride(self) -> int:
        """Frames between the hypervectors of the heads' memory (``head.memory_stride``)."""
        return memory_stride(self.learner)

    def hypervector(self, frame: np.ndarray) -> np.ndarray:
        """One frame -> its hypervector (D,)."""
        return self.learner.hypervector(frame)

    def act_hypervector(self, h: np.ndarray) -> Action:
        """A hypervector -> (steer, throttle) of the current heads."""
        return self.learner.act_hypervector(h)

    def fit(self, X: np.ndarray, steer: np.ndarray, throttle: np.ndarray, seed: int) -> None:
        """Retrain both heads on all of D (the robot stands meanwhile) and print the time."""
        self.log(f"retraining the heads on |D| = {len(X)} frames (the robot stands) ...")
        t0 = time.perf_counter()
        self.learner.fit(X, steer, throttle, seed)
        self.log(f"retrained on |D| = {len(X)} frames in {time.perf_counter() - t0:.2f} s")

    def save(self, path: Path) -> None:
        """Write the current policy."""
        self.learner.save(path)

    def load_heads(self, path: Path) -> None:
        """Continue from the heads of a saved policy (resume)."""
        self.learner.load_heads(path)


class Reference:
    """``onrobot.reference_policy``: its steering on the iteration's frames, for Eq. 2 (a .pt or an .onnx)."""

    def __init__(self, path: Path, manifest: dict[str, Any]) -> None:
        self.path = path
        self.agent = load_policy(path)
        key = self.agent.manifest.get("perception_key")
        # Same frozen perception: its heads on our hypervectors, no second CNN pass.
        self.shares_perception = bool(key) and key == manifest.get("perception_key")

    def steer(self, D_i: Rollout, frames: list[np.ndarray]) -> np.ndarray:
        """The reference's steering on each frame of ``D_i``."""
        if not D_i.n:
            return np.zeros(0)
        if self.shares_perception:
            H = D_i.hypervectors
        else:
            H = np.concatenate([self.agent.features(np.stack(frames[k : k + 32])) for k in range(0, D_i.n, 32)])
        X = stacked(H, self.agent.memory, memory_stride(self.agent))
        return self.agent.act_hypervectors(X)[0].astype(np.float64)


def label_lag(raw: np.ndarray, filtered: np.ndarray, dt: float) -> float:
    """The filter's lag measured from the labels: the time constant of the best-fitting first-order filter.

    ``y_k - y_(k-1) = a (x_k - y_(k-1))`` by least squares gives ``a``, and the time constant
    ``-dt / ln(1 - a)`` is the lag of a first-order low-pass (1 / (2 pi fc) for cutoff fc).
    """
    e, dy = raw[1:] - filtered[:-1], np.diff(filtered)
    energy = float(np.dot(e, e))
    if len(raw) < 3 or energy < 1e-12 or dt <= 0:
        return float("nan")
    a = float(np.dot(dy, e)) / energy
    return -dt / math.log(1.0 - a) if 0.0 < a < 1.0 else float("nan")


def metrics_row(result: IterationResult, aef: float, against: str, estops: int, frames_asked: int) -> dict[str, Any]:
    """One row of ``metrics.csv``: Eq. 2 as ``aef`` (and ``aef_steer``), Eq. 1 parts where known."""
    D_i = result.D_i
    x1, x2, x3 = D_i.aef_components() if D_i.meta.get("ground_truth", np.zeros(1)).all() else (math.nan,) * 3
    raw, filtered = D_i.meta["expert_raw"][:, 0], D_i.meta["expert_filtered"][:, 0]
    return {
        "iteration": result.i,
        "beta": result.beta,
        "frames_total": result.frames_total,
        "aef": aef,
        "aef_collision": x1,
        "aef_other_lane": x2,
        "aef_offroad": x3,
        "aef_steer": aef,
        "expert_aef": 0.0,  # Eq. 2 of the expert against itself
        "progress": result.D_i.progress,  # metres along the track in the rehearsal; nan on a robot
        "expert_progress": float("nan"),  # no expert episode on a robot
        "train_condition": result.D_i.condition,
        "train_aef": x1 + x2 + x3,
        "train_aef_steer": D_i.aef_steer(),
        "takeovers": D_i.takeovers,
        "train_seconds": result.train_seconds,
        "rollout_fps": D_i.fps(),
        "aef_against": against,
        "iteration_frames": D_i.n,
        "ended_early": int(D_i.n < frames_asked),
        "estops": estops,
        "label_lag_s": label_lag(raw, filtered, float(np.median(D_i.meta["label_dt"])) if D_i.n else 0.0),
    }


def train_onrobot(cfg: DeployTrainApp, out: Path, log: Log = _stderr) -> None:
    """Run (or resume, or skip when done) the on-robot DAgger run of ``cfg`` in ``out``."""
    run = RunDir(out, ".onnx" if is_onnx_perception(cfg) else ".pt")

    def body(first: int) -> None:
        with ExitStack() as stack:  # closes the board link (ESTOP), the camera and the gamepad
            _train(cfg, run, first, stack, log)

    supervise(run, body, f"imitcli deploy --train --resume {out}", cfg)


def _build_agent(cfg: DeployTrainApp, log: Log) -> Agent:

    from imitcli.learn.policy import Agent, Heads
    from imitcli.perception import load_or_pretrain

    apply_threads(cfg.threads)
    perception = load_or_pretrain(cfg, log=log)
    heads = Heads(perception.hypervector_size, cfg.head, seed=cfg.seed)
    manifest = {"frame_shape": [cfg.camera.height, cfg.camera.width], "scene": cfg.scene.name, "onrobot": True}
    agent = Agent(perception, heads, manifest)
    if cfg.onrobot.start_policy:
        start = Agent.load(Path(cfg.onrobot.start_policy), expected=agent.manifest)
        agent.heads.load_state_dict(start.heads.state_dict())
    return agent


def _open_board(cfg: DeployTrainApp, stack: ExitStack, log: Log) -> Any:
    from imitcli.deploy.loop import DeployOptions, open_link

    o = cfg.onrobot
    if o.port is None:
        return None
    opts = DeployOptions(Path(), o.camera, o.port, o.rate, o.max_throttle, False, None, 0, o.arm, boot_wait=o.boot_wait)
    events: list[str] = []
    link = open_link(opts, events)
    assert link is not None

    def stop_board() -> None:
        from imitcli.deploy.link import LinkLost

        if link.connected:
            with suppress(LinkLost):
                link.estop()
        link.close()

    stack.callback(stop_board)  # ESTOP on every way out
    log(f"board on {o.port}: protocol {link.hello.version if link.hello else '?'}")
    return link


def _frame_source(cfg: DeployTrainApp, stack: ExitStack) -> tuple[World, Any]:
    """Where the frames come from, and the start poses: the simulator, or the robot's camera (none)."""
    if cfg.onrobot.world == "sim":
        from imitcli.sim import SimWorld, load_scene

        sim = SimWorld(load_scene(cfg.scene.name), cfg.camera, condition=cfg.scene.condition, seed=cfg.seed)
        stack.callback(sim.close)
        return sim, StartPoseSampler(sim, cfg.dagger.start_lateral_m, math.radians(cfg.dagger.start_heading_deg))
    from imitcli.deploy.camera import Camera

    camera = Camera.open(cfg.onrobot.camera, (cfg.camera.height, cfg.camera.width))
    stack.callback(camera.close)
    return CameraSource(camera), StandStill()


def _adapt_perception(cfg: DeployTrainApp, run: RunDir, model: Agent, source: World, log: Log) -> Agent:
    """``onrobot.adapt_frames`` (``--adapt-frames N``): AdaBN on N frames of the run's own camera first.

    The perception's BatchNorm statistics are re-estimated on frames read from the robot's camera
    (the simulated camera, driven along the track by the autopilot, with ``--sim``), with the same
    :func:`~imitcli.perception.adapt.adapt_perception` as `imitcli adapt`. It runs after the start
    policy's heads were loaded (they are checked against the perception they were trained on).
    The adapted perception is kept in the run directory, and a resumed run uses it again: its D
    was made with it.
    """
    n = cfg.onrobot.adapt_frames
    if not n:
        return model
    from imitcli.perception.adapt import adapt_from, adapted_agent
    from imitcli.perception.checkpoint import load_perception, save_perception
    from imitcli.perception.frames import FrameSource, drive_frames, reader_source

    path = run.root / ADAPTED_PERCEPTION
    if path.is_file():
        expected = {k: v for k, v in model.perception.manifest().items() if k != "perception_key"}
        perception = load_perception(path, expected)
        log(f"perception: this run's adapted perception {path} (AdaBN, key {perception.key[:16]})")
        return adapted_agent(model, perception)
    if cfg.onrobot.world == "sim":
        from imitcli.sim import Autopilot

        poses = np.random.default_rng([cfg.seed, ADAPT_SEED])
        frames = drive_frames(source, Autopilot(cfg.expert), poses)
        name = f"the simulated camera (scene {cfg.scene.name}, condition {cfg.scene.condition})"
        camera = FrameSource(name, frames, f"{name} gave no frame")
    else:
        assert isinstance(source, CameraSource)
        camera = reader_source(source.camera.read, f"camera {cfg.onrobot.camera}")
    adaptation = adapt_from(model.perception, camera, n, log=log)
    log(adaptation.summary())
    save_perception(model.perception, path)
    log(f"adapted perception: {path} (key {model.perception.key[:16]}; per-layer figures in {path.stem}.json)")
    return adapted_agent(model, model.perception)


def _build_world(
    cfg: DeployTrainApp, stack: ExitStack, source: World, link: Any, reference_needs_frames: bool, log: Log
) -> tuple[LoopWorld, GamepadExpert, Operator]:
    o = cfg.onrobot
    hands = None
    sim_dt: float | None = None
    if o.world == "sim":
        from imitcli.sim import Autopilot, SimWorld

        assert isinstance(source, SimWorld)
        sim_dt = source.dt
        if o.person == "scripted":
            from imitcli.deploy.person import ScriptedPerson
            from imitcli.deploy.virtual_pad import VirtualGamepad

            m = cfg.gamepad
            virtual = VirtualGamepad(
                axes=max(m.steer_axis, m.throttle_axis) + 1,
                buttons=max(m.estop_button, m.arm_button, m.end_button, m.pause_button) + 1,
            ).attach()
            stack.callback(virtual.detach)
            hands = ScriptedPerson(virtual, m, source, Autopilot(cfg.expert), cfg.person)
    pad = Gamepad(cfg.gamepad)
    if not pad.connected:
        log(f"waiting up to {o.gamepad_wait_s:.0f} s for a gamepad ({cfg.gamepad.name} mapping) ...")
    if not pad.wait_connected(o.gamepad_wait_s):
        raise UserError(
            "no gamepad found; plug one in (check with `python -m imitcli.deploy.gamepad`), "
            "or rehearse with --sim --scripted"
        )
    log(f"gamepad: {pad.name} ({cfg.gamepad.name} mapping)")
    operator = Operator(pad, link, hands, log)
    world = LoopWorld(source, operator, link, o.rate, o.max_throttle, sim_dt, o.start_paused, reference_needs_frames)
    return world, GamepadExpert(operator, o.cutoff_hz), operator


def _build_learner(cfg: DeployTrainApp, run: RunDir, source: World, log: Log) -> tuple[Learner, dict[str, Any]]:
    """(the learner, its policy manifest): numpy heads on an ONNX perception, or the torch agent."""
    if is_onnx_perception(cfg):
        if cfg.onrobot.adapt_frames:
            raise UserError(
                "--adapt-frames re-estimates BatchNorm in torch; adapt the perception checkpoint "
                "(imitcli adapt), then export it, or train with the .pt perception"
            )
        numpy_learner = NumpyLearner.from_config(cfg)
        log(f"perception: ONNX {cfg.perception.checkpoint} (onnxruntime; numpy heads, closed-form ridge)")
        return numpy_learner, numpy_learner.manifest
    from imitcli.learn.parts import OnlineAgent

    model = _adapt_perception(cfg, run, _build_agent(cfg, log), source, log)
    return OnlineAgent(model, cfg.head.max_iter), model.manifest


def _train(cfg: DeployTrainApp, run: RunDir, first: int, stack: ExitStack, log: Log) -> None:
    settings = dataclasses.replace(dagger_settings(cfg), eval_episodes=0)
    source, poses = _frame_source(cfg, stack)
    learner, manifest = _build_learner(cfg, run, source, log)
    reference = Reference(Path(cfg.onrobot.reference_policy), manifest) if cfg.onrobot.reference_policy else None
    against = "reference_policy" if reference is not None else "filtered_labels"
    link = _open_board(cfg, stack, log)
    world, expert, operator = _build_world(
        cfg, stack, source, link, reference is not None and not reference.shares_perception, log
    )
    agent = RetrainingAgent(learner, log)
    D = Dataset([load_block(run.dataset_path(i)) for i in range(1, first)])
    if first > 1:
        agent.load_heads(run.policy_path(first - 1))
        log(f"resuming after iteration {first - 1}: |D| = {len(D)} frames")
    else:
        agent.save(run.policy_path(0))
    rows: list[dict[str, Any]] = list(run.read_metrics()[: first - 1])
    run.set_status(RUNNING, world=cfg.onrobot.world, person=cfg.onrobot.person, aef_against=against)
    estops_before = [operator.estops]

    def on_iteration(result: IterationResult) -> None:
        D_i = result.D_i
        n = D_i.n
        D_i.meta = world.take_log(n)
        D_i.meta["expert_raw"] = np.array(expert.raw[:n]).reshape(n, 2)
        D_i.meta["expert_filtered"] = np.array(expert.filtered[:n]).reshape(n, 2)
        D_i.meta["label_dt"] = np.array(expert.dts[:n])
        D_i.meta["beta"] = np.full(n, result.beta)
        D_i.meta["ground_truth"] = np.full(n, cfg.onrobot.world == "sim")
        if reference is not None:
            D_i.meta["reference_steer"] = reference.steer(D_i, world.log.frames[:n])
            aef = float(np.abs(D_i.agent[:, 0] - D_i.meta["reference_steer"]).mean()) if n else math.nan
        else:
            aef = D_i.aef_steer()
        save_block(run.dataset_path(result.i), D_i)
        agent.save(run.policy_path(result.i))
        rows.append(metrics_row(result, aef, against, operator.estops - estops_before[0], settings.frames))
        estops_before[0] = operator.estops
        run.write_metrics(rows, COLUMNS)
        run.set_status(RUNNING, last_completed=result.i)
        row = rows[-1]
        log(
            f"iteration {result.i}/{settings.iterations}  beta={result.beta:.3f}  frames={n}  |D|={len(D)}  "
            f"AEF (Eq. 2 vs {against}) = {aef:.4f}  retrain {result.train_seconds:.2f} s"
            + ("  (ended early)" if row["ended_early"] else "")
        )

    tasks = [scene_task(world, poses, settings, cfg.seed, cfg.onrobot.world)]
    dagger(settings, cfg.seed, tasks, expert, agent, D, first, on_iteration, end_early=world.end_requested)
    from imitcli.deploy.onrobot_plots import plot_run

    plot_run(run, rows, world.source if cfg.onrobot.world == "sim" else None)
