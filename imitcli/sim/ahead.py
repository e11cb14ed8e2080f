"""Along-track queries: how far ahead of a robot the next obstacle or wall is.

Distances are measured along the centreline from the robot's front edge (its centre's arc length
plus half the robot length) to the near face of the thing, so they read as "free road ahead".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from imitcli.sim.robot import LENGTH
from imitcli.sim.scene import Obstacle, Scene
from imitcli.sim.track import Track


def signed_delta(track: Track, s_from: float, s_to: float) -> float:
    """Signed along-track distance from ``s_from`` to ``s_to``; on a closed loop the shorter way round."""
    d = s_to - s_from
    if track.closed:
        d = (d + 0.5 * track.length) % track.length - 0.5 * track.length
    return d


@dataclass(frozen=True)
class Ahead:
    """An obstacle relative to a robot: free distance to its near face (negative once beside it)."""

    obstacle: Obstacle
    gap: float  # from the robot's front edge to the obstacle's near face, along the track
    behind: float  # from the obstacle's far face to the robot's rear edge (positive once passed)


def obstacles_near(scene: Scene, s: float) -> list[Ahead]:
    """Every obstacle with its gap and passed distance seen from a robot centred at arc length ``s``."""
    out = []
    for ob in scene.obstacles:
        d = signed_delta(scene.track, s, ob.s)
        gap = d - 0.5 * ob.length - 0.5 * LENGTH
        behind = -d - 0.5 * ob.length - 0.5 * LENGTH
        out.append(Ahead(ob, gap, behind))
    return out


def wall_gap(scene: Scene, s: float) -> float:
    """Free distance from the robot's front edge to the nearest wall ahead (inf when there is none)."""
    best = math.inf
    for wall in scene.walls:
        d = signed_delta(scene.track, s, wall.s) - 0.5 * wall.thickness - 0.5 * LENGTH
        # A wall just behind the front edge (d slightly negative) is one the robot is touching.
        if d > -0.5 * LENGTH:
            best = min(best, d)
    return best
