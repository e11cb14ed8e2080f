"""`imitcli drive`: one episode in a scene, with the autopilot or another actor, written to a run folder.

Outputs in the run directory: ``drive.avi`` / ``drive.mp4`` (camera frames), ``frames.csv`` (one
row per frame: the pose and x1 x2 x3 of the state it shows, the executed and expert action),
``trajectory.png`` (top-down plot), and ``summary.json`` (the AEF and its components). The expert's
action is computed and logged for every frame, whoever drives, so the same file serves Eq. 1 and Eq. 2.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from imitcli.config import DriveApp
from imitcli.deploy.policy_file import is_onnx
from imitcli.errors import UserError
from imitcli.sim.aef import EpisodeAEF
from imitcli.sim.autopilot import Autopilot
from imitcli.sim.scene_file import load_scene
from imitcli.sim.topdown import plot_trajectories
from imitcli.sim.track import track_progress
from imitcli.sim.world import SimWorld
from imitcli.storage import atomic_path, write_text
from imitcli.threads import choose_threads

Actor = Callable[[np.ndarray, SimWorld], tuple[float, float]]
CSV_COLUMNS = (
    "frame", "t", "x", "y", "yaw", "steer", "throttle", "expert_steer", "expert_throttle", "x1", "x2", "x3",
)  # fmt: skip
_FOURCC = {"avi": "MJPG", "mp4": "mp4v"}


def policy_actor(path: str, threads: int = 0, runtime: str = "torch", device: str = "cpu") -> Actor:
    """An actor that drives a saved policy file (a torch ``Agent``, or an exported ``.onnx``) on ``threads``;
    ``runtime="onnx"``: an Agent's perception in onnxruntime; its CNN on ``device`` (a resolved one)."""
    from imitcli.deploy.policy_file import load_policy

    if not is_onnx(path) and importlib.util.find_spec("imitcli.learn.policy") is None:
        raise UserError(
            "drive.policy: driving a saved policy needs the policy module (imitcli.learn.policy); "
            "drive the autopilot with drive.policy=null"
        )
    try:
        agent = load_policy(path, threads, runtime, device)
    except UserError as exc:
        raise UserError(f"drive.policy: {exc}") from None

    def act(frame: np.ndarray, world: SimWorld) -> tuple[float, float]:
        return agent.act(frame)

    return act


@contextmanager
def video_writer(path: Path, fps: float, size: tuple[int, int], enabled: bool) -> Iterator[Any]:
    """An OpenCV writer for RGB frames (None when disabled); raises UserError if it cannot open."""
    if not enabled:
        yield None
        return
    fourcc = cv2.VideoWriter.fourcc(*_FOURCC[path.suffix.lstrip(".")])
    with atomic_path(path, suffix=path.suffix) as tmp:  # OpenCV picks the container by the suffix
        writer = cv2.VideoWriter(str(tmp), fourcc, fps, size)
        if not writer.isOpened():
            raise UserError(f"drive.video_format: OpenCV cannot write {path}; try drive.video_format=avi")
        try:
            yield writer
        finally:
            writer.release()


def drive_episode(
    world: SimWorld,
    expert: Autopilot,
    frames: int,
    out: Path,
    actor: Actor | None = None,
    video_format: str = "avi",
    video: bool = True,
) -> EpisodeAEF:
    """Drive ``frames`` control steps from the world's current state and write video and CSV to ``out``.

    The actor (default: the expert) sees the frame of the current state and picks the command.
    Each CSV row is one frame as imitcli's rollouts record it: the state the frame shows (time,
    pose, x1 x2 x3), the command taken on it and the expert's label, so frame k's row matches
    row k of a rollout and step k's ``info`` in :class:`imitcli.sim.env.ImitEnv`.
    """
    acc = EpisodeAEF()
    frame = world.render()
    size = (world.cfg.width, world.cfg.height)
    with (
        video_writer(out / f"drive.{video_format}", world.cfg.rate_hz, size, video) as writer,
        atomic_path(out / "frames.csv") as csv_tmp,
        csv_tmp.open("w", newline="") as fh,
    ):
        rows = csv.writer(fh)
        rows.writerow(CSV_COLUMNS)
        for i in range(frames):
            expert_steer, expert_throttle = expert.act(world)
            steer, throttle = (expert_steer, expert_throttle) if actor is None else actor(frame, world)
            steer, expert_steer = steer + 0.0, expert_steer + 0.0  # no "-0.00000" in the CSV
            if writer is not None:
                writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
            err, pose = world.errors(), world.pose
            acc.add(err, steer, expert_steer)
            rows.writerow(
                [i, f"{world.t:.3f}", f"{pose.x:.5f}", f"{pose.y:.5f}", f"{pose.yaw:.5f}", f"{steer:.5f}",
                 f"{throttle:.5f}", f"{expert_steer:.5f}", f"{expert_throttle:.5f}", f"{err.collision:g}",
                 f"{err.other_lane:.5f}", f"{err.offroad:.5f}"]
            )  # fmt: skip
            frame_next = world.step(steer, throttle, render=video or actor is not None)
            if frame_next is not None:
                frame = frame_next
    return acc


