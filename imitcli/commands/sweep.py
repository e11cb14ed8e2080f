"""`imitcli sweep`: Hydra's multirun of the training app, with a preflight and a failure summary.

The grid is Hydra's own: the overrides on the command line plus ``hydra.sweeper.params`` (set by the
``conf/experiment/`` presets) are parsed with Hydra's override parser and expanded with
:meth:`BasicSweeper.split_arguments`, and each point is composed with the config loader the
launchers use. So every job is validated before the first one starts, and the run directory of
each job is known in advance, which is how the outcome of each job is read back at the end.

One job failing at run time does not stop the others: the training app marks its run failed in
``status.json`` and returns; :func:`run_sweep` lists the failed runs and exits non-zero.
"""

from __future__ import annotations

import contextlib
import copy
import json
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf, open_dict

from imitcli.commands.chunks import Chunk, launching_only, parse_chunk
from imitcli.commands.preflight import check_scene_choices
from imitcli.config import SCHEMAS, validate
from imitcli.errors import ConfigError, RunDamaged, SceneError, UserError
from imitcli.paths import conf_dir
from imitcli.progress import enabled, polled, task
from imitcli.runs import DONE, FAILED, INTERRUPTED, RUNNING, RunDir, check_identity, check_unlocked
from imitcli.stopping import EXIT_TERMINATED, handled, stop_reason
from imitcli.tracking import SweepTracker, check_available

COMMAND = "train"
BASIC_SWEEPER = "hydra._internal.core_plugins.basic_sweeper.BasicSweeper"


class SweepFailed(UserError):
    """Some jobs of a sweep did not finish; the message names how many and where they are."""

    exit_code = 1


@dataclass(frozen=True)
class Job:
    """One grid point: its job number, its overrides and the run directory Hydra will give it."""

    num: int
    overrides: tuple[str, ...]
    run_dir: Path
    config: Any = field(default=None, compare=False, repr=False)  # the validated config of the point

    @property
    def label(self) -> str:
        """The point as the user would type it."""
        return " ".join(self.overrides) or "(defaults)"


@dataclass(frozen=True)
class SweepPlan:
    """The expanded grid of a sweep and the exact overrides to hand to Hydra."""

    sweep_dir: Path
    jobs: tuple[Job, ...]
    args: tuple[str, ...]
    chunk: Chunk | None = None  # the part of the grid its jobs are (None: the whole grid)


@dataclass(frozen=True)
class Outcome:
    """What a job left behind: the run's state (``done``, ``failed``, ...) and its error, if any."""

    job: Job
    state: str
    error: str

    @property
    def ok(self) -> bool:
        """Whether the run finished."""
        return self.state == DONE


# ----------------------------------------------------------------------------------------- preflight
@contextmanager
def _hydra() -> Iterator[Any]:
    """Hydra initialised on the shipped configs; yields its ``Hydra`` object (config loader inside)."""
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3", job_name=COMMAND):
        yield GlobalHydra.instance().hydra


def _master(hydra: Any, overrides: list[str]) -> DictConfig:
    from hydra.errors import HydraException
    from hydra.types import RunMode

    from imitcli.config import _hydra_message

    try:
        cfg = hydra.compose_config(COMMAND, overrides, run_mode=RunMode.MULTIRUN)
    except HydraException as exc:
        raise ConfigError(f"config error: {_hydra_message(exc)}") from None
    assert isinstance(cfg, DictConfig)
    return cfg


