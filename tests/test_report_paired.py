"""`imitcli report`'s paired part on run directories with hand-chosen per-episode numbers.

Two variants x 3 seeds x 2 evaluation episodes x 3 iterations, with eval_episodes.csv written by
:mod:`imitcli.eval_log`, so the pairwise differences, intervals and verdicts are known exactly.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from imitcli.cli import app
from imitcli.eval_log import EPISODE_COLUMNS, EPISODES_FILE, write_episode_rows
from imitcli.report.paired import t_quantile
from imitcli.report.summary import write_report

from .test_report import make_run

EXPERT = (0.1, 0.0)  # the expert's AEF from episode 0's and episode 1's start pose


def make_paired_run(root: Path, num: int, beta0: float, seed: int, episodes: np.ndarray) -> Path:
    """A finished run whose per-episode AEF is ``episodes`` (E x I) and whose metrics are their means."""
    path = make_run(root, num, beta0, seed, [float(v) for v in episodes.mean(axis=0)])
    rows = []
    for i in range(episodes.shape[1]):
        for k in range(episodes.shape[0]):
            row = dict.fromkeys(EPISODE_COLUMNS, 0.0)
            row.update(iteration=i + 1, episode=k, condition="noon", aef=float(episodes[k, i]), expert_aef=EXPERT[k])
            rows.append(row)
    write_episode_rows(path, rows)
    return path


# Variant 0.7 is variant 0.5 + 0.1 + a little per seed: "worse" at 95% on 3 seeds.
BASE = {s: np.array([[0.9, 0.5, 0.2], [0.7, 0.3, 0.1]]) + 0.1 * s for s in range(3)}
EXTRA = (0.10, 0.12, 0.11)


def make_sweep(root: Path, extra: tuple[float, ...]) -> Path:
    """Variant 0.5 on BASE, variant 0.7 on BASE + ``extra[seed]``, 3 seeds."""
    for s in range(3):
        make_paired_run(root, s, 0.5, s, BASE[s])
    for s in range(3):
        make_paired_run(root, 3 + s, 0.7, s, BASE[s] + extra[s])
    return root


@pytest.fixture()
def paired_sweep(tmp_path: Path) -> Path:
    return make_sweep(tmp_path / "sweep_p", EXTRA)


def test_pairwise_table_has_the_paired_differences(paired_sweep: Path) -> None:
    report = write_report([paired_sweep])
    table = pd.read_csv(paired_sweep / "report" / "pairwise.csv").set_index("metric")
    assert list(table["a"]) == ["dagger.beta0=0.5"] * 2 and list(table["b"]) == ["dagger.beta0=0.7"] * 2
    half = t_quantile(0.975, 2) * np.std(EXTRA, ddof=1) / math.sqrt(3)
    final = table.loc["final AEF"]
    assert final["difference"] == pytest.approx(-0.11)
    assert (final["lo95"], final["hi95"]) == (pytest.approx(-0.11 - half), pytest.approx(-0.11 + half))
    assert (final["seeds"], final["episodes"], final["verdict"]) == (3, 2, "better")
    area = table.loc["area under AEF"]
    assert area["difference"] == pytest.approx(-0.22)  # 0.11 more at every iteration, over i = 1 .. 3
    assert area["verdict"] == "better"
    text = (paired_sweep / "report" / "summary.md").read_text()
    assert "## Pairwise verdicts" in text
    assert "| `dagger.beta0=0.5` | `dagger.beta0=0.7` | final AEF | -0.110 |" in text
    assert "`dagger.beta0=0.5` ★" in text  # best with confidence, starred in the summary table too
    assert (paired_sweep / "report" / "floor.png").read_bytes()[:4] == b"\x89PNG"
    assert report.warnings == ()


def test_without_eval_episodes_the_seed_means_pair(paired_sweep: Path) -> None:
    for run in paired_sweep.iterdir():
        (run / EPISODES_FILE).unlink()
    write_report([paired_sweep])
    table = pd.read_csv(paired_sweep / "report" / "pairwise.csv").set_index("metric")
    assert table.loc["final AEF", "difference"] == pytest.approx(-0.11)  # the same paired t over seeds
    assert table.loc["final AEF", "episodes"] == 1


def test_identical_variants_warn_and_power_answers(tmp_path: Path) -> None:
    root = make_sweep(tmp_path / "sweep_same", (-0.05, 0.04, 0.02))  # noise of either sign: can't tell
    result = CliRunner().invoke(app, ["report", str(root), "--power", "0.05"])
    assert result.exit_code == 0, result.output
    table = pd.read_csv(root / "report" / "pairwise.csv")
    assert set(table["verdict"]) == {"can't tell"}
    assert "intervals are wider than the largest difference" in result.output
    assert "Seeds needed to detect a difference of 0.05" in result.output
    power = (root / "report" / "power.md").read_text()
    assert "final AEF" in power and "seeds needed with 2 episodes:" in power


def test_margin_calls_a_narrow_interval_around_zero_equivalent(tmp_path: Path) -> None:
    root = make_sweep(tmp_path / "sweep_eq", (0.001, -0.001, 0.0005))  # A - B within +-0.003 at 95%
    result = CliRunner().invoke(app, ["report", str(root), "--margin", "0.02"])
    assert result.exit_code == 0, result.output
    table = pd.read_csv(root / "report" / "pairwise.csv").set_index("metric")
    assert list(table["verdict"]) == ["equivalent", "equivalent"]
    # The area's margin is per iteration, over the span i = 1 .. 3, as --power's difference.
    assert table.loc["final AEF", "margin"] == pytest.approx(0.02)
    assert table.loc["area under AEF", "margin"] == pytest.approx(0.04)
    assert "`equivalent`: the interval lies within ± the margin" in (root / "report" / "summary.md").read_text()
    CliRunner().invoke(app, ["report", str(root), "--margin", "0.001"])
    assert set(pd.read_csv(root / "report" / "pairwise.csv")["verdict"]) == {"can't tell"}


@pytest.mark.parametrize(
    "flag, value", [("--margin", "-0.1"), ("--margin", "nan"), ("--power", "0"), ("--power", "inf")]
)
def test_bad_power_or_margin_is_one_line(paired_sweep: Path, flag: str, value: str) -> None:
    result = CliRunner().invoke(app, ["report", str(paired_sweep), flag, value])
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert f"error: {flag} {float(value)}: give a difference in AEF above 0" in result.output
    assert not (paired_sweep / "report").exists()
