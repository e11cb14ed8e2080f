"""Scene files: the shipped ones load; each bad one is a one-line error naming the file and the key."""

from __future__ import annotations

import copy
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import pytest
import yaml

from imitcli.errors import SceneError
from imitcli.paths import scenes_dir
from imitcli.sim import load_scene

SHIPPED = ("lane_keep", "brake_wall", "obstacle", "overtake")


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenes_load_with_ten_conditions(name: str) -> None:
    scene = load_scene(name)
    assert len(scene.condition_names) >= 10
    assert scene.lane_width == pytest.approx(0.45)
    assert scene.starts


def test_scene_contents_match_the_paper_tasks() -> None:
    assert load_scene("lane_keep").track.closed and not load_scene("lane_keep").obstacles
    wall = load_scene("brake_wall")
    assert not wall.track.closed and len(wall.walls) == 1
    assert [ob.lane for ob in load_scene("obstacle").obstacles] == ["right"]
    overtake = load_scene("overtake")
    assert overtake.track.closed and len(overtake.obstacles) >= 3
    assert all(ob.lane == "right" for ob in overtake.obstacles)


def _set(path: tuple[Any, ...], value: Any) -> Callable[[dict], None]:
    def edit(data: dict) -> None:
        node = data
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value

    return edit


def _drop_conditions(data: dict) -> None:
    data["conditions"] = dict(list(data["conditions"].items())[:4])


def _unclose(data: dict) -> None:
    data["track"]["segments"][0]["length"] = 2.0


# (what is wrong, edit of obstacle.yaml, text the one-line message must contain)
BAD: list[tuple[str, Callable[[dict], None], str]] = [
    ("unknown top-level key", _set(("lighting",), 1), "lighting: unknown key"),
    ("unknown key in a segment", _set(("track", "segments", 1, "radious"), 0.9), "track.segments[1].radious"),
    ("negative radius", _set(("track", "segments", 1, "radius"), -0.9), "track.segments[1].radius: must be > 0"),
    ("obstacle off the road", _set(("obstacles", 0, "offset"), -0.3), "obstacles[0].offset"),
    ("obstacle beyond the end", _set(("obstacles", 0, "s"), 99.0), "obstacles[0].s"),
    ("closed track that does not close", _unclose, "track.closed"),
    ("wrong type", _set(("track", "lane_width"), "wide"), "track.lane_width: expected a number"),
    ("wrong lane name", _set(("obstacles", 0, "lane"), "middle"), "obstacles[0].lane"),
    ("colour out of range", _set(("colours", "road"), [2, 0, 0]), "colours.road"),
    ("unknown texture", _set(("conditions", "noon", "textures"), {"road": "plaid"}), "conditions.noon.textures.road"),
    ("too few conditions", _drop_conditions, "conditions: at least 10"),
]


def write_bad(tmp_path: Path, edit: Callable[[dict], None]) -> Path:
    data = copy.deepcopy(yaml.safe_load((scenes_dir() / "obstacle.yaml").read_text()))
    edit(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.mark.parametrize(("what", "edit", "needle"), BAD, ids=[b[0] for b in BAD])
def test_bad_scene_is_one_line_naming_file_and_key(tmp_path: Path, what: str, edit, needle: str) -> None:
    path = write_bad(tmp_path, edit)
    with pytest.raises(SceneError) as info:
        load_scene(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ")
    assert needle in message
    assert "\n" not in message


def test_libyamls_parse_of_every_scene_file_is_pyyamls_and_errors_keep_pyyamls_words() -> None:
    from imitcli.sim.scene_file import parse_yaml

    assert yaml.__with_libyaml__, "PyYAML's wheel has libyaml here; without it the fast parser is never tried"
    files = sorted(scenes_dir().glob("*.yaml")) + sorted((Path(__file__).parent / "scenes").glob("*.yaml"))
    assert len(files) >= 6
    for path in files:
        text = path.read_text(encoding="utf-8")
        assert parse_yaml(text) == yaml.safe_load(text), path
    with pytest.raises(yaml.YAMLError) as fast:
        parse_yaml("track: [1, 2\n")
    assert fast.value.problem == "expected ',' or ']', but got '<stream end>'"  # libyaml: "did not find expected ..."


def test_invalid_yaml_and_missing_file(tmp_path: Path) -> None:
    broken = tmp_path / "broken.yaml"
    broken.write_text("track: [1, 2\n")
    with pytest.raises(SceneError, match="not valid YAML"):
        load_scene(broken)
    with pytest.raises(SceneError, match="scene file not found; shipped scenes: brake_wall"):
        load_scene(tmp_path / "nowhere.yaml")


@pytest.mark.parametrize(("what", "edit", "needle"), BAD[:6], ids=[b[0] for b in BAD[:6]])
def test_bad_scene_on_the_command_line(cli, tmp_path: Path, what: str, edit, needle: str) -> None:
    path = write_bad(tmp_path, edit)
    result = cli("drive", f"scene.name={path}", "drive.frames=5", f"hydra.run.dir={tmp_path / 'run'}")
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    lines = [ln for ln in result.stderr.splitlines() if ln.strip() and "pybullet build time" not in ln]
    assert len(lines) == 1 and str(path) in lines[0] and needle in lines[0]


def test_unknown_condition_on_the_command_line(cli, tmp_path: Path) -> None:
    result = cli("drive", "scene=lane_keep", "scene.condition=sunny", f"hydra.run.dir={tmp_path}")
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert "scene.condition='sunny' is not a condition" in result.stderr
    assert "lane_keep.yaml" in result.stderr


def test_drive_writes_video_csv_and_plot(cli, tmp_path: Path) -> None:
    result = cli("drive", "scene=lane_keep", "drive.frames=200", f"hydra.run.dir={tmp_path}")
    assert result.returncode == 0, result.stderr
    assert "AEF" in result.stdout and "x2 other lane" in result.stdout
    cap = cv2.VideoCapture(str(tmp_path / "drive.avi"))
    count = 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        assert frame.shape == (128, 128, 3)
        count += 1
    cap.release()
    assert count == 200
    rows = (tmp_path / "frames.csv").read_text().splitlines()
    assert rows[0] == "frame,t,x,y,yaw,steer,throttle,expert_steer,expert_throttle,x1,x2,x3"
    assert len(rows) == 201
    png = (tmp_path / "trajectory.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_drive_mp4(cli, tmp_path: Path) -> None:
    result = cli(
        "drive", "scene=overtake", "camera=small", "drive.frames=30", "drive.video_format=mp4",
        f"hydra.run.dir={tmp_path}",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    cap = cv2.VideoCapture(str(tmp_path / "drive.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 30
    assert (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))) == (32, 32)
    cap.release()
