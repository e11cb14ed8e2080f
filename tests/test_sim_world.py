"""The pybullet world: determinism, collisions, conditions, targets, random poses and the gym env."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from imitcli.config import CameraConfig
from imitcli.sim import Autopilot, Pose, SimWorld
from imitcli.sim.drive import drive_episode
from imitcli.sim.robot import TOP_SPEED

from .conftest import egl_unavailable

SMALL = CameraConfig(width=48, height=48)


def frames_of(seed: int, condition: str, n: int = 12) -> list[bytes]:
    world = SimWorld("overtake", SMALL, condition=condition, seed=seed)
    world.reset(pose=world.random_pose())
    expert = Autopilot()
    out = [world.render().tobytes()]
    for _ in range(n):
        frame = world.step(*expert.act(world))
        assert frame is not None
        out.append(frame.tobytes())
    world.close()
    return out


def test_same_seed_gives_byte_identical_frames() -> None:
    assert frames_of(7, "low_sun_left") == frames_of(7, "low_sun_left")
    assert frames_of(7, "noon")[0] != frames_of(8, "noon")[0]  # another seed, another start pose


def test_same_seed_gives_byte_identical_csv(tmp_path: Path) -> None:
    texts = []
    for run in ("a", "b"):
        out = tmp_path / run
        out.mkdir()
        world = SimWorld("obstacle", SMALL, seed=1)
        world.reset(pose=world.random_pose())
        drive_episode(world, Autopilot(), 80, out, video=False)
        world.close()
        texts.append((out / "frames.csv").read_bytes())
    assert texts[0] == texts[1]
    assert texts[0].count(b"\n") == 81


def test_frames_have_the_configured_size_and_conditions_differ() -> None:
    world = SimWorld("lane_keep", CameraConfig(width=40, height=30))
    means, frames = {}, set()
    for name in world.scene.condition_names:
        world.set_condition(name)
        frame = world.render()
        assert frame.shape == (30, 40, 3) and frame.dtype == np.uint8
        means[name] = float(frame.mean())
        frames.add(frame.tobytes())
    world.close()
    assert len(world.scene.condition_names) >= 10
    assert len(frames) == len(means)  # every condition gives a different image
    assert means["night_lamps"] < 0.6 * means["noon"]


def test_kinematics_follow_the_mixing_function() -> None:
    world = SimWorld("lane_keep", SMALL)
    world.reset(pose=Pose(0.0, -0.225, 0.0))
    for _ in range(10):  # 1 s straight at full throttle
        world.step(0.0, 1.0, render=False)
    assert world.pose.x == pytest.approx(TOP_SPEED * 1.0, abs=1e-9)
    world.reset(pose=Pose(0.0, -0.225, 0.0))
    world.step(0.5, 0.5, render=False)  # positive steer turns right: yaw decreases
    assert world.pose.yaw < 0.0
    world.close()


def test_collision_with_an_obstacle_and_a_wall() -> None:
    world = SimWorld("obstacle", SMALL)
    ob = world.scene.obstacles[0]
    x, y, h = world.track.point_at(ob.s, ob.lateral(world.track.lane_width))
    world.reset(pose=Pose(x, y, h))
    assert world.errors().collision == 1.0
    world.reset(start=0)
    assert world.errors().collision == 0.0
    world.close()
    wall = SimWorld("brake_wall", SMALL)
    x, y, h = wall.track.point_at(wall.scene.walls[0].s - 0.1, -0.225)
    wall.reset(pose=Pose(x, y, h))
    assert wall.errors().collision == 1.0
    wall.close()


def test_scene_targets_have_documented_meaning() -> None:
    world = SimWorld("obstacle", SMALL)
    ob = world.scene.obstacles[0]  # 0.2 x 0.15 m, centred in the right lane, on a straight
    x, y, h = world.track.point_at(ob.s - 1.0, -0.225 + 0.05)
    world.reset(pose=Pose(x, y, h + 0.1))
    t = dict(zip(SimWorld.TARGET_NAMES, world.scene_targets(), strict=True))
    assert t["lateral_offset"] == pytest.approx(0.05, abs=1e-3)
    assert t["heading_error"] == pytest.approx(0.1, abs=1e-2)
    free = 1.0 - ob.length / 2 - 0.11  # from the robot's front edge to the obstacle's near face
    assert t["obstacle_distance"] == pytest.approx(free, abs=1e-2)
    assert t["obstacle_gap"] == pytest.approx(0.05 - (0.16 + ob.width) / 2, abs=1e-3)  # overlapping: in its path
    assert t["obstacle_side"] == pytest.approx(-0.05 / 0.3, abs=1e-3)  # 5 cm right of the robot's centre line
    assert t["wall_distance"] == 3.0 and t["curvature_ahead"] == 0.0
    # Straight on at 0.3 m/s its footprint's right half meets the obstacle (within the 0.1 rad turn's cm).
    assert t["time_to_collision"] == pytest.approx(free / 0.3, abs=0.03 / 0.3)
    world.reset(pose=Pose(x, y, h + 1.3))  # turned 75 degrees left: the obstacle is out of view
    t = dict(zip(SimWorld.TARGET_NAMES, world.scene_targets(), strict=True))
    assert (t["obstacle_distance"], t["obstacle_gap"], t["obstacle_side"], t["time_to_collision"]) == (2.5, 0.5, 0, 4)
    x, y, h = world.track.point_at(ob.s - 1.0, 0.225 - 0.12)  # the other lane: in view, clear of its path
    world.reset(pose=Pose(x, y, h))
    t = dict(zip(SimWorld.TARGET_NAMES, world.scene_targets(), strict=True))
    assert t["obstacle_distance"] == 2.5 and t["time_to_collision"] == 4.0
    assert t["obstacle_gap"] == pytest.approx(0.33 - (0.16 + ob.width) / 2, abs=1e-3)
    assert t["obstacle_side"] == -1.0  # 33 cm to the right: beyond the 0.3 m unit
    world.close()


def test_time_to_collision_is_the_free_distance_straight_ahead_at_cruise() -> None:
    world = SimWorld("brake_wall", SMALL)
    wall = world.scene.walls[0]
    for gap in (0.3, 0.9):
        x, y, h = world.track.point_at(wall.s - wall.thickness / 2 - 0.11 - gap, -0.225)
        world.reset(pose=Pose(x, y, h))
        ttc = world.scene_targets()[SimWorld.TARGET_NAMES.index("time_to_collision")]
        assert ttc == pytest.approx(gap / 0.3, abs=0.02)
    world.close()


def test_random_pose_is_seeded_and_collision_free() -> None:
    world = SimWorld("overtake", SMALL)
    a = [world.random_pose(np.random.default_rng(5)) for _ in range(2)]
    assert a[0] == a[1]
    rng = np.random.default_rng(0)
    for _ in range(30):
        world.reset(pose=world.random_pose(rng, lateral_sigma=0.15))
        assert world.errors().collision == 0.0
    world.close()


EGL_THEN_LBFGS = """
import numpy as np, torch
from imitcli.config import CameraConfig, HeadConfig
from imitcli.learn.policy import Heads, train_heads
from imitcli.sim import SimWorld
world = SimWorld("lane_keep", CameraConfig(width=32, height=32, renderer="egl"))
assert world.camera.renderer_name == "egl"
world.render()
x = np.random.default_rng(0).normal(size=(64, 8)).astype(np.float32)
train_heads(Heads(8, HeadConfig(max_iter=3)), x, np.zeros(64, np.float32), np.full(64, 0.6, np.float32), seed=0)
print("fitted")
"""


@pytest.mark.skipif(egl_unavailable() is not None, reason=str(egl_unavailable()))
def test_a_process_that_renders_with_egl_then_fits_the_heads_does_not_crash() -> None:
    """The heads' first L-BFGS fit imports torch._dynamo, and with it triton's LLVM; after Mesa's
    llvmpipe had loaded its own with the EGL plugin, that import segfaulted
    (`imitcli train camera.renderer=egl dagger.world_processes=false`: exit 139)."""
    import subprocess
    import sys

    result = subprocess.run([sys.executable, "-c", EGL_THEN_LBFGS], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "fitted" in result.stdout.splitlines()


@pytest.mark.skipif(egl_unavailable() is not None, reason=str(egl_unavailable()))
def test_egl_renderer_renders_with_egl() -> None:
    world = SimWorld("lane_keep", CameraConfig(width=32, height=32, renderer="egl"))
    tiny = SimWorld("lane_keep", CameraConfig(width=32, height=32))
    try:
        assert (world.camera.renderer_name, tiny.camera.renderer_name) == ("egl", "tiny")
        frame = world.render()
        assert frame.shape == (32, 32, 3)
        assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 5  # a scene, not a blank sky
        # The same pose through the other rasteriser: close (the same scene), not the same bytes.
        other = tiny.render()
        assert (frame != other).any()
        assert np.abs(frame.astype(int) - other.astype(int)).mean() < 40
    finally:
        world.close()
        tiny.close()


def test_a_renderer_that_cannot_load_falls_back_to_tinyrenderer_with_a_warning(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import pkgutil

    monkeypatch.setattr(pkgutil, "get_loader", lambda name: None)  # as where pybullet has no EGL plugin
    world = SimWorld("lane_keep", CameraConfig(width=32, height=32, renderer="egl"))
    try:
        assert world.camera.renderer_name == "tiny"
        assert "camera.renderer=egl: the EGL plugin is not available; using TinyRenderer" in capsys.readouterr().err
    finally:
        world.close()


@pytest.mark.parametrize("scene", ["brake_wall", "overtake"])
def test_the_sky_is_painted_exactly_where_the_renderer_hit_nothing(scene: str) -> None:
    import pybullet as p

    # The camera finds the sky in the depth buffer (no segmentation pass); it must be the same
    # pixels as pybullet's own "no body hit" mask, for a view with much sky and a normal one.
    world = SimWorld(scene, CameraConfig(width=64, height=48))
    cam, cond = world.camera, world.condition
    sky = (np.asarray(cond.sky) * 255).astype(np.uint8)
    looked = 0
    for pitch in (35.0, cam.cfg.pitch_deg):
        cam.cfg.pitch_deg = pitch
        frame = cam.render(world.pose, cond)
        *_, seg = p.getCameraImage(
            64, 48, viewMatrix=cam.view(world.pose), projectionMatrix=cam.projection, physicsClientId=world.cid
        )
        nothing_hit = np.asarray(seg).reshape(48, 64) < 0
        assert (frame[nothing_hit] == sky).all()
        assert not (frame[~nothing_hit] == sky).all(axis=1).all()
        looked += int(nothing_hit.sum())
    assert looked > 100
    world.close()


def _mirror_scene(tmp_path: Path) -> Path:
    """A straight open road, plain surfaces, nothing on or beside it, light from straight above:
    a world that is its own mirror image about the centreline."""
    import yaml

    from imitcli.paths import scenes_dir

    data = yaml.safe_load((scenes_dir() / "lane_keep.yaml").read_text())
    data.update(
        name="mirror",
        track={**data["track"], "closed": False, "segments": [{"type": "straight", "length": 8.0}]},
        textures={"road": "plain", "verge": "plain", "arena": "plain"},
        walls=[],
        obstacles=[],
        objects=[],
        starts=[{"s": 1.0}],
    )
    data["conditions"]["noon"]["light_direction"] = [0.0, 0.0, 1.0]
    path = tmp_path / "mirror.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_mirrored_targets_are_those_of_the_mirrored_pose(tmp_path: Path) -> None:
    """The targets of a frame flipped left-right: on a symmetric road, the targets of the pose
    mirrored about the centreline, whose frame is the flipped frame."""
    world = SimWorld(_mirror_scene(tmp_path), CameraConfig(width=64, height=64))
    x, y, h = world.track.point_at(3.0, -0.225 + 0.05)  # right lane, 5 cm left of its centre
    world.reset(pose=Pose(x, y, h + 0.2))
    frame, mirrored = world.render(), world.scene_targets(mirrored=True)
    x, y, h = world.track.point_at(3.0, 0.225 - 0.05)
    world.reset(pose=Pose(x, y, h - 0.2))
    np.testing.assert_allclose(mirrored, world.scene_targets(), atol=1e-5)
    assert mirrored[0] == pytest.approx(0.45 - 0.05, abs=1e-4) and mirrored[1] == pytest.approx(-0.2, abs=1e-4)
    flipped = frame[:, ::-1].astype(float)
    gap = np.abs(flipped - world.render()).mean()
    # Poses that mirror only one of the two: their frames are further from the flipped frame.
    wrong = []
    for lateral, dh in ((0.225 - 0.05, 0.2), (-0.225 + 0.05, -0.2)):
        x, y, h = world.track.point_at(3.0, lateral)
        world.reset(pose=Pose(x, y, h + dh))
        wrong.append(np.abs(flipped - world.render()).mean())
    # What is left is the rasteriser's own asymmetry (edge pixels of markings and verges).
    assert gap < 0.4 * min(wrong), (gap, wrong)
    world.close()


def test_mirrored_targets_negate_curvature_and_obstacle_side() -> None:
    world = SimWorld("obstacle", SMALL)
    ob = world.scene.obstacles[0]
    x, y, h = world.track.point_at(ob.s - 1.0, -0.225 + 0.05)
    world.reset(pose=Pose(x, y, h))
    t, m = world.scene_targets(), world.scene_targets(mirrored=True)
    side = SimWorld.TARGET_NAMES.index("obstacle_side")
    assert t[side] < 0 and m[side] == pytest.approx(-t[side])
    same = [
        i
        for i, name in enumerate(SimWorld.TARGET_NAMES)
        if "distance" in name or name in ("obstacle_gap", "time_to_collision")
    ]
    np.testing.assert_array_equal(m[same], t[same])
    world.close()
    world = SimWorld("lane_keep", SMALL)  # a loop of left bends
    s = next(s for s in np.linspace(0, world.track.length, 200) if world.track.mean_curvature(s, s + 0.5) > 0.3)
    x, y, h = world.track.point_at(float(s), -0.225)
    world.reset(pose=Pose(x, y, h))
    t, m = world.scene_targets(), world.scene_targets(mirrored=True)
    assert t[2] > 0.3 and m[2] == pytest.approx(-t[2]) and m[0] == pytest.approx(0.45 - t[0], abs=1e-5)
    world.close()


def test_near_obstacle_poses_start_that_share_before_an_obstacle_and_zero_draws_nothing_extra() -> None:
    from imitcli.sim.ahead import signed_delta
    from imitcli.sim.world import NEAR_OBSTACLE_M

    world = SimWorld("overtake", SMALL)
    plain = [world.random_pose(np.random.default_rng(3)) for _ in range(3)]
    zero = [world.random_pose(np.random.default_rng(3), near_obstacles=0.0) for _ in range(3)]
    assert plain == zero  # the share 0 leaves every existing run's start poses as they were
    rng = np.random.default_rng(1)
    lo, hi = NEAR_OBSTACLE_M
    before = []
    for _ in range(40):
        pose = world.random_pose(rng, near_obstacles=0.5)
        s = world.track.project(pose.x, pose.y).s
        gaps = [signed_delta(world.track, s, ob.s) for ob in world.scene.obstacles]
        before.append(any(lo - 0.05 <= g <= hi + 0.05 for g in gaps))
        world.reset(pose=pose)
        assert world.errors().collision == 0.0
    assert 0.3 <= np.mean(before) <= 0.9  # about half, plus the plain draws that land there by chance
    from imitcli.learn.dagger import StartPoseSampler, evaluation_poses

    near, anywhere = StartPoseSampler(world, 0.08, 0.2, near_obstacles=1.0), StartPoseSampler(world, 0.08, 0.2)
    assert evaluation_poses(near, 0, 3) == evaluation_poses(anywhere, 0, 3)  # it shapes only training starts
    world.close()


def test_the_train_config_share_of_near_obstacle_starts_reaches_the_training_start_poses(tmp_path: Path) -> None:
    from imitcli.commands.hydra_app import compose_run
    from imitcli.learn.parts import build_parts
    from imitcli.sim.ahead import signed_delta
    from imitcli.sim.world import NEAR_OBSTACLE_M

    cfg, _ = compose_run("train", ["dagger.start_near_obstacles=1.0", "threads=1"])  # the shipped perception
    parts = build_parts(cfg, tmp_path)
    rng = np.random.default_rng(0)
    track, lo, hi = parts.world.track, *NEAR_OBSTACLE_M
    for _ in range(8):
        pose = parts.poses.random_pose(rng)
        s = track.project(pose.x, pose.y).s
        assert any(lo - 0.05 <= signed_delta(track, s, ob.s) <= hi + 0.05 for ob in parts.world.scene.obstacles)
    parts.world.close()
