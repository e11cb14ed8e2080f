"""Rendering speed of the simulator camera, in frames per second (a measurement, not a test).

Usage: python -m benchmarks.render_speed [--size 128] [--frames 300] [--scene overtake] [--renderer tiny]

Prints frames/s for rendering alone and for a full control step (autopilot + kinematics +
AEF + render), on the machine it runs on.
"""

from __future__ import annotations

import argparse
import time

from imitcli.config import CameraConfig
from imitcli.sim import Autopilot, SimWorld


def measure(scene: str, size: int, frames: int, renderer: str) -> tuple[float, float]:
    """(render-only fps, full-step fps) over ``frames`` frames after a short warm-up."""
    world = SimWorld(scene, CameraConfig(width=size, height=size, renderer=renderer))
    expert = Autopilot()
    for _ in range(10):
        world.step(*expert.act(world))
    t0 = time.perf_counter()
    for _ in range(frames):
        world.render()
    render_fps = frames / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    for _ in range(frames):
        world.step(*expert.act(world), render=True)
        world.errors()
    step_fps = frames / (time.perf_counter() - t0)
    world.close()
    return render_fps, step_fps


def main() -> None:
    """Parse the arguments, measure, print one line per measurement."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--scene", default="overtake")
    parser.add_argument("--renderer", default="tiny", choices=("tiny", "egl"))
    args = parser.parse_args()
    render_fps, step_fps = measure(args.scene, args.size, args.frames, args.renderer)
    label = f"{args.scene} {args.size}x{args.size} {args.renderer}"
    print(f"render only : {render_fps:8.1f} frames/s  ({label})")
    print(f"full step   : {step_fps:8.1f} frames/s  (autopilot + kinematics + AEF + render)")


if __name__ == "__main__":
    main()
