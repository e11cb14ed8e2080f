"""`imitcli report` on run directories written the way a sweep writes them, with known numbers.

The end-to-end check (a real sweep, then the report) lives in ``test_sweep.py``; here the metrics
are chosen by hand so the means, bands, areas and the 1.2x-expert iteration are known exactly.
"""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
import pytest
from omegaconf import OmegaConf
from typer.testing import CliRunner

from imitcli.cli import app
from imitcli.errors import UserError
from imitcli.report.summary import load_runs, mixed_perception, t975, varying_keys, write_report
from imitcli.runs import DONE, FAILED, METRIC_COLUMNS, RunDir

EXPERT = 0.1


def make_run(
    root: Path, num: int, beta0: float, seed: int, aef: list[float], state: str = DONE, error: str = ""
) -> Path:
    """A run directory as Hydra and the training app leave it."""
    path = root / f"{num}_+experiment=smoke,dagger.beta0={beta0},seed={seed}"
    hydra = path / ".hydra"
    hydra.mkdir(parents=True)
    OmegaConf.save(OmegaConf.create({"seed": seed, "dagger": {"beta0": beta0}}), hydra / "config.yaml")
    OmegaConf.save(
        OmegaConf.create(["+experiment=smoke", f"dagger.beta0={beta0}", f"seed={seed}"]), hydra / "overrides.yaml"
    )
    choices = {"backbone": "mobilenet", "head": "linear", "hydra/launcher": "basic"}
    OmegaConf.save(OmegaConf.create({"hydra": {"runtime": {"choices": choices}}}), hydra / "hydra.yaml")
    run = RunDir(path)
    rows = []
    for i, value in enumerate(aef, start=1):
        row = {k: 0.0 for k in METRIC_COLUMNS}
        row.update(iteration=i, aef=value, aef_steer=value / 2, expert_aef=EXPERT, frames_total=10 * i)
        rows.append(row)
    run.write_metrics(rows)
    run.set_status(
        state,
        last_completed=len(aef),
        error=error,
        trainable_parameters=2050,
        conv_parameters=3_206_976,
        hypervector_fps=100.0 + seed,
        wall_seconds=10.0 * (seed + 1),
    )
    return path


@pytest.fixture()
def sweep_dir(tmp_path: Path) -> Path:
    root = tmp_path / "sweep_x"
    make_run(root, 0, 0.5, 0, [0.9, 0.3, 0.11])
    make_run(root, 1, 0.5, 1, [0.7, 0.5, 0.13])
    make_run(root, 2, 0.7, 0, [1.0, 0.2, 0.2])
    make_run(root, 3, 0.7, 1, [0.8, 0.4, 0.3], state=FAILED, error="SceneError: broken scene")
    (root / "multirun.yaml").write_text("hydra: {}\n")
    return root


def test_t_quantiles() -> None:
    assert t975(1) == 0.0
    assert t975(2) == pytest.approx(12.706)
    assert t975(3) == pytest.approx(4.303)
    assert t975(200) == pytest.approx(1.97, abs=0.01)


def test_variants_are_the_swept_values_without_the_seed(sweep_dir: Path) -> None:
    runs = load_runs([sweep_dir])
    assert varying_keys(runs) == ["dagger.beta0"]
    assert [r.variant for r in runs] == ["dagger.beta0=0.5"] * 2 + ["dagger.beta0=0.7"] * 2
    assert [r.state for r in runs] == [DONE, DONE, DONE, FAILED]


