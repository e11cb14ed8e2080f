"""Top-down plots of a scene: road, lanes, markings, walls, obstacles and driven trajectories."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import PathPatch
from matplotlib.patches import Polygon as PolygonPatch
from matplotlib.path import Path as MplPath
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient

from imitcli.sim.build import wall_segments
from imitcli.sim.scene import Scene
from imitcli.storage import atomic_path

_CORNERS = ((1, 1), (-1, 1), (-1, -1), (1, -1))


def _fill(ax: Axes, geom: BaseGeometry, colour: tuple[float, ...], zorder: int) -> None:
    """Fill a shapely polygon (or the parts of a multipolygon), holes left empty."""
    for part in getattr(geom, "geoms", [geom]):
        # Exterior counter-clockwise and holes clockwise, so the non-zero fill rule leaves holes open.
        part = orient(part, 1.0)
        rings = [np.asarray(part.exterior.coords), *(np.asarray(r.coords) for r in part.interiors)]
        path = MplPath.make_compound_path(*(MplPath(r, closed=True) for r in rings))
        ax.add_patch(PathPatch(path, facecolor=colour, edgecolor="none", zorder=zorder))


def draw_scene(ax: Axes, scene: Scene) -> None:
    """Draw the road with its lanes, the centre line, walls and obstacles onto ``ax``."""
    track = scene.track
    _fill(ax, track.other_lane, (0.80, 0.80, 0.82), 1)
    _fill(ax, track.right_lane, (0.70, 0.74, 0.80), 1)
    for lateral, style in ((-track.lane_width, "-"), (0.0, "--"), (track.lane_width, "-")):
        line = track.offset(lateral)
        ax.plot(line[:, 0], line[:, 1], style, color="0.35", linewidth=0.8, zorder=2)
    for (x0, y0), (x1, y1) in wall_segments(scene):
        ax.plot([x0, x1], [y0, y1], color="firebrick", linewidth=3, zorder=3)
    for ob in scene.obstacles:
        x, y, h = track.point_at(ob.s, ob.lateral(track.lane_width))
        c, s = np.cos(h), np.sin(h)
        hl, hw = ob.length / 2, ob.width / 2
        pts = [(x + c * a * hl - s * b * hw, y + s * a * hl + c * b * hw) for a, b in _CORNERS]
        ax.add_patch(PolygonPatch(pts, closed=True, color="darkorange", zorder=3))
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def plot_trajectories(
    scene: Scene,
    trajectories: Sequence[tuple[str, np.ndarray]],
    path: Path,
    title: str = "",
    colours: Sequence[str] | None = None,
) -> Path:
    """Write a top-down plot of ``scene`` with labelled (N, 2+) x, y trajectories to ``path``.

    ``colours``: one matplotlib colour per trajectory (default: the colour cycle); a label that
    starts with ``_`` stays out of the legend, so several episodes of one policy share an entry.
    """
    # A bare Figure (no pyplot): no global backend state, safe in headless runs and threads.
    fig = Figure(figsize=(7, 5), dpi=120)
    ax = fig.add_subplot()
    draw_scene(ax, scene)
    for k, (label, xy) in enumerate(trajectories):
        style: dict[str, Any] = {"color": colours[k]} if colours is not None else {}
        ax.plot(xy[:, 0], xy[:, 1], linewidth=1.2, label=label, zorder=4, **style)
        ax.plot(xy[0, 0], xy[0, 1], "o", markersize=4, color="black", zorder=5)
    if trajectories:
        ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title or f"{scene.name}: trajectory (right lane blue-grey, driving direction = increasing s)")
    fig.tight_layout()
    with atomic_path(Path(path)) as tmp:
        fig.savefig(tmp, format=Path(path).suffix.lstrip(".") or "png")
    return path
