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

import colorsys
import copy
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from imitcli.paths import scenes_dir
from imitcli.sim.looks import paint_colour, road_colour, verge_colour
from imitcli.sim.scene import TEXTURES, Scene
from imitcli.sim.scene_file import parse_yaml, scene_from_data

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


SAME_LANE_GAP_M = 0.9  # centre to centre along the road, two obstacles in one lane
OTHER_LANE_GAP_M = 1.9  # ... in different lanes: the autopilot can pass the one and return before the other


def _obstacles(rng: np.random.Generator, end: float, closed: bool, length: float) -> list[dict[str, Any]]:
    """Obstacles of random shape, size, colour, texture, lane and place in the lane, about one per
    1.4 m of road, in bends and straights alike, each far enough from the next that the autopilot
    can pass it (see the gaps above)."""
    wanted = int(rng.integers(1, max(2, round(end / 1.4)) + 1))
    out: list[dict[str, Any]] = []
    for s in sorted(rng.uniform(0.8, max(0.9, end - 0.6), size=wanted)):
        lane = "right" if rng.random() < 0.65 else "left"
        if any(_too_close(s, other, lane, closed, length) for other in out):
            continue
        if rng.random() < 0.6:
            shape, size = "box", [_round(rng.uniform(0.08, 0.35)), _round(rng.uniform(0.08, 0.28))]
        else:
            shape, d = "cylinder", _round(rng.uniform(0.08, 0.25))
            size = [d, d]
        size.append(_round(rng.uniform(0.07, 0.3)))
        room = max(0.0, 0.5 * (LANE_WIDTH - size[1]) - 0.01)  # the obstacle stays inside its lane
        ob: dict[str, Any] = {"s": _round(s), "lane": lane, "size": size, "offset": _round(rng.uniform(-room, room))}
        ob["shape"] = shape
        if rng.random() < 0.7:
            ob["colour"] = list(_any_colour(rng))
            ob["texture"] = str(rng.choice(TEXTURES))
        out.append(ob)
    return out


def _too_close(s: float, other: dict[str, Any], lane: str, closed: bool, length: float) -> bool:
    d = abs(s - other["s"])
    if closed:
        d = min(d, length - d)
    return d < (SAME_LANE_GAP_M if other["lane"] == lane else OTHER_LANE_GAP_M)


def _any_colour(rng: np.random.Generator) -> tuple[float, float, float]:
    """Any hue, from pale to deep, never so dark it vanishes in the shade."""
    r, g, b = colorsys.hsv_to_rgb(float(rng.uniform()), float(rng.uniform(0.0, 1.0)), float(rng.uniform(0.25, 1.0)))
    return (_round(r), _round(g), _round(b))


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
    obstacles = _obstacles(rng, end, closed, length)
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
    for ob in obstacles:  # now and then something beside an obstacle, on its side of the road
        if rng.random() < 0.3:
            d = _round(rng.uniform(0.08, 0.2))
            objects.append(
                {"s": ob["s"], "side": ob["lane"], "distance": _round(rng.uniform(0.05, 0.2)), "shape": "cylinder",
                 "size": [d, d, _round(rng.uniform(0.15, 0.35))], "colour": _colour(rng)}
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
    return dict(parse_yaml(path.read_text())["conditions"])


# Layout seeds by split, so that no test layout is ever one that pretraining or training drew
# (Procgen's disjoint level ranges): pretraining [0, 1e6), training [1e6, 2e6), testing [2e6, 3e6).
SPLITS = {"pretrain": 0, "train": 1_000_000, "test": 2_000_000}
SPLIT_SIZE = 1_000_000
TEMPLATE = "overtake"  # whose twelve named looks a layout carries


def layout_seeds(split: str, count: int, start: int = 0) -> list[int]:
    """The seeds of layouts ``start .. start + count - 1`` of a split (a ValueError past its range)."""
    if split not in SPLITS:
        raise ValueError(f"unknown layout split {split!r}; one of {', '.join(SPLITS)}")
    if start < 0 or count < 0 or start + count > SPLIT_SIZE:
        raise ValueError(f"layouts {start}..{start + count - 1} are outside the {split} split's {SPLIT_SIZE}")
    return [SPLITS[split] + start + k for k in range(count)]


def split_of(seed: int) -> str:
    """The split a layout seed belongs to."""
    for name, base in SPLITS.items():
        if base <= seed < base + SPLIT_SIZE:
            return name
    raise ValueError(f"layout seed {seed} is in no split")


def layout_data(seed: int, template: str | Path = TEMPLATE, right_loops: float = 0.5) -> dict[str, Any]:
    """Scene-file data of the layout with this seed; a closed loop turns right with probability
    ``right_loops`` (its own stream: the layout is otherwise the same)."""
    rng = np.random.default_rng([seed, 11])
    clockwise = bool(np.random.default_rng([seed, 12]).random() < right_loops)
    return random_scene_data(rng, template_conditions(template), f"layout_{seed}", clockwise)


def layout(seed: int, template: str | Path = TEMPLATE, right_loops: float = 0.5) -> Scene:
    """The layout with this seed, as a scene."""
    data = layout_data(seed, template, right_loops)
    return scene_from_data(data, Path(f"<{data['name']}>"))


def write_layout(seed: int, path: Path, template: str | Path = TEMPLATE, right_loops: float = 0.5) -> Path:
    """Write the layout with this seed as a scene file that ``scene.name=<path>`` opens and drives."""
    data = layout_data(seed, template, right_loops)
    data["description"] = f"procedural layout {seed} ({split_of(seed)} split; imitcli.sim.procedural)"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def expand_scene_names(names: list[str]) -> list[str]:
    """Scene lists with layouts by count: ``procedural:N`` is the first N test layouts and
    ``procedural:train:N`` the first N training layouts, as ``layout:<seed>`` names; other names stay.

    Raises:
        ValueError: a malformed ``procedural:`` entry (the message names it and the forms).
    """
    out: list[str] = []
    for name in names:
        if not str(name).startswith("procedural:"):
            out.append(str(name))
            continue
        parts = str(name).split(":")[1:]
        split, count = ("test", parts[0]) if len(parts) == 1 else (parts[0], parts[1] if len(parts) == 2 else "")
        if split not in ("test", "train") or not count.isdigit() or int(count) < 1:
            raise ValueError(f"{name}: give procedural:N (test layouts) or procedural:train:N, N >= 1")
        out += [f"layout:{seed}" for seed in layout_seeds(split, int(count))]
    return out


def random_scenes(count: int, seed: int, template: str | Path, right_loops: float = 0.0) -> list[Scene]:
    """``count`` pretraining layouts for the perception seed ``seed``, with the named conditions of
    ``template``; a closed loop turns right with probability ``right_loops``."""
    start = (seed * 1009) % (SPLIT_SIZE - count) if count < SPLIT_SIZE else 0
    return [layout(k, template, right_loops) for k in layout_seeds("pretrain", count, start)]
