"""Random looks: appearance randomisation of a scene for pretraining a perception that carries over.

A look is a :class:`Condition` drawn at random: light direction, colour and coefficients, shadows,
sky and exposure, and the colour and texture of every surface (road, verge, markings, walls, arena,
obstacles, roadside objects). Geometry is untouched, so the scene-state targets of a pose are the
same under every look; what a hypervector has to learn is what stays when the look changes.

The ranges are wide on purpose (dark, bright, warm, cold, grey and coloured roads, faded or yellow
paint) but keep what a camera on a road shows: markings lighter than the road, a road that differs
from its verge. Named conditions are never drawn here, so a held-out condition stays held out:
:func:`resolve_conditions` says which named ones a perception trains on and which it holds out.
"""

from __future__ import annotations

import colorsys
import math

import numpy as np

from imitcli.config import PerceptionConfig
from imitcli.errors import ConfigError
from imitcli.sim.scene import RGB, TEXTURES, Condition


def _hsv(rng: np.random.Generator, hue: tuple[float, float], sat: tuple[float, float], val: tuple[float, float]) -> RGB:
    r, g, b = colorsys.hsv_to_rgb(float(rng.uniform(*hue)) % 1.0, float(rng.uniform(*sat)), float(rng.uniform(*val)))
    return (round(r, 4), round(g, 4), round(b, 4))


def road_colour(rng: np.random.Generator) -> RGB:
    """Asphalt, concrete, gravel or a painted floor: mostly grey, now and then tinted."""
    return _hsv(rng, (0.0, 1.0), (0.0, 0.25), (0.08, 0.6))


def verge_colour(rng: np.random.Generator, road: RGB) -> RGB:
    """Grass, soil, sand, a carpet: any hue; re-drawn until it differs from the road."""
    colour = road
    for _ in range(20):
        colour = _hsv(rng, (0.0, 1.0), (0.1, 0.8), (0.12, 0.85))
        if float(np.abs(np.subtract(colour, road)).sum()) > 0.25:
            break
    return colour


def paint_colour(rng: np.random.Generator, road: RGB) -> RGB:
    """White, cream or yellow paint, bright or faded, always lighter than the road."""
    lightest = max(road)
    value = float(rng.uniform(max(0.55, lightest + 0.2), 1.0)) if lightest < 0.8 else 1.0
    return _hsv(rng, (0.1, 0.18), (0.0, 0.5), (value, value))


def random_look(rng: np.random.Generator) -> Condition:
    """A random condition (see the module docstring); the same generator state gives the same look."""
    azimuth = float(rng.uniform(0.0, 2.0 * math.pi))
    elevation = float(rng.uniform(0.15, 1.5))
    direction = (
        round(math.cos(elevation) * math.cos(azimuth), 4),
        round(math.cos(elevation) * math.sin(azimuth), 4),
        round(math.sin(elevation), 4),
    )
    tint = rng.uniform(0.6, 1.0, size=3)
    light_colour = tuple(round(float(v), 4) for v in tint / tint.max())
    road = road_colour(rng)
    surfaces = {
        "road": road,
        "verge": verge_colour(rng, road),
        "markings": paint_colour(rng, road),
        "walls": _hsv(rng, (0.0, 1.0), (0.0, 0.7), (0.2, 0.95)),
        "arena": _hsv(rng, (0.0, 1.0), (0.0, 0.6), (0.2, 0.95)),
        "obstacles": _hsv(rng, (0.0, 1.0), (0.3, 1.0), (0.3, 1.0)),
    }
    if rng.random() < 0.5:
        surfaces["objects"] = _hsv(rng, (0.0, 1.0), (0.2, 1.0), (0.2, 1.0))
    textures = {name: str(rng.choice(TEXTURES)) for name in ("road", "verge", "walls", "arena", "obstacles")}
    return Condition(
        light_direction=direction,  # type: ignore[arg-type]
        light_colour=light_colour,  # type: ignore[arg-type]
        ambient=round(float(rng.uniform(0.15, 0.85)), 4),
        diffuse=round(float(rng.uniform(0.1, 0.65)), 4),
        specular=round(float(rng.uniform(0.0, 0.4)), 4),
        shadow=bool(rng.random() < 0.2),
        sky=_hsv(rng, (0.0, 1.0), (0.0, 0.6), (0.05, 1.0)),
        brightness=round(float(np.exp(rng.uniform(math.log(0.55), math.log(1.35)))), 4),
        colours=surfaces,
        textures=textures,
    )


def resolve_conditions(cfg: PerceptionConfig) -> tuple[list[str], list[str]]:
    """(training conditions, held-out conditions) of a perception config.

    ``conditions: null`` takes every condition of the first scene; the last ``holdout_conditions``
    of the list are held out for the R^2 report.
    """
    from imitcli.sim.scene_file import load_scene

    if not cfg.scenes:
        raise ConfigError("config error: perception.scenes is empty; name at least one scene")
    names = list(cfg.conditions) if cfg.conditions else load_scene(cfg.scenes[0]).condition_names
    for scene_name in cfg.scenes:
        missing = sorted(set(names) - set(load_scene(scene_name).condition_names))
        if missing:
            raise ConfigError(f"config error: perception.conditions: scene {scene_name} has no {missing[0]!r}")
    if cfg.holdout_conditions >= len(names):
        raise ConfigError(
            f"config error: perception.holdout_conditions={cfg.holdout_conditions} leaves no training "
            f"condition out of {len(names)}"
        )
    split = len(names) - cfg.holdout_conditions
    return names[:split], names[split:]
