"""`imitcli bench`: the speed and memory benchmarks of a source checkout (its ``benchmarks/`` folder)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from imitcli.errors import UserError


def run_bench(quick: bool, only: Sequence[str], out: Path | None) -> None:
    """Run ``benchmarks.run`` (every benchmark, or ``only`` those), print its table, write its JSON.

    Raises:
        UserError: no ``benchmarks/`` folder (a wheel has none), a missing development package, an
            unknown benchmark name or a bad ``--out``.
    """
    try:
        from benchmarks.run import run_benchmarks
    except ModuleNotFoundError as exc:
        if exc.name is None or exc.name.split(".")[0] != "benchmarks":
            raise UserError(f"imitcli bench needs {exc.name}; pip install -e '.[dev]' (make setup)") from None
        raise UserError(
            "imitcli bench needs the benchmarks/ folder of a source checkout (a wheel has none); "
            "run `make bench` in a clone of the repository"
        ) from None
    try:
        run_benchmarks(quick, only, out)
    except ValueError as exc:
        raise UserError(str(exc)) from None
