"""Scene images with ground-truth scene-state targets for transfer learning.

Per condition, the images are spread over the scenes; each sample starts at a perturbed pose along
the track (lane, off-lane and obstacle states alike) and follows the autopilot for a few steps, so
the images also hold the recovery states an agent visits. The targets are the simulator's scene
quantities (``SimWorld.TARGET_NAMES``), never the expert's actions: the imitation stays honest and
one perception module serves every task.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import multiprocessing.util
import os
import shutil
import sys
import tempfile
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from imitcli.config import CameraConfig, ExpertConfig, PerceptionConfig
from imitcli.errors import ConfigError
from imitcli.perception.augment import sensor_jitter
from imitcli.perception.rowfile import RowFile
from imitcli.progress import enabled, polled, task
from imitcli.stopping import in_child_process, killed_on_error, map_interruptible


@dataclass
class SceneImages:
    """Frames, their scene-state targets and the condition each was rendered under."""

    frames: RowFile | np.ndarray  # (N, H, W, 3) uint8, on disk as rendered (indexed like an array)
    targets: np.ndarray  # (N, K) float32
    condition: np.ndarray  # (N,) int, index into ``conditions``
    conditions: list[str]
    target_names: tuple[str, ...]
    drive: np.ndarray  # (N,) int, the perturbed start an image's short drive began from
    look: np.ndarray | None = None  # (N,) str, what was rendered: a condition name, or "random"
    mirrored: np.ndarray | None = None  # (N, K) float32, targets of each frame flipped left-right (perception.mirror)

    def subset(self, mask: np.ndarray) -> SceneImages:
        """The images where ``mask`` holds."""
        return SceneImages(
            self.frames[mask],
            self.targets[mask],
            self.condition[mask],
            self.conditions,
            self.target_names,
            self.drive[mask],
            None if self.look is None else self.look[mask],
            None if self.mirrored is None else self.mirrored[mask],
        )


@dataclass(frozen=True)
class _Job:
    """What rendering any one condition's images needs (sent to the render processes)."""

    cfg: PerceptionConfig
    camera: CameraConfig
    expert: ExpertConfig
    conditions: tuple[str, ...]
    per_condition: int
    seed: int


FLUSH_ROWS = 256  # frames a render process holds before it writes them out
_WORLDS: list[tuple[_Job, list[Any]]] = []  # a process's worlds, built for its first condition of a job
_RENDERED: Any = None  # a shared count of rendered images while a progress bar watches it (fork inherits it)


def _worlds(job: _Job) -> list[Any]:
    from imitcli.sim import SimWorld
    from imitcli.sim.procedural import random_scenes

    if not _WORLDS or _WORLDS[0][0] != job:
        _close_worlds()
        scenes: list[Any] = [
            *job.cfg.scenes,
            *random_scenes(job.cfg.random_scenes, job.seed, job.cfg.scenes[0], job.cfg.right_loops),
        ]
        _WORLDS.append(
            (job, [SimWorld(scene, job.camera, condition=job.conditions[0], seed=job.seed) for scene in scenes])
        )
    return _WORLDS[0][1]


def _close_worlds() -> None:
    for _, worlds in _WORLDS:
        for w in worlds:
            w.close()
    _WORLDS.clear()


