"""Eq. 1's area terms: the fractions of the robot's footprint in the other lane and off the road.

Exact polygon areas (shapely) of the footprint rectangle against the lane polygons of the curved
track, with a fast path when the footprint lies inside its own lane.
"""

from __future__ import annotations

from shapely import prepared
from shapely.geometry import Polygon

from imitcli.sim.robot import Pose, footprint
from imitcli.sim.track import Track


class LaneAreas:
    """Footprint area fractions against a track's lanes, with a fast path for the common case."""

    def __init__(self, track: Track) -> None:
        self.track = track
        self._own = prepared.prep(track.right_lane)

    def fractions(self, pose: Pose) -> tuple[float, float]:
        """(x2, x3): fractions of the footprint in the other lane and off the road."""
        return self.polygon_fractions(Polygon(footprint(pose)))

    def polygon_fractions(self, poly: Polygon) -> tuple[float, float]:
        """(x2, x3) for any footprint polygon."""
        if self._own.contains(poly):
            return 0.0, 0.0
        area = poly.area
        other = poly.intersection(self.track.other_lane).area / area
        on_road = poly.intersection(self.track.road).area / area
        return _unit(other), _unit(1.0 - on_road)


AREA_EPS = 1e-9  # fractions this close to 0 or 1 are floating-point noise of the polygon clipping


def _unit(v: float) -> float:
    """Clamp to [0, 1], snapping rounding noise at either end."""
    if v < AREA_EPS:
        return 0.0
    if v > 1.0 - AREA_EPS:
        return 1.0
    return float(v)
