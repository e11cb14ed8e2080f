"""The scene: a track with its markings, colours, walls, obstacles, objects, start poses and conditions.

A :class:`Scene` is plain data read from a ``scenes/*.yaml`` file by
:func:`imitcli.sim.scene_file.load_scene`; the pybullet world is built from it by
:mod:`imitcli.sim.build`. Lengths are metres, angles in the file are degrees, colours are RGB in
[0, 1]. See :mod:`imitcli.sim.track` for the s / lateral convention.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from imitcli.sim.track import Track

RGB = tuple[float, float, float]
SURFACES = ("road", "verge", "walls", "arena", "obstacles", "objects", "markings")
TEXTURES = ("plain", "noise", "checker", "stripes", "gravel")
SHAPES = ("box", "cylinder")


@dataclass(frozen=True)
class Markings:
    """Painted lines: a dashed centre line and solid edge lines."""

    width: float = 0.02
    dash: float = 0.12
    gap: float = 0.12
    centre: bool = True
    edges: bool = True


@dataclass(frozen=True)
class Arena:
    """A rectangle of walls around the whole track, ``margin`` outside the road."""

    margin: float = 0.6
    height: float = 0.3
    thickness: float = 0.05


@dataclass(frozen=True)
class Wall:
    """A wall across the road at arc length ``s`` (e.g. where a road ends)."""

    s: float
    height: float = 0.3
    thickness: float = 0.05
    extend: float = 0.3  # how far it reaches beyond each road edge


@dataclass(frozen=True)
class Obstacle:
    """A static box or cylinder on the road: centred at ``s`` in a lane (plus a lateral ``offset``).

    A cylinder's diameter is its ``length`` and ``width`` alike. ``colour`` and ``texture`` (None:
    the scene's obstacle colour and texture) give one obstacle its own look.
    """

    s: float
    lane: str  # "right" (the driving lane) or "left"
    length: float
    width: float
    height: float
    offset: float = 0.0
    shape: str = "box"
    colour: RGB | None = None
    texture: str | None = None

    def lateral(self, lane_width: float) -> float:
        """Lateral position of its centre (positive left)."""
        return (-0.5 if self.lane == "right" else 0.5) * lane_width + self.offset


@dataclass(frozen=True)
class RoadsideObject:
    """A box or cylinder beside the road, ``distance`` from the road edge on one side."""

    s: float
    side: str  # "left" or "right"
    distance: float
    shape: str  # "box" or "cylinder"
    size: tuple[float, float, float]  # length, width, height (cylinder: diameter, diameter, height)
    colour: RGB = (0.6, 0.4, 0.2)

    def lateral(self, lane_width: float) -> float:
        """Lateral position of its centre (positive left)."""
        sign = 1.0 if self.side == "left" else -1.0
        return sign * (lane_width + self.distance + 0.5 * self.size[1])


@dataclass(frozen=True)
class StartPose:
    """A start pose in track coordinates: lateral offset from the right-lane centre, heading error."""

    s: float
    offset: float = 0.0
    heading_deg: float = 0.0


@dataclass(frozen=True)
class Condition:
    """Lighting and appearance: pybullet light parameters plus colour and texture changes."""

    light_direction: tuple[float, float, float] = (0.3, 0.2, 1.0)
    light_colour: RGB = (1.0, 1.0, 1.0)
    ambient: float = 0.6
    diffuse: float = 0.35
    specular: float = 0.05
    shadow: bool = False
    sky: RGB = (0.70, 0.80, 0.95)
    brightness: float = 1.0  # overall exposure applied to the rendered frame
    colours: dict[str, RGB] = field(default_factory=dict)  # surface -> replacement colour
    textures: dict[str, str] = field(default_factory=dict)  # surface -> texture kind


@dataclass
class Scene:
    """Everything a scene file describes, with its track geometry already built."""

    name: str
    path: Path
    track: Track
    markings: Markings
    colours: dict[str, RGB]
    textures: dict[str, str]
    arena: Arena | None
    walls: list[Wall]
    obstacles: list[Obstacle]
    objects: list[RoadsideObject]
    starts: list[StartPose]
    conditions: dict[str, Condition]
    description: str = ""

    @property
    def condition_names(self) -> list[str]:
        """Names of the scene's conditions, in file order."""
        return list(self.conditions)

    @property
    def lane_width(self) -> float:
        """Width of one lane (m)."""
        return self.track.lane_width

    def condition(self, name: str) -> Condition:
        """The named condition, or a :class:`SceneError` listing the known names."""
        from imitcli.errors import SceneError

        if name not in self.conditions:
            known = ", ".join(self.conditions)
            raise SceneError(
                f"{self.path}: conditions: scene.condition={name!r} is not a condition of this scene; "
                f"pick one of: {known}"
            )
        return self.conditions[name]
