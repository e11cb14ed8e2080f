"""Run every benchmark, print one table and write ``benchmarks/results/<date>.json``.

Usage: python -m benchmarks.run [--quick] [--only NAME ...] [--out FILE] [--threads N]
(``make bench``, ``make bench-quick``, ``imitcli bench [--quick]``).

Figures are ratios measured side by side in one run, because a shared machine is noisy; the JSON
file holds every raw figure and a description of the machine.
"""

from __future__ import annotations

import argparse
import datetime as dt
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from benchmarks.common import ROOT, Section, Sizes, machine, write_json
from imitcli.progress import task
from imitcli.storage import check_writable

NAMES = ("extraction", "rollout", "retraining", "deploy", "runtimes", "memory", "sweep", "threads", "pretraining")
RESULTS = ROOT / "benchmarks" / "results"


def _runners() -> dict[str, Callable[[Sizes, dict[str, Section]], Section]]:
    from benchmarks import (
        deploy_latency,
        deploy_runtimes,
        extract_speed,
        memory,
        pretrain_speed,
        retrain_speed,
        rollout_speed,
        sweep_speed,
        threads_speed,
    )

    def mem(sizes: Sizes, done: dict[str, Section]) -> Section:
        deploy = done.get("deploy")
        return memory.run(sizes, deploy.details.get("deploy_peak_rss_bytes") if deploy else None)

    return {
        "extraction": lambda s, _: extract_speed.run(s),
        "rollout": lambda s, _: rollout_speed.run(s),
        "retraining": lambda s, _: retrain_speed.run(s),
        "deploy": lambda s, _: deploy_latency.run(s),
        "runtimes": lambda s, _: deploy_runtimes.run(s),
        "memory": mem,
        "sweep": lambda s, _: sweep_speed.run(s),
        "threads": lambda s, _: threads_speed.run(s),
        "pretraining": lambda s, _: pretrain_speed.run(s),
    }


def default_out(quick: bool) -> Path:
    """``benchmarks/results/<date>.json`` (``<date>-quick.json`` for the quick sizes)."""
    stamp = dt.datetime.now().strftime("%Y-%m-%d")
    return RESULTS / f"{stamp}{'-quick' if quick else ''}.json"


def run_benchmarks(
    quick: bool = False, only: Sequence[str] = (), out: Path | None = None, threads: int = 0
) -> tuple[list[Section], Path]:
    """Run the chosen benchmarks (all by default), print the table, write the JSON; (sections, path).

    Raises:
        ValueError: an unknown benchmark name in ``only``, or ``out`` is a folder.
        DiskError: the folder of ``out`` cannot be written (read-only, forbidden, full).
    """
    import torch

    unknown = sorted(set(only) - set(NAMES))
    if unknown:
        raise ValueError(f"unknown benchmark {', '.join(unknown)}; choose from {', '.join(NAMES)}")
    out = out or default_out(quick)
    if out.is_dir():
        raise ValueError(f"--out {out} is a folder; give a file name, e.g. --out {out / 'bench.json'}")
    check_writable(out.parent, option="--out FILE")  # before minutes of measuring, not after
    if threads:
        torch.set_num_threads(threads)
    sizes = Sizes.make(quick)
    runners = _runners()
    desc = machine()
    done: dict[str, Section] = {}
    seconds: dict[str, float] = {}
    chosen = [name for name in NAMES if not only or name in only]
    with task("bench", len(chosen), "benchmarks") as bar:
        for name in chosen:
            bar.update(description=f"bench: {name}")
            t0 = time.perf_counter()
            done[name] = runners[name](sizes, done)
            seconds[name] = round(time.perf_counter() - t0, 2)
            bar.advance()
    sections = list(done.values())
    payload: dict[str, Any] = {
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "quick": quick,
        "machine": desc,
        "load_average_after": machine()["load_average"],
        "benchmark_seconds": seconds,
        "sections": [s.as_dict() for s in sections],
    }
    path = write_json(out, payload)
    print_table(sections, desc, path)
    return sections, path


def _value(v: float) -> str:
    return f"{v:,.3f}" if abs(v) < 10 else f"{v:,.1f}"


def print_table(sections: list[Section], desc: dict[str, Any], path: Path) -> None:
    """The rich table of every row, with the machine in the caption."""
    from rich.console import Console
    from rich.table import Table

    caption = f"{desc['cpu']}, {desc['cores']} cores, torch {desc['torch']} with {desc['torch_threads']} threads"
    table = Table(title="imitcli benchmarks", caption=caption)
    for col in ("benchmark", "measure", "value", "unit", "target", "note"):
        table.add_column(col, justify="right" if col == "value" else "left")
    for section in sections:
        for row in section.rows:
            target = row.target
            if row.met is not None:
                target = f"{target} {'[green]met[/]' if row.met else '[red]missed[/]'}"
            table.add_row(row.benchmark, row.name, _value(row.value), row.unit, target, row.note)
    console = Console(width=None if Console().is_terminal else 160)
    console.print(table)
    console.print(f"results: {path}")


def markdown_table(sections: list[Section]) -> str:
    """The rows as a Markdown table (for the docs)."""
    lines = ["| benchmark | measure | value | unit | target |", "|---|---|---:|---|---|"]
    for section in sections:
        for row in section.rows:
            target = row.target + ("" if row.met is None else (" met" if row.met else " missed"))
            name = row.name.strip().replace("|", "\\|")
            lines.append(f"| {row.benchmark} | {name} | {_value(row.value)} | {row.unit} | {target.strip()} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    """Parse the arguments and run."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny sizes (CI): checks the scripts run")
    parser.add_argument("--only", nargs="*", default=[], choices=NAMES, help="run only these")
    parser.add_argument("--out", type=Path, default=None, help="JSON file (default benchmarks/results/<date>.json)")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (default: torch's own)")
    parser.add_argument("--markdown", action="store_true", help="also print the table as Markdown")
    args = parser.parse_args(argv)
    sections, _ = run_benchmarks(args.quick, args.only, args.out, args.threads)
    if args.markdown:
        print(markdown_table(sections))


if __name__ == "__main__":
    main()
