"""Algorithm 1 of the paper: the DAgger variant with beta = beta0 ** (i - 1).

Read it beside the paper::

    D <- {}
    pi_1 <- any policy                         (untrained heads, saved as pi_0)
    for i = 1 .. N:
        beta   = beta0 ** (i - 1)
        pi_mix = beta * pi_expert + (1 - beta) * pi_i
        sample f frames by driving with pi_mix  (the expert labels every visited frame)
        D      = D  union  D_i
        train pi_{i+1} on D                     (warm start; saved as pi_<i>)
    return pi_N

After each retraining the pure agent (beta = 0) drives E evaluation episodes from fixed start poses
that training never uses; their AEF (Eq. 1 and Eq. 2) is the iteration's score, and the expert's
own AEF from the same start poses is the floor. Every random choice of iteration i comes from a
generator seeded by (seed, i), so a resumed run repeats an uninterrupted one exactly.

The same loop runs over several scenes (``dagger.scenes``): a world per scene (:class:`SceneTask`),
their training rollouts interleaved in each iteration or one scene after another (:func:`plan`), and
the evaluation on every scene. A run of one scene is the paper's algorithm above.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from imitcli.learn.mixed_policy import Envelope, Mixer, beta_schedule
from imitcli.learn.parallel import EpisodeSpec, WorldPool
from imitcli.learn.rollout import SCENE_META, ExpertLike, Learner, Rollout, World, episodes_of, join, rollout
from imitcli.memory import memory_stride, stacked
from imitcli.sim import Pose

if TYPE_CHECKING:
    from imitcli.sim import SimWorld

# Stream names of the per-iteration generators: distinct streams for distinct uses.
_START, _MIX, _TRAIN, _EVAL, _CONDITION = 1, 2, 3, 4, 5


def rng_for(seed: int, *stream: int) -> np.random.Generator:
    """A generator for one use in one iteration, independent of everything run before it."""
    return np.random.default_rng([seed, *stream])


class Trainable(Learner, Protocol):
    """The agent as DAgger sees it: it acts, and its heads retrain on D."""

    def fit(self, X: np.ndarray, steer: np.ndarray, throttle: np.ndarray, seed: int) -> None: ...


class StartPoses(Protocol):
    """Draws start poses along the track (``SimWorld.random_pose``); None: start where it stands (robot)."""

    def random_pose(self, rng: np.random.Generator) -> Pose | None: ...


@dataclass
class StartPoseSampler:
    """Start poses along the track with the config's perturbation (``dagger.start_*``)."""

    world: SimWorld
    lateral_sigma: float
    heading_sigma: float
    ahead_m: float = 0.0  # road left ahead on an open track (see SimWorld.random_pose)
    near_obstacles: float = 0.0  # share of poses just before an obstacle (see SimWorld.random_pose)

    def random_pose(self, rng: np.random.Generator) -> Pose:
        """A collision-free perturbed pose near the right-lane centre."""
        return self.world.random_pose(
            rng, self.lateral_sigma, self.heading_sigma, ahead_m=self.ahead_m, near_obstacles=self.near_obstacles
        )


@dataclass
class DaggerSettings:
    """The numbers of Algorithm 1 and its evaluation (from ``conf/dagger``)."""

    iterations: int  # N
    frames: int  # f
    beta0: float
    schedule: str = "exponential"
    mixing: str = "blend"
    envelope: Envelope | None = None
    eval_episodes: int = 3  # E; 0 on a robot: no evaluation episodes, the AEF comes from D_i (Eq. 2)
    eval_frames: int = 200
    constant_throttle: float | None = None
    keep_frames: bool = False
    conditions: list[str] | None = None  # the training rollouts' looks, one drawn per rollout; None: the world's
    eval_conditions: list[str] | None = None  # evaluation episode k drives in [k % len]; None: the world's
    rollouts: int = 1  # the f frames of an iteration come from this many episodes, each from its own start

    def training_condition(self, seed: int, i: int, *stream: int) -> str | None:
        """The condition of a training rollout of iteration i: drawn from ``conditions`` on its own
        stream (``stream``: the scene's index where there are several, then the rollout's after the first)."""
        if not self.conditions:
            return None
        if len(self.conditions) == 1:
            return self.conditions[0]
        return str(rng_for(seed, i, _CONDITION, *stream).choice(self.conditions))

    def rollout_frames(self) -> list[int]:
        """The frames of each of an iteration's ``rollouts`` training episodes: f in all, the first the longest."""
        share, rest = divmod(self.frames, self.rollouts)
        return [share + (1 if j < rest else 0) for j in range(self.rollouts)]

    def eval_condition(self, k: int) -> str | None:
        """The condition of evaluation episode k."""
        return self.eval_conditions[k % len(self.eval_conditions)] if self.eval_conditions else None