def run_drive(cfg: DriveApp, out: Path, actor: Actor | None = None) -> EpisodeAEF:
    """`imitcli drive`: drive the configured scene and write the video, CSV, plot and summary to ``out``."""
    scene = load_scene(cfg.scene.name)
    scene.condition(cfg.scene.condition)  # an unknown condition fails before anything is built
    threads = None
    device = "cpu"
    if actor is None and cfg.drive.policy:
        from imitcli.device import use_device

        device = use_device(cfg.device)
        threads = choose_threads(cfg.threads)
        actor = policy_actor(cfg.drive.policy, threads, cfg.drive.runtime, device)
    out.mkdir(parents=True, exist_ok=True)
    world = SimWorld(scene, cfg.camera, condition=cfg.scene.condition, seed=cfg.seed)
    try:
        start = world.start_pose(cfg.scene.start)
        world.reset(pose=start)
        t0 = time.perf_counter()
        acc = drive_episode(
            world, Autopilot(cfg.expert), cfg.drive.frames, out, actor, cfg.drive.video_format, cfg.drive.video
        )
        seconds = time.perf_counter() - t0
        xy = np.loadtxt(out / "frames.csv", delimiter=",", skiprows=1, usecols=(2, 3), ndmin=2)
        xy = np.vstack([xy, [world.pose.x, world.pose.y]])  # the frames' states and where the last step ended
        extra: dict[str, Any] = {"progress": track_progress(world.track, xy)}
        extra["frames_per_s"] = round(acc.frames / seconds, 1) if seconds > 0 else 0.0
        if threads is not None:
            extra["threads"] = threads
            extra["perception_runtime"] = "onnx" if is_onnx(str(cfg.drive.policy)) else cfg.drive.runtime
            extra["device"] = device
        if actor is not None:
            # The expert from the same start (no frames needed): the floor and the distance to compare with.
            world.reset(pose=start)
            expert_aef, expert_xy = expert_episode(world, Autopilot(cfg.expert), cfg.drive.frames)
            extra["expert_aef"] = expert_aef
            extra["expert_progress"] = track_progress(world.track, expert_xy)
            extra["progress_ratio"] = (
                extra["progress"] / extra["expert_progress"] if extra["expert_progress"] > 0 else float("nan")
            )
    finally:
        world.close()
    who = "autopilot" if actor is None else "policy"
    plot_trajectories(scene, [(who, xy)], out / "trajectory.png", f"{scene.name} / {cfg.scene.condition}: {who}")
    summary = {"scene": scene.name, "condition": cfg.scene.condition, "frames": acc.frames, **acc.as_dict(), **extra}
    write_text(out / "summary.json", json.dumps(summary, indent=2))
    print_summary(summary, out)
    return acc


def expert_episode(world: SimWorld, expert: Autopilot, frames: int) -> tuple[float, np.ndarray]:
    """The autopilot from the world's current state, without rendering: (Eq. 1 AEF, path with the start).

    Each frame's errors are those of the state it shows (before its step), as in the rollouts."""
    acc = EpisodeAEF()
    path = [(world.pose.x, world.pose.y)]
    for _ in range(frames):
        steer, throttle = expert.act(world)
        acc.add(world.errors(), steer, steer)
        world.step(steer, throttle, render=False)
        path.append((world.pose.x, world.pose.y))
    return float(acc.as_dict()["aef"]), np.asarray(path)


def print_summary(summary: dict[str, Any], out: Path) -> None:
    """Print the AEF and its components as a small table."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"AEF over {summary['frames']} frames: {summary['scene']} / {summary['condition']}")
    for col in ("AEF (Eq. 1)", "x1 collision", "x2 other lane", "x3 off road", "steer AEF (Eq. 2)"):
        table.add_column(col, justify="right")
    keys = ("aef", "aef_collision", "aef_other_lane", "aef_offroad", "aef_steer")
    table.add_row(*(f"{summary[k]:.4f}" for k in keys))
    console = Console(width=110)
    console.print(table)
    if "expert_progress" in summary:
        console.print(
            f"progress {summary['progress']:.2f} m along the centreline, {summary['progress_ratio']:.2f}x the "
            f"autopilot's {summary['expert_progress']:.2f} m from the same start (its AEF {summary['expert_aef']:.4f})"
        )
    elif "progress" in summary:
        console.print(f"progress {summary['progress']:.2f} m along the centreline")
    if "frames_per_s" in summary:
        on = f" on {summary['threads']} CNN thread(s)" if "threads" in summary else ""
        console.print(f"drove {summary['frames_per_s']:.1f} frames/s{on}")
    console.print(f"outputs in {out}")
