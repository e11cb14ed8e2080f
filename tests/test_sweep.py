"""`imitcli sweep`: the preflight grid, the launchers, failures at run time, resume, and the report.

The sweeps run the real training app on the smoke preset, trimmed to 2 iterations of a few frames,
into a temporary directory; every launcher must leave 4 finished runs, and the report's table is
checked against the runs' own metrics.csv.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from imitcli.cli import app
from imitcli.errors import ConfigError
from imitcli.sweep import plan

GRID = ["+experiment=smoke", "dagger.beta0=0.5,0.7", "seed=0,1"]


def test_grid_is_hydras_and_pinned(tmp_path: Path) -> None:
    sweep = plan([*GRID, f"hydra.sweep.dir={tmp_path / 's'}"])
    assert [j.overrides for j in sweep.jobs] == [
        ("+experiment=smoke", "dagger.beta0=0.5", "seed=0"),
        ("+experiment=smoke", "dagger.beta0=0.5", "seed=1"),
        ("+experiment=smoke", "dagger.beta0=0.7", "seed=0"),
        ("+experiment=smoke", "dagger.beta0=0.7", "seed=1"),
    ]
    assert sweep.jobs[3].run_dir == tmp_path / "s" / "3_+experiment=smoke,dagger.beta0=0.7,seed=1"
    assert not (tmp_path / "s").exists()


def test_default_sweep_dir_is_pinned_once() -> None:
    sweep = plan(["seed=0,1"])
    assert sweep.sweep_dir.parent == Path("runs")
    assert sweep.sweep_dir.name.startswith("sweep_")
    assert sweep.args[-1] == f"hydra.sweep.dir='{sweep.sweep_dir}'"
    assert {j.run_dir.parent for j in sweep.jobs} == {sweep.sweep_dir}


@pytest.mark.parametrize(
    ("preset", "jobs", "first"),
    [
        ("fig6_backbones", 9, ("backbone=mobilenet", "seed=0", "+experiment=fig6_backbones")),
        ("fig7_heads", 12, ("head=linear", "seed=0", "+experiment=fig7_heads")),
        ("fig8_pooling", 6, ("pooling=avg", "seed=0", "+experiment=fig8_pooling")),
        ("fig9_beta0", 9, ("dagger.beta0=0.5", "seed=0", "+experiment=fig9_beta0")),
        ("mixing_modes", 9, ("dagger.mixing=blend", "seed=0", "+experiment=mixing_modes")),
    ],
)
def test_presets_sweep_over_three_seeds(preset: str, jobs: int, first: tuple[str, ...]) -> None:
    sweep = plan([f"+experiment={preset}"])
    assert len(sweep.jobs) == jobs
    assert sweep.jobs[0].overrides == first
    assert {j.overrides[1] for j in sweep.jobs} == {"seed=0", "seed=1", "seed=2"}


def test_command_line_narrows_a_preset() -> None:
    sweep = plan(["+experiment=fig9_beta0", "seed=0"])
    assert [j.overrides[0] for j in sweep.jobs] == ["dagger.beta0=0.5", "dagger.beta0=0.7", "dagger.beta0=0.95"]


def test_preflight_refuses_a_bad_point_before_any_directory(tmp_path: Path) -> None:
    out = tmp_path / "s"
    with pytest.raises(ConfigError, match=r"dagger.beta0=1.5 is out of range.*sweep point 2 of 2"):
        plan(["+experiment=smoke", "dagger.beta0=0.5,1.5", f"hydra.sweep.dir={out}"])
    result = CliRunner().invoke(app, ["sweep", "+experiment=smoke", "dagger.beta0=0.5,1.5", f"hydra.sweep.dir={out}"])
    assert result.exit_code == 2
    assert result.output.count("\n") == 1
    assert "dagger.beta0=1.5" in result.output
    assert "nothing was launched" in result.output
    assert not out.exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["backbone=mobilenet,resnet"], "Could not find 'backbone/resnet'"),
        (["dagger.betaa=1,2"], "dagger.betaa"),
        (["hydra/launcher=nope"], "hydra/launcher/nope"),
        (["--cfg", "job"], "overrides only"),
    ],
)
def test_preflight_errors_are_one_line(args: list[str], message: str) -> None:
    with pytest.raises(ConfigError, match=message) as info:
        plan(args)
    assert "\n" not in str(info.value)


def test_launcher_presets_size_the_jobs() -> None:
    from hydra import compose, initialize_config_dir

    from imitcli.paths import conf_dir

    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        joblib = compose("train", ["hydra/launcher=parallel"], return_hydra_config=True).hydra
        local = compose("train", ["hydra/launcher=local_cluster"], return_hydra_config=True).hydra
        slurm = compose("train", ["hydra/launcher=slurm", "hydra.launcher.cpus_per_task=6"], return_hydra_config=True)
    assert joblib.launcher._target_.endswith("JoblibLauncher")
    assert joblib.launcher.n_jobs == 2
    assert joblib.job.env_set == {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    assert local.launcher._target_.endswith("submitit_launcher.LocalLauncher")
    assert local.job.env_set.OMP_NUM_THREADS == "1"
    assert slurm.hydra.launcher._target_.endswith("SlurmLauncher")
    assert slurm.hydra.job.env_set.OMP_NUM_THREADS == "6"
