"""`imitcli evaluate`: the robustness matrix, its cells' values, progress, and its one-line errors."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
import torch

from imitcli.commands.evaluate import EXPERT_FLOOR, cell, evaluate_matrix, policies_of, run_evaluate, start_poses
from imitcli.config import BackboneConfig, PoolingConfig, compose
from imitcli.errors import UserError
from imitcli.learn.dagger import DaggerSettings, evaluation_episodes
from imitcli.learn.parts import OnlineAgent
from imitcli.learn.policy import Agent, Heads
from imitcli.learn.rollout import Rollout, rollout
from imitcli.perception import build_perception
from imitcli.sim import Autopilot, SimWorld, load_scene
from imitcli.sim.track import track_progress

from .conftest import egl_unavailable

torch.set_num_threads(1)
SIZE = ["camera.width=40", "camera.height=40"]


def _lines(stderr: str) -> list[str]:
    """stderr less pybullet's banner (its C library prints it on import)."""
    return [ln for ln in stderr.splitlines() if ln.strip() and "pybullet build time" not in ln]


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    """A tiny policy file (32 px MobileNet, untrained heads) for 40x40 frames."""
    perception = build_perception(BackboneConfig(input_size=32), PoolingConfig())
    heads = Heads(perception.hypervector_size, seed=3)
    agent = Agent(perception, heads, {"frame_shape": [40, 40], "scene": "overtake"})
    path = tmp_path_factory.mktemp("policy") / "pi_1.pt"
    agent.save(path)
    return path


def _cfg(tmp_path, *extra: str):
    return compose(
        "evaluate",
        [
            *SIZE,
            "evaluate.episodes=2",
            "evaluate.frames=12",
            "evaluate.scenes=[overtake,brake_wall]",
            "evaluate.conditions=[noon,dusk]",
            f"evaluate.out={tmp_path / 'out'}",
            *extra,
        ],
    )


def test_matrix_has_every_cell_with_the_values_of_sequential_rollouts(policy, tmp_path) -> None:
    cfg = _cfg(tmp_path)
    table = run_evaluate(cfg, policy)
    with open(tmp_path / "out" / "evaluation.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["scene"], r["condition"]) for r in rows] == [
        ("overtake", "noon"), ("overtake", "dusk"), ("brake_wall", "noon"), ("brake_wall", "dusk"),
    ]  # fmt: skip
    for column in ("aef", "aef_collision", "aef_other_lane", "aef_offroad", "progress", "expert_aef", "ratio"):
        assert column in rows[0]
    assert all(r["expert_collision_episodes"] == "0" for r in rows)  # the autopilot passes cleanly here
    assert (tmp_path / "out" / "heatmap.png").stat().st_size > 1000
    assert "| pi_1 | overtake | dusk |" in table

    # The same cell again, one episode after another on one world, with the agent and the expert.
    agent = OnlineAgent(Agent.load(policy))
    expert = Autopilot(cfg.expert)
    settings = DaggerSettings(iterations=1, frames=12, beta0=0.5, eval_episodes=2, eval_frames=12)
    with SimWorld(load_scene("overtake"), cfg.camera, seed=0) as world:
        starts = start_poses(world, cfg, 0)
        mine = [
            rollout(world, expert, agent, s.mixer, s.frames, s.start, condition="dusk")
            for s in evaluation_episodes(agent, starts, settings)
        ]
        theirs = [
            rollout(world, expert, None, s.mixer, s.frames, s.start)
            for s in evaluation_episodes(None, starts, settings)
        ]
    row = rows[1]
    aef = float(np.mean([e.aef() for e in mine]))
    expert_aef = float(np.mean([e.aef() for e in theirs]))
    assert float(row["aef"]) == pytest.approx(aef, rel=1e-5, abs=1e-9)
    assert float(row["expert_aef"]) == pytest.approx(expert_aef, rel=1e-5, abs=1e-9)
    assert float(row["ratio"]) == pytest.approx(aef / max(expert_aef, EXPERT_FLOOR), rel=1e-5)
    assert float(row["progress"]) == pytest.approx(np.mean([e.progress for e in mine]), rel=1e-5)
    assert float(row["expert_progress"]) > 0.1  # the autopilot moves: 12 frames at cruise


