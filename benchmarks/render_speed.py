"""Rendering speed of the simulator camera: the tiled scene geometry beside the old one, in one run.

Usage: python -m benchmarks.render_speed [--size 128] [--frames 300] [--scene overtake]
       [--renderer tiny] [--looks 6] [--image side_by_side.png]

Both geometries (imitcli.sim.ground.GEOMETRIES: "tiles", the default, and "quad", the single-quad scene
of before) render the same autopilot drive, in alternating rounds so that a busy machine
slows both alike; the best round of each is reported, in ms per frame (wall and CPU time), with
the ratio. Then the two are compared pixel by pixel on the same poses under every condition of
the scene and ``--looks`` random looks: the max and mean absolute difference (0-255) and the
share of pixels that differ by more than 8. ``--image`` writes old | new | 8 x |difference| for
a few poses. A full control step (autopilot + kinematics + AEF + render) is timed at the end.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

from imitcli.config import CameraConfig
from imitcli.sim import Autopilot, SimWorld
from imitcli.sim.looks import random_look
from imitcli.sim.robot import Pose

ROUNDS = 5


def drive_poses(world: SimWorld, frames: int) -> list[Pose]:
    """The poses of an autopilot drive from the scene's start, one per control step."""
    expert = Autopilot()
    world.reset()
    poses = []
    for _ in range(frames):
        world.step(*expert.act(world), render=False)
        poses.append(world.pose)
    return poses


def time_renders(worlds: dict[str, SimWorld], poses: list[Pose]) -> dict[str, tuple[float, float]]:
    """Best-round (wall ms, CPU ms) per frame of each world over ``poses``, rounds alternating."""
    best = {name: (float("inf"), float("inf")) for name in worlds}
    for _ in range(ROUNDS):
        for name, world in worlds.items():
            t0, c0 = time.perf_counter(), time.process_time()
            for pose in poses:
                world.reset(pose)  # places the robot there (its own body must not be in view) and renders
            wall = (time.perf_counter() - t0) * 1e3 / len(poses)
            cpu = (time.process_time() - c0) * 1e3 / len(poses)
            best[name] = (min(best[name][0], wall), min(best[name][1], cpu))
    return best


def compare(old: SimWorld, new: SimWorld, poses: list[Pose], looks: int) -> list[tuple[str, int, float, float]]:
    """(condition, max, mean, share > 8) of |old - new| over ``poses`` for each condition and look."""
    rows = []
    names = list(old.scene.conditions) + [f"look {i}" for i in range(looks)]
    for name in names:
        for world in (old, new):
            if name.startswith("look "):
                world.set_look(random_look(np.random.default_rng(int(name.split()[1]))))
            else:
                world.set_condition(name)
        d = np.stack([np.abs(_frame(old, q) - _frame(new, q)) for q in poses])
        rows.append((name, int(d.max()), float(d.mean()), float((d.max(axis=3) > 8).mean())))
    return rows


def _frame(world: SimWorld, pose: Pose) -> np.ndarray:
    return world.reset(pose).astype(np.int16)


def side_by_side(old: SimWorld, new: SimWorld, poses: list[Pose], path: Path) -> None:
    """Write old | new | 8 x |difference| for each pose, scaled 2x, one row per pose."""
    rows = []
    for pose in poses:
        a, b = _frame(old, pose), _frame(new, pose)
        diff = np.clip(8 * np.abs(a - b), 0, 255)
        rows.append(np.hstack([a, b, diff]).astype(np.uint8))
    image = np.vstack(rows)
    image = cv2.resize(image, None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST)
    cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))


def full_step_fps(world: SimWorld, frames: int) -> float:
    """Frames/s of full control steps (autopilot + kinematics + AEF + render)."""
    expert = Autopilot()
    world.reset()
    t0 = time.perf_counter()
    for _ in range(frames):
        world.step(*expert.act(world), render=True)
        world.errors()
    return frames / (time.perf_counter() - t0)


def main() -> None:
    """Parse the arguments, measure, print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--scene", default="overtake")
    parser.add_argument("--renderer", default="tiny", choices=("tiny", "egl"))
    parser.add_argument("--looks", type=int, default=6, help="random looks in the pixel comparison")
    parser.add_argument("--image", type=Path, default=None, help="write a side-by-side PNG here")
    args = parser.parse_args()
    cfg = CameraConfig(width=args.size, height=args.size, renderer=args.renderer)
    worlds = {g: SimWorld(args.scene, cfg, geometry=g) for g in ("quad", "tiles")}
    poses = drive_poses(worlds["tiles"], args.frames)
    best = time_renders(worlds, poses)
    label = f"{args.scene} {args.size}x{args.size} {args.renderer}, {args.frames} autopilot poses, best of {ROUNDS}"
    print(f"render only ({label})")
    for name, (wall, cpu) in best.items():
        print(f"  {name:6s}: {wall:6.2f} ms wall ({1e3 / wall:6.1f} frames/s), {cpu:6.2f} ms CPU")
    ratio_wall = best["quad"][0] / best["tiles"][0]
    ratio_cpu = best["quad"][1] / best["tiles"][1]
    print(f"  speed-up tiles / quad: {ratio_wall:.2f}x wall, {ratio_cpu:.2f}x CPU")
    sample = poses[:: max(1, len(poses) // 60)]
    print(f"pixel difference |quad - tiles| on {len(sample)} poses (0-255)")
    rows = compare(worlds["quad"], worlds["tiles"], sample, args.looks)
    for name, mx, mean, share in rows:
        print(f"  {name:14s} max {mx:3d}  mean {mean:.4f}  pixels > 8: {100 * share:.2f}%")
    print(f"  all            max {max(r[1] for r in rows):3d}  mean {np.mean([r[2] for r in rows]):.4f}")
    for world in worlds.values():
        world.set_condition("noon")
    if args.image is not None:
        side_by_side(worlds["quad"], worlds["tiles"], poses[:: max(1, len(poses) // 4)][:4], args.image)
        print(f"side by side (old | new | 8 x difference): {args.image}")
    fps = full_step_fps(worlds["tiles"], args.frames)
    print(f"full step (tiles): {fps:.1f} frames/s (autopilot + kinematics + AEF + render)")
    for world in worlds.values():
        world.close()


if __name__ == "__main__":
    main()
