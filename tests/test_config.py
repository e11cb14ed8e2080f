"""Config composition and validation: every mistake is one line naming the key."""

from __future__ import annotations

import pytest

from imitcli.commands.hydra_app import split_flags
from imitcli.config import DriveApp, compose
from imitcli.errors import ConfigError


def test_default_drive_config_composes() -> None:
    cfg = compose("drive", [])
    assert isinstance(cfg, DriveApp)
    assert (cfg.camera.width, cfg.camera.height) == (128, 128)
    assert cfg.scene.name == "overtake"


@pytest.mark.parametrize("scene", ["lane_keep", "brake_wall", "obstacle", "overtake"])
def test_every_scene_option_composes(scene: str) -> None:
    assert compose("drive", [f"scene={scene}"]).scene.name == scene


@pytest.mark.parametrize(
    ("override", "needle"),
    [
        ("camera.width=abc", "camera.width"),
        ("camera.width=3", "camera.width=3 is out of range"),
        ("camera.widht=64", "camera.widht"),
        ("+camera.widht=64", "camera.widht: unknown key"),
        ("scene=nowhere", "scene/nowhere"),
        ("expert.kind=human", "expert.kind='human' is not one of"),
        ("camera.renderer=opengl", "camera.renderer"),
        ("drive.frames=0", "drive.frames=0 is out of range"),
        ("expert.cruise_throttle=1.5", "expert.cruise_throttle"),
        ("camera.fov_deg=nan", "camera.fov_deg=nan is not a finite number"),
        ("expert.lookahead_m=inf", "expert.lookahead_m=inf is not a finite number"),
    ],
)
def test_bad_values_are_one_line_errors(override: str, needle: str) -> None:
    with pytest.raises(ConfigError) as info:
        compose("drive", [override])
    message = str(info.value)
    assert needle in message
    assert "\n" not in message


@pytest.mark.parametrize(
    ("command", "override", "needle"),
    [
        ("drive", "camera.width=abc", "camera.width"),
        ("drive", "scene=nowhere", "scene/nowhere"),
        ("drive", "+camera.widht=64", "camera.widht"),
        ("drive", "drive.frames=-5", "drive.frames"),
        ("train", "dagger.mixing=mixed", "dagger.mixing"),
        ("train", "backbone=resnet", "backbone/resnet"),
        ("train", "head.hidden=[0]", "head.hidden"),
        ("train", "dagger.iterations=0", "dagger.iterations"),
        ("train", "dagger.beta0=nan", "dagger.beta0=nan is not a finite number"),
        ("train", "backbone.mean=[0.5,inf,0.5]", "backbone.mean[1]=inf is not a finite number"),
        ("train", "dagger.scenes=procedural:train:4", "dagger.scenes: takes a list: write dagger.scenes=[...]"),
    ],
)
def test_bad_value_on_command_line_is_one_line(cli, command: str, override: str, needle: str) -> None:
    result = cli(command, override)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert result.stderr.strip().count("\n") == 0
    assert needle in result.stderr


def test_hydra_flags_are_not_overrides() -> None:
    flags, overrides = split_flags(["--cfg", "job", "scene=lane_keep", "-m"])
    assert flags == ["--cfg", "job", "-m"]
    assert overrides == ["scene=lane_keep"]
