"""Episodes in world processes: each world renders in its own process while the CNN runs here.

A closed loop cannot render frame j+1 before the agent has acted on frame j, so within one
episode the CNN and the renderer take turns. Episodes that do not depend on each other overlap:
the E evaluation episodes of pi_i, and the training rollout of iteration i+1, which drives with
pi_i too. While this process runs the CNN on episode k's frame, the world processes of the other
episodes have the expert label their state, mix, step and render. pybullet holds the GIL while it
renders, so threads cannot overlap it with the CNN (measured: no gain); processes can.

Each world process owns a :class:`~imitcli.sim.SimWorld` of the same scene, camera, condition and
seed, and the expert, and runs :class:`~imitcli.learn.rollout.Episode` (the code of
:func:`~imitcli.learn.rollout.rollout`) on the actions this process sends, so frames, actions and AEF
equal the sequential rollouts bit for bit (``tests/test_speed_equivalence.py``).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection
from types import TracebackType
from typing import TYPE_CHECKING, Any

import numpy as np

from imitcli.learn.mixed_policy import Mixer
from imitcli.learn.rollout import Episode, ExpertLike, Learner, Rollout, batch_act, merge_hypervectors
from imitcli.memory import memory_stride, with_memory
from imitcli.sim import Pose
from imitcli.stopping import in_child_process, raise_if_lost, signals_deferred

if TYPE_CHECKING:
    from imitcli.sim import SimWorld

START_TIMEOUT_S = 60.0


@dataclass
class EpisodeSpec:
    """One episode to drive: pi_mix, f frames, the start pose (the arguments of ``rollout``)."""

    mixer: Mixer
    frames: int
    start: Pose | None
    constant_throttle: float | None = None
    keep_frames: bool = False
    condition: str | None = None  # the named condition to drive in; None: the world's current one


class WorldProcessError(RuntimeError):
    """A world process failed or died; the message says what it reported."""


def _serve(conn: Connection, inherited: list[Connection], world_args: tuple[Any, ...], expert: ExpertLike) -> None:
    """The world process: build the world, then run episodes on the actions that arrive."""
    in_child_process()  # Ctrl-C and SIGTERM are the parent's to handle; killed when it dies
    for other in inherited:  # a forked child holds the parent's pipe ends too; they would hide EOF
        other.close()
    try:
        from imitcli.sim import SimWorld  # here, not at the top: a robot run imports no pybullet

        world = SimWorld(*world_args)
    except Exception as exc:  # reported to the parent, which raises it
        _reply(conn, ("error", f"{type(exc).__name__}: {exc}"))
        return
    try:
        _episodes(conn, world, expert)
    finally:
        world.close()


def _reply(conn: Connection, message: tuple[str, Any]) -> bool:
    """Send ``message`` to the parent; False when the parent is gone (Ctrl-C or an error there
    closed its end), which ends this process quietly instead of with a BrokenPipeError traceback."""
    try:
        conn.send(message)
    except (BrokenPipeError, ConnectionResetError, EOFError):
        return False
    return True


def _episodes(conn: Connection, world: SimWorld, expert: ExpertLike) -> None:
    """Run episodes on the commands that arrive until the parent stops or goes."""
    if not _reply(conn, ("ok", world.camera.renderer_name)):
        return
    episode: Episode | None = None
    with_agent = False
    while True:
        try:
            command, arg = conn.recv()
        except (EOFError, ConnectionResetError):  # the parent is gone
            break
        try:
            if command == "begin":
                mixer, frames, start, constant_throttle, keep_frames, condition, with_agent, render = arg
                args = (mixer, frames, start, constant_throttle, keep_frames, None, condition)
                episode = Episode(world, expert, *args, render=render)  # the expert's own: no frames but asked
                reply: Any = _drive_to_agent(episode, with_agent)
            elif command == "advance":
                assert episode is not None
                episode.advance(None, arg)
                reply = _drive_to_agent(episode, with_agent)
            elif command == "pending":
                assert episode is not None
                reply = episode.pending()
            elif command == "result":
                assert episode is not None
                if arg is not None:
                    episode.fill(arg)
                reply = episode.result()
            else:
                break
        except Exception as exc:
            if not _reply(conn, ("error", f"{type(exc).__name__}: {exc}")):
                break
            continue
        if not _reply(conn, ("ok", reply)):
            break


def _drive_to_agent(episode: Episode, with_agent: bool | str) -> np.ndarray | None:
    """Drive the frames that need no agent action; the next frame that does, or None when the episode ends.

    Without an agent (the expert's own episodes) that is the whole episode; with one, the frames
    the expert alone drives are deferred (their agent actions come in a batch at the end), but
    with ``"every"`` (heads with memory) every frame goes to the agent as it comes.
    """
    while not episode.done:
        if not with_agent:
            episode.advance(None, (0.0, 0.0))
        elif with_agent == "every" or episode.needs_agent():
            return episode.frame
        else:
            episode.advance_deferred()
    return None


class WorldPool:
    """``n`` world processes, each with a copy of ``world`` (scene, camera, condition, seed) and ``expert``.

    Use as a context manager, or call :meth:`close`. On Linux the processes are forked: they
    never touch torch (whose threads make a fork unsafe only for a child that uses them), start
    in milliseconds and import nothing. Elsewhere, and when ``world`` renders with EGL (whose
    context a forked child cannot use nor make anew), they are spawned, in about a second.
    """

    def __init__(self, world: SimWorld, expert: ExpertLike, n: int) -> None:
        # A child forked from a process with an EGL context hangs loading EGL: spawn with camera.renderer=egl.
        fork = sys.platform.startswith("linux") and world.cfg.renderer != "egl"
        ctx: Any = mp.get_context("fork" if fork else "spawn")
        self.renderers: list[str] = []  # each world process's renderer (``egl`` or ``tiny``), as it reported
        args = (world.scene, world.cfg, world.condition_name, world.seed)
        self._conns: list[Connection] = []
        self._procs: list[Any] = []
        try:
            with signals_deferred():
                for _ in range(n):
                    parent, child = ctx.Pipe()
                    inherited = [*self._conns, parent] if fork else []
                    proc = ctx.Process(
                        target=_serve, args=(child, inherited, args, expert), daemon=True, name="imitcli-world"
                    )
                    self._conns.append(parent)
                    proc.start()
                    child.close()
                    self._procs.append(proc)
            for conn in self._conns:
                if not conn.poll(START_TIMEOUT_S):
                    raise WorldProcessError(f"a world process did not start within {START_TIMEOUT_S:.0f} s")
                self.renderers.append(self._reply(conn))
        except BaseException:
            self.close()
            raise

    def __len__(self) -> int:
        return len(self._conns)

    def __enter__(self) -> WorldPool:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        """End the world processes."""
        for conn in self._conns:
            with contextlib.suppress(BrokenPipeError, OSError):
                conn.send(("close", None))
            conn.close()
        for proc in self._procs:
            proc.join(timeout=5)
            if proc.is_alive():
                proc.kill()
        self._conns, self._procs = [], []

    @staticmethod
    def _reply(conn: Connection) -> Any:
        try:
            status, value = conn.recv()
        except EOFError:
            raise WorldProcessError("a world process died; see the messages above") from None
        if status == "error":
            raise WorldProcessError(f"a world process failed: {value}")
        return value

    def run(self, learner: Learner | None, episodes: Sequence[EpisodeSpec], render: bool = False) -> list[Rollout]:
        """Drive ``episodes`` (at most one per process) in lock-step; their rollouts, in order.

        Each tick gathers the current frame of every episode that needs the agent and runs ONE CNN
        call on them. The batch holds those frames only (padding the tail of a longer episode to
        the pool's width cost 100 CNN rows of 4 per training rollout), so an episode's last bits
        may depend on which episodes share its ticks: the callers drive the same episodes together
        on a resume as the first time (:func:`imitcli.learn.dagger.dagger`). ``learner`` None
        drives expert-only episodes (no CNN), each world process on its own, rendering no frames
        unless ``render`` (the render's own limit, which ``benchmarks/rollout_speed.py`` measures).
        """
        if len(episodes) > len(self._conns):
            raise ValueError(f"{len(episodes)} episodes need {len(episodes)} world processes, the pool has {len(self)}")
        conns = self._conns[: len(episodes)]
        # With memory every frame's hypervector is needed as it comes: the world processes defer none.
        memory = getattr(learner, "memory", 0) if learner is not None else 0
        agent = "every" if memory else learner is not None
        for conn, ep in zip(conns, episodes, strict=True):
            drawn = bool(agent) or render
            spec = (ep.mixer, ep.frames, ep.start, ep.constant_throttle, ep.keep_frames, ep.condition, agent, drawn)
            conn.send(("begin", spec))
        frames: list[np.ndarray | None] = [self._reply(conn) for conn in conns]
        hyper: list[list[np.ndarray]] = [[] for _ in episodes]
        active = [k for k, frame in enumerate(frames) if frame is not None]
        while active:
            raise_if_lost()  # a Ctrl-C whose KeyboardInterrupt Python swallowed (imitcli.stopping)
            assert learner is not None
            batch = np.stack([frames[k] for k in active])  # type: ignore[misc]
            H, actions = _act_rows(learner, batch, [hyper[k] for k in active])
            for row, k in enumerate(active):
                hyper[k].append(H[row])
                conns[k].send(("advance", (float(actions[row, 0]), float(actions[row, 1]))))
            for k in active:
                frames[k] = self._reply(conns[k])  # the next frame that needs the agent, rendered meanwhile
            active = [k for k in active if frames[k] is not None]
        return [self._result(conn, learner, hs) for conn, hs in zip(conns, hyper, strict=True)]

    def _result(self, conn: Connection, learner: Learner | None, driven: list[np.ndarray]) -> Rollout:
        """One episode's rollout; the agent's actions of its expert-driven frames computed here, in batches."""
        if learner is None:
            conn.send(("result", None))
            result: Rollout = self._reply(conn)
            return result
        conn.send(("pending", None))
        deferred, frames = self._reply(conn)
        H, actions = batch_act(learner, frames)
        conn.send(("result", actions))
        result = self._reply(conn)
        result.hypervectors = merge_hypervectors(result.n, deferred, driven, H)
        return result


def _act_rows(learner: Learner, batch: np.ndarray, histories: list[list[np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Hypervectors and actions of a tick's frames in one CNN call (one at a time for a learner without
    batches); ``histories``: each row's episode's hypervectors so far, for the heads' memory."""
    batched = hasattr(learner, "hypervectors") and hasattr(learner, "act_hypervectors")
    if batched:
        H = np.asarray(learner.hypervectors(batch), np.float32)  # type: ignore[attr-defined]
    else:
        H = np.stack([learner.hypervector(frame) for frame in batch]).astype(np.float32)
    m, stride = getattr(learner, "memory", 0), memory_stride(learner)
    X = H
    if m:
        X = np.stack([with_memory(h, past, m, stride) for past, h in zip(histories, H, strict=True)])
    if batched:
        steer, throttle = learner.act_hypervectors(X)  # type: ignore[attr-defined]
        return H, np.stack([np.asarray(steer, np.float64), np.asarray(throttle, np.float64)], axis=1)
    return H, np.array([learner.act_hypervector(x) for x in X], np.float64)