@dataclass
class Dataset:
    """D: the aggregated hypervectors and expert labels, one block per iteration."""

    blocks: list[Rollout] = field(default_factory=list)

    def add(self, D_i: Rollout) -> None:
        """D = D union D_i."""
        self.blocks.append(D_i)

    def __len__(self) -> int:
        return sum(b.n for b in self.blocks)

    def arrays(self, memory: int = 0, stride: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(X, steer, throttle) of all of D, ready for training; with ``memory`` each row of X holds its
        frame's hypervector and the ``memory`` before it in the same episode, ``stride`` frames apart
        (:mod:`imitcli.memory`)."""
        X = np.concatenate([stacked(b.hypervectors[e], memory, stride) for b in self.blocks for e in episodes_of(b)])
        labels = np.concatenate([b.expert for b in self.blocks])
        return X, labels[:, 0].astype(np.float32), labels[:, 1].astype(np.float32)


@dataclass
class Evaluation:
    """The pure agent's (or the expert's) episodes from the fixed evaluation start poses."""

    episodes: list[Rollout]

    def aef(self) -> float:
        """Mean Eq. 1 AEF over the episodes (nan without episodes)."""
        return float(np.mean([e.aef() for e in self.episodes])) if self.episodes else float("nan")

    def components(self) -> np.ndarray:
        """Mean x1, x2, x3 over the episodes."""
        if not self.episodes:
            return np.full(3, np.nan)
        return np.mean([e.aef_components() for e in self.episodes], axis=0)

    def aef_steer(self) -> float:
        """Mean Eq. 2 steering gap over the episodes."""
        return float(np.mean([e.aef_steer() for e in self.episodes])) if self.episodes else float("nan")

    def progress(self) -> float:
        """Mean metres driven along the centreline per episode (standing still scores 0, not a perfect AEF)."""
        return float(np.mean([e.progress for e in self.episodes])) if self.episodes else float("nan")


def in_simulator(world: World) -> bool:
    """Whether ``world`` is a ``SimWorld``, without importing pybullet for a robot's world."""
    module = sys.modules.get("imitcli.sim.world")  # never imported: no SimWorld exists
    return module is not None and isinstance(world, module.SimWorld)


def evaluation_poses(poses: StartPoses, seed: int, episodes: int) -> list[Pose | None]:
    """The fixed evaluation start poses: their own stream, never used by training, and drawn along the
    whole track (``dagger.start_near_obstacles`` shapes only the training starts)."""
    if isinstance(poses, StartPoseSampler):
        poses = dataclasses.replace(poses, near_obstacles=0.0)
    rng = rng_for(seed, _EVAL)
    return [poses.random_pose(rng) for _ in range(episodes)]


def evaluation_episodes(
    learner: Learner | None, starts: list[Pose | None], settings: DaggerSettings
) -> list[EpisodeSpec]:
    """One episode per evaluation start pose: the pure agent (beta = 0), or the expert if no agent."""
    beta = 1.0 if learner is None else 0.0
    return [
        EpisodeSpec(
            Mixer("blend", beta, rng_for(0, _EVAL)),
            settings.eval_frames,
            start,
            settings.constant_throttle,
            condition=settings.eval_condition(k),
        )
        for k, start in enumerate(starts)
    ]


def drive(
    world: World,
    expert: ExpertLike,
    learner: Learner | None,
    episodes: Sequence[EpisodeSpec],
    pool: WorldPool | None = None,
    end_early: Callable[[], bool] | None = None,
) -> list[Rollout]:
    """Drive ``episodes``: in lock-step on the world processes of ``pool``, or one after another on ``world``."""
    if pool is not None and end_early is None:
        return pool.run(learner, episodes)
    return [
        rollout(
            world,
            expert,
            learner,
            e.mixer,
            e.frames,
            e.start,
            e.constant_throttle,
            e.keep_frames,
            end_early,
            e.condition,
        )
        for e in episodes
    ]


def evaluate(
    world: SimWorld,
    expert: ExpertLike,
    learner: Learner | None,
    starts: list[Pose | None],
    settings: DaggerSettings,
    pool: WorldPool | None = None,
) -> Evaluation:
    """Drive one episode per start pose with the pure agent (beta = 0), or the expert if no agent.

    With ``pool`` (:mod:`imitcli.learn.parallel`) the episodes run in lock-step in world processes:
    the same episodes, faster.
    """
    return Evaluation(drive(world, expert, learner, evaluation_episodes(learner, starts, settings), pool))


