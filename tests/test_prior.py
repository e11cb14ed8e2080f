"""New tracks: procedural test layouts in `evaluate`, and `train init=<policy>` (a driving prior).

Real runs through the command line: a smoke-sized DAgger run gives the prior, a second run starts
from it, and `evaluate` drives procedural test layouts and writes them as scene files.
"""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import torch

from imitcli.learn.blocks import load_block
from imitcli.learn.policy import Agent
from imitcli.sim import load_scene

from .conftest import copy_run, run_cli, smoke_cache

SMOKE = ["+experiment=smoke", "threads=1"]


@pytest.fixture(scope="module")
def prior(smoke_perception: Path, smoke_run: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(the policy of iteration 2 of a copy of the session's smoke run, a perception cache of its perception)."""
    root = tmp_path_factory.mktemp("prior")
    cache = smoke_cache(smoke_perception, root / "cache")
    return copy_run(smoke_run, root / "run") / "policies" / "pi_2.pt", cache


def test_a_run_from_init_starts_from_the_priors_heads(prior: tuple[Path, Path], tmp_path: Path) -> None:
    policy, cache = prior
    out = tmp_path / "run"
    args = [*SMOKE, "dagger.iterations=1", f"init={policy}", f"hydra.run.dir={out}", f"perception.cache_dir={cache}"]
    result = run_cli("train", *args, "init_data=true")
    assert result.returncode == 0, result.stderr[-1500:]
    assert "pretraining" not in result.stdout + result.stderr  # the prior's perception, found by its key
    start, given = Agent.load(out / "policies" / "pi_0.pt").heads.state_dict(), Agent.load(policy).heads.state_dict()
    assert given.keys() == start.keys() and all(torch.equal(given[k], start[k]) for k in given)
    # init_data: D starts with the prior's 2 x 30 frames; the run's own block holds its 30
    with open(out / "metrics.csv", newline="") as fh:
        assert [row["frames_total"] for row in csv.DictReader(fh)] == ["90"]
    assert len(load_block(out / "dataset" / "iter_001.npz").expert) == 30


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        ([], "error: config error: init_data=true needs init=runs/<run>/policies/pi_N.pt"),
        (["init=COPY"], "is not a run's policy (runs/<run>/policies/pi_N.pt)"),
    ],
)
def test_init_data_without_a_runs_policy_is_one_line_and_writes_nothing(
    prior: tuple[Path, Path], tmp_path: Path, extra: list[str], needle: str
) -> None:
    policy, cache = prior
    copy = tmp_path / "pi_2.pt"
    copy.write_bytes(policy.read_bytes())
    out = tmp_path / "run"
    args = [a.replace("COPY", str(copy)) for a in extra]
    result = run_cli("train", *SMOKE, "init_data=true", *args, f"hydra.run.dir={out}", f"perception.cache_dir={cache}")
    lines = [ln for ln in result.stderr.splitlines() if ln.strip() and "pybullet build time" not in ln]
    assert result.returncode == 2 and len(lines) == 1 and needle in lines[0], lines
    assert not out.exists()


@pytest.mark.parametrize(
    ("override", "needle"),
    [
        ("perception.seed=1", "its perception is nature_cnn-"),
        ("head.memory=1", "its heads have memory=0, this run's head.memory=1"),
    ],
)
def test_init_of_another_perception_or_head_is_one_line_and_writes_nothing(
    prior: tuple[Path, Path], tmp_path: Path, override: str, needle: str
) -> None:
    policy, cache = prior
    out = tmp_path / "run"
    result = run_cli(
        "train", *SMOKE, override, f"init={policy}", f"hydra.run.dir={out}", f"perception.cache_dir={cache}"
    )
    lines = [ln for ln in result.stderr.splitlines() if ln.strip() and "pybullet build time" not in ln]
    assert result.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: init=") and needle in lines[0]
    assert not out.exists()


def test_evaluate_drives_procedural_test_layouts_and_writes_them(prior: tuple[Path, Path], tmp_path: Path) -> None:
    policy, _ = prior
    out = tmp_path / "eval"
    args = ["camera=small", "evaluate.scenes=[procedural:2]", "evaluate.conditions=[noon,dusk]"]
    result = run_cli("evaluate", str(policy), *args, "evaluate.episodes=1", "evaluate.frames=8", f"evaluate.out={out}")
    assert result.returncode == 0, result.stderr[-1500:]
    with open(out / "evaluation.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["scene"], r["condition"]) for r in rows] == [
        (f"layout_{s}", c) for s in (2_000_000, 2_000_001) for c in ("noon", "dusk")
    ]
    for seed in (2_000_000, 2_000_001):
        written = load_scene(out / "layouts" / f"layout_{seed}.yaml")
        assert written.obstacles == load_scene(f"layout:{seed}").obstacles
        assert f"layout_{seed}: seed {seed} (test layouts)" in (out / "evaluation.md").read_text()
    bad = run_cli("evaluate", str(policy), "camera=small", "evaluate.scenes=[procedural:x]", f"evaluate.out={out}2")
    assert bad.returncode == 2 and "procedural:x: give procedural:N" in bad.stderr and not (tmp_path / "eval2").exists()
