"""The `imitcli` command line. Commands only parse, call a module and print; no logic lives here."""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

import typer

from imitcli.errors import UserError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Lightweight direct-policy imitation learning (DAgger) for robot navigation.",
)
HYDRA = {"allow_extra_args": True, "ignore_unknown_options": True}
OVERRIDES = typer.Argument(None, help="Hydra overrides, e.g. scene=lane_keep camera.width=64")


@app.callback()
def _root() -> None:
    """imitcli: train, sweep, report, drive, pretrain, describe, deploy, bench."""


def _guard(call: Callable[[], Any]) -> Any:
    """Run ``call``; a user mistake becomes one line on stderr and a non-zero exit."""
    try:
        return call()
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise typer.Exit(exc.exit_code) from None


@app.command(context_settings=HYDRA)
def drive(overrides: list[str] = OVERRIDES) -> None:
    """Drive a scene with the autopilot (or policy=RUN/policies/pi_N.pt) and write video, CSV, plot."""
    from imitcli import hydra_app

    _guard(lambda: hydra_app.run("drive", overrides or []))


@app.command(context_settings=HYDRA)
def train(overrides: list[str] = OVERRIDES) -> None:
    """Run DAgger (Algorithm 1) and log AEF per iteration; `train resume=RUN_DIR` continues a run."""
    from imitcli import hydra_app

    _guard(lambda: hydra_app.train(overrides or []))


def main() -> None:
    """Entry point for `python -m imitcli`."""
    app()
