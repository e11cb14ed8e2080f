"""Multi-scene DAgger (imitcli.learn.dagger), the EWC-style anchor and the forgetting matrix."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from imitcli.config import HeadConfig
from imitcli.learn.anchor import Anchor, head_matrix
from imitcli.learn.dagger import Step, plan, stage_ends
from imitcli.learn.policy import Heads
from imitcli.learn.ridge_heads import RidgeHeads
from imitcli.report.forgetting import backward_transfer
from imitcli.runs import TIMING_COLUMNS

from .conftest import REPO, run_cli, smoke_cache

TWO = "dagger.scenes=[lane_keep,brake_wall]"


def test_plans_of_both_orders() -> None:
    assert plan("interleaved", 2, 3) == [Step(1, 1, 0, (0, 1)), Step(2, 2, 0, (0, 1)), Step(3, 3, 0, (0, 1))]
    seq = plan("sequential", 3, 2)
    assert [(s.i, s.k, s.stage, s.scenes) for s in seq] == [
        (1, 1, 0, (0,)), (2, 2, 0, (0,)), (3, 1, 1, (1,)), (4, 2, 1, (1,)), (5, 1, 2, (2,)), (6, 2, 2, (2,)),
    ]  # fmt: skip
    assert stage_ends("sequential", 3, 2) == [2, 4, 6]
    assert stage_ends("interleaved", 3, 2) == []


def test_backward_transfer_numbers() -> None:
    M = np.array([[0.10, 0.50, 0.60], [0.20, 0.05, 0.40], [0.30, 0.15, 0.02]])
    assert backward_transfer(M) == pytest.approx(((0.30 - 0.10) + (0.15 - 0.05)) / 2)
    assert np.isnan(backward_transfer(M[:1, :1]))


def _linear_heads(dim: int) -> Heads:
    return Heads(dim, HeadConfig(layout="linear", hidden=[], solver="ridge", l2=1e-3), seed=0)


def test_anchor_keeps_a_finished_task_closer() -> None:
    """Adding task B moves the heads away from task A's solution; the anchor shrinks that move, more with lambda."""
    rng = np.random.default_rng(0)
    dim = 16
    XA, XB = rng.normal(size=(400, dim)), rng.normal(size=(400, dim)) + 0.5
    wA, wB = rng.normal(size=dim) * 0.2, rng.normal(size=dim) * 0.2
    sA, sB = np.tanh(XA @ wA), np.tanh(XB @ wB)
    uA, uB = np.full(400, 0.6), np.full(400, 0.4)
    moved = {}
    for strength in (0.0, 1.0, 10.0):
        heads, ridge = _linear_heads(dim), RidgeHeads()
        ridge.fit(heads, XA.astype(np.float32), sA, uA, l2=1e-3)
        anchor = Anchor(strength)
        anchor.finish("A", heads, XA)
        W_A = head_matrix(heads)
        X, s, u = np.vstack([XA, XB]).astype(np.float32), np.concatenate([sA, sB]), np.concatenate([uA, uB])
        ridge.fit(heads, X, s, u, l2=1e-3, prior=anchor.prior)
        moved[strength] = float(np.linalg.norm(head_matrix(heads) - W_A))
    assert anchor.tasks == ["A"]
    assert moved[1.0] < 0.8 * moved[0.0]  # measured: 0.638 (plain), 0.485 (lambda 1), 0.193 (lambda 10)
    assert moved[10.0] < 0.5 * moved[1.0]
    assert Anchor(0.0).prior is None


