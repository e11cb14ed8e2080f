"""Track geometry: a centreline made of straights and arcs, its lanes, and projection onto it.

Conventions (used everywhere in ``imitcli.sim``):

* World frame: x, y on the ground in metres, z up; yaw is counter-clockwise from +x, in radians.
* ``s`` is the arc length along the centreline; the robot drives in the direction of increasing s.
* ``lateral`` is the signed distance from the centreline, **positive to the left** of the driving
  direction. With two lanes of width ``w`` the **right lane** (the driving lane) is
  ``-w <= lateral <= 0``, its centre at ``-w/2``; the other lane is ``0 <= lateral <= w``.
* A positive arc ``angle`` turns left (counter-clockwise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

# Sampling step of the centreline. Offsets of a 1 cm polyline differ from the true curves by far
# less than a millimetre for the radii we allow, so polygon areas are exact to well under 1 %.
SAMPLE_STEP = 0.01


@dataclass(frozen=True)
class Segment:
    """One piece of the centreline: a straight (``radius`` is None) or an arc."""

    kind: str  # "straight" or "arc"
    length: float  # straight length, or arc length radius * |angle|
    radius: float | None = None
    angle: float = 0.0  # signed turn in radians for an arc, positive = left

    @property
    def curvature(self) -> float:
        """Signed curvature (1/m), positive for a left turn."""
        if self.radius is None:
            return 0.0
        return math.copysign(1.0 / self.radius, self.angle)


@dataclass(frozen=True)
class TrackPoint:
    """Where a world point lies relative to the track."""

    s: float  # arc length of the nearest centreline point
    lateral: float  # signed distance, positive left
    heading: float  # track heading at s (rad)
    curvature: float  # centreline curvature at s (1/m)


def wrap_angle(a: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class Track:
    """The sampled centreline with its lanes as shapely polygons."""

    def __init__(
        self,
        segments: list[Segment],
        lane_width: float,
        start_xy: tuple[float, float] = (0.0, 0.0),
        start_heading: float = 0.0,
        closed: bool = False,
    ) -> None:
        self.segments = list(segments)
        self.lane_width = float(lane_width)
        self.closed = closed
        self.length = float(sum(seg.length for seg in segments))
        self.s, self.x, self.y, self.heading, self.kappa = _sample(segments, start_xy, start_heading)
        self.end_gap, self.end_heading_gap = self._closure_error(start_xy, start_heading)
        self.right_lane = self.band(-self.lane_width, 0.0)
        self.other_lane = self.band(0.0, self.lane_width)
        self.road = self.band(-self.lane_width, self.lane_width)

    @property
    def half_width(self) -> float:
        """Half the road width (two lanes)."""
        return self.lane_width

    def _closure_error(self, start_xy: tuple[float, float], start_heading: float) -> tuple[float, float]:
        gap = math.hypot(self.x[-1] - start_xy[0], self.y[-1] - start_xy[1])
        return gap, abs(wrap_angle(float(self.heading[-1]) - start_heading))

    # ----------------------------------------------------------------------------- curves
    def offset(self, lateral: float) -> np.ndarray:
        """The curve at a constant lateral offset, as an (N, 2) array of points."""
        nx, ny = -np.sin(self.heading), np.cos(self.heading)
        return np.column_stack([self.x + lateral * nx, self.y + lateral * ny])

    def band(self, lat_low: float, lat_high: float) -> BaseGeometry:
        """The area between two lateral offsets along the whole track, as a shapely polygon."""
        low, high = self.offset(lat_low), self.offset(lat_high)
        if self.closed:
            # Two nested rings: whichever is outside, the band is their symmetric difference.
            return Polygon(low[:-1]).symmetric_difference(Polygon(high[:-1]))
        return Polygon(np.vstack([low, high[::-1]])).buffer(0)

    # ------------------------------------------------------------------------ at a point
    def point_at(self, s: float, lateral: float = 0.0) -> tuple[float, float, float]:
        """World (x, y, heading) of the point at arc length ``s`` and a lateral offset."""
        s = self.wrap_s(s)
        i = self._index(s)
        frac = (s - self.s[i]) / (self.s[i + 1] - self.s[i])
        x = self.x[i] + frac * (self.x[i + 1] - self.x[i])
        y = self.y[i] + frac * (self.y[i + 1] - self.y[i])
        h = float(self.heading[i] + frac * wrap_angle(float(self.heading[i + 1] - self.heading[i])))
        return float(x - lateral * math.sin(h)), float(y + lateral * math.cos(h)), wrap_angle(h)

    def curvature_at(self, s: float) -> float:
        """Centreline curvature at ``s`` (1/m, positive left)."""
        return float(self.kappa[self._index(self.wrap_s(s)) + 1])

    def _index(self, s: float) -> int:
        """Index i of the sample interval [s_i, s_i+1] that holds ``s``."""
        i = int(np.searchsorted(self.s, s, side="right")) - 1
        return min(max(i, 0), len(self.s) - 2)

    def mean_curvature(self, s0: float, s1: float) -> float:
        """Mean curvature over [s0, s1] (the turn angle divided by the distance)."""
        n = max(2, int((s1 - s0) / SAMPLE_STEP))
        values = [self.curvature_at(s) for s in np.linspace(s0, s1, n)]
        return float(np.mean(values))

    def wrap_s(self, s: float) -> float:
        """Arc length wrapped onto a closed track, or clamped to an open one."""
        if self.closed:
            return s % self.length
        return min(max(s, 0.0), self.length)

    def ahead(self, s_from: float, s_to: float) -> float:
        """Distance along the track from ``s_from`` forward to ``s_to`` (wraps on closed tracks)."""
        d = s_to - s_from
        return d % self.length if self.closed else d

    def project(self, x: float, y: float) -> TrackPoint:
        """The nearest centreline point of (x, y): arc length, signed lateral offset, heading."""
        d2 = (self.x - x) ** 2 + (self.y - y) ** 2
        i = int(np.argmin(d2))
        h = float(self.heading[i])
        dx, dy = x - self.x[i], y - self.y[i]
        along = dx * math.cos(h) + dy * math.sin(h)
        lateral = -dx * math.sin(h) + dy * math.cos(h)
        s = float(self.s[i]) + along
        s = s % self.length if self.closed else min(max(s, 0.0), self.length)
        return TrackPoint(s=s, lateral=lateral, heading=wrap_angle(h), curvature=float(self.kappa[i]))

    def bounds(self, margin: float = 0.0) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the road plus a margin."""
        xmin, ymin, xmax, ymax = self.road.bounds
        return xmin - margin, ymin - margin, xmax + margin, ymax + margin