ORDERS = ("interleaved", "sequential")


@dataclass
class SceneTask:
    """One scene of a run: its world, start poses, looks (``settings``) and fixed evaluation starts.

    A run of one scene (the paper's) is a run of one task; ``dagger.scenes`` gives several.
    """

    name: str
    world: World
    poses: StartPoses
    settings: DaggerSettings
    starts: list[Pose | None]  # the fixed evaluation start poses (evaluation_poses)
    pool: WorldPool | None = None  # its world processes (at least E + rollouts), or None: one after another


def scene_task(
    world: World, poses: StartPoses, settings: DaggerSettings, seed: int, name: str = "", pool: WorldPool | None = None
) -> SceneTask:
    """The task of a run in one world, its evaluation starts drawn from ``seed``."""
    return SceneTask(name, world, poses, settings, evaluation_poses(poses, seed, settings.eval_episodes), pool)


@dataclass(frozen=True)
class Step:
    """One iteration of a run: the metrics row ``i``, beta's exponent ``k``, the scenes it rolls out in."""

    i: int  # global iteration (the row of metrics.csv, the block and policy number)
    k: int  # the iteration within its stage: beta = beta0 ** (k - 1)
    stage: int  # sequential: the index of the scene trained; interleaved: 0
    scenes: tuple[int, ...]  # indices of the scenes whose training rollouts this iteration drives


def plan(order: str, scenes: int, iterations: int) -> list[Step]:
    """Every iteration of a run of ``scenes`` scenes, N = ``iterations`` (per scene when sequential).

    With one scene both orders are Algorithm 1's N iterations.
    """
    if order == "interleaved":
        return [Step(i, i, 0, tuple(range(scenes))) for i in range(1, iterations + 1)]
    if order == "sequential":
        return [Step(s * iterations + k, k, s, (s,)) for s in range(scenes) for k in range(1, iterations + 1)]
    raise ValueError(f"scene order {order!r}: pick one of {', '.join(ORDERS)}")


def stage_ends(order: str, scenes: int, iterations: int) -> list[int]:
    """The global iterations after which a stage (a scene of a sequential run) is finished."""
    return [s.i for s in plan(order, scenes, iterations) if order == "sequential" and s.k == iterations]


def scene_rows(D: Dataset, scene: int) -> np.ndarray:
    """The hypervectors of D driven in scene ``scene`` (a run of several scenes tags each row)."""
    return np.concatenate([b.hypervectors[b.meta[SCENE_META] == scene] for b in D.blocks])


@dataclass
class IterationResult:
    """What iteration i produced, handed to the caller to log and save."""

    step: Step
    beta: float
    D_i: Rollout  # this iteration's training rollouts, one block (rows tagged by scene when there are several)
    frames_total: int
    train_seconds: float
    evaluations: list[Evaluation]  # one per scene, in the order of the tasks
    drive_fps: float = 0.0  # frames/s of all the driving done in this iteration (rollouts and evaluation)

    @property
    def i(self) -> int:
        """The iteration's number (its row, block and policy)."""
        return self.step.i

    @property
    def evaluation(self) -> Evaluation:
        """Every scene's evaluation episodes together (a run of one scene: its evaluation)."""
        return Evaluation([e for ev in self.evaluations for e in ev.episodes])


