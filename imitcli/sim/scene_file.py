"""Reading and validating ``scenes/*.yaml``: every mistake is one line naming the file and the key."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, NoReturn

import yaml
from shapely.geometry import Point

from imitcli.config import resolve_file
from imitcli.errors import SceneError
from imitcli.paths import scenes_dir
from imitcli.sim.scene import (
    RGB,
    SHAPES,
    SURFACES,
    TEXTURES,
    Arena,
    Condition,
    Markings,
    Obstacle,
    RoadsideObject,
    Scene,
    StartPose,
    Wall,
)
from imitcli.sim.track import Segment, Track

MIN_CONDITIONS = 10
# Physical bounds of the geometry: a typo such as a 1e9 m straight is refused before any sampling.
MAX_SEGMENT_M = 100.0  # a straight's length and an arc's radius
MAX_ARC_DEG = 360.0  # an arc's turn, in magnitude
MAX_TRACK_M = 500.0  # the whole centreline
MAX_SIZE_M = 5.0  # each of an obstacle's or a roadside object's length, width, height
CLOSE_TOLERANCE_M = 0.01
CLOSE_TOLERANCE_DEG = 1.0
_MISSING: Any = object()

_TOP_KEYS = {
    "name", "description", "track", "markings", "colours", "textures", "arena",
    "walls", "obstacles", "objects", "starts", "conditions",
}  # fmt: skip


class _Reader:
    """Typed access to a parsed YAML tree that reports the file and key path of a bad value."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, key: str, message: str) -> NoReturn:
        """Raise the one-line :class:`SceneError` for ``key``."""
        raise SceneError(f"{self.path}: {key}: {message}")

    def mapping(self, value: Any, key: str, allowed: set[str], required: tuple[str, ...] = ()) -> dict:
        """A mapping with only ``allowed`` keys and all ``required`` ones."""
        if not isinstance(value, dict):
            self.fail(key or "(top level)", f"expected a mapping, got {type(value).__name__}")
        for name in value:
            if name not in allowed:
                where = f"{key}.{name}" if key else str(name)
                self.fail(where, f"unknown key; allowed here: {', '.join(sorted(allowed))}")
        for name in required:
            if name not in value:
                self.fail(f"{key}.{name}" if key else name, "missing required key")
        return value

    def items(self, value: Any, key: str) -> list[Any]:
        """A list (``None`` counts as empty)."""
        if value is None:
            return []
        if not isinstance(value, list):
            self.fail(key, f"expected a list, got {type(value).__name__}")
        return value

    def number(
        self,
        m: dict,
        name: str,
        key: str,
        default: Any = _MISSING,
        low: float | None = None,
        positive: bool = False,
        high: float | None = None,
    ) -> float:
        """A finite float; ``positive`` requires > 0, ``low`` requires >= low, ``high`` <= high."""
        where = f"{key}.{name}"
        value = m.get(name, default)
        if value is _MISSING:
            self.fail(where, "missing required key")
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(where, f"expected a number, got {value!r}")
        if not math.isfinite(value):
            self.fail(where, f"expected a finite number, got {value!r}")
        if positive and value <= 0:
            self.fail(where, f"must be > 0, got {value}")
        if low is not None and value < low:
            self.fail(where, f"must be >= {low:g}, got {value}")
        if high is not None and value > high:
            self.fail(where, f"must be <= {high:g}, got {value}")
        return float(value)

    def choice(self, m: dict, name: str, key: str, choices: tuple[str, ...], default: Any = _MISSING) -> str:
        """One of ``choices``."""
        value = m.get(name, default)
        if value is _MISSING:
            self.fail(f"{key}.{name}", "missing required key")
        if value not in choices:
            self.fail(f"{key}.{name}", f"{value!r} is not one of: {', '.join(choices)}")
        return str(value)

    def flag(self, m: dict, name: str, key: str, default: bool) -> bool:
        """A boolean."""
        value = m.get(name, default)
        if not isinstance(value, bool):
            self.fail(f"{key}.{name}", f"expected true or false, got {value!r}")
        return value

    def triple(self, value: Any, key: str, unit: bool = False) -> tuple[float, float, float]:
        """Three finite numbers (``unit``: each in [0, 1], as for a colour)."""
        ok = isinstance(value, list) and len(value) == 3
        ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in value)
        if not ok:
            self.fail(key, f"expected a list of 3 finite numbers, got {value!r}")
        if unit and not all(0.0 <= v <= 1.0 for v in value):
            self.fail(key, f"colour components must be in [0, 1], got {value!r}")
        return float(value[0]), float(value[1]), float(value[2])

    def surface_map(self, value: Any, key: str, kind: str) -> dict[str, Any]:
        """A surface -> colour (``kind='colour'``) or surface -> texture mapping."""
        m = self.mapping(value or {}, key, set(SURFACES))
        if kind == "colour":
            return {name: self.triple(v, f"{key}.{name}", unit=True) for name, v in m.items()}
        return {name: self.choice(m, name, key, TEXTURES) for name in m}

    def size(self, value: Any, key: str) -> tuple[float, float, float]:
        """A box's length, width and height, each in (0, MAX_SIZE_M] metres."""
        size = self.triple(value, key)
        if not all(0.0 < v <= MAX_SIZE_M for v in size):
            self.fail(key, f"each of length, width, height must be in (0, {MAX_SIZE_M:g}] m, got {list(size)}")
        return size