def _grid(hydra: Any, master: DictConfig) -> list[list[str]]:
    """The job overrides in launch order, expanded exactly as BasicSweeper.sweep does."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    sweeper = master.hydra.sweeper
    if sweeper.get("_target_") != BASIC_SWEEPER:
        raise ConfigError(
            f"config error: hydra/sweeper: only Hydra's basic sweeper is supported, not {sweeper._target_}"
        )
    params = sweeper.get("params") or {}
    arguments = [f"{k}={v}" for k, v in params.items()]
    arguments += list(OmegaConf.to_container(master.hydra.overrides.task, resolve=False))  # type: ignore[arg-type]
    try:
        parsed = OverridesParser.create(config_loader=hydra.config_loader).parse_overrides(arguments)
        batches = BasicSweeper.split_arguments(parsed, sweeper.get("max_batch_size"))
    except HydraException as exc:
        raise ConfigError(f"config error: {str(exc).splitlines()[0]}") from None
    return [list(job) for batch in batches for job in batch]


def _job(hydra: Any, master: DictConfig, num: int, overrides: list[str], total: int) -> Job:
    """Compose and validate one point the way a launcher does, and resolve its run directory."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.errors import HydraException

    from imitcli.config import _hydra_message

    where = f"sweep point {num + 1} of {total} [{' '.join(overrides)}]"
    try:
        cfg = hydra.config_loader.load_sweep_config(master, overrides)
    except HydraException as exc:
        raise ConfigError(f"config error: {_hydra_message(exc)}; in {where}; nothing was launched") from None
    with open_dict(cfg):
        cfg.hydra.job.num = num
        cfg.hydra.job.id = f"{cfg.hydra.job.name}_{num}"
    # ${hydra:job.num} and ${hydra:job.override_dirname} resolve against the Hydra config singleton.
    HydraConfig.instance().set_config(cfg)
    run_dir = Path(str(cfg.hydra.sweep.dir)) / str(cfg.hydra.sweep.subdir)
    task = copy.deepcopy(cfg)
    with open_dict(task):
        del task["hydra"]
    try:
        config = validate(task, SCHEMAS[COMMAND])
        check_scene_choices(config)
        check_available(config)
    except (ConfigError, SceneError) as exc:
        raise type(exc)(f"{exc}; in {where}; nothing was launched") from None
    return Job(num=num, overrides=tuple(overrides), run_dir=run_dir, config=config)


def check_existing(jobs: tuple[Job, ...]) -> None:
    """Refuse the sweep up front when a job's folder holds a run of another identity or one that
    another process is writing. A damaged run is left to its job (it is then listed as damaged).

    Raises:
        UserError: one line naming the job; nothing was launched.
    """
    for job in jobs:
        if not job.run_dir.is_dir():
            continue
        where = f"sweep point {job.num + 1} of {len(jobs)} [{job.label}]; nothing was launched"
        try:
            check_unlocked(job.run_dir)
            RunDir(job.run_dir).status()
            check_identity(RunDir(job.run_dir), job.config, "use another hydra.sweep.dir")
        except RunDamaged:
            continue
        except UserError as exc:
            raise type(exc)(f"{exc}; in {where}") from None


def _quote(value: str) -> str:
    return "'" + value.replace("\\", "\\\\").replace("'", "\\'") + "'"


def plan(args: list[str], chunk: Chunk | None = None) -> SweepPlan:
    """Expand and validate the whole grid of ``imitcli sweep args`` without starting anything.

    The sweep directory is resolved once (``runs/sweep_<time>`` by default) and pinned in the
    returned ``args``, so the jobs land where the plan says even when a second ticks over. With
    ``chunk`` (:mod:`imitcli.commands.chunks`) the plan holds only that part's jobs, and
    :func:`launch` launches only them.

    Raises:
        ConfigError: one line naming the first invalid point, or a chunk of no job; no directory
            has been created.
    """
    from hydra.core.hydra_config import HydraConfig

    from imitcli.commands.hydra_app import split_flags

    flags, overrides = split_flags(args)
    if flags:
        raise ConfigError(f"config error: sweep takes overrides only, not {' '.join(flags)}")
    saved = HydraConfig.instance().cfg
    try:
        with _hydra() as hydra:
            master = _master(hydra, overrides)
            sweep_dir = str(master.hydra.sweep.dir)
            pinned = [o for o in overrides if not o.startswith("hydra.sweep.dir=")]
            pinned.append(f"hydra.sweep.dir={_quote(sweep_dir)}")
            master = _master(hydra, pinned)
            points = _grid(hydra, master)
            jobs = tuple(_job(hydra, master, i, p, len(points)) for i, p in enumerate(points))
    finally:
        HydraConfig.instance().cfg = saved  # type: ignore[assignment]
    if chunk is not None:
        part = chunk.jobs(len(jobs))
        if not part:
            raise ConfigError(
                f"config error: --chunk {chunk}: the grid has {len(jobs)} jobs, so part {chunk} is empty; "
                f"split it into at most {len(jobs)} parts"
            )
        jobs = jobs[part.start : part.stop]
    check_existing(jobs)
    return SweepPlan(sweep_dir=Path(sweep_dir), jobs=jobs, args=tuple(pinned), chunk=chunk)


