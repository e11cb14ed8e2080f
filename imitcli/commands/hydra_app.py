"""The module-level Hydra apps behind the Typer commands.

Typer owns the command line; Hydra owns composition, multirun, launchers and output directories.
Each command first composes and validates its config (a preflight that turns every mistake into
one line), then calls its ``@hydra.main`` function with ``sys.argv`` rewritten to the overrides and
restored afterwards (Hydra reads argv itself; see Hydra issues #1964 and #2459).

The commands that write a run directory (``train``, ``deploy --train``) also resolve that folder in
the preflight and, before Hydra writes anything into it, take its lock and check what it holds: a
run of another identity, a damaged one or one another process is writing is refused in one line,
and a finished one is skipped, so an existing run's files are never touched by a refused attempt.
The folder is then pinned (``hydra.run.dir``) so that Hydra writes where the preflight looked.
"""

from __future__ import annotations

import contextlib
import shutil
import sys
from collections.abc import Callable
from importlib import import_module
from pathlib import Path
from typing import Any

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from imitcli import progress
from imitcli.commands.preflight import check_device, check_scene_choices
from imitcli.commands.presets import apply_presets
from imitcli.commands.resume import check_resumable, parse_resume_from, rewind
from imitcli.config import SCHEMAS, compose, validate
from imitcli.errors import ConfigError, RunDamaged, RunMismatch, UserError
from imitcli.log_files import guard_log_files
from imitcli.paths import conf_dir
from imitcli.resolvers import register as register_resolvers
from imitcli.runs import (
    DONE,
    RunDir,
    check_identity,
    identity_difference,
    locked,
    run_identity,
    saved_config,
    skipped_line,
    stored_identity,
)
from imitcli.stopping import sigterm_interrupts
from imitcli.storage import check_writable
from imitcli.tracking import check_available

CONF = str(conf_dir())
register_resolvers()


def output_dir() -> Path:
    """The output directory Hydra made for the current job."""
    return Path(HydraConfig.get().runtime.output_dir)


def _guarded(command: str, body: Callable[..., Any], cfg: DictConfig) -> None:
    guard_log_files()  # Hydra's log on a full disk: one warning line, not a traceback per record
    try:
        with sigterm_interrupts():  # a sweep job in a launcher's worker too: SIGTERM marks it interrupted
            body(validate(cfg, SCHEMAS[command]), output_dir())
    except UserError as exc:
        # Hydra would print a stack trace for an exception; a user mistake gets one line.
        print(f"error: {exc}", file=sys.stderr)
        if HydraConfig.get().mode == RunMode.MULTIRUN:
            # SystemExit would end the whole sweep; the run is marked failed and `sweep` reports it.
            return
        raise SystemExit(exc.exit_code) from None


@hydra.main(config_path=CONF, config_name="drive", version_base="1.3")
def drive_app(cfg: DictConfig) -> None:
    """`imitcli drive`: one episode with the autopilot (or a saved policy)."""
    from imitcli.sim.drive import run_drive

    _guarded("drive", run_drive, cfg)


@hydra.main(config_path=CONF, config_name="train", version_base="1.3")
def train_app(cfg: DictConfig) -> None:
    """`imitcli train` and every job of `imitcli sweep`: one DAgger run."""
    from imitcli.commands.train import train_run

    _guarded("train", train_run, cfg)


@hydra.main(config_path=CONF, config_name="pretrain", version_base="1.3")
def pretrain_app(cfg: DictConfig) -> None:
    """`imitcli pretrain`: transfer learning of the perception module (cached by content key)."""
    from imitcli.perception.command import run_pretrain

    _guarded("pretrain", run_pretrain, cfg)


@hydra.main(config_path=CONF, config_name="deploy_train", version_base="1.3")
def deploy_train_app(cfg: DictConfig) -> None:
    """`imitcli deploy --train`: DAgger on the robot (or the simulator) with a person as the expert."""
    from imitcli.deploy.onrobot import train_onrobot

    _guarded("deploy_train", train_onrobot, cfg)


def describe(args: list[str]) -> str:
    """`imitcli describe`: compose and validate (no Hydra app, no run directory) and describe as JSON."""
    from imitcli.perception.command import run_describe

    _, overrides = split_flags(apply_presets("describe", args))
    return run_describe(compose("describe", overrides))


def adapt(source_model: str, args: list[str]) -> None:
    """`imitcli adapt SOURCE_MODEL`: compose and validate (no Hydra app, no run directory), then AdaBN."""
    from imitcli.commands.adapt import run_adapt

    _, overrides = split_flags(apply_presets("adapt", args))
    run_adapt(source_model, compose("adapt", overrides))


def evaluate(target: Path, args: list[str], every: bool) -> str:
    """`imitcli evaluate`: compose and validate (no Hydra run directory), then the matrix."""
    _, overrides = split_flags(apply_presets("evaluate", args))
    cfg = compose("evaluate", overrides)
    check_device(cfg)  # device=cuda without a GPU: one line, before the simulator loads
    from imitcli.commands.evaluate import run_evaluate

    return run_evaluate(cfg, target, every)