def test_summary_numbers(sweep_dir: Path) -> None:
    report = write_report([sweep_dir])
    assert report.out == sweep_dir / "report"
    table = pd.read_csv(report.out / "summary.csv").set_index("variant")
    low = table.loc["dagger.beta0=0.5"]
    assert low["runs"] == 2
    assert low["final_aef"] == pytest.approx(0.12)
    # two seeds: t(1) = 12.706, sd of (0.11, 0.13) = 0.01 * sqrt(2)
    assert low["final_aef_ci95"] == pytest.approx(12.706 * 0.01 * math.sqrt(2) / math.sqrt(2))
    assert low["final_aef_steer"] == pytest.approx(0.06)
    # the mean curve 0.8, 0.4, 0.12 first gets within 1.2 x 0.1 at iteration 3
    assert low["first_within_1.2x_expert"] == 3
    # trapezoids: (0.9+0.3)/2+(0.3+0.11)/2 = 0.805 and (0.7+0.5)/2+(0.5+0.13)/2 = 0.915
    assert low["auc_aef"] == pytest.approx(0.86)
    assert low["trainable_parameters"] == 2050
    assert low["conv_parameters"] == 3_206_976
    assert low["hypervector_fps"] == pytest.approx(100.5)
    assert low["wall_seconds"] == pytest.approx(15.0)
    high = table.loc["dagger.beta0=0.7"]
    # the failed seed is left out; one run has no band and never gets within 1.2x of the expert
    assert high["runs"] == 1
    assert high["final_aef"] == pytest.approx(0.2)
    assert high["final_aef_ci95"] == 0.0
    assert math.isnan(high["first_within_1.2x_expert"])
    assert [r.path.name for r in report.unfinished] == ["3_+experiment=smoke,dagger.beta0=0.7,seed=1"]
    md = (report.out / "summary.md").read_text()
    assert "| `dagger.beta0=0.5` | 2 | 0.120 ± 0.127 |" in md
    assert "3_+experiment=smoke,dagger.beta0=0.7,seed=1`: failed, last completed iteration 3: SceneError" in md
    for name in ("aef.png", "aef_steer.png"):
        assert (report.out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_mixed_perception_checkpoints_are_flagged(sweep_dir: Path) -> None:
    RunDir(sweep_dir / "0_+experiment=smoke,dagger.beta0=0.5,seed=0").set_status(DONE, perception_key="aaa")
    RunDir(sweep_dir / "1_+experiment=smoke,dagger.beta0=0.5,seed=1").set_status(DONE, perception_key="bbb")
    RunDir(sweep_dir / "2_+experiment=smoke,dagger.beta0=0.7,seed=0").set_status(DONE, perception_key="aaa")
    assert mixed_perception(load_runs([sweep_dir])) == {"dagger.beta0=0.5": 2}
    md = (write_report([sweep_dir]).out / "summary.md").read_text()
    assert "`dagger.beta0=0.5` used 2 different perception checkpoints" in md
    assert "dagger.beta0=0.7` used" not in md


def test_run_dirs_and_out(sweep_dir: Path, tmp_path: Path) -> None:
    runs = sorted(p for p in sweep_dir.iterdir() if p.name[0] in "01")
    report = write_report(runs, tmp_path / "elsewhere")
    table = pd.read_csv(report.out / "summary.csv")
    # only the seeds of one variant: no swept value left, one group
    assert list(table["variant"]) == ["all runs"]
    assert table["final_aef"][0] == pytest.approx(0.12)


def test_not_a_run_directory(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="not a run directory or a sweep directory"):
        write_report([tmp_path])


def test_cli_report(sweep_dir: Path) -> None:
    result = CliRunner().invoke(app, ["report", str(sweep_dir)])
    assert result.exit_code == 0, result.output
    assert "1 failed or incomplete" in result.output
    assert (sweep_dir / "report" / "summary.md").exists()
    missing = CliRunner().invoke(app, ["report", str(sweep_dir / "nope")])
    assert missing.exit_code == 2
    assert "no such directory" in missing.output


def test_report_of_only_damaged_runs_is_one_error_line_and_exit_2(tmp_path: Path) -> None:
    run = make_run(tmp_path / "sweep_y", 0, 0.5, 0, [0.9, 0.3])
    (run / "metrics.csv").write_bytes(b"\x00\xffgarbage,,\n\x01")
    result = CliRunner().invoke(app, ["report", str(run)])
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: no run could be reported: "), lines
    assert "metrics.csv is damaged" in lines[0]
    assert not (run.parent / "report").exists()  # nothing written: no empty summary


def test_report_with_one_good_run_lists_the_damaged_one_and_exits_0(sweep_dir: Path) -> None:
    damaged = next(p for p in sweep_dir.iterdir() if p.name.startswith("1_"))
    (damaged / "metrics.csv").write_text("not,a\nmetrics file\n")
    result = CliRunner().invoke(app, ["report", str(sweep_dir)])
    assert result.exit_code == 0, result.output
    assert f"{damaged} [damaged]" in result.output
    table = pd.read_csv(sweep_dir / "report" / "summary.csv")
    assert table["runs"].sum() == 2  # the two good finished runs; the failed and the damaged are listed
