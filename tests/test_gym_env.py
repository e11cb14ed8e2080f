"""The registered gymnasium env: ids, reset options, collisions, the callable expert, and info's AEF."""

from __future__ import annotations

import csv
import json
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import imitcli.envs
from imitcli.errors import ConfigError, SceneError
from imitcli.sim.env import ImitEnv

from .conftest import REPO

SMALL = {"camera": "small"}


def test_one_id_per_shipped_scene() -> None:
    gym.register_envs(imitcli.envs)
    shipped = sorted(p.stem for p in (REPO / "scenes").glob("*.yaml"))
    ids = sorted(k for k in gym.registry if k.startswith("imitcli/"))
    assert ids == sorted(imitcli.envs.env_id(s) for s in shipped)
    assert "imitcli/Overtake-v0" in ids and "imitcli/LaneKeep-v0" in ids
    env = gym.make("imitcli/BrakeWall-v0", **SMALL)
    assert env.unwrapped.world.scene.name == "brake_wall"
    env.close()


def test_the_env_passes_check_env_through_make() -> None:
    env = gym.make("imitcli/Overtake-v0", condition="dusk", render_mode="rgb_array", max_frames=30, **SMALL)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env.unwrapped, skip_render_check=False)
    obs, info = env.reset(seed=0)
    assert obs.shape == (32, 32, 3) and env.unwrapped.world.condition_name == "dusk"
    assert set(info) == {"frame", "pose", "expert_action"}
    steps = 0
    while True:
        obs, reward, terminated, truncated, info = env.step(env.unwrapped.expert_action())
        assert info["frame"] == steps and info["aef"] == info["x1"] + info["x2"] + info["x3"]
        steps += 1
        if terminated or truncated:
            break
    assert steps == 30 and truncated and not terminated
    env.close()


def test_any_scene_file_through_the_scene_kwarg() -> None:
    env = gym.make("imitcli/Overtake-v0", scene=str(REPO / "tests/scenes/rounded_square.yaml"), **SMALL)
    assert env.unwrapped.world.scene.name == "rounded_square"
    env.close()


def test_camera_as_a_mapping_and_bad_inputs_are_one_line() -> None:
    env = gym.make("imitcli/LaneKeep-v0", camera={"width": 48, "height": 40})
    assert env.observation_space.shape == (40, 48, 3)
    env.close()
    with pytest.raises(SceneError, match="scene.condition='sunset' is not a condition"):
        gym.make("imitcli/LaneKeep-v0", condition="sunset", **SMALL)
    with pytest.raises(ConfigError, match="camera: config error: width"):
        gym.make("imitcli/LaneKeep-v0", camera={"width": 4})
    with pytest.raises(ValueError, match="start_sigma"):
        gym.make("imitcli/LaneKeep-v0", start_sigma=(0.1,), **SMALL)


def test_reset_options_pose_start_and_start_sigma() -> None:
    env = ImitEnv("overtake", "small")
    _, info = env.reset(options={"pose": (0.5, 0.1, 0.2)})
    assert info["pose"].tolist() == [0.5, 0.1, 0.2] and env.world.pose.yaw == 0.2
    _, info = env.reset(options={"start": 1})
    start = env.world.start_pose(1)
    assert info["pose"].tolist() == [start.x, start.y, start.yaw]
    draws = [env.reset(seed=3, options={"start_sigma": (0.1, 15.0)})[1]["pose"] for _ in range(2)]
    other = env.reset(seed=4, options={"start_sigma": (0.1, 15.0)})[1]["pose"]
    assert np.array_equal(draws[0], draws[1]) and not np.array_equal(draws[0], other)
    # No spread: the lateral offset is exactly the right-lane centre, the heading the track's.
    _, info = env.reset(seed=3, options={"start_sigma": (0.0, 0.0)})
    tp = env.world.track.project(info["pose"][0], info["pose"][1])
    assert abs(tp.lateral + 0.5 * env.world.track.lane_width) < 1e-6
    env.close()


def _drive_into_the_wall(env: ImitEnv) -> tuple[list[dict], bool]:
    env.reset()
    infos, terminated, truncated = [], False, False
    while not (terminated or truncated):
        _, _, terminated, truncated, info = env.step(np.array([0.0, 1.0], dtype=np.float32))
        infos.append(info)
    return infos, terminated


def test_episodes_drive_through_collisions_unless_asked_to_stop() -> None:
    # Full throttle straight on brake_wall reaches the wall well inside 120 frames.
    f = 120
    infos, terminated = _drive_into_the_wall(ImitEnv("brake_wall", "small", max_frames=f))
    hits = [i["frame"] for i in infos if i["x1"] == 1.0]
    assert not terminated and len(infos) == f and hits and hits[0] > 5
    stopping = ImitEnv("brake_wall", "small", max_frames=f, terminate_on_collision=True)
    stopped, terminated = _drive_into_the_wall(stopping)
    # It ends at the step that reached the first colliding state: the next frame is that state.
    assert terminated and len(stopped) == hits[0]
    assert [i["x1"] for i in stopped] == [i["x1"] for i in infos[: hits[0]]]


def _drive(cli, tmp_path: Path, scene: str, condition: str, frames: int) -> tuple[dict, np.ndarray]:
    out = tmp_path / scene
    result = cli(
        "drive", f"scene={scene}", f"scene.condition={condition}", "camera=small", f"drive.frames={frames}",
        "drive.video=false", f"hydra.run.dir={out}",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-1500:]
    with open(out / "frames.csv", newline="") as fh:
        rows = np.array([[float(r["x1"]), float(r["x2"]), float(r["x3"])] for r in csv.DictReader(fh)])
    return json.loads((out / "summary.json").read_text()), rows


def _make(gym_id: str, condition: str, frames: int):
    return lambda: gym.make(gym_id, condition=condition, max_frames=frames, **SMALL)


def test_an_async_vector_env_of_two_ids_gives_imitcli_drives_aef(cli, tmp_path: Path) -> None:
    f = 80
    cases = [("imitcli/Overtake-v0", "overtake", "dusk"), ("imitcli/Obstacle-v0", "obstacle", "noon")]
    envs = gym.vector.AsyncVectorEnv([_make(gym_id, cond, f) for gym_id, _, cond in cases])
    envs.reset(seed=0)
    terms = np.zeros((f, 2, 3))
    for k in range(f):
        actions = np.stack(envs.call("expert_action"))  # the autopilot, asked in each worker process
        _, _, terminated, truncated, info = envs.step(actions)
        assert not terminated.any() and truncated.all() == (k == f - 1)
        assert (info["frame"] == k).all()
        terms[k] = np.stack([info["x1"], info["x2"], info["x3"]], axis=1)
    envs.close()
    for j, (_, scene, cond) in enumerate(cases):
        summary, rows = _drive(cli, tmp_path, scene, cond, f)
        np.testing.assert_allclose(terms[:, j], rows, atol=5e-6)  # frames.csv has 5 decimals
        info_aef = terms[:, j].sum(axis=1).mean()
        assert abs(info_aef - summary["aef"]) < 1e-12, (scene, info_aef, summary["aef"])
        assert abs(terms[:, j, 1].mean() - summary["aef_other_lane"]) < 1e-12
    # Both episodes pass obstacles: a nonzero AEF, so the match is not 0 == 0.
    assert (terms.sum(axis=2).mean(axis=0) > 0.01).all()