LAYOUT = re.compile(r"^layout:(\d+)$")


def parse_yaml(text: str) -> Any:
    """``yaml.safe_load`` of ``text``, parsed by libyaml where PyYAML has it (about 8x faster: a
    command reads a dozen scene files before it starts). The data are the same: only the parser is
    in C, the safe constructor and the resolver are PyYAML's own. On an error the pure-Python
    parser parses again, so that the message is its own words, whichever parser is installed."""
    fast = getattr(yaml, "CSafeLoader", None)
    if fast is not None:
        try:
            return yaml.load(text, Loader=fast)
        except yaml.YAMLError:
            pass
    return yaml.safe_load(text)


def load_scene(name_or_path: str | Path) -> Scene:
    """Load and validate a shipped scene by name, a scene file by path, or ``layout:<seed>``: the
    procedural layout of that seed (:mod:`imitcli.sim.procedural`, the same scene every time).

    Raises:
        SceneError: one line naming the file and the key, for any malformed content.
    """
    match = LAYOUT.match(str(name_or_path))
    if match:
        from imitcli.sim.procedural import layout

        return layout(int(match.group(1)))
    path = resolve_file(str(name_or_path), scenes_dir())
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in scenes_dir().glob("*.yaml")))
        raise SceneError(f"{path}: scene file not found; shipped scenes: {known} (scene.name=NAME or a path)")
    try:
        data = parse_yaml(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise SceneError(
            f"{path}: not a text file (byte {exc.object[exc.start]:#04x} at offset {exc.start} is not UTF-8); "
            "a scene file is UTF-8 YAML"
        ) from None
    except OSError as exc:
        raise SceneError(f"{path}: cannot read it ({exc.strerror or type(exc).__name__})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else f"offset {getattr(exc, 'position', '?')}"
        problem = str(getattr(exc, "problem", None) or getattr(exc, "reason", None) or exc).splitlines()[0]
        raise SceneError(f"{path}: {where}: not valid YAML ({problem})") from None
    return _parse(_Reader(path), data, path)


def scene_from_data(data: Any, path: Path) -> Scene:
    """A scene from already-read scene-file data (``path`` names it in errors), with the file's checks."""
    return _parse(_Reader(path), data, path)


def _parse(r: _Reader, data: Any, path: Path) -> Scene:
    top = r.mapping(data, "", _TOP_KEYS, required=("track", "conditions", "starts"))
    track = _track(r, top["track"])
    colours = {**_DEFAULT_COLOURS, **r.surface_map(top.get("colours"), "colours", "colour")}
    scene = Scene(
        name=str(top.get("name", path.stem)),
        path=path,
        track=track,
        markings=_markings(r, top.get("markings") or {}),
        colours=colours,
        textures=r.surface_map(top.get("textures"), "textures", "texture"),
        arena=_arena(r, top.get("arena")),
        walls=[_wall(r, w, f"walls[{i}]", track) for i, w in enumerate(r.items(top.get("walls"), "walls"))],
        obstacles=[
            _obstacle(r, o, f"obstacles[{i}]", track) for i, o in enumerate(r.items(top.get("obstacles"), "obstacles"))
        ],
        objects=[_object(r, o, f"objects[{i}]", track) for i, o in enumerate(r.items(top.get("objects"), "objects"))],
        starts=[_start(r, s, f"starts[{i}]", track) for i, s in enumerate(r.items(top["starts"], "starts"))],
        conditions=_conditions(r, top["conditions"]),
        description=str(top.get("description", "")),
    )
    if not scene.starts:
        r.fail("starts", "at least one start pose is needed")
    return scene


_DEFAULT_COLOURS: dict[str, RGB] = {
    "road": (0.24, 0.24, 0.26),
    "verge": (0.36, 0.52, 0.30),
    "walls": (0.80, 0.76, 0.70),
    "arena": (0.62, 0.62, 0.68),
    "obstacles": (0.90, 0.45, 0.10),
    "objects": (0.55, 0.35, 0.20),
    "markings": (0.95, 0.95, 0.95),
}


def _track(r: _Reader, value: Any) -> Track:
    key = "track"
    m = r.mapping(value, key, {"closed", "lanes", "lane_width", "start", "segments"}, ("lane_width", "segments"))
    lanes = m.get("lanes", 2)
    if lanes != 2:
        r.fail("track.lanes", f"only 2 lanes are supported, got {lanes!r}")
    lane_width = r.number(m, "lane_width", key, positive=True)
    closed = r.flag(m, "closed", key, False)
    start = r.mapping(m.get("start") or {}, "track.start", {"x", "y", "heading_deg"})
    x0 = r.number(start, "x", "track.start", 0.0)
    y0 = r.number(start, "y", "track.start", 0.0)
    h0 = math.radians(r.number(start, "heading_deg", "track.start", 0.0))
    segments = [
        _segment(r, s, f"track.segments[{i}]", lane_width)
        for i, s in enumerate(r.items(m["segments"], "track.segments"))
    ]
    if not segments:
        r.fail("track.segments", "at least one segment is needed")
    total = sum(seg.length for seg in segments)
    if total > MAX_TRACK_M:
        r.fail("track.segments", f"the track is {total:g} m long; at most {MAX_TRACK_M:g} m are allowed")
    track = Track(segments, lane_width, (x0, y0), h0, closed=closed)
    if closed and (track.end_gap > CLOSE_TOLERANCE_M or math.degrees(track.end_heading_gap) > CLOSE_TOLERANCE_DEG):
        r.fail(
            "track.closed",
            f"the track is marked closed but ends {track.end_gap:.3f} m from its start with the heading "
            f"off by {math.degrees(track.end_heading_gap):.1f} deg; fix the segments or set closed: false",
        )
    if closed and not track.road.is_valid:
        r.fail("track.segments", "the road overlaps itself; make the loop wider or the radii larger")
    return track


def _segment(r: _Reader, value: Any, key: str, lane_width: float) -> Segment:
    m = r.mapping(value, key, {"type", "length", "radius", "angle_deg"}, ("type",))
    kind = r.choice(m, "type", key, ("straight", "arc"))
    if kind == "straight":
        r.mapping(m, key, {"type", "length"}, ("length",))
        return Segment("straight", r.number(m, "length", key, positive=True, high=MAX_SEGMENT_M))
    r.mapping(m, key, {"type", "radius", "angle_deg"}, ("radius", "angle_deg"))
    radius = r.number(m, "radius", key, positive=True, high=MAX_SEGMENT_M)
    if radius <= lane_width * 1.05:
        r.fail(f"{key}.radius", f"must exceed the road half width {lane_width:g} m, got {radius}")
    degrees = r.number(m, "angle_deg", key)
    if degrees == 0.0:
        r.fail(f"{key}.angle_deg", "must not be 0 (use a straight)")
    if abs(degrees) > MAX_ARC_DEG:
        r.fail(f"{key}.angle_deg", f"must be within +-{MAX_ARC_DEG:g} degrees, got {degrees}")
    angle = math.radians(degrees)
    return Segment("arc", radius * abs(angle), radius, angle)


def _markings(r: _Reader, value: Any) -> Markings:
    m = r.mapping(value, "markings", {"width", "dash", "gap", "centre", "edges"})
    return Markings(
        width=r.number(m, "width", "markings", 0.02, positive=True),
        dash=r.number(m, "dash", "markings", 0.12, positive=True),
        gap=r.number(m, "gap", "markings", 0.12, low=0.0),
        centre=r.flag(m, "centre", "markings", True),
        edges=r.flag(m, "edges", "markings", True),
    )


def _arena(r: _Reader, value: Any) -> Arena | None:
    if value is None or value is False:
        return None
    m = r.mapping(value, "arena", {"margin", "height", "thickness"})
    return Arena(
        margin=r.number(m, "margin", "arena", 0.6, positive=True),
        height=r.number(m, "height", "arena", 0.3, positive=True),
        thickness=r.number(m, "thickness", "arena", 0.05, positive=True),
    )


def _s_on_track(r: _Reader, m: dict, key: str, track: Track) -> float:
    s = r.number(m, "s", key, low=0.0)
    if s > track.length:
        r.fail(f"{key}.s", f"{s} is beyond the end of the track (length {track.length:.2f} m)")
    return s


def _wall(r: _Reader, value: Any, key: str, track: Track) -> Wall:
    m = r.mapping(value, key, {"s", "height", "thickness", "extend"}, ("s",))
    return Wall(
        s=_s_on_track(r, m, key, track),
        height=r.number(m, "height", key, 0.3, positive=True),
        thickness=r.number(m, "thickness", key, 0.05, positive=True),
        extend=r.number(m, "extend", key, 0.3, low=0.0),
    )


def _obstacle(r: _Reader, value: Any, key: str, track: Track) -> Obstacle:
    m = r.mapping(value, key, {"s", "lane", "size", "offset", "shape", "colour", "texture"}, ("s", "lane", "size"))
    size = r.size(m["size"], f"{key}.size")
    shape = r.choice(m, "shape", key, SHAPES, "box")
    if shape == "cylinder" and size[0] != size[1]:
        r.fail(f"{key}.size", f"a cylinder's length and width are its diameter; got {size[0]} and {size[1]}")
    ob = Obstacle(
        s=_s_on_track(r, m, key, track),
        lane=r.choice(m, "lane", key, ("right", "left")),
        length=size[0],
        width=size[1],
        height=size[2],
        offset=r.number(m, "offset", key, 0.0),
        shape=shape,
        colour=r.triple(m["colour"], f"{key}.colour", unit=True) if "colour" in m else None,
        texture=r.choice(m, "texture", key, TEXTURES) if "texture" in m else None,
    )
    x, y, _ = track.point_at(ob.s, ob.lateral(track.lane_width))
    if abs(ob.lateral(track.lane_width)) + 0.5 * ob.width > track.lane_width or not track.road.contains(Point(x, y)):
        r.fail(f"{key}.offset", "the obstacle lies (partly) off the road; move it into its lane")
    return ob


def _object(r: _Reader, value: Any, key: str, track: Track) -> RoadsideObject:
    m = r.mapping(value, key, {"s", "side", "distance", "shape", "size", "colour"}, ("s", "side", "size"))
    size = r.size(m["size"], f"{key}.size")
    colour = r.triple(m["colour"], f"{key}.colour", unit=True) if "colour" in m else (0.55, 0.35, 0.20)
    return RoadsideObject(
        s=_s_on_track(r, m, key, track),
        side=r.choice(m, "side", key, ("left", "right")),
        distance=r.number(m, "distance", key, 0.15, low=0.0),
        shape=r.choice(m, "shape", key, SHAPES, "box"),
        size=size,
        colour=colour,
    )


def _start(r: _Reader, value: Any, key: str, track: Track) -> StartPose:
    m = r.mapping(value, key, {"s", "offset", "heading_deg"}, ("s",))
    offset = r.number(m, "offset", key, 0.0)
    if abs(offset - 0.5 * track.lane_width) > track.lane_width:
        r.fail(f"{key}.offset", f"{offset} m from the right-lane centre is off the road")
    return StartPose(s=_s_on_track(r, m, key, track), offset=offset, heading_deg=r.number(m, "heading_deg", key, 0.0))


_CONDITION_KEYS = {
    "light_direction", "light_colour", "ambient", "diffuse", "specular", "shadow", "sky",
    "brightness", "colours", "textures",
}  # fmt: skip


def _conditions(r: _Reader, value: Any) -> dict[str, Condition]:
    if not isinstance(value, dict):
        r.fail("conditions", f"expected a mapping of named conditions, got {type(value).__name__}")
    if len(value) < MIN_CONDITIONS:
        r.fail("conditions", f"at least {MIN_CONDITIONS} named conditions are needed, got {len(value)}")
    return {str(name): _condition(r, c, f"conditions.{name}") for name, c in value.items()}


def _condition(r: _Reader, value: Any, key: str) -> Condition:
    m = r.mapping(value or {}, key, _CONDITION_KEYS)
    base = Condition()
    direction = r.triple(m.get("light_direction", list(base.light_direction)), f"{key}.light_direction")
    if math.hypot(*direction) == 0:
        r.fail(f"{key}.light_direction", "must not be the zero vector")
    return Condition(
        light_direction=direction,
        light_colour=r.triple(m.get("light_colour", list(base.light_colour)), f"{key}.light_colour", unit=True),
        ambient=r.number(m, "ambient", key, base.ambient, low=0.0),
        diffuse=r.number(m, "diffuse", key, base.diffuse, low=0.0),
        specular=r.number(m, "specular", key, base.specular, low=0.0),
        shadow=r.flag(m, "shadow", key, base.shadow),
        sky=r.triple(m.get("sky", list(base.sky)), f"{key}.sky", unit=True),
        brightness=r.number(m, "brightness", key, base.brightness, positive=True),
        colours=r.surface_map(m.get("colours"), f"{key}.colours", "colour"),
        textures=r.surface_map(m.get("textures"), f"{key}.textures", "texture"),
    )
