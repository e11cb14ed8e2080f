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
from imitcli.learn.rollout import ExpertLike, Learner, Rollout, World, episodes_of, join, rollout
from imitcli.memory import stacked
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

    def training_condition(self, seed: int, i: int, j: int = 0) -> str | None:
        """The condition of iteration i's training rollout j: drawn from ``conditions`` on its own stream."""
        if not self.conditions:
            return None
        if len(self.conditions) == 1:
            return self.conditions[0]
        return str(rng_for(seed, i, _CONDITION, *([j] if j else [])).choice(self.conditions))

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

    def arrays(self, memory: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(X, steer, throttle) of all of D, ready for training; with ``memory`` each row of X holds its
        frame's hypervector and the ``memory`` before it in the same episode (:mod:`imitcli.memory`)."""
        X = np.concatenate([stacked(b.hypervectors[e], memory) for b in self.blocks for e in episodes_of(b)])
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


@dataclass
class IterationResult:
    """What iteration i produced, handed to the caller to log and save."""

    i: int
    beta: float
    D_i: Rollout
    frames_total: int
    train_seconds: float
    evaluation: Evaluation
    drive_fps: float = 0.0  # frames/s of all the driving done in this iteration (rollouts and evaluation)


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


def dagger(
    settings: DaggerSettings,
    seed: int,
    world: World,
    poses: StartPoses,
    expert: ExpertLike,
    agent: Trainable,
    D: Dataset,
    first: int = 1,
    on_iteration: Callable[[IterationResult], None] | None = None,
    end_early: Callable[[], bool] | None = None,
    pool: WorldPool | None = None,
) -> Dataset:
    """Run iterations ``first`` .. N of Algorithm 1 and return the aggregated dataset D.

    ``D`` and ``agent`` hold the state after iteration ``first - 1`` (empty and untrained for a new
    run; loaded from the run directory on resume). ``on_iteration`` saves each result before the
    next iteration starts. ``end_early`` (a person's button on the robot) ends an iteration before
    its f frames. With ``settings.eval_episodes == 0`` no evaluation episodes are driven. With
    ``pool`` (at least E + 1 world processes) the evaluation of pi_i and the training rollout of
    iteration i + 1 run in lock-step; the results are the same as without.
    """
    beta_of = beta_schedule(settings.schedule, settings.beta0)
    eval_starts = evaluation_poses(poses, seed, settings.eval_episodes)
    ahead = pool is not None and end_early is None and in_simulator(world)

    def training_episodes(i: int) -> list[EpisodeSpec]:
        """Iteration i's training rollouts: f frames from ``settings.rollouts`` start poses (one: the paper's)."""
        starts = rng_for(seed, i, _START)
        out = []
        for j, frames in enumerate(settings.rollout_frames()):
            mixing = rng_for(seed, i, _MIX, *([j] if j else []))
            pi_mix = Mixer(settings.mixing, beta_of(i), mixing, settings.envelope)
            condition = settings.training_condition(seed, i, j)
            spec = EpisodeSpec(
                pi_mix, frames, poses.random_pose(starts), settings.constant_throttle, settings.keep_frames, condition
            )
            out.append(spec)
        return out

    E = settings.eval_episodes
    D_next: Rollout | None = None  # D_i, driven beside the evaluation of pi_(i-1)
    if ahead and first > 1 and E:
        # A resumed run drives D_first beside the evaluation of pi_(first-1) again, as the
        # uninterrupted run did: the same episodes share the same CNN batches, so the same bits.
        replay = evaluation_episodes(agent, eval_starts, settings) + training_episodes(first)
        D_next = join(drive(world, expert, agent, replay, pool)[E:])
    for i in range(first, settings.iterations + 1):
        beta = beta_of(i)
        driving = 0.0
        t0 = time.perf_counter()
        D_i = D_next if D_next is not None else join(drive(world, expert, agent, training_episodes(i), pool, end_early))
        driving += time.perf_counter() - t0
        frames = 0 if D_next is not None else D_i.n
        D.add(D_i)
        t0 = time.perf_counter()
        agent.fit(*D.arrays(getattr(agent, "memory", 0)), seed=int(rng_for(seed, i, _TRAIN).integers(2**31)))
        train_seconds = time.perf_counter() - t0
        episodes = evaluation_episodes(agent, eval_starts, settings) if settings.eval_episodes else []
        if episodes:
            assert in_simulator(world), "evaluation episodes need the simulator"
        # D_(i+1) depends only on pi_i, like the evaluation: with world processes it runs beside it.
        if ahead and i < settings.iterations:
            episodes += training_episodes(i + 1)
        t0 = time.perf_counter()
        driven = drive(world, expert, agent, episodes, pool) if episodes else []
        driving += time.perf_counter() - t0
        frames += sum(r.n for r in driven)
        evaluation = Evaluation(driven[:E])
        D_next = join(driven[E:]) if len(driven) > E else None
        if on_iteration is not None:
            fps = frames / driving if driving > 0 else 0.0
            on_iteration(IterationResult(i, beta, D_i, len(D), train_seconds, evaluation, fps))
    return D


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