def test_world_processes_give_the_same_cells(policy, tmp_path) -> None:
    cfg = _cfg(tmp_path, "evaluate.scenes=[overtake]", "evaluate.conditions=dusk")
    one = evaluate_matrix(cfg, [("p", policy)], log=lambda s: None)
    cfg = _cfg(tmp_path, "evaluate.scenes=[overtake]", "evaluate.conditions=dusk", "evaluate.world_processes=false")
    two = evaluate_matrix(cfg, [("p", policy)], log=lambda s: None)
    # one batched CNN call per tick against batch-1 calls: the same within the heads' last bits
    assert [c.aef for c in one] == pytest.approx([c.aef for c in two], abs=1e-3)
    assert [c.progress for c in one] == pytest.approx([c.progress for c in two], abs=1e-3)


def test_the_onnx_runtime_drives_the_same_cells_and_says_so(policy, tmp_path) -> None:
    """evaluate.runtime=onnx: the .pt policy's perception as the exported graph in onnxruntime."""
    cfg = _cfg(tmp_path, "evaluate.scenes=[overtake]", "evaluate.conditions=dusk")
    torch_cells = evaluate_matrix(cfg, [("p", policy)], log=lambda s: None)
    said: list[str] = []
    cfg = _cfg(tmp_path, "evaluate.scenes=[overtake]", "evaluate.conditions=dusk", "evaluate.runtime=onnx")
    onnx_cells = evaluate_matrix(cfg, [("p", policy)], log=said.append)
    assert any("onnxruntime" in line for line in said)
    from imitcli.deploy.policy_file import load_policy

    assert load_policy(policy, 1, "onnx").onnx is not None and load_policy(policy, 1).onnx is None
    # the graph's hypervectors agree with torch's to 1e-4 of their scale: the same cells but for the last bits
    assert [c.aef for c in onnx_cells] == pytest.approx([c.aef for c in torch_cells], abs=1e-3)
    assert [c.progress for c in onnx_cells] == pytest.approx([c.progress for c in torch_cells], abs=1e-3)


def test_start_poses_leave_road_ahead_on_an_open_track(tmp_path) -> None:
    cfg = _cfg(tmp_path, "evaluate.episodes=20", "evaluate.frames=300")
    scene = load_scene("brake_wall")
    with SimWorld(scene, cfg.camera, seed=0) as world:
        starts = start_poses(world, cfg, 1)
        s = [world.track.project(p.x, p.y).s for p in starts]
    wall = scene.walls[0].s
    # 300 frames at cruise are 9 m, more than the road: the starts keep to its first 40%.
    assert max(s) <= 0.22 + 0.4 * (wall - 0.22) + 0.05
    assert len({round(v, 3) for v in s}) == 20


def test_progress_counts_laps_and_not_projection_jumps() -> None:
    track = load_scene("overtake").track
    points = np.array([track.point_at(s % track.length)[:2] for s in np.linspace(0, 2 * track.length, 800)])
    assert track_progress(track, points) == pytest.approx(2 * track.length, rel=0.01)
    assert track_progress(track, points[::-1]) == pytest.approx(-2 * track.length, rel=0.01)
    # Standing still is no progress (and a perfect Eq. 1 cannot hide it).
    assert track_progress(track, np.repeat(points[:1], 50, axis=0)) == 0.0
    # Across the infield: the nearest centreline point jumps by metres, the robot moved 0.2 m.
    across = np.array([[2.0, 0.1], [2.0, 0.3]])
    assert abs(track_progress(track, across)) <= 0.2 + 1e-9