def _render_condition(
    job: _Job, index: int, out: RowFile | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str], np.ndarray | None]:
    """(frames, targets, drive numbers, looks, mirrored targets or None without
    ``perception.mirror``) of condition ``index``; its own seeded streams, so a
    condition's images do not depend on which process renders it or in what order.

    With ``out``, the frames go into its rows of this condition as they are rendered (in blocks),
    and the returned frames are an empty array: no process holds a condition's frames.
    """
    from imitcli.sim import Autopilot
    from imitcli.sim.looks import random_look

    cfg, condition = job.cfg, job.conditions[index]
    rng = np.random.default_rng([job.seed, 2, index])
    look_rng = np.random.default_rng([job.seed, 1, index])
    autopilot = Autopilot(job.expert)
    worlds = _worlds(job)
    for w in worlds:
        w.set_condition(condition)
    randomised = index < len(job.conditions) - cfg.holdout_conditions
    # Images of one pose: its autopilot steps, or (training conditions) its other looks.
    group = (cfg.drive_steps + 1) * (cfg.looks_per_pose if randomised else 1)
    frames: list[np.ndarray] = []
    targets, drives, looks, mirrored = [], [], [], []
    written = index * job.per_condition  # the next row of ``out``

    def flush() -> None:
        nonlocal written
        if out is not None and frames:
            out.write(written, np.stack(frames))
            written += len(frames)
            frames.clear()

    for j in range(job.per_condition):
        # Round-robin over scenes and a fresh perturbed pose every ``group`` images.
        world = worlds[(j // group) % len(worlds)]
        relook = randomised and cfg.looks_per_pose > 1 and j % group != 0
        if randomised and cfg.random_looks > 0 and (j % group == 0 or relook):
            if look_rng.random() < cfg.random_looks:
                world.set_look(random_look(look_rng))
            else:
                world.set_condition(condition)
        if relook:
            frame = world.render()
        elif j % group == 0:
            pose = world.random_pose(
                rng, lateral_sigma=cfg.lateral_sigma, heading_sigma=cfg.heading_sigma, left_lane=cfg.left_lane_poses
            )
            frame = world.reset(pose=pose)
        else:
            steer, throttle = autopilot.act(world)
            # At least some motion, so a braking autopilot does not repeat the same frame.
            stepped = world.step(steer, max(throttle, 0.3))
            frame = stepped if stepped is not None else world.render()
        if randomised and cfg.sensor_jitter:
            frame = sensor_jitter(frame, look_rng)
        frames.append(frame)
        if len(frames) >= FLUSH_ROWS:
            flush()
        if _RENDERED is not None:
            with _RENDERED.get_lock():
                _RENDERED.value += 1
        targets.append(world.scene_targets())
        if cfg.mirror > 0:
            mirrored.append(world.scene_targets(mirrored=True))
        drives.append(index * job.per_condition + j // group)
        looks.append(world.condition_name)
    flush()
    return (
        np.stack(frames) if frames else np.empty((0,), np.uint8),
        np.stack(targets).astype(np.float32),
        np.asarray(drives, dtype=np.int64),
        looks,
        np.stack(mirrored).astype(np.float32) if mirrored else None,
    )


def render_processes(cfg: PerceptionConfig, conditions: int) -> int:
    """How many processes render: ``perception.render_processes``, 0 = one per core, at most one per condition."""
    wanted = cfg.render_processes or (os.cpu_count() or 1)
    return max(1, min(wanted, conditions))


def generate_scene_images(
    cfg: PerceptionConfig,
    camera: CameraConfig,
    expert: ExpertConfig,
    conditions: list[str],
    per_condition: int,
    seed: int,
    label: str = "rendering scene images",
    folder: Path | None = None,
) -> SceneImages:
    """Render ``per_condition`` images under each condition, spread evenly over ``cfg.scenes`` and
    ``cfg.random_scenes`` random layouts (:mod:`imitcli.sim.procedural`, with the first scene's
    named conditions).

    In the training conditions (all but the last ``cfg.holdout_conditions``), a fraction
    ``cfg.random_looks`` of the poses is rendered in a random look instead of the named condition
    (:func:`imitcli.sim.looks.random_look`), each pose in ``cfg.looks_per_pose`` looks, and with
    ``cfg.sensor_jitter`` every training image gets a random camera response
    (:func:`imitcli.perception.augment.sensor_jitter`). The held-out conditions are always rendered
    as they are. The conditions are rendered in ``render_processes`` forked processes (they never
    touch torch); every condition has its own seeded streams, so the images are the same for any
    number of processes. The processes write the frames straight into a file on disk
    (:class:`~imitcli.perception.rowfile.RowFile`), read back per batch.

    Args:
        cfg: scenes, pose perturbation, autopilot steps, look and sensor randomisation.
        camera: the robot camera (the frames are at its resolution).
        expert: the autopilot that drives after each perturbed pose.
        conditions: condition names, all present in every scene.
        per_condition: images per condition.
        seed: seeds the poses; the same arguments give the same images.
        label: what the progress bar (on a terminal) calls this rendering.
        folder: where the frames' file goes (the caller removes it); None: a temporary folder,
            removed with the returned images.

    Raises:
        NoRoom: the disk has not the room for the frames (checked before anything is rendered).
    """
    from imitcli.sim import SimWorld

    if cfg.looks_per_pose > 1 and (cfg.drive_steps or per_condition % cfg.looks_per_pose):
        raise ConfigError(
            f"config error: perception.looks_per_pose={cfg.looks_per_pose} needs perception.drive_steps=0 and "
            f"images per condition ({per_condition}) divisible by it"
        )
    job = _Job(cfg, camera, expert, tuple(conditions), per_condition, seed)
    processes = render_processes(cfg, len(conditions))
    own = folder is None
    where = Path(tempfile.mkdtemp(prefix="imitcli-frames-")) if folder is None else Path(folder)
    try:
        frames = RowFile(
            where / f"frames-{seed}-{len(conditions)}x{per_condition}.u8",
            (per_condition * len(conditions), camera.height, camera.width, 3),
            np.uint8,
        )
        with _watch_rendering(f"{label} ({processes} processes)", per_condition * len(conditions)):
            parts = _render_all(job, processes, frames)
    except BaseException:
        if own:
            shutil.rmtree(where, ignore_errors=True)
        raise
    images = SceneImages(
        frames,
        np.concatenate([p[0] for p in parts]),
        np.concatenate([np.full(per_condition, i, np.int64) for i in range(len(parts))]),
        list(conditions),
        tuple(SimWorld.TARGET_NAMES),
        np.concatenate([p[1] for p in parts]),
        np.asarray([look for p in parts for look in p[2]], dtype=str),
        None if any(p[3] is None for p in parts) else np.concatenate([p[3] for p in parts]),
    )
    if own:
        frames.remove_with(images, where)
    return images


def _render_all(
    job: _Job, processes: int, out: RowFile
) -> list[tuple[np.ndarray, np.ndarray, list[str], np.ndarray | None]]:
    """Every condition of ``job``, in order, here or in ``processes`` forked processes (here when this
    process holds an EGL context, which a fork cannot use), its frames written into ``out``:
    (targets, drives, looks, mirrored targets) per condition."""
    from imitcli.sim.camera import holds_egl

    n = len(job.conditions)
    parts: list[tuple[np.ndarray, np.ndarray, list[str], np.ndarray | None]] = []
    with contextlib.ExitStack() as stack:
        if processes == 1 or holds_egl():  # a fork of a process with an EGL context hangs: render here
            stack.callback(_close_worlds)
            rendered: Iterator[Any] = (_render_condition(job, i, out) for i in range(n))
        else:
            pool = ProcessPoolExecutor(processes, mp_context=mp.get_context("fork"), initializer=_in_render_process)
            stack.enter_context(killed_on_error(pool))  # Ctrl-C, SIGTERM: no waiting for the renders
            rendered = map_interruptible(pool, _render_condition, [job] * n, range(n), [out] * n)
        for _, targets, drives, looks, mirrored in rendered:
            parts.append((targets, drives, looks, mirrored))
    return parts


@contextmanager
def _watch_rendering(label: str, total: int) -> Iterator[None]:
    """On a terminal, a bar of the images rendered so far: the render processes (forked after the
    shared count is made, so they inherit it) count each image, and a thread here reads the count."""
    global _RENDERED
    if not enabled():
        yield
        return
    _RENDERED = count = mp.get_context("fork").Value("q", 0)
    with task(label, total, "images") as bar:
        try:
            with polled(lambda: bar.update(completed=count.value), 0.2):
                yield
        finally:
            _RENDERED = None


def _in_render_process() -> None:
    """A render process: Ctrl-C is the parent's to handle; the worlds close with the process; it writes
    to the real streams, not to the parent's progress display (whose lock a fork may have copied held)."""
    in_child_process()  # Ctrl-C and SIGTERM are the parent's to handle; killed when it dies
    sys.stdout, sys.stderr = sys.__stdout__, sys.__stderr__
    # A forked process ends in os._exit, which skips atexit: multiprocessing's own exit hooks run
    # (with atexit, every render process left its worlds' temporary folders behind).
    multiprocessing.util.Finalize(None, _close_worlds, exitpriority=0)