# ------------------------------------------------------------------------------- end to end (slow)
@pytest.fixture(scope="module")
def cache(smoke_perception: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The module's perception cache, holding the session's smoke perception."""
    return smoke_cache(smoke_perception, tmp_path_factory.mktemp("perception_cache"))


def _args(cache: Path, out: Path, *extra: str) -> list[str]:
    return ["+experiment=smoke", f"perception.cache_dir={cache}", f"hydra.run.dir={out}", "threads=1", TWO, *extra]


SEQUENTIAL = ("dagger.scene_order=sequential", "dagger.iterations=2", "head=linear", "head.solver=ridge")


@pytest.fixture(scope="module")
def interleaved(cache: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "interleaved"
    result = run_cli("train", *_args(cache, out, "dagger.iterations=2"))
    assert result.returncode == 0, result.stderr[-2000:]
    return out


@pytest.fixture(scope="module")
def sequential(cache: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "sequential"
    result = run_cli("train", *_args(cache, out, *SEQUENTIAL, "dagger.anchor=1.0"))
    assert result.returncode == 0, result.stderr[-2000:]
    return out


def _rows(run: Path) -> list[dict[str, str]]:
    with open(run / "metrics.csv", newline="") as fh:
        return [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in csv.DictReader(fh)]


@pytest.mark.slow
def test_per_scene_columns_match_driving_each_scene_alone(interleaved: Path) -> None:
    """aef@<scene> of every row = the saved policy driven alone in that scene from the run's evaluation starts."""
    import math

    from imitcli.commands.train import resume_config
    from imitcli.learn.dagger import DaggerSettings, evaluate, evaluation_poses
    from imitcli.learn.parallel import WorldPool
    from imitcli.learn.parts import OnlineAgent, StartPoseSampler, expert_distance
    from imitcli.learn.policy import Agent
    from imitcli.sim import Autopilot, SimWorld, load_scene

    torch.set_num_threads(1)
    cfg = resume_config(interleaved)
    rows = _rows(interleaved)
    assert [r["train_scene"] for r in rows] == ["lane_keep;brake_wall"] * 2
    d = cfg.dagger
    settings = DaggerSettings(
        iterations=1, frames=1, beta0=0.5, eval_episodes=d.eval_episodes, eval_frames=d.eval_frames,
        eval_conditions=[cfg.scene.condition],
    )  # fmt: skip
    checked = 0
    for name in ("lane_keep", "brake_wall"):
        world = SimWorld(load_scene(name), cfg.camera, condition=cfg.scene.condition, seed=cfg.seed)
        poses = StartPoseSampler(
            world, d.start_lateral_m, math.radians(d.start_heading_deg), expert_distance(cfg, d.eval_frames)
        )
        starts = evaluation_poses(poses, cfg.seed, d.eval_episodes)
        expert = Autopilot(cfg.expert)
        assert evaluate(world, expert, None, starts, settings).aef() == pytest.approx(
            float(rows[0][f"expert_aef@{name}"]), rel=1e-5, abs=1e-7
        )
        for row in rows:
            agent = OnlineAgent(Agent.load(interleaved / "policies" / f"pi_{row['iteration']}.pt"))
            # In world processes, one episode each, as the run drove them. Driven one after another
            # in one world they came out otherwise: lane_keep's progress 4.7e-5 off the run's once
            # in a one-worker pytest, and 1% off with another CNN arithmetic.
            with WorldPool(world, expert, d.eval_episodes) as pool:
                alone = evaluate(world, expert, agent, starts, settings, pool)
            assert alone.aef() == pytest.approx(float(row[f"aef@{name}"]), rel=1e-5, abs=1e-7)
            assert alone.progress() == pytest.approx(float(row[f"progress@{name}"]), rel=1e-5)
            checked += 1
        world.close()
    assert checked == 4
    mean = np.mean([float(rows[-1][f"aef@{n}"]) for n in ("lane_keep", "brake_wall")])
    assert float(rows[-1]["aef"]) == pytest.approx(mean, rel=1e-5, abs=1e-7)  # equal episodes per scene
    assert (interleaved / "plots" / "aef.png").stat().st_size > 1000


def test_a_run_over_scenes_keeps_every_scenes_evaluation_episodes(interleaved: Path) -> None:
    """eval_episodes.csv: each scene's E episodes per iteration, numbered on across the scenes, whose
    means are metrics.csv's aef@<scene>; their paths in eval_paths/."""
    from imitcli.eval_log import read_paths

    E = 2  # the smoke preset's dagger.eval_episodes
    with open(interleaved / "eval_episodes.csv", newline="") as fh:
        episodes = list(csv.DictReader(fh))
    rows = _rows(interleaved)
    assert len(episodes) == len(rows) * 2 * E
    for row in rows:
        mine = [e for e in episodes if e["iteration"] == row["iteration"]]
        assert [e["scene"] for e in mine] == ["lane_keep"] * E + ["brake_wall"] * E
        assert [int(e["episode"]) for e in mine] == list(range(2 * E))
        for name in ("lane_keep", "brake_wall"):
            mean = np.mean([float(e["aef"]) for e in mine if e["scene"] == name])
            assert mean == pytest.approx(float(row[f"aef@{name}"]), rel=1e-4, abs=1e-6)
        paths = read_paths(interleaved, int(row["iteration"]), 2 * E)
        assert paths is not None and all(len(p) == 20 for p in paths)  # the preset's eval_frames


@pytest.mark.slow
def test_resume_after_kill_9_gives_identical_metrics(cache: Path, sequential: Path, tmp_path: Path) -> None:
    """A sequential, anchored run killed after iteration 3 (mid second scene) resumes to the same metrics."""
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "imitcli", "train", *_args(cache, out, *SEQUENTIAL, "dagger.anchor=1.0")],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    status, deadline = out / "status.json", time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if status.exists() and json.loads(status.read_text()).get("last_completed", 0) >= 3:
            os.kill(proc.pid, signal.SIGKILL)
            break
        time.sleep(0.02)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    done = json.loads(status.read_text())["last_completed"]
    assert 3 <= done < 4
    result = run_cli("train", f"resume={out}")
    assert result.returncode == 0, result.stderr[-2000:]
    assert _rows(out) == _rows(sequential)
    assert len(_rows(out)) == 4


