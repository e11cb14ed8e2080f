"""Building the pybullet bodies of a scene: ground, road, markings, walls, obstacles and objects.

Flat surfaces are visual-only meshes (the robot is moved kinematically, so nothing rests on them);
walls, obstacles and roadside objects are static boxes or cylinders with collision shapes, which
is what the collision term x1 of the AEF is checked against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet as p

from imitcli.sim.boxmesh import needs_pieces, write_box_obj
from imitcli.sim.ground import GEOMETRIES, UV_TILE, Mesh, ground_quad, ground_tiles
from imitcli.sim.scene import SURFACES, TEXTURES, Scene
from imitcli.sim.textures import write_texture
from imitcli.sim.track import Track

MESH_STEP = 0.05  # spacing of road mesh vertices along s; the camera cannot tell 5 cm chords from arcs
STRAIGHT_STEP = 0.2  # piece length along straights: few triangles, yet small boxes near the camera
Z_ROAD, Z_MARK = 0.002, 0.004  # above the verge (z = 0), a few mm apart so the depth test never flickers


@dataclass
class Built:
    """The pybullet ids of a built scene, grouped by surface and by role."""

    surfaces: dict[str, list[int]] = field(default_factory=lambda: {name: [] for name in SURFACES})
    collidable: list[int] = field(default_factory=list)
    textures: dict[str, int] = field(default_factory=dict)


def build_scene(cid: int, scene: Scene, folder: Path, geometry: str = "tiles") -> Built:
    """Create every body of ``scene`` in the pybullet client ``cid``; textures are written to ``folder``.

    TinyRenderer draws bodies in the order they were made, tests every pixel of each triangle's
    screen bounding box and shades those that pass the depth test. So with ``geometry='tiles'``
    the bodies come nearest-first (what stands on the road, the markings, the road, then the
    ground: imitcli.sim.ground), and flat meshes are cut into pieces with small boxes: the road
    in its two lanes, in STRAIGHT_STEP pieces along straights (5 cm along bends, as before).
    ``'quad'`` is the older geometry: one ground quad made first, then the road as one
    strip of 5 cm pieces; benchmarks.render_speed measures it beside the tiles.
    """
    if geometry not in GEOMETRIES:
        raise ValueError(f"unknown scene geometry {geometry!r}; choose one of {', '.join(GEOMETRIES)}")
    built = Built()
    if geometry == "quad":
        _visual(cid, built, "verge", ground_quad(scene), folder)
        _road(cid, built, scene, folder, tiled=False)
        _markings(cid, built, scene, folder, straight_step=None)
        _solids(cid, built, scene, None)
    else:
        _solids(cid, built, scene, folder)
        _markings(cid, built, scene, folder, straight_step=STRAIGHT_STEP)
        _road(cid, built, scene, folder, tiled=True)
        ground = ground_tiles(scene, _mesh_samples(scene.track, straight_step=STRAIGHT_STEP))
        _visual(cid, built, "verge", ground, folder)
    # Every kind, so that any condition or random look (imitcli.sim.looks) can use any of them.
    for kind in TEXTURES:
        built.textures[kind] = p.loadTexture(str(write_texture(folder, kind)), physicsClientId=cid)
    return built


def _road(cid: int, built: Built, scene: Scene, folder: Path, tiled: bool) -> None:
    """The road as one mesh: one strip of MESH_STEP pieces, or (``tiled``) piece by segment.

    Tiled, a straight is cut into its two lanes and STRAIGHT_STEP pieces, which map the texture
    exactly as the 5 cm strip did (a rectangle's texture coordinates are affine). A bend keeps its
    one 5 cm strip: halving its trapezoids at the centre line would save a tenth of a render, but
    it maps the texture differently (by up to a texel of the noise), in 2% of the pixels.
    """
    track = scene.track
    w = track.lane_width
    if not tiled:
        _visual(cid, built, "road", _strip(track, -w, w, Z_ROAD, _mesh_samples(track)), folder)
        return
    vertices: list[list[float]] = []
    indices: list[int] = []
    uvs: list[list[float]] = []
    start = 0.0
    for seg in track.segments:
        idx = _mesh_samples(track, start, start + seg.length, STRAIGHT_STEP)
        for low, high in ((-w, 0.0), (0.0, w)) if seg.kind == "straight" else ((-w, w),):
            v, i, u = _strip(track, low, high, Z_ROAD, idx)
            indices += [k + len(vertices) for k in i]
            vertices += v
            uvs += u
        start += seg.length
    _visual(cid, built, "road", (vertices, indices, uvs), folder)


def _markings(cid: int, built: Built, scene: Scene, folder: Path, straight_step: float | None) -> None:
    """The edge lines and the dashed centre line."""
    track, mk = scene.track, scene.markings
    if mk.edges:
        idx = _mesh_samples(track, straight_step=straight_step)
        for edge in (-track.lane_width, track.lane_width):
            strip = _strip(track, edge - mk.width / 2, edge + mk.width / 2, Z_MARK, idx)
            _visual(cid, built, "markings", strip, folder)
    if mk.centre:
        _visual(cid, built, "markings", _dashes(track, mk.width, mk.dash, mk.gap, straight_step), folder)


def _solids(cid: int, built: Built, scene: Scene, pieces: Path | None) -> None:
    """Walls across the road, the arena, obstacles and roadside objects.

    With a ``pieces`` folder, long boxes are drawn as meshes cut into pieces (imitcli.sim.boxmesh).
    """
    track = scene.track
    for wall in scene.walls:
        x, y, h = track.point_at(wall.s)
        half_span = track.lane_width + wall.extend
        _box(cid, built, "walls", (x, y, h), (wall.thickness / 2, half_span, wall.height / 2), pieces)
    if scene.arena is not None:
        _arena(cid, built, track, scene, pieces)
    # One body per obstacle and per object, in scene order: appearance.py colours body i as item i.
    for ob in scene.obstacles:
        x, y, h = track.point_at(ob.s, ob.lateral(track.lane_width))
        if ob.shape == "box":
            _box(cid, built, "obstacles", (x, y, h), (ob.length / 2, ob.width / 2, ob.height / 2), pieces)
        else:
            _cylinder(cid, built, "obstacles", (x, y), ob.length / 2, ob.height)
    for obj in scene.objects:
        x, y, h = track.point_at(obj.s, obj.lateral(track.lane_width))
        if obj.shape == "box":
            _box(cid, built, "objects", (x, y, h), (obj.size[0] / 2, obj.size[1] / 2, obj.size[2] / 2), pieces)
        else:
            _cylinder(cid, built, "objects", (x, y), obj.size[0] / 2, obj.size[2])


def _strip(track: Track, lat_low: float, lat_high: float, z: float, idx: np.ndarray) -> Mesh:
    """A triangle strip between two lateral offsets, through the centreline samples ``idx``."""
    low, high = track.offset(lat_low)[idx], track.offset(lat_high)[idx]
    s = track.s[idx]
    vertices: list[list[float]] = []
    uvs: list[list[float]] = []
    indices: list[int] = []
    for i in range(len(idx)):
        vertices += [[low[i, 0], low[i, 1], z], [high[i, 0], high[i, 1], z]]
        u = float(s[i]) / UV_TILE
        uvs += [[u, lat_low / UV_TILE], [u, lat_high / UV_TILE]]
        if i > 0:
            a = 2 * (i - 1)
            indices += [a, a + 1, a + 3, a, a + 3, a + 2]
    return vertices, _upward(indices, vertices), uvs


def _mesh_samples(
    track: Track, s0: float = 0.0, s1: float | None = None, straight_step: float | None = None
) -> np.ndarray:
    """Indices of centreline samples in [s0, s1], both ends included.

    MESH_STEP apart along arcs; along straights, where a longer piece is exactly as straight,
    ``straight_step`` apart, with a sample at every joint between segments. With no
    ``straight_step``, MESH_STEP apart throughout (the older geometry).
    """
    s1 = track.length if s1 is None else s1
    i0 = int(np.searchsorted(track.s, s0))
    i1 = int(np.searchsorted(track.s, s1, side="right")) - 1
    ds = track.s[1] - track.s[0]
    if straight_step is None:
        idx = list(range(i0, i1 + 1, max(1, round(MESH_STEP / ds))))
        if idx[-1] != i1:
            idx.append(i1)
        return np.array(idx)
    idx = [i0]
    start = 0.0
    for seg in track.segments:
        end = start + seg.length
        step = max(1, round((MESH_STEP if seg.kind == "arc" else straight_step) / ds))
        joint = min(int(np.searchsorted(track.s, end - 1e-9)), i1)
        while idx[-1] < joint:
            idx.append(min(idx[-1] + step, joint))
        start = end
    if idx[-1] != i1:
        idx.append(i1)
    return np.array(idx)


def _dashes(track: Track, width: float, dash: float, gap: float, straight_step: float | None) -> Mesh:
    """One mesh holding every dash of the centre line."""
    vertices: list[list[float]] = []
    indices: list[int] = []
    uvs: list[list[float]] = []
    s = 0.0
    while s + dash <= track.length + 1e-9:
        idx = _mesh_samples(track, s, s + dash, straight_step)
        if len(idx) >= 2:
            low, high = track.offset(-width / 2)[idx], track.offset(width / 2)[idx]
            base = len(vertices)
            for i in range(len(idx)):
                vertices += [[low[i, 0], low[i, 1], Z_MARK], [high[i, 0], high[i, 1], Z_MARK]]
                uvs += [[i / len(idx), 0.0], [i / len(idx), 1.0]]
                if i > 0:
                    a = base + 2 * (i - 1)
                    indices += [a, a + 1, a + 3, a, a + 3, a + 2]
        s += dash + gap
    return vertices, _upward(indices, vertices), uvs


def _upward(indices: list[int], vertices: list[list[float]]) -> list[int]:
    """Reorder each triangle counter-clockwise seen from above, so its normal points up."""
    out: list[int] = []
    for t in range(0, len(indices), 3):
        a, b, c = indices[t : t + 3]
        (ax, ay, _), (bx, by, _), (cx, cy, _) = vertices[a], vertices[b], vertices[c]
        cross = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        out += [a, b, c] if cross >= 0 else [a, c, b]
    return out


def _visual(cid: int, built: Built, surface: str, mesh: Mesh, folder: Path) -> None:
    """A visual-only flat mesh, written as an OBJ file.

    pybullet can take vertices directly, but the EGL renderer plugin cannot draw such shapes;
    an OBJ file with texture coordinates works with both renderers.
    """
    vertices, indices, uvs = mesh
    if not indices:
        return
    path = folder / f"{surface}_{len(built.surfaces[surface])}.obj"
    lines = [f"v {x:.5f} {y:.5f} {z:.5f}" for x, y, z in vertices]
    lines += [f"vt {u:.5f} {v:.5f}" for u, v in uvs]
    lines.append("vn 0 0 1")
    for t in range(0, len(indices), 3):
        a, b, c = (i + 1 for i in indices[t : t + 3])
        lines.append(f"f {a}/{a}/1 {b}/{b}/1 {c}/{c}/1")
    path.write_text("\n".join(lines) + "\n")
    vis = p.createVisualShape(p.GEOM_MESH, fileName=str(path), physicsClientId=cid)
    body = p.createMultiBody(0, -1, vis, [0, 0, 0], physicsClientId=cid)
    built.surfaces[surface].append(body)


def _box(
    cid: int,
    built: Built,
    surface: str,
    pose: tuple[float, float, float],
    half: tuple[float, float, float],
    pieces: Path | None,
) -> None:
    """A static box standing on the ground at (x, y) with yaw ``pose[2]``; drawn in pieces if long."""
    x, y, yaw = pose
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
    if pieces is not None and needs_pieces(half):
        path = write_box_obj(pieces / f"box_{surface}_{len(built.surfaces[surface])}.obj", half)
        vis = p.createVisualShape(p.GEOM_MESH, fileName=str(path), physicsClientId=cid)
    else:
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
    orn = p.getQuaternionFromEuler([0.0, 0.0, yaw])
    body = p.createMultiBody(0, col, vis, [x, y, half[2]], orn, physicsClientId=cid)
    built.surfaces[surface].append(body)
    built.collidable.append(body)


def _cylinder(cid: int, built: Built, surface: str, xy: tuple[float, float], radius: float, height: float) -> None:
    """A static upright cylinder standing on the ground at ``xy``."""
    col = p.createCollisionShape(p.GEOM_CYLINDER, radius=radius, height=height, physicsClientId=cid)
    vis = p.createVisualShape(p.GEOM_CYLINDER, radius=radius, length=height, physicsClientId=cid)
    body = p.createMultiBody(0, col, vis, [xy[0], xy[1], height / 2], physicsClientId=cid)
    built.surfaces[surface].append(body)
    built.collidable.append(body)


def _arena(cid: int, built: Built, track: Track, scene: Scene, pieces: Path | None) -> None:
    """Four walls on a rectangle ``arena.margin`` outside the road's bounding box."""
    arena = scene.arena
    assert arena is not None
    x0, y0, x1, y1 = track.bounds(arena.margin)
    t, hz = arena.thickness / 2, arena.height / 2
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    hx, hy = (x1 - x0) / 2 + 2 * t, (y1 - y0) / 2 + 2 * t
    for pose, half in (
        ((cx, y0 - t, 0.0), (hx, t, hz)),
        ((cx, y1 + t, 0.0), (hx, t, hz)),
        ((x0 - t, cy, 0.0), (t, hy, hz)),
        ((x1 + t, cy, 0.0), (t, hy, hz)),
    ):
        _box(cid, built, "arena", pose, half, pieces)


def wall_segments(scene: Scene) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """The walls across the road as 2-D line segments (for distance measurements)."""
    out = []
    for wall in scene.walls:
        x, y, h = scene.track.point_at(wall.s)
        half = scene.track.lane_width + wall.extend
        nx, ny = -math.sin(h), math.cos(h)
        out.append(((x - half * nx, y - half * ny), (x + half * nx, y + half * ny)))
    return out
