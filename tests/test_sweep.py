"""`imitcli sweep`: the preflight grid, the launchers, failures at run time, resume, and the report.

The sweeps run the real training app on the smoke preset, trimmed to 2 iterations of a few frames,
into a temporary directory; the basic launcher's 2x2 grid must leave 4 finished runs whose report's
table is checked against the runs' own metrics.csv, and the parallel launchers, two jobs at once,
the basic launcher's metrics of the same points.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path

import pandas as pd
import pytest
import torch
from typer.testing import CliRunner

from imitcli.cli import app
from imitcli.commands.sweep import Outcome, plan, resume_args, run_sweep
from imitcli.errors import ConfigError, UserError
from imitcli.report.summary import write_report
from imitcli.resolvers import MAX_DIRNAME, job_dirname
from imitcli.runs import DONE, FAILED, TIMING_COLUMNS, RunDir

from .conftest import REPO, smoke_cache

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
        ("fig6_backbones", 15, ("backbone=mobilenet", "seed=0", "+experiment=fig6_backbones")),
        ("fig7_heads", 20, ("head=linear", "seed=0", "+experiment=fig7_heads")),
        ("fig8_pooling", 10, ("pooling=avg", "seed=0", "+experiment=fig8_pooling")),
        ("fig9_beta0", 15, ("dagger.beta0=0.5", "seed=0", "+experiment=fig9_beta0")),
        ("mixing_modes", 15, ("dagger.mixing=blend", "seed=0", "+experiment=mixing_modes")),
    ],
)
def test_presets_sweep_over_five_seeds_with_six_episodes(preset: str, jobs: int, first: tuple[str, ...]) -> None:
    sweep = plan([f"+experiment={preset}"])
    assert len(sweep.jobs) == jobs
    assert sweep.jobs[0].overrides == first
    assert {j.overrides[1] for j in sweep.jobs} == {f"seed={s}" for s in range(5)}
    assert all(j.config.dagger.eval_episodes >= 6 for j in sweep.jobs)


@pytest.mark.parametrize(
    ("preset", "variants"),
    [
        ("paper_fig6", ["backbone=mobilenet", "backbone=inceptionv3"]),
        ("paper_fig7", ["head=linear", "head=1024-8", "head=1024-512", "head=1024-1024"]),
        ("paper_fig8", ["pooling=avg", "pooling=max"]),
        ("paper_fig9", ["dagger.beta0=0.5", "dagger.beta0=0.7", "dagger.beta0=0.95"]),
    ],
)
def test_the_paper_scale_presets_are_15_iterations_of_300_frames_over_24_seeds(
    preset: str, variants: list[str]
) -> None:
    """The whole grid is expanded as the sweep expands it (every variant x seeds 0..23); one seed of
    it is composed and validated (each point of the whole grid would take a minute)."""
    from imitcli.commands.sweep import _grid, _hydra, _master

    with _hydra() as hydra:
        grid = _grid(hydra, _master(hydra, [f"+experiment={preset}"]))
    # Seed-major: each --chunk of the sweep holds whole seeds of every variant, so it pairs by itself.
    assert [tuple(p[:2]) for p in grid] == [(f"seed={s}", v) for s in range(24) for v in variants]
    if preset == "paper_fig6":  # VGG19's own grid: 6 seeds (its cost is in the preset)
        with _hydra() as hydra:
            vgg = _grid(hydra, _master(hydra, ["+experiment=paper_fig6_vgg19"]))
        assert [p[0] for p in vgg] == [f"seed={s}" for s in range(6)]
    sweep = plan([f"+experiment={preset}", "seed=0"])
    assert [j.overrides[:2] for j in sweep.jobs] == [("seed=0", v) for v in variants]
    for job in sweep.jobs:
        d = job.config.dagger
        assert (d.iterations, d.frames, d.eval_episodes, d.eval_frames) == (15, 300, 6, 200)
        assert d.beta0 == (0.75 if preset == "paper_fig7" else d.beta0 if preset == "paper_fig9" else 0.7)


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


def test_job_folder_is_one_safe_name(tmp_path: Path) -> None:
    assert job_dirname("perception.cache_dir=/tmp/a/b,seed=0") == "perception.cache_dir=_tmp_a_b,seed=0"
    long_a, long_b = "x" * 300 + "a", "x" * 300 + "b"
    assert len(job_dirname(long_a)) == MAX_DIRNAME
    assert job_dirname(long_a) != job_dirname(long_b)
    scene = tmp_path / "s" / "copy.yaml"  # a scene given by its path (the plan checks it exists)
    scene.parent.mkdir()
    shutil.copy(REPO / "scenes" / "lane_keep.yaml", scene)
    sweep = plan([f"scene.name={scene},lane_keep", "hydra.sweep.dir=/tmp/sw"])
    assert [j.run_dir for j in sweep.jobs] == [
        Path("/tmp/sw/0_scene.name=" + str(scene).replace("/", "_")),
        Path("/tmp/sw/1_scene.name=lane_keep"),
    ]


# ------------------------------------------------------------------------------- real sweeps
TRIM = ["dagger.iterations=2", "dagger.frames=10", "dagger.eval_episodes=1", "dagger.eval_frames=10", "threads=1"]


@pytest.fixture(scope="module")
def cache(smoke_perception: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The module's perception cache, holding the session's smoke perception."""
    return smoke_cache(smoke_perception, tmp_path_factory.mktemp("perception_cache"))