def dagger(
    settings: DaggerSettings,
    seed: int,
    tasks: list[SceneTask],
    expert: ExpertLike,
    agent: Trainable,
    D: Dataset,
    first: int = 1,
    on_iteration: Callable[[IterationResult], None] | None = None,
    order: str = "interleaved",
    end_early: Callable[[], bool] | None = None,
) -> Dataset:
    """Run iterations ``first`` .. of :func:`plan` over ``tasks`` and return the aggregated dataset D.

    ``D`` and ``agent`` hold the state after iteration ``first - 1`` (empty and untrained for a new
    run; loaded from the run directory on resume). ``on_iteration`` saves each result before the
    next iteration starts. ``end_early`` (a person's button on the robot) ends an iteration before
    its f frames. A scene with ``eval_episodes == 0`` drives no evaluation episodes.

    Several scenes (``order``): ``interleaved`` drives one training rollout in *every* scene per
    iteration; ``sequential`` (the paper's way) N iterations in scene 1, then N in scene 2, ..., beta
    restarting at 1 on each new scene; one D throughout. After every retraining the pure agent drives
    the evaluation starts of every scene. Every random choice of iteration i comes from a generator
    seeded by (seed, i, stream), with the scene's index appended where there are several scenes, so a
    resumed run repeats an uninterrupted one exactly and a run of one scene is the paper's.

    With a scene's world processes (``task.pool``) its evaluation of pi_i and its training rollouts
    of the next iteration, which drive with pi_i too, run in lock-step: the same results, faster.
    """
    beta_of = beta_schedule(settings.schedule, settings.beta0)
    steps = plan(order, len(tasks), settings.iterations)
    several = len(tasks) > 1

    def training_episodes(step: Step, s: int) -> list[EpisodeSpec]:
        """Step's training rollouts in scene s: f frames from ``settings.rollouts`` start poses (one: the paper's)."""
        task = tasks[s]
        tag = (s,) if several else ()
        starts = rng_for(seed, step.i, _START, *tag)
        out = []
        for j, frames in enumerate(task.settings.rollout_frames()):
            stream = (*tag, *((j,) if j else ()))
            pi_mix = Mixer(settings.mixing, beta_of(step.k), rng_for(seed, step.i, _MIX, *stream), settings.envelope)
            condition = task.settings.training_condition(seed, step.i, *stream)
            start = task.poses.random_pose(starts)
            out.append(EpisodeSpec(pi_mix, frames, start, settings.constant_throttle, settings.keep_frames, condition))
        return out

    def drives_ahead(task: SceneTask) -> bool:
        """Whether a scene's next training rollouts drive beside its evaluation (world processes)."""
        return task.pool is not None and end_early is None and in_simulator(task.world)

    ahead: dict[int, list[Rollout]] = {}  # scene -> this iteration's rollouts, driven beside the last evaluation
    if first > 1 and first <= len(steps):
        # A resumed run drives its first rollouts beside the last evaluation again, as the
        # uninterrupted run did: the same episodes share the same CNN batches, so the same bits.
        for s in steps[first - 1].scenes:
            task = tasks[s]
            E = task.settings.eval_episodes
            if drives_ahead(task) and E:
                episodes = evaluation_episodes(agent, task.starts, task.settings)
                episodes += training_episodes(steps[first - 1], s)
                ahead[s] = drive(task.world, expert, agent, episodes, task.pool)[E:]
    for n in range(first - 1, len(steps)):
        step = steps[n]
        driving, frames = 0.0, 0
        t0 = time.perf_counter()
        rollouts: list[Rollout] = []
        tags: list[np.ndarray] = []  # per rollout: its scene's index on every row
        for s in step.scenes:
            if s in ahead:
                driven = ahead.pop(s)
            else:
                driven = drive(tasks[s].world, expert, agent, training_episodes(step, s), tasks[s].pool, end_early)
                frames += sum(r.n for r in driven)
            rollouts += driven
            tags += [np.full(r.n, s, dtype=np.int16) for r in driven]
        driving += time.perf_counter() - t0
        D_i = join(rollouts, {SCENE_META: np.concatenate(tags)} if several else None)
        D.add(D_i)
        t0 = time.perf_counter()
        X, steer, throttle = D.arrays(getattr(agent, "memory", 0), memory_stride(agent))
        agent.fit(X, steer, throttle, seed=int(rng_for(seed, step.i, _TRAIN).integers(2**31)))
        train_seconds = time.perf_counter() - t0
        following = steps[n + 1] if n + 1 < len(steps) else None
        evaluations = []
        t0 = time.perf_counter()
        for s, task in enumerate(tasks):
            E = task.settings.eval_episodes
            episodes = evaluation_episodes(agent, task.starts, task.settings) if E else []
            if episodes:
                assert in_simulator(task.world), "evaluation episodes need the simulator"
            # The next iteration's rollouts in this scene drive with pi_i too: beside the evaluation.
            if drives_ahead(task) and following is not None and s in following.scenes:
                episodes += training_episodes(following, s)
            driven = drive(task.world, expert, agent, episodes, task.pool) if episodes else []
            frames += sum(r.n for r in driven)
            evaluations.append(Evaluation(driven[:E]))
            if len(driven) > E:
                ahead[s] = driven[E:]
        driving += time.perf_counter() - t0
        if on_iteration is not None:
            fps = frames / driving if driving > 0 else 0.0
            result = IterationResult(step, beta_of(step.k), D_i, len(D), train_seconds, evaluations, fps)
            on_iteration(result)
    return D


def dagger_settings(cfg: Any) -> DaggerSettings:
    """The algorithm's numbers from the validated ``dagger`` config section; a scene's looks
    (``conditions``, ``eval_conditions``) are its task's (:func:`imitcli.learn.parts.scene_tasks`)."""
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
    )
