"""A box's visual shape as a mesh of pieces, textured and lit exactly as pybullet draws a box.

A long box (an arena wall is as long as the scene) has faces whose two triangles each span its
whole length; TinyRenderer tests every pixel of a triangle's screen bounding box, so such a
face costs far more than the pixels it covers. Cut into pieces of at most PIECE metres, each
triangle's box stays near its pixels. The texture coordinates are interpolated from the corners
of pybullet's own box (each face maps a quarter-square of the texture, as in its renderer's
``cube_vertices_textured`` table), and a face is flat, so the cut leaves the texture in place.
"""

from __future__ import annotations

import math
from pathlib import Path

PIECE = 0.5  # metres: the longest edge of a piece of a box face

# pybullet's box faces: (outward normal, four corners as signs of the half extents, their uv).
# The corners go counter-clockwise seen from outside, so the mesh's front faces point outward.
_FACES: list[tuple[tuple[int, int, int], list[tuple[int, int, int]], list[tuple[float, float]]]] = [
    ((0, 0, 1), [(-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1)], [(0.75, 0.25), (1, 0.25), (1, 0), (0.75, 0)]),
    (
        (0, 0, -1),
        [(1, 1, -1), (1, -1, -1), (-1, -1, -1), (-1, 1, -1)],
        [(0.25, 0), (0.25, 0.25), (0.5, 0.25), (0.5, 0)],
    ),
    (
        (-1, 0, 0),
        [(-1, 1, 1), (-1, 1, -1), (-1, -1, -1), (-1, -1, 1)],
        [(0.75, 0.25), (0.75, 0), (0.5, 0), (0.5, 0.25)],
    ),
    ((1, 0, 0), [(1, -1, -1), (1, 1, -1), (1, 1, 1), (1, -1, 1)], [(0.25, 0.5), (0.25, 0.25), (0, 0.25), (0, 0.5)]),
    (
        (0, -1, 0),
        [(1, -1, 1), (-1, -1, 1), (-1, -1, -1), (1, -1, -1)],
        [(0.5, 0.25), (0.25, 0.25), (0.25, 0.5), (0.5, 0.5)],
    ),
    ((0, 1, 0), [(-1, 1, -1), (-1, 1, 1), (1, 1, 1), (1, 1, -1)], [(0, 0), (0, 0.25), (0.25, 0.25), (0.25, 0)]),
]


def needs_pieces(half: tuple[float, float, float]) -> bool:
    """Whether a box with these half extents has an edge longer than PIECE."""
    return 2.0 * max(half) > PIECE + 1e-9


def write_box_obj(path: Path, half: tuple[float, float, float]) -> Path:
    """Write the OBJ of a box centred on the origin, each face cut into a grid of pieces."""
    lines: list[str] = []
    faces: list[str] = []
    n_v = 0
    for n_i, (normal, corners, uvs) in enumerate(_FACES, start=1):
        lines.append(f"vn {normal[0]} {normal[1]} {normal[2]}")
        p = [tuple(s * h for s, h in zip(c, half, strict=True)) for c in corners]
        nu = max(1, math.ceil(_dist(p[0], p[1]) / PIECE - 1e-9))
        nv = max(1, math.ceil(_dist(p[0], p[3]) / PIECE - 1e-9))
        grid: dict[tuple[int, int], int] = {}
        for i in range(nu + 1):
            for j in range(nv + 1):
                a, b = i / nu, j / nv
                x, y, z = (_bilinear([q[k] for q in p], a, b) for k in range(3))
                u, v = (_bilinear([t[k] for t in uvs], a, b) for k in range(2))
                lines.append(f"v {x:.6f} {y:.6f} {z:.6f}")
                lines.append(f"vt {u:.6f} {v:.6f}")
                n_v += 1
                grid[i, j] = n_v
        for i in range(nu):
            for j in range(nv):
                c0, c1, c2, c3 = grid[i, j], grid[i + 1, j], grid[i + 1, j + 1], grid[i, j + 1]
                faces.append(f"f {c0}/{c0}/{n_i} {c1}/{c1}/{n_i} {c2}/{c2}/{n_i}")
                faces.append(f"f {c0}/{c0}/{n_i} {c2}/{c2}/{n_i} {c3}/{c3}/{n_i}")
    path.write_text("\n".join(lines + faces) + "\n")
    return path


def _bilinear(values: list[float], a: float, b: float) -> float:
    """The value at (a, b) in [0, 1]^2 of a quad with corner values in the order 00, 10, 11, 01."""
    v00, v10, v11, v01 = values
    return (1 - a) * (1 - b) * v00 + a * (1 - b) * v10 + a * b * v11 + (1 - a) * b * v01


def _dist(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    return math.dist(a, b)