# -------------------------------------------------------------------------------------------- run
def outcome(job: Job) -> Outcome:
    """Read back what ``job`` left in its run directory."""
    if not job.run_dir.is_dir():
        return Outcome(job, "missing", "the job never started (its run directory does not exist)")
    try:
        status = RunDir(job.run_dir).status()
        RunDir(job.run_dir).read_metrics()
    except RunDamaged as exc:
        return Outcome(job, "damaged", str(exc))
    if not status:
        return Outcome(job, "missing", "the job started but wrote no status.json (its error is printed above)")
    return Outcome(job, str(status.get("state", "?")), str(status.get("error") or ""))


def launch(sweep: SweepPlan) -> list[Outcome]:
    """Run the planned sweep through the training app's Hydra multirun and read every job's outcome."""
    from imitcli.commands import hydra_app

    numbers = range(sweep.jobs[0].num, sweep.jobs[-1].num + 1)  # a chunk's jobs are consecutive
    only = launching_only(numbers) if sweep.chunk is not None else contextlib.nullcontext()
    try:
        with only:
            hydra_app.run_app(COMMAND, list(sweep.args), multirun=True)
    except KeyboardInterrupt as exc:  # here, not in a job: the launcher's workers (joblib) were killed
        handled()
        mark_interrupted(sweep, stop_reason(exc))
        raise
    except SystemExit as exc:
        if exc.code in (130, EXIT_TERMINATED):  # Ctrl-C or SIGTERM: the job said where it stopped
            raise
        # Hydra reports a job that raised (a bug, not a user mistake) and exits; the others have run.
        if exc.code not in (0, None):
            print(f"sweep: Hydra exited with status {exc.code}; reading the outcome of every job")
    return [outcome(job) for job in sweep.jobs]


def mark_interrupted(sweep: SweepPlan, reason: str) -> None:
    """Mark the jobs whose writer is gone, but whose status.json still says running, interrupted
    with the sweep's resume line (a job in a killed launcher worker could not write it itself)."""
    hint = f"imitcli sweep --resume {sweep.sweep_dir}"
    for job in sweep.jobs:
        run = RunDir(job.run_dir)
        if not run.status_path.is_file():
            continue
        with contextlib.suppress(UserError, OSError):
            stored = json.loads(run.status_path.read_text(encoding="utf-8"))
            if stored.get("state") == RUNNING and run.status().get("state") == INTERRUPTED:
                run.set_status(INTERRUPTED, error=f"interrupted by {reason}; resume with {hint}")


def job_counts(jobs: tuple[Job, ...], since: float) -> dict[str, int]:
    """How many jobs are done, failed (a status written since ``since``: not a previous attempt's) and running."""
    counts = {DONE: 0, FAILED: 0, RUNNING: 0}
    for job in jobs:
        run = RunDir(job.run_dir)
        try:
            state = run.status().get("state") if run.status_path.is_file() else None
            fresh = state is not None and run.status_path.stat().st_mtime >= since
        except (UserError, OSError):
            continue  # being written, or damaged: the outcome at the end says which
        if state in (DONE, RUNNING):
            counts[state] += 1
        elif state in (FAILED, INTERRUPTED) and fresh:
            counts[FAILED] += 1
    return counts