def smoke_args(root: Path, cache: Path, *extra: str) -> list[str]:
    return [*GRID, *TRIM, f"perception.cache_dir={cache}", f"hydra.sweep.dir={root}", *extra]


def smoke_sweep(root: Path, cache: Path, *extra: str) -> list[Outcome]:
    return run_sweep(smoke_args(root, cache, *extra))


@pytest.fixture(scope="module")
def basic(tmp_path_factory: pytest.TempPathFactory, cache: Path) -> Path:
    root = tmp_path_factory.mktemp("basic") / "sweep"
    smoke_sweep(root, cache)
    return root


def metrics(run: Path) -> list[dict[str, str]]:
    with open(run / "metrics.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def check_sweep_and_report(root: Path, cache: Path) -> None:
    """4 finished runs of 2 iterations, and a report whose numbers are the runs' own."""
    runs = sorted(p for p in root.iterdir() if (p / ".hydra").is_dir())
    expected = plan(smoke_args(root, cache)).jobs
    assert runs == [j.run_dir for j in expected]
    assert [j.overrides[:3] for j in expected] == [
        ("+experiment=smoke", f"dagger.beta0={b}", f"seed={s}") for b in ("0.5", "0.7") for s in (0, 1)
    ]
    assert [RunDir(p).status()["state"] for p in runs] == [DONE] * 4
    assert [len(metrics(p)) for p in runs] == [2] * 4
    report = write_report([root])
    assert report.unfinished == ()
    for name in ("aef.png", "aef_steer.png"):
        assert (root / "report" / name).read_bytes()[:4] == b"\x89PNG"
    table = pd.read_csv(root / "report" / "summary.csv").set_index("variant")
    assert list(table.index) == ["dagger.beta0=0.5", "dagger.beta0=0.7"]
    for variant, pair in zip(table.index, (runs[:2], runs[2:]), strict=True):
        finals = [metrics(p)[-1] for p in pair]
        row = table.loc[variant]
        assert row["runs"] == 2
        assert row["final_aef"] == pytest.approx(sum(float(f["aef"]) for f in finals) / 2)
        assert row["final_aef_steer"] == pytest.approx(sum(float(f["aef_steer"]) for f in finals) / 2)
        areas = [sum(float(r["aef"]) for r in metrics(p)) / 2 for p in pair]  # trapezoid over i = 1, 2
        assert row["auc_aef"] == pytest.approx(sum(areas) / 2)
        status = RunDir(pair[0]).status()
        assert row["trainable_parameters"] == status["trainable_parameters"] == 4114  # 2 x (512 x 4 + 4 + 4 + 1)
        assert row["conv_parameters"] == status["conv_parameters"]
        fps = [RunDir(p).status()["hypervector_fps"] for p in pair]
        assert row["hypervector_fps"] == pytest.approx(sum(fps) / 2)
        walls = [RunDir(p).status()["wall_seconds"] for p in pair]
        assert row["wall_seconds"] == pytest.approx(sum(walls) / 2)
        expert = [float(f["expert_aef"]) for f in finals]
        assert row["expert_aef"] == pytest.approx(sum(expert) / 2)
        first = row["first_within_1.2x_expert"]
        means = [sum(float(metrics(p)[i]["aef"]) for p in pair) / 2 for i in (0, 1)]
        floor = [sum(float(metrics(p)[i]["expert_aef"]) for p in pair) / 2 for i in (0, 1)]
        expected = next((i + 1 for i in (0, 1) if means[i] <= 1.2 * floor[i]), math.nan)
        assert first == expected or (math.isnan(first) and math.isnan(expected))
    check_pairwise(root, runs)


def check_pairwise(root: Path, runs: list[Path]) -> None:
    """The pairwise table of the 2x2 sweep: beta0 0.5 - 0.7 on the units of seeds 0 and 1."""
    for run in runs:  # one evaluation episode, 2 iterations: 2 per-episode rows beside the metrics
        episodes = pd.read_csv(run / "eval_episodes.csv")
        assert list(episodes["iteration"]) == [1, 2] and list(episodes["episode"]) == [0, 0]
        assert list(episodes["aef"]) == pytest.approx([float(r["aef"]) for r in metrics(run)], abs=1e-5)
    pairs = pd.read_csv(root / "report" / "pairwise.csv").set_index("metric")
    assert list(pairs.index) == ["area under AEF", "final AEF"]
    assert set(pairs["a"]) == {"dagger.beta0=0.5"} and set(pairs["b"]) == {"dagger.beta0=0.7"}
    final = [float(metrics(p)[-1]["aef"]) for p in runs]
    d = [final[0] - final[2], final[1] - final[3]]  # seed 0, seed 1
    row = pairs.loc["final AEF"]
    assert row["difference"] == pytest.approx(sum(d) / 2, abs=1e-5)
    half = 12.7062 * abs(d[0] - d[1]) / 2  # t(0.975, 1) x sd of two / sqrt(2)
    assert row["hi95"] - row["lo95"] == pytest.approx(2 * half, abs=1e-4)
    assert (row["seeds"], row["episodes"]) == (2, 1)
    assert row["verdict"] in ("better", "worse", "can't tell")
    assert "## Pairwise verdicts" in (root / "report" / "summary.md").read_text()
    assert (root / "report" / "floor.png").read_bytes()[:4] == b"\x89PNG"


def test_basic_launcher(basic: Path, cache: Path) -> None:
    check_sweep_and_report(basic, cache)
    assert (basic / "multirun.yaml").exists()


@pytest.mark.slow
@pytest.mark.parametrize("launcher", ["parallel", "local_cluster"])
def test_parallel_launchers(launcher: str, tmp_path: Path, cache: Path, basic: Path) -> None:
    """Two jobs at once (the basic sweep's beta0 = 0.7 half): both finish, each with the basic
    launcher's metrics, and the report reads them."""
    root = tmp_path / "sweep"
    args = ["+experiment=smoke", "dagger.beta0=0.7", "seed=0,1", *TRIM, f"perception.cache_dir={cache}"]
    outcomes = run_sweep([*args, f"hydra.sweep.dir={root}", f"hydra/launcher={launcher}"])
    assert [o.state for o in outcomes] == [DONE, DONE]
    runs = sorted(p for p in root.iterdir() if (p / ".hydra").is_dir())
    same = sorted(p for p in basic.iterdir() if (p / ".hydra").is_dir())[2:]  # beta0=0.7, seeds 0 and 1
    untimed = lambda run: [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in metrics(run)]  # noqa: E731
    assert [untimed(r) for r in runs] == [untimed(r) for r in same]
    # every job saw the 1-thread limit of the launcher preset
    assert (RunDir(runs[0]).config_path.parent / "hydra.yaml").read_text().count("OMP_NUM_THREADS: '1'")
    report = write_report([root])
    assert report.unfinished == ()
    assert list(pd.read_csv(root / "report" / "summary.csv")["runs"]) == [2]


@pytest.mark.slow
def test_a_failing_job_does_not_stop_the_others(tmp_path: Path, cache: Path) -> None:
    # A real perception checkpoint whose manifest says it was made for max pooling: the plan (which
    # reads each job's scene files and checkpoint) accepts the grid; only building the run's
    # perception, which checks the checkpoint against the config, finds that it does not fit.
    pretrained = CliRunner().invoke(
        app, ["pretrain", "+experiment=smoke", f"perception.cache_dir={cache}", f"hydra.run.dir={tmp_path / 'pre'}"]
    )
    assert pretrained.exit_code == 0, pretrained.output
    payload = torch.load(next(cache.glob("*.pt")), weights_only=True)
    payload["manifest"] = json.dumps({**json.loads(payload["manifest"]), "pooling": "max"})
    broken = tmp_path / "broken.pt"
    torch.save(payload, broken)
    root = tmp_path / "sweep"
    args = ["sweep", "+experiment=smoke", *TRIM, "scene.name=lane_keep", f"perception.checkpoint=null,{broken}"]
    result = CliRunner().invoke(app, [*args, f"perception.cache_dir={cache}", f"hydra.sweep.dir={root}"])
    assert result.exit_code == 1, result.output
    assert "1 of 2 runs done" in result.output
    assert f"job 1 [failed] {root}/1_" in result.output
    assert f"perception checkpoint {broken} was made for pooling='max'" in result.output
    good, bad = sorted(p for p in root.iterdir() if (p / ".hydra").is_dir())
    assert RunDir(good).status()["state"] == DONE
    assert RunDir(bad).status()["state"] == FAILED
    report = write_report([root])
    assert [r.path for r in report.unfinished] == [bad]
    assert len(report.summary) == 1
    assert report.summary["variant"][0] == "perception.checkpoint=null"
    text = (root / "report" / "summary.md").read_text()
    assert f"`{bad.name}`: failed, last completed iteration 0" in text


@pytest.mark.slow
def test_resume_skips_done_and_continues_interrupted(tmp_path: Path, basic: Path) -> None:
    root = tmp_path / "copy"
    shutil.copytree(basic, root)
    runs = sorted(p for p in root.iterdir() if (p / ".hydra").is_dir())
    before = {p: (p / "metrics.csv").stat().st_mtime_ns for p in runs}
    full = metrics(runs[3])
    # What a run killed during iteration 2 leaves: iteration 1 saved, nothing of iteration 2.
    RunDir(runs[3]).write_metrics(full[:1])
    (runs[3] / "policies" / "pi_2.pt").unlink()
    (runs[3] / "dataset" / "iter_002.npz").unlink()
    RunDir(runs[3]).set_status("interrupted", last_completed=1)
    assert resume_args(root)[-1] == f"hydra.sweep.dir='{root}'"
    outcomes = run_sweep([], resume=root)
    assert [o.state for o in outcomes] == [DONE] * 4
    assert [(p / "metrics.csv").stat().st_mtime_ns == before[p] for p in runs] == [True, True, True, False]
    again = metrics(runs[3])
    keep = [c for c in full[0] if c not in TIMING_COLUMNS]
    assert [{c: r[c] for c in keep} for r in again] == [{c: r[c] for c in keep} for r in full]


def test_resume_needs_a_sweep_dir(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="not a sweep directory"):
        resume_args(tmp_path)


def test_records_of_a_sweep_redraw_its_report_and_are_never_rewritten(basic: Path, tmp_path: Path) -> None:
    """`report --records DIR`: each finished run's small files, a few kB, in DIR; the report drawn from
    DIR alone (the sweep folder gone) has the sweep's own numbers; a second export adds nothing, and
    another run under a recorded name is refused in one line with nothing written."""
    from imitcli.report.records import RECORD_FILES

    original = write_report([basic], tmp_path / "original").out  # the sweep's own report
    sweep = tmp_path / "sweep"
    shutil.copytree(basic, sweep, ignore=shutil.ignore_patterns("report"))
    failed = sweep / "9_failed"  # an unfinished run beside them: listed by the report, never recorded
    shutil.copytree(next(sweep.glob("0_*")), failed)
    status = json.loads((failed / "status.json").read_text())
    (failed / "status.json").write_text(json.dumps({**status, "state": FAILED, "error": "boom"}))
    records = tmp_path / "records"
    result = CliRunner().invoke(app, ["report", str(sweep), "--records", str(records)])
    assert result.exit_code == 0, result.output
    assert result.output.splitlines()[:2] == [
        f"records: 4 runs recorded in {records}",
        "records: 1 unfinished runs not recorded",
    ]
    recorded = sorted(p for p in records.iterdir() if p.name != "report")
    assert [p.name for p in recorded] == sorted(p.name for p in basic.iterdir() if (p / ".hydra").is_dir())
    for run in recorded:
        files = sorted(str(p.relative_to(run)) for p in run.rglob("*") if p.is_file())
        assert files == sorted(RECORD_FILES)
        assert sum((run / f).stat().st_size for f in files) < 64_000
        assert all((run / f).read_bytes() == (sweep / run.name / f).read_bytes() for f in files)
    # A fresh clone has the records and nothing else: the report from a moved copy of them alone.
    shutil.rmtree(sweep)
    moved = tmp_path / "clone" / "records"
    shutil.copytree(records, moved, ignore=shutil.ignore_patterns("report"))
    redrawn = CliRunner().invoke(app, ["report", str(moved)])
    assert redrawn.exit_code == 0, redrawn.output
    for table in ("summary.csv", "pairwise.csv"):
        ours = (moved / "report" / table).read_bytes()
        assert ours == (records / "report" / table).read_bytes()
        assert pd.read_csv(moved / "report" / table).equals(pd.read_csv(original / table)), table
    # Records are added to, never rewritten.
    before = {p: p.read_bytes() for p in moved.rglob("*") if p.is_file() and "report" not in p.parts}
    again = CliRunner().invoke(app, ["report", str(basic), "--records", str(moved)])
    assert again.exit_code == 0, again.output
    assert again.output.splitlines()[:2] == [
        f"records: 0 runs recorded in {moved}",
        "records: 4 runs were recorded there before (the same files)",
    ]
    other = moved / recorded[0].name / "metrics.csv"
    other.write_bytes(other.read_bytes().replace(b"\n1,", b"\n1,0", 1))
    before[other] = other.read_bytes()
    refused = CliRunner().invoke(app, ["report", str(basic), "--records", str(moved)])
    assert refused.exit_code == 2
    assert refused.output.strip() == (
        f"error: --records: {moved / recorded[0].name} holds another record of {recorded[0].name} "
        "(records are never rewritten); record into a new folder"
    )
    assert {p: p.read_bytes() for p in moved.rglob("*") if p.is_file() and "report" not in p.parts} == before


def test_a_sweep_in_chunks_leaves_the_whole_sweeps_runs_and_the_report_reads_any_part(
    basic: Path, cache: Path, tmp_path: Path
) -> None:
    """`--chunk 2/2` runs jobs 2 and 3 of the 2x2 grid, with the folders and numbers of the whole
    sweep and its runs' own numbers; the report reads that part; with the other part beside it the
    report's numbers are the whole sweep's; a resume of the folder is the whole grid again."""
    root = tmp_path / "sweep"
    outcomes = run_sweep(smoke_args(root, cache), chunk="2/2")
    assert [(o.job.num, o.state) for o in outcomes] == [(2, DONE), (3, DONE)]
    whole = sorted(p for p in basic.iterdir() if (p / ".hydra").is_dir())
    assert sorted(p.name for p in root.iterdir() if (p / ".hydra").is_dir()) == [p.name for p in whole[2:]]
    untimed = [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in metrics(root / whole[2].name)]
    assert untimed == [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in metrics(whole[2])]
    part = write_report([root], tmp_path / "part")
    # Both its runs are beta0 = 0.7 (nothing but the seed varies yet): one variant of two seeds.
    assert list(part.summary["runs"]) == [2] and part.unfinished == ()
    for run in whole[:2]:  # the other chunk, as run on another machine into the same folder
        shutil.copytree(run, root / run.name)
    ours = write_report([root], tmp_path / "ours").summary.set_index("variant")
    theirs = write_report([basic], tmp_path / "theirs").summary.set_index("variant")
    numbers = ["runs", "final_aef", "final_aef_steer", "auc_aef", "expert_aef", "trainable_parameters"]
    assert ours[numbers].equals(theirs[numbers])
    assert len(plan(resume_args(root)).jobs) == 4  # the folder resumes as the whole grid


@pytest.mark.parametrize(
    ("chunk", "needle"),
    [
        ("0/2", "--chunk 0/2: give K/N with 1 <= K <= N"),
        ("3/2", "--chunk 3/2: give K/N with 1 <= K <= N"),
        ("half", "--chunk half: give K/N with 1 <= K <= N"),
        ("1/8", "--chunk 1/8: the grid has 4 jobs, so part 1/8 is empty; split it into at most 4 parts"),
    ],
)
def test_a_bad_chunk_is_one_line_and_nothing_is_made(chunk: str, needle: str, cache: Path, tmp_path: Path) -> None:
    root = tmp_path / "sweep"
    result = CliRunner().invoke(app, ["sweep", *smoke_args(root, cache), "--chunk", chunk])
    assert result.exit_code == 2, result.output
    (line,) = result.output.strip().splitlines()
    assert line.startswith(f"error: config error: {needle}")
    assert not root.exists()