def _sample(
    segments: list[Segment], start_xy: tuple[float, float], start_heading: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sample the centreline every ``SAMPLE_STEP`` metres with exact straight/arc formulas."""
    xs, ys, hs, ks, ss = [start_xy[0]], [start_xy[1]], [start_heading], [0.0], [0.0]
    x, y, h, s_total = start_xy[0], start_xy[1], start_heading, 0.0
    for seg in segments:
        n = max(1, math.ceil(seg.length / SAMPLE_STEP - 1e-9))
        k = seg.curvature
        for j in range(1, n + 1):
            d = seg.length * j / n
            hx, hy, hh = _advance(x, y, h, k, d)
            xs.append(hx)
            ys.append(hy)
            hs.append(hh)
            ks.append(k)
            ss.append(s_total + d)
        x, y, h = _advance(x, y, h, k, seg.length)
        s_total += seg.length
    kappa = np.array(ks)
    if len(segments) > 0:
        kappa[0] = segments[0].curvature
    return np.array(ss), np.array(xs), np.array(ys), np.unwrap(np.array(hs)), kappa


def _advance(x: float, y: float, h: float, k: float, d: float) -> tuple[float, float, float]:
    """Move ``d`` metres from (x, y, h) along a curve of constant curvature ``k``."""
    if abs(k) < 1e-12:
        return x + d * math.cos(h), y + d * math.sin(h), h
    h1 = h + k * d
    return x + (math.sin(h1) - math.sin(h)) / k, y - (math.cos(h1) - math.cos(h)) / k, h1


def track_progress(track: Track, xy: np.ndarray) -> float:
    """Metres along the centreline over a path of (x, y) points.

    Summed over consecutive points with a closed track's wrap undone, so laps add up and driving
    backwards counts against; on an open track the ends clamp it. A step never counts more than
    the distance actually moved: off the road the nearest centreline point can jump between two
    stretches of track, and such a jump is not progress.
    """
    if len(xy) < 2:
        return 0.0
    points = np.asarray(xy, dtype=np.float64)[:, :2]
    s = np.array([track.project(float(x), float(y)).s for x, y in points])
    ds = np.diff(s)
    if track.closed:
        ds = (ds + 0.5 * track.length) % track.length - 0.5 * track.length
    moved = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return float(np.clip(ds, -moved, moved).sum())