@contextmanager
def watch_jobs(jobs: tuple[Job, ...], every_s: float = 1.0) -> Iterator[None]:
    """On a terminal, a bar of the jobs done, failed and running, read from their status files
    (the same for every launcher: in this process, in joblib's or on a cluster)."""
    if not enabled():
        yield
        return
    since = time.time() - 1.0  # file times have a coarser clock than time.time()
    with task(f"sweep: 0 of {len(jobs)} done", len(jobs), "jobs") as bar:

        def update() -> None:
            c = job_counts(jobs, since)
            bar.update(
                completed=c[DONE] + c[FAILED],
                description=f"sweep: {c[DONE]} done, {c[FAILED]} failed, {c[RUNNING]} running",
            )

        update()
        with polled(update, every_s):
            yield


def summary(outcomes: list[Outcome]) -> list[str]:
    """Lines naming every job that did not finish, with its run directory and error."""
    lines = []
    for out in outcomes:
        if not out.ok:
            error = f": {out.error}" if out.error else ""
            lines.append(f"  job {out.job.num} [{out.state}] {out.job.run_dir}{error}")
    return lines


def run_sweep(args: list[str], resume: Path | None = None, chunk: str | None = None) -> list[Outcome]:
    """`imitcli sweep [overrides]`: preflight every grid point, launch them all, summarise.

    With ``resume``, the sweep in that folder is started again with its own overrides (then
    ``args``): finished runs are skipped, interrupted or failed ones continue. With ``chunk``
    (``K/N``), only the K-th of N consecutive parts of the grid is launched, into the same folder.

    Raises:
        ConfigError: a grid point is invalid, or the chunk is (nothing was launched).
        SweepFailed: at least one job did not finish; the others did.
    """
    part = parse_chunk(chunk) if chunk is not None else None
    sweep = plan([*resume_args(resume), *args] if resume else args, part)
    if part is None:
        print(f"sweep: {len(sweep.jobs)} jobs validated -> {sweep.sweep_dir}", flush=True)
    else:
        first, last = sweep.jobs[0].num, sweep.jobs[-1].num
        print(f"sweep: chunk {part}: jobs {first} to {last} validated -> {sweep.sweep_dir}", flush=True)
    # tracking=mlflow: the sweep's parent run, made before the jobs so that each finds its id
    tracker = SweepTracker(sweep.jobs[0].config, sweep.sweep_dir, list(sweep.args), len(sweep.jobs))
    with watch_jobs(sweep.jobs):
        outcomes = launch(sweep)
    tracker.finish([o.state for o in outcomes])
    done = sum(o.ok for o in outcomes)
    print(f"sweep: {done} of {len(outcomes)} runs done in {sweep.sweep_dir}")
    bad = summary(outcomes)
    if bad:
        print("\n".join(["sweep: runs that did not finish:", *bad]))
        raise SweepFailed(
            f"{len(bad)} of {len(outcomes)} runs did not finish (listed above); fix the cause and re-run "
            f"the same command with hydra.sweep.dir={sweep.sweep_dir} to resume them"
        )
    return outcomes


def resume_args(sweep_dir: Path) -> list[str]:
    """The overrides a sweep was started with, read from its ``multirun.yaml``, to re-run it in place.

    Raises:
        UserError: ``sweep_dir`` is not a sweep directory.
    """
    path = sweep_dir / "multirun.yaml"
    if not path.is_file():
        raise UserError(f"{sweep_dir} is not a sweep directory (no multirun.yaml); pass the folder sweep made")
    saved = OmegaConf.load(path).hydra.overrides
    hydra_args = [o for o in saved.hydra if o != "hydra.mode=MULTIRUN" and not o.startswith("hydra.sweep.dir=")]
    return [*saved.task, *hydra_args, f"hydra.sweep.dir={_quote(os.fspath(sweep_dir))}"]
