"""The module-level Hydra apps behind the Typer commands.

Typer owns the command line; Hydra owns composition, multirun, launchers and output directories.
Each command first composes and validates its config (a preflight that turns every mistake into
one line), then calls its ``@hydra.main`` function with ``sys.argv`` rewritten to the overrides and
restored afterwards (Hydra reads argv itself; see Hydra issues #1964 and #2459).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from imitcli.config import SCHEMAS, compose, validate
from imitcli.errors import UserError
from imitcli.paths import conf_dir
from imitcli.resolvers import register as register_resolvers

CONF = str(conf_dir())
register_resolvers()


def output_dir() -> Path:
    """The output directory Hydra made for the current job."""
    return Path(HydraConfig.get().runtime.output_dir)


def _guarded(command: str, body: Callable[..., Any], cfg: DictConfig) -> None:
    try:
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

    _, overrides = split_flags(args)
    return run_describe(compose("describe", overrides))


def adapt(source_model: str, args: list[str]) -> None:
    """`imitcli adapt SOURCE_MODEL`: compose and validate (no Hydra app, no run directory), then AdaBN."""
    from imitcli.commands.adapt import run_adapt

    _, overrides = split_flags(args)
    run_adapt(source_model, compose("adapt", overrides))


def evaluate(target: Path, args: list[str], every: bool) -> str:
    """`imitcli evaluate`: compose and validate (no Hydra run directory), then the matrix."""
    from imitcli.commands.evaluate import run_evaluate

    _, overrides = split_flags(args)
    return run_evaluate(compose("evaluate", overrides), target, every)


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


def run(command: str, args: list[str], multirun: bool = False) -> None:
    """Preflight the overrides in ``args`` for ``command``, then run its Hydra app."""
    _, overrides = split_flags(args)
    compose(command, overrides)
    run_app(command, args, multirun)


def run_app(command: str, args: list[str], multirun: bool = False) -> None:
    """Call the Hydra app of ``command`` with ``sys.argv`` set to ``args``, restoring it after."""
    argv = sys.argv
    sys.argv = [argv[0], *(["--multirun"] if multirun else []), *args]
    try:
        APPS[command]()
    finally:
        sys.argv = argv


def train(args: list[str]) -> None:
    """`imitcli train [overrides]`, or `imitcli train resume=DIR` to continue a run where it stopped."""
    _, overrides = split_flags(args)
    resume = [o.split("=", 1)[1] for o in overrides if o.startswith("resume=")]
    if not resume:
        run("train", args)
        return
    from imitcli.commands.train import resume_config, train_run

    run_dir = Path(resume[0])
    cfg = validate(resume_config(run_dir), SCHEMAS["train"])
    train_run(cfg, run_dir)