APPS: dict[str, Callable[[], Any]] = {
    "drive": drive_app,
    "train": train_app,
    "pretrain": pretrain_app,
    "deploy_train": deploy_train_app,
}


_VALUED_FLAGS = {"--cfg", "-c", "--package", "-p", "--config-dir", "-cd", "--info", "-i"}


def split_flags(args: list[str]) -> tuple[list[str], list[str]]:
    """Separate Hydra's own flags (``--cfg job``, ``-m``) from config overrides."""
    flags: list[str] = []
    overrides: list[str] = []
    it = iter(args)
    for arg in it:
        if arg.startswith("-"):
            flags.append(arg)
            if arg in _VALUED_FLAGS:
                nxt = next(it, None)
                if nxt is not None:
                    flags.append(nxt)
        else:
            overrides.append(arg)
    return flags, overrides


# The commands whose Hydra app writes one run directory (hydra.run.dir) through runs.supervise.
RUN_DIR_COMMANDS = ("train", "deploy_train")
RESUME_HINTS = {"train": "imitcli train resume={run}", "deploy_train": "imitcli deploy --train --resume {run}"}


def run(command: str, args: list[str], multirun: bool = False) -> None:
    """Preflight the overrides in ``args`` for ``command``, then run its Hydra app."""
    args = apply_presets(command, args)
    flags, overrides = split_flags(args)
    if flags or multirun:
        compose(command, overrides)
        run_app(command, args, multirun)
        return
    cfg, run_dir = compose_run(command, overrides)
    check_available(cfg)
    check_device(cfg)
    # Pinned: Hydra writes where the preflight looked, even when the clock ticks over in between.
    pinned = [*(a for a in args if not a.startswith("hydra.run.dir=")), f"hydra.run.dir={_quote(str(run_dir))}"]
    check_writable(run_dir, "hydra.run.dir=DIR")
    import_heavy(command)  # after the cheap refusals; the checks below import the training code
    run_checked(command, cfg, run_dir, pinned)


def run_checked(command: str, cfg: Any, run_dir: Path, pinned: list[str]) -> None:
    """The rest of :func:`run`: the checks that read scene files and the run folder, then the app."""
    if command not in RUN_DIR_COMMANDS:
        check_scene_choices(cfg)
        fresh = not run_dir.exists()
        try:
            run_app(command, pinned)
        except SystemExit as exc:
            if fresh and exc.code:  # refused late (a damaged policy file): nothing is left of it
                remove_hydra_only(run_dir)
            raise
        return
    run = RunDir(run_dir)
    fresh = not run_dir.exists()
    if fresh:  # nothing may be made for a config that fails later: check it all first
        check_scene_choices(cfg)
    with locked(run_dir):  # held by this process until the Hydra app returns; supervise re-enters it
        if preflight_run(run, cfg, "use another hydra.run.dir"):
            if not fresh:  # after the cheap refusals of an existing run (these import torch)
                check_resumable(run, RESUME_HINTS[command].format(run=run_dir))
                check_scene_choices(cfg)
            run_app(command, pinned)


HYDRA_FILES = {".hydra", "hydra_app.log"}


def remove_hydra_only(folder: Path) -> None:
    """Remove ``folder`` if it holds only what Hydra writes into every job folder (its config
    copies and log): an output folder of a command that failed before it wrote anything."""
    with contextlib.suppress(OSError):
        if folder.is_dir() and {p.name for p in folder.iterdir()} <= HYDRA_FILES:
            shutil.rmtree(folder)


def preflight_run(run: RunDir, cfg: Any, hint: str) -> bool:
    """Check an existing run directory before anything is written to it (the caller holds its lock).

    Returns False for a finished run (skipped, with the line saying so) whose files all read back.

    Raises:
        RunDamaged: its status.json or metrics.csv cannot be read, or a finished run's file is
            damaged (:func:`imitcli.commands.verify.check_finished`).
        RunMismatch: it holds a run of another identity (``hint`` says what to do).
    """
    state = run.status().get("state")
    run.read_metrics()
    check_identity(run, cfg, hint)
    if state == DONE:
        from imitcli.commands.verify import check_finished

        check_finished(run)  # done means every file reads back, not only status.json
        print(skipped_line(run))
        return False
    return True


