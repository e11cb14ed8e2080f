"""The simulated world: track scenes, the pybullet world with robot and camera, the autopilot, AEF.

Public API::

    scene = load_scene("lane_keep")
    world = SimWorld(scene, camera_cfg, condition="noon", seed=0)
    frame = world.reset(start=0)
    steer, throttle = Autopilot(expert_cfg).act(world)
    frame = world.step(steer, throttle)
    world.errors()  # FrameErrors(collision, other_lane, offroad), .total

The names load on first use (PEP 562): `from imitcli.sim import Pose, FrameErrors` imports numpy
only, so the robot's torch-free on-robot training needs neither pybullet, shapely nor gymnasium;
`SimWorld`, `ImitEnv`, `load_scene` and the rest bring those in when they are asked for.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from imitcli.sim.aef import EpisodeAEF, FrameErrors, steer_aef
    from imitcli.sim.autopilot import Autopilot
    from imitcli.sim.env import ImitEnv
    from imitcli.sim.robot import Pose
    from imitcli.sim.scene import Scene
    from imitcli.sim.scene_file import load_scene
    from imitcli.sim.track import Track, TrackPoint
    from imitcli.sim.world import SimWorld

_HOMES = {
    "Autopilot": "autopilot",
    "EpisodeAEF": "aef",
    "FrameErrors": "aef",
    "ImitEnv": "env",
    "Pose": "robot",
    "Scene": "scene",
    "SimWorld": "world",
    "Track": "track",
    "TrackPoint": "track",
    "load_scene": "scene_file",
    "steer_aef": "aef",
}

__all__ = [
    "Autopilot",
    "EpisodeAEF",
    "FrameErrors",
    "ImitEnv",
    "Pose",
    "Scene",
    "SimWorld",
    "Track",
    "TrackPoint",
    "load_scene",
    "steer_aef",
]


def __getattr__(name: str) -> Any:
    """Import a public name's module on first use and keep the name here."""
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(f"{__name__}.{home}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_HOMES))
