"""The simulated world: track scenes, the pybullet world with robot and camera, the autopilot, AEF.

Public API::

    scene = load_scene("lane_keep")
    world = SimWorld(scene, camera_cfg, condition="noon", seed=0)
    frame = world.reset(start=0)
    steer, throttle = Autopilot(expert_cfg).act(world)
    frame = world.step(steer, throttle)
    world.errors()  # FrameErrors(collision, other_lane, offroad), .total
"""

from imitcli.sim.aef import EpisodeAEF, FrameErrors, steer_aef
from imitcli.sim.autopilot import Autopilot
from imitcli.sim.env import ImitEnv
from imitcli.sim.robot import Pose
from imitcli.sim.scene import Scene
from imitcli.sim.scene_file import load_scene
from imitcli.sim.track import Track, TrackPoint
from imitcli.sim.world import SimWorld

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
