"""Random track scenes for pretraining: road layouts beyond the shipped four.

A perception trained on four layouts can read the robot's state from where the arena walls and
roadside objects stand in them; on a new layout that cue is gone. Random scenes take it away:
open roads of random straights and bends (half of them ending at a wall), rounded rectangles and
stadium loops of random size, with random obstacles, roadside objects, markings and colours. Every
shipped loop turns left; a share ``right_loops`` of the random ones turns right (driven clockwise),
so the bends ahead are not all of one hand. Each scene carries the named conditions of a template
scene, so pretraining can still render them.

Scenes are built as scene-file data and parsed by the scene reader, so they obey every rule a
scene file does; the same generator state gives the same scene.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from imitcli.paths import scenes_dir
from imitcli.sim.looks import paint_colour, road_colour, verge_colour
from imitcli.sim.scene import TEXTURES, Scene
from imitcli.sim.scene_file import scene_from_data

LANE_WIDTH = 0.45  # the robot's lane, as in every shipped scene: the lateral target keeps its meaning


def _round(value: float) -> float:
    return round(float(value), 3)


def _colour(rng: np.random.Generator) -> list[float]:
    return [_round(v) for v in rng.uniform(0.1, 0.95, size=3)]


def _open_segments(rng: np.random.Generator) -> list[dict[str, Any]]:
    segments: list[dict[str, Any]] = [{"type": "straight", "length": _round(rng.uniform(1.2, 2.2))}]
    turned = 0.0
    for _ in range(int(rng.integers(3, 6))):
        if rng.random() < 0.35:
            segments.append({"type": "straight", "length": _round(rng.uniform(0.6, 2.5))})
            continue
        angle = float(rng.uniform(30.0, 110.0)) * (1 if rng.random() < 0.5 else -1)
        if abs(turned + angle) > 150.0:  # keep the road from curling back onto itself
            angle = -angle
        turned += angle
        segments.append({"type": "arc", "radius": _round(rng.uniform(0.8, 2.5)), "angle_deg": _round(angle)})
    segments.append({"type": "straight", "length": _round(rng.uniform(1.0, 2.0))})
    return segments


def _closed_segments(rng: np.random.Generator, clockwise: bool) -> list[dict[str, Any]]:
    turn = -1 if clockwise else 1
    radius = _round(rng.uniform(0.7, 1.6))
    a = _round(rng.uniform(1.5, 5.0))
    if rng.random() < 0.5:  # stadium
        return [
            {"type": "straight", "length": a},
            {"type": "arc", "radius": radius, "angle_deg": 180 * turn},
            {"type": "straight", "length": a},
            {"type": "arc", "radius": radius, "angle_deg": 180 * turn},
        ]
    b = _round(rng.uniform(1.0, 4.0))
    corner = {"type": "arc", "radius": radius, "angle_deg": 90 * turn}
    return [
        {"type": "straight", "length": a}, corner, {"type": "straight", "length": b}, corner,
        {"type": "straight", "length": a}, corner, {"type": "straight", "length": b}, corner,
    ]  # fmt: skip


def _length(segments: list[dict[str, Any]]) -> float:
    total = 0.0
    for s in segments:
        total += s["length"] if s["type"] == "straight" else s["radius"] * abs(np.radians(s["angle_deg"]))
    return total


def random_scene_data(
    rng: np.random.Generator, conditions: dict[str, Any], name: str, clockwise: bool = False
) -> dict[str, Any]:
    """Scene-file data of one random scene with the given named ``conditions`` (raw scene-file data);
    ``clockwise``: a closed loop turns right."""
    closed = bool(rng.random() < 0.4)
    segments = _closed_segments(rng, clockwise) if closed else _open_segments(rng)
    length = _length(segments)
    walls: list[dict[str, Any]] = []
    end = length
    if not closed and rng.random() < 0.5:
        end = length - 0.3
        walls.append({"s": _round(end), "height": 0.3, "thickness": 0.05, "extend": 0.3})
    obstacles: list[dict[str, Any]] = []
    for s in sorted(rng.uniform(1.0, max(1.1, end - 1.0), size=int(rng.integers(0, 4)))):
        if obstacles and s - obstacles[-1]["s"] < 1.2:
            continue
        size = [_round(rng.uniform(0.15, 0.3)), _round(rng.uniform(0.1, 0.2)), _round(rng.uniform(0.1, 0.2))]
        lane = "right" if rng.random() < 0.8 else "left"
        obstacles.append({"s": _round(s), "lane": lane, "size": size})
    objects: list[dict[str, Any]] = []
    for s in rng.uniform(0.3, max(0.4, end - 0.3), size=int(rng.integers(0, 5))):
        shape = "box" if rng.random() < 0.5 else "cylinder"
        d = _round(rng.uniform(0.08, 0.2))
        size = [d, d, _round(rng.uniform(0.15, 0.35))] if shape == "cylinder" else [
            _round(rng.uniform(0.1, 0.3)), _round(rng.uniform(0.1, 0.2)), _round(rng.uniform(0.1, 0.3))
        ]  # fmt: skip
        side = "left" if rng.random() < 0.5 else "right"
        objects.append(
            {"s": _round(s), "side": side, "distance": _round(rng.uniform(0.1, 0.4)), "shape": shape,
             "size": size, "colour": _colour(rng)}
        )  # fmt: skip
    surfaces = ("road", "verge", "walls", "arena", "obstacles")
    colours = {s: _colour(rng) for s in surfaces}
    road = road_colour(rng)
    colours.update(
        {"road": list(road), "verge": list(verge_colour(rng, road)), "markings": list(paint_colour(rng, road))}
    )
    return {
        "name": name,
        "description": "a random scene for pretraining (imitcli.sim.procedural)",
        "track": {"closed": closed, "lanes": 2, "lane_width": LANE_WIDTH, "segments": segments},
        "markings": {
            "width": _round(rng.uniform(0.015, 0.03)),
            "dash": _round(rng.uniform(0.06, 0.25)),
            "gap": _round(rng.uniform(0.06, 0.25)),
            "centre": bool(rng.random() < 0.9),
            "edges": bool(rng.random() < 0.9),
        },
        "colours": colours,
        "textures": {s: str(rng.choice(TEXTURES)) for s in surfaces},
        "arena": {"margin": _round(rng.uniform(0.3, 1.0)), "height": _round(rng.uniform(0.2, 0.5)), "thickness": 0.05}
        if rng.random() < 0.8
        else None,
        "walls": walls,
        "obstacles": obstacles,
        "objects": objects,
        "starts": [{"s": 0.3}],
        "conditions": copy.deepcopy(conditions),
    }


def template_conditions(template: str | Path) -> dict[str, Any]:
    """The raw ``conditions`` of a scene file (a shipped name or a path)."""
    path = Path(template)
    if not path.suffix:
        path = scenes_dir() / f"{template}.yaml"
    return dict(yaml.safe_load(path.read_text())["conditions"])


def random_scenes(count: int, seed: int, template: str | Path, right_loops: float = 0.0) -> list[Scene]:
    """``count`` random scenes with the named conditions of ``template``, seeded by ``seed``; a closed
    loop turns right with probability ``right_loops`` (its own stream: the layouts stay the same)."""
    conditions = template_conditions(template)
    scenes = []
    for k in range(count):
        rng = np.random.default_rng([seed, 11, k])
        clockwise = bool(np.random.default_rng([seed, 12, k]).random() < right_loops)
        name = f"random_{seed}_{k}"
        scenes.append(scene_from_data(random_scene_data(rng, conditions, name, clockwise), Path(f"<{name}>")))
    return scenes
