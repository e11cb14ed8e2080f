"""The ground (the verge) under a scene: a band along the road and tiles, or the old single quad.

TinyRenderer tests every pixel of a triangle's screen bounding box and shades each pixel that
passes the depth test. The old quad under the whole scene had two triangles whose boxes cover the
whole frame, and, drawn before the road, it was shaded under the road too. The tiled ground keeps
each triangle's box small and leaves out what the road hides: a band of pieces along each road
edge (BAND metres wide, starting HOLE_INSET under the road, so no gap can open between them),
and square tiles for the rest, COARSE metres far from the road and FINE near it, where a tile
that lies under the road or the band is left out. It covers exactly the rectangle the quad
covered, with the same texture coordinates (world x, y), so the camera sees the same ground.
"""

from __future__ import annotations

import numpy as np
import shapely
import shapely.prepared
from shapely.geometry import Polygon, box

from imitcli.sim.scene import Scene
from imitcli.sim.track import Track

Mesh = tuple[list[list[float]], list[int], list[list[float]]]

UV_TILE = 0.5  # metres of ground per texture repeat
Z_VERGE = 0.0
GROUND_MARGIN = 3.0  # metres of ground beyond the arena (or 0.5 m beyond the road without one)
# Metres the band reaches under the road's edge. Far away, where a pixel spans many thin pieces,
# 1 cm left single pixels of sky between the road and the band; 10 cm leaves none.
HOLE_INSET = 0.1
BAND = 0.4  # metres of band beside each road edge: more than a FINE tile's diagonal
FINE, COARSE = 0.25, 1.0  # tile sides (m) near the road and away from it
INNER_CLEARANCE = 0.05  # metres the band keeps from the centre of a bend, so it never folds over

GEOMETRIES = ("tiles", "quad")  # "quad": the older single-quad geometry, kept for benchmarks.render_speed


def ground_rectangle(scene: Scene) -> tuple[float, float, float, float]:
    """(xmin, ymin, xmax, ymax) of the ground: the road's bounding box plus a margin."""
    margin = (scene.arena.margin if scene.arena else 0.5) + GROUND_MARGIN
    return scene.track.bounds(margin)


def ground_quad(scene: Scene) -> Mesh:
    """One large textured quad under everything (two triangles)."""
    x0, y0, x1, y1 = ground_rectangle(scene)
    vertices = [[x0, y0, Z_VERGE], [x1, y0, Z_VERGE], [x1, y1, Z_VERGE], [x0, y1, Z_VERGE]]
    return vertices, [0, 1, 2, 0, 2, 3], [_uv(x, y) for x, y, _ in vertices]


def ground_tiles(scene: Scene, idx: np.ndarray) -> Mesh:
    """The band along both road edges through the centreline samples ``idx``, and the tiles."""
    track = scene.track
    quads = _band_quads(track, idx)
    covered = shapely.prepared.prep(shapely.union_all([track.road, *(Polygon(q) for q in quads)]))
    near = shapely.prepared.prep(track.road.buffer(BAND))
    x0, y0, x1, y1 = ground_rectangle(scene)
    for cx in np.arange(x0, x1 - 1e-9, COARSE):
        for cy in np.arange(y0, y1 - 1e-9, COARSE):
            cell = (float(cx), float(cy), min(x1, float(cx) + COARSE), min(y1, float(cy) + COARSE))
            if not near.intersects(box(*cell)):
                quads.append(_corners(cell))
                continue
            for fx in np.arange(cell[0], cell[2] - 1e-9, FINE):
                for fy in np.arange(cell[1], cell[3] - 1e-9, FINE):
                    tile = (float(fx), float(fy), min(cell[2], float(fx) + FINE), min(cell[3], float(fy) + FINE))
                    if not covered.contains(box(*tile)):
                        quads.append(_corners(tile))
    vertices: list[list[float]] = []
    indices: list[int] = []
    for quad in quads:
        base = len(vertices)
        vertices += [[x, y, Z_VERGE] for x, y in quad]
        indices += _upward_quad(base, quad)
    return vertices, indices, [_uv(x, y) for x, y, _ in vertices]


def _band_quads(track: Track, idx: np.ndarray) -> list[list[tuple[float, float]]]:
    """Quads from HOLE_INSET under each road edge to BAND beyond it, narrower on a bend's inside."""
    x, y, h = track.x[idx], track.y[idx], track.heading[idx]
    nx, ny = -np.sin(h), np.cos(h)
    kappa = np.maximum(np.abs(track.kappa[idx]), np.abs(track.kappa[np.minimum(idx + 1, len(track.kappa) - 1)]))
    signed = np.where(kappa > 0, np.sign(track.kappa[idx] + track.kappa[np.minimum(idx + 1, len(track.kappa) - 1)]), 0)
    w = track.lane_width
    quads: list[list[tuple[float, float]]] = []
    for side in (1.0, -1.0):
        reach = np.full(len(idx), BAND)
        inside = signed == side  # the bend turns towards this edge: its centre is on this side
        with np.errstate(divide="ignore"):
            room = np.where(inside, 1.0 / np.maximum(kappa, 1e-12) - w - INNER_CLEARANCE, BAND)
        reach = np.clip(np.minimum(reach, room), 0.0, BAND)
        low = side * (w - HOLE_INSET)
        high = side * (w + reach)
        a = np.column_stack([x + low * nx, y + low * ny])
        b = np.column_stack([x + high * nx, y + high * ny])
        for i in range(len(idx) - 1):
            if reach[i] <= 0.0 and reach[i + 1] <= 0.0:
                continue
            quads.append([_pt(a[i]), _pt(a[i + 1]), _pt(b[i + 1]), _pt(b[i])])
    return quads


def _pt(v: np.ndarray) -> tuple[float, float]:
    return float(v[0]), float(v[1])


def _corners(rect: tuple[float, float, float, float]) -> list[tuple[float, float]]:
    ax, ay, bx, by = rect
    return [(ax, ay), (bx, ay), (bx, by), (ax, by)]


def _upward_quad(base: int, quad: list[tuple[float, float]]) -> list[int]:
    """Two triangles of a convex quad, counter-clockwise seen from above (normal up)."""
    (ax, ay), (bx, by), (cx, cy) = quad[0], quad[1], quad[2]
    ccw = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax) >= 0
    first, second = [base, base + 1, base + 2], [base, base + 2, base + 3]
    if not ccw:
        first, second = first[::-1], second[::-1]
    return first + second


def _uv(x: float, y: float) -> list[float]:
    """Texture coordinates in world units, so every piece of ground continues the same pattern."""
    return [x / UV_TILE, y / UV_TILE]