def compose_run(command: str, overrides: list[str]) -> tuple[Any, Path]:
    """The validated config of ``command`` and the run directory Hydra would make for it."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.errors import HydraException
    from omegaconf import open_dict

    from imitcli.config import _hydra_message

    try:
        with initialize_config_dir(config_dir=CONF, version_base="1.3", job_name=command):
            full = hydra_compose(config_name=command, overrides=list(overrides), return_hydra_config=True)
            run_dir = Path(str(full.hydra.run.dir))
    except HydraException as exc:
        raise ConfigError(f"config error: {_hydra_message(exc)}") from None
    with open_dict(full):
        del full["hydra"]
    return validate(full, SCHEMAS[command]), run_dir


def _quote(value: str) -> str:
    # Hydra's override grammar: a path is quoted (the sweep pins its folder the same way).
    return "'" + value.replace("\\", "\\\\").replace("'", "\\'") + "'"


# What a command's Hydra app imports before its first step. On a terminal, `imitcli train` and
# `pretrain` draw a "starting" bar (progress.starting, opened in cli.py) from the first import until
# their first own step: torch alone takes 3-10 s on a busy 2-core machine, a silent start otherwise.
_HEAVY = ("torch", "torchvision", "matplotlib.pyplot", "pybullet", "imitcli.learn.parts", "imitcli.sim.world")
START_IMPORTS = {"train": (*_HEAVY, "imitcli.commands.train"), "pretrain": (*_HEAVY, "imitcli.perception.command")}


def import_heavy(command: str) -> None:
    """Import ``command``'s heavy packages now, under the "starting" bar, rather than silently
    inside the checks below (only on a terminal: elsewhere they are imported where they are used)."""
    if progress.enabled():
        for name in START_IMPORTS.get(command, ()):
            import_module(name)


def run_app(command: str, args: list[str], multirun: bool = False) -> None:
    """Call the Hydra app of ``command`` with ``sys.argv`` set to ``args``, restoring it after."""
    argv = sys.argv
    sys.argv = [argv[0], *(["--multirun"] if multirun else []), *args]
    try:
        APPS[command]()
    finally:
        sys.argv = argv


def train(args: list[str]) -> None:
    """`imitcli train [overrides]`, or `imitcli train resume=DIR` to continue a run where it stopped.

    With ``resume=DIR`` the run continues with its saved config; other ``key=value`` overrides are
    applied to it, and refused if they change the run's identity (``threads=2`` does not).
    """
    _, overrides = split_flags(args)
    resume = [o.split("=", 1)[1] for o in overrides if o.startswith("resume=")]
    resume_from = [o.split("=", 1)[1] for o in overrides if o.startswith("resume_from=")]
    if not resume:
        if resume_from:
            raise UserError("resume_from=<i> goes with resume=DIR: imitcli train resume=runs/<run> resume_from=<i>")
        run("train", args)
        return
    from omegaconf import OmegaConf

    run_dir = Path(resume[0])
    extra = [o for o in overrides if not o.startswith(("resume=", "resume_from="))]
    saved = saved_config(run_dir, "resume=")
    check_writable(run_dir, "copy the run to a writable disk and resume it there")
    for override in extra:
        key = override.split("=", 1)[0]
        if "=" not in override or key.startswith(("+", "~", "hydra")) or (conf_dir() / key).is_dir():
            raise UserError(
                f"resume={run_dir} continues the run with its saved config: {override} cannot be applied to it "
                "(only single values, such as threads=2)"
            )
    merged = OmegaConf.merge(saved, OmegaConf.from_dotlist(extra))
    assert isinstance(merged, DictConfig)
    run_ = RunDir(run_dir)
    cfg = _saved_config_checked(run_, merged, bool(extra))
    with locked(run_dir):
        hint = "resume it without the overrides that differ, or start a new run in another hydra.run.dir"
        if not extra:  # the config is the saved one alone: a mismatch is damage, not a request
            check_saved_identity(run_, cfg)
        if resume_from:  # the run must be this one before anything of it is moved aside
            check_identity(run_, cfg, hint)
            rewind(run_, parse_resume_from(resume_from[0]))
        if preflight_run(run_, cfg, hint):
            check_resumable(run_, f"imitcli train resume={run_dir}")
            check_device(cfg)
            check_scene_choices(cfg)
            from imitcli.commands.train import train_run  # after the checks: it imports torch and pybullet

            train_run(cfg, run_dir)


_SAVED_HINT = "restore it, or start a new run in another hydra.run.dir"


def _saved_config_checked(run: RunDir, merged: DictConfig, overridden: bool) -> Any:
    """The validated config of a resume; a saved config that no longer validates is damaged."""
    try:
        return validate(merged, SCHEMAS["train"])
    except ConfigError as exc:
        if overridden:
            raise
        raise RunDamaged(f"{run.config_path} is damaged or was edited ({exc}); {_SAVED_HINT}") from None


def check_saved_identity(run: RunDir, cfg: Any) -> None:
    """Refuse (RunDamaged) a saved config that disagrees with the identity the run was started with."""
    try:
        check_identity(run, cfg)
    except RunMismatch:
        stored = stored_identity(run, type(cfg)) or {}
        asked = {k: v for k, v in run_identity(cfg).items() if k in stored}
        had, says = identity_difference({k: v for k, v in stored.items() if k in asked}, asked, limit=3)
        raise RunDamaged(
            f"{run.config_path} is damaged or was edited: the run was started with {had}, the file says {says}; "
            f"{_SAVED_HINT}"
        ) from None