@pytest.mark.slow
def test_report_writes_the_forgetting_matrix(sequential: Path, tmp_path: Path) -> None:
    rows = _rows(sequential)
    assert [r["stage"] for r in rows] == ["0", "0", "1", "1"]
    assert [r["beta"] for r in rows] == ["1", "0.7", "1", "0.7"]  # beta restarts on each new scene
    result = run_cli("report", str(sequential), "--out", str(tmp_path / "report"))
    assert result.returncode == 0, result.stderr[-2000:]
    with open(tmp_path / "report" / "forgetting.csv", newline="") as fh:
        cells = list(csv.DictReader(fh))
    assert len(cells) == 4
    M = {(int(c["stage"]), c["evaluated"]): float(c["aef"]) for c in cells}
    for stage, i in ((1, 2), (2, 4)):
        for scene in ("lane_keep", "brake_wall"):
            assert M[stage, scene] == pytest.approx(float(rows[i - 1][f"aef@{scene}"]), rel=1e-5, abs=1e-7)
    bwt = M[2, "lane_keep"] - M[1, "lane_keep"]
    assert float(cells[0]["bwt"]) == pytest.approx(bwt, rel=1e-5, abs=1e-7)
    md = (tmp_path / "report" / "forgetting.md").read_text()
    assert f"BWT {bwt:+.4f}" in md
    assert (tmp_path / "report" / "forgetting.png").stat().st_size > 1000


def _error_lines(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.strip() and "pybullet build time" not in ln]


def test_unknown_scene_fails_before_anything_is_written(tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = run_cli("train", f"hydra.run.dir={out}", "dagger.scenes=[lane_keep,no_such_scene]")
    assert result.returncode != 0
    lines = _error_lines(result.stderr)
    assert len(lines) == 1 and "no_such_scene" in lines[0] and "shipped scenes" in lines[0], result.stderr
    assert not out.exists()


@pytest.mark.parametrize(
    ("scenes", "needs"),
    [(TWO, "dagger.scene_order=sequential"), ("dagger.scenes=[]", "several, dagger.scenes=[a,b,...]")],
)
def test_anchor_without_sequential_scenes_is_refused(scenes: str, needs: str, tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = run_cli("train", f"hydra.run.dir={out}", scenes, "dagger.anchor=1", "head=linear", "head.solver=ridge")
    assert result.returncode != 0
    refusal = f"error: config error: dagger.anchor anchors finished scenes: it needs {needs}"
    assert _error_lines(result.stderr) == [refusal]
    assert not out.exists()


def test_stop_distance_is_metres_to_the_wall_face() -> None:
    """brake_wall's wall stands at s = 6.0 m, 0.05 m thick: a robot ending at s = 5.0 stops 0.975 m before it."""
    from imitcli.commands.evaluate import stop_distance
    from imitcli.config import CameraConfig
    from imitcli.learn.rollout import Rollout
    from imitcli.sim import SimWorld, load_scene

    def ending_at(world: SimWorld, s: float) -> Rollout:
        x, y, yaw = world.track.point_at(s, -0.2)
        z2, z3 = np.zeros((1, 2)), np.zeros((1, 3))
        poses = np.array([[x, y, yaw]])
        return Rollout(np.zeros((1, 0)), z2, z2, z2, z3, poses, np.zeros(1, dtype=bool), 0.0)

    with SimWorld(load_scene("brake_wall"), CameraConfig(width=32, height=32)) as world:
        assert stop_distance(world, [ending_at(world, 5.0)]) == pytest.approx(0.975, abs=1e-3)
        assert stop_distance(world, [ending_at(world, 5.0), ending_at(world, 5.5)]) == pytest.approx(0.725, abs=1e-3)
    with SimWorld(load_scene("lane_keep"), CameraConfig(width=32, height=32)) as world:
        assert np.isnan(stop_distance(world, [ending_at(world, 1.0)]))


def test_presets_sweep_the_forgetting_comparison_and_all_tasks() -> None:
    from imitcli.commands.sweep import plan as sweep_plan

    forgetting = sweep_plan(["+experiment=forgetting"])
    assert [j.overrides[:2] for j in forgetting.jobs] == [
        ("dagger.anchor=0.0", "seed=0"), ("dagger.anchor=0.0", "seed=1"), ("dagger.anchor=0.0", "seed=2"),
        ("dagger.anchor=1.0", "seed=0"), ("dagger.anchor=1.0", "seed=1"), ("dagger.anchor=1.0", "seed=2"),
    ]  # fmt: skip
    all_tasks = sweep_plan(["+experiment=all_tasks"])
    assert [j.overrides[0] for j in all_tasks.jobs] == ["seed=0", "seed=1", "seed=2"]