def test_run_and_sweep_targets(policy, tmp_path) -> None:
    run = tmp_path / "sweep" / "0_seed=0"
    (run / "policies").mkdir(parents=True)
    for i in (0, 2, 10):
        (run / "policies" / f"pi_{i}.pt").write_bytes(policy.read_bytes())
    assert [p.name for _, p in policies_of(run)] == ["pi_10.pt"]
    assert [n for n, _ in policies_of(run, every=True)] == ["0_seed=0/pi_2", "0_seed=0/pi_10"]
    assert [n for n, _ in policies_of(tmp_path / "sweep")] == ["0_seed=0"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["evaluate.conditions=[noon,mars]"], "has no condition 'mars'"),
        (["evaluate.scenes=[nowhere]"], "nowhere"),
        (["evaluate.episodes=0"], "evaluate.episodes"),
        (["evaluate.frames=nan"], "evaluate.frames"),
    ],
)
def test_bad_overrides_are_one_line_errors(cli, policy, tmp_path, args, message) -> None:
    result = cli("evaluate", str(policy), *SIZE, f"evaluate.out={tmp_path / 'out'}", *args)
    assert result.returncode != 0
    assert message in result.stderr
    assert "Traceback" not in result.stderr
    assert len(_lines(result.stderr)) == 1, result.stderr
    assert not (tmp_path / "out").exists()


def test_bad_policy_files_are_one_line_errors(cli, tmp_path) -> None:
    broken = tmp_path / "pi_3.pt"
    broken.write_bytes(b"not a policy")
    for target in (broken, tmp_path / "missing.pt", tmp_path):
        result = cli("evaluate", str(target), *SIZE)
        assert result.returncode != 0, target
        assert "Traceback" not in result.stderr
        assert len(_lines(result.stderr)) == 1, result.stderr


def test_a_camera_that_does_not_fit_the_policy_is_refused(policy, tmp_path) -> None:
    cfg = compose("evaluate", ["camera.width=64", "camera.height=64", "evaluate.episodes=1", "evaluate.frames=2"])
    with pytest.raises(UserError, match="camera.width=40 camera.height=40"):
        evaluate_matrix(cfg, [("p", policy)], log=lambda s: None)


def _episode(errors: list[tuple[int, int, int]]) -> Rollout:
    """An episode of len(errors) frames with these x1, x2, x3 per frame (the rest zeros)."""
    n = len(errors)
    zeros = np.zeros((n, 2))
    return Rollout(
        np.zeros((n, 0), np.float32), zeros, zeros, zeros, np.asarray(errors, float), np.zeros((n, 3)),
        np.zeros(n, bool), 1.0, progress=1.5,
    )  # fmt: skip


def test_expert_floor_keeps_the_ratio_finite() -> None:
    agent = [_episode([(0, 1, 0), (0, 0, 0)]), _episode([(0, 0, 0), (0, 0, 0)])]  # AEF 0.5 and 0: mean 0.25
    flawless = [_episode([(0, 0, 0), (0, 0, 0)])] * 2  # an expert at AEF 0
    c = cell("p", "overtake", "noon", agent, flawless)
    assert (c.aef, c.expert_aef) == (0.25, 0.0)
    assert c.ratio == pytest.approx(0.25 / 0.01) and EXPERT_FLOOR == 0.01  # the floor, not a division by 0
    above = cell("p", "overtake", "noon", agent, [_episode([(0, 1, 0), (0, 1, 1)])])  # expert AEF 1.5
    assert above.ratio == pytest.approx(0.25 / 1.5)  # above the floor it is the plain ratio
    assert math.isfinite(c.ratio) and c.progress_ratio == 1.0


@pytest.mark.skipif(egl_unavailable() is not None, reason=str(egl_unavailable()))
def test_evaluate_with_egl_world_processes_renders_with_egl(policy, tmp_path) -> None:
    cfg = _cfg(tmp_path, "camera.renderer=egl", "evaluate.scenes=[overtake]", "evaluate.conditions=dusk")
    lines: list[str] = []
    cells = evaluate_matrix(cfg, [("p", policy)], log=lines.append)  # with world processes, the default
    assert cfg.evaluate.world_processes and len(cells) == 1 and cells[0].episodes == 2
    assert lines[0] == "evaluate: overtake rendered by egl, egl"  # both world processes, not TinyRenderer
    assert cells[0].expert_progress > 0.1
