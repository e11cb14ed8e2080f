"""`imitcli report`: many runs -> the paper's comparison figures with seeds, a summary table and a
list of the runs that did not finish.

Runs are grouped into *variants* by the overrides that differ between them (the swept values),
leaving the seed out, so each variant's seeds give a mean and a 95% band. Only finished runs
(``status.json`` state ``done``) enter the curves and the table; the others are listed, and so is
a run whose files cannot be read (state ``damaged``, with what is wrong), beside the failed ones.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from omegaconf import DictConfig, OmegaConf

from imitcli.errors import UserError
from imitcli.runs import DONE, RunDir, write_text
from imitcli.storage import check_writable

DAMAGED = "damaged"
# The metrics columns the report reads; a metrics.csv without them is damaged.
REPORT_COLUMNS = ("iteration", "aef", "aef_steer", "expert_aef")

SEED_KEYS = frozenset({"seed"})
# Two-sided 95% quantiles of Student's t for 1..30 degrees of freedom.
_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145,
         2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048,
         2.045, 2.042)  # fmt: skip
WITHIN = 1.2  # "close to the expert": AEF at most this many times the expert's


@dataclass
class Run:
    """One run directory as the report sees it."""

    path: Path
    overrides: dict[str, str]
    choices: dict[str, str]
    config: DictConfig
    status: dict[str, Any]
    metrics: pd.DataFrame
    variant: str = ""
    values: dict[str, str] = field(default_factory=dict)

    @property
    def state(self) -> str:
        """``done``, ``failed``, ``interrupted``, ``running``, ``missing`` (no status.json) or ``damaged``."""
        return str(self.status.get("state", "missing"))

    @property
    def complete(self) -> bool:
        """Finished, with metrics to show."""
        return self.state == DONE and not self.metrics.empty

    def value(self, key: str) -> str:
        """The run's value for an override key: the override, else its group choice or config value."""
        if key in self.overrides:
            return self.overrides[key]
        if key in self.choices:
            return self.choices[key]
        found = OmegaConf.select(self.config, key, default=None)
        return "(default)" if found is None else str(found)


# -------------------------------------------------------------------------------------------- load
def t975(n: int) -> float:
    """Half-width factor of a 95% confidence interval of a mean of ``n`` samples (0 for n < 2)."""
    if n < 2:
        return 0.0
    df = n - 1
    return _T975[df - 1] if df <= len(_T975) else 1.96 + 2.5 / df


def find_runs(paths: Sequence[Path]) -> list[Path]:
    """The run directories in ``paths``: run directories themselves, or sweep directories' jobs.

    Raises:
        UserError: a path is neither a run directory nor a folder holding run directories.
    """
    found: list[Path] = []
    for path in paths:
        if (path / ".hydra").is_dir():
            found.append(path)
            continue
        jobs = [p for p in path.iterdir() if (p / ".hydra").is_dir()] if path.is_dir() else []
        if not jobs:
            raise UserError(f"{path}: not a run directory or a sweep directory (no .hydra/ in it or below)")
        found.extend(sorted(jobs, key=_job_order))
    return found


def _job_order(path: Path) -> tuple[int, str]:
    head = path.name.split("_", 1)[0]
    return (int(head), path.name) if head.isdigit() else (1 << 30, path.name)


def _parse_overrides(lines: Iterable[str]) -> dict[str, str]:
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parser = OverridesParser.create()
    out: dict[str, str] = {}
    for override in parser.parse_overrides(list(lines)):
        out[override.key_or_group] = override.get_value_element_as_str()
    return out


def load_run(path: Path) -> Run:
    """Read one run's config, overrides, Hydra choices, status and metrics.

    A run whose files cannot be read (a damaged status.json, metrics.csv or saved config) is
    returned with state ``damaged`` and the reason as its error, so the report lists it and goes on.
    """
    try:
        return _load_run(path)
    except _DAMAGE as exc:
        reason = str(exc).splitlines()[0] if str(exc).strip() else type(exc).__name__
        if not isinstance(exc, UserError):
            reason = f"{type(exc).__name__}: {reason}"
        status: dict[str, Any] = {"state": DAMAGED, "error": reason[:300]}
        return Run(
            path=path, overrides={}, choices={}, config=OmegaConf.create({}), status=status, metrics=pd.DataFrame()
        )


def _damage_types() -> tuple[type[BaseException], ...]:
    import yaml
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    return (UserError, OSError, ValueError, KeyError, TypeError, yaml.YAMLError, OmegaConfBaseException, HydraException)


_DAMAGE = _damage_types()


def _read_metrics(run: RunDir) -> pd.DataFrame:
    if not run.metrics_path.exists():
        return pd.DataFrame()
    try:
        metrics = pd.read_csv(run.metrics_path)
    except (ValueError, UnicodeDecodeError) as exc:  # pandas' ParserError and EmptyDataError are ValueErrors
        raise UserError(f"{run.metrics_path} is damaged ({type(exc).__name__})") from None
    for column in REPORT_COLUMNS:
        if column not in metrics or not pd.api.types.is_numeric_dtype(metrics[column]):
            raise UserError(f"{run.metrics_path} is damaged (no numeric column {column!r})")
    return metrics


def _load_run(path: Path) -> Run:
    hydra_dir = path / ".hydra"
    config = OmegaConf.load(hydra_dir / "config.yaml") if (hydra_dir / "config.yaml").exists() else None
    overrides: Any = []
    if (hydra_dir / "overrides.yaml").exists():
        overrides = OmegaConf.load(hydra_dir / "overrides.yaml")
    choices: dict[str, str] = {}
    if (hydra_dir / "hydra.yaml").exists():
        raw = OmegaConf.select(OmegaConf.load(hydra_dir / "hydra.yaml"), "hydra.runtime.choices", default={})
        choices = {str(k): str(v) for k, v in dict(raw).items() if not str(k).startswith("hydra/")}
    run = RunDir(path)
    return Run(
        path=path,
        overrides=_parse_overrides(str(o) for o in overrides),
        choices=choices,
        config=config if isinstance(config, DictConfig) else OmegaConf.create({}),
        status=run.status(),
        metrics=_read_metrics(run),
    )


def load_runs(paths: Sequence[Path]) -> list[Run]:
    """Load every run under ``paths``, with a progress bar when there are many, and name variants."""
    from imitcli.progress import track

    dirs = find_runs(paths)
    many = track(dirs, "reading runs", len(dirs), "runs") if len(dirs) >= 10 else dirs
    runs = [load_run(path) for path in many]
    name_variants(runs)
    return runs


def varying_keys(runs: Sequence[Run]) -> list[str]:
    """The override keys whose value differs between runs, seeds left out, in first-seen order."""
    keys: list[str] = []
    for run in runs:
        keys.extend(k for k in run.overrides if k not in keys and k not in SEED_KEYS)
    return [k for k in keys if len({run.value(k) for run in runs}) > 1]


def name_variants(runs: Sequence[Run]) -> list[str]:
    """Set each run's variant name from its swept values; return the variants in first-seen order."""
    keys = varying_keys([r for r in runs if r.state != DAMAGED])  # a damaged run's overrides are unknown
    order: list[str] = []
    for run in runs:
        run.values = {k: run.value(k) for k in keys}
        run.variant = ", ".join(f"{k}={v}" for k, v in run.values.items()) or "all runs"
        if run.variant not in order:
            order.append(run.variant)
    return order


# --------------------------------------------------------------------------------------- aggregate
def curve(runs: Sequence[Run], metric: str) -> pd.DataFrame:
    """Per iteration: mean, 95% band (``lo``, ``hi``) and ``n`` over the runs of one variant."""
    table = pd.concat(
        [r.metrics.set_index("iteration")[metric].rename(str(r.path)) for r in runs if metric in r.metrics],
        axis=1,
    )
    n = table.notna().sum(axis=1)
    mean = table.mean(axis=1)
    half = table.std(axis=1, ddof=1).fillna(0.0) / np.sqrt(n) * n.map(t975)
    return pd.DataFrame({"mean": mean, "lo": mean - half, "hi": mean + half, "n": n})


def _mean_ci(values: Sequence[float]) -> tuple[float, float]:
    arr = np.asarray([v for v in values if v is not None and not math.isnan(v)], dtype=float)
    if arr.size == 0:
        return math.nan, math.nan
    half = float(arr.std(ddof=1) / math.sqrt(arr.size) * t975(arr.size)) if arr.size > 1 else 0.0
    return float(arr.mean()), half


def _status_number(runs: Sequence[Run], key: str) -> list[float]:
    return [float(r.status[key]) for r in runs if r.status.get(key) is not None]


def first_within(mean_aef: pd.Series, mean_expert: pd.Series, factor: float = WITHIN) -> float:
    """The first iteration whose mean AEF is at most ``factor`` x the expert's (NaN if none)."""
    close = mean_aef[mean_aef <= factor * mean_expert.reindex(mean_aef.index)]
    return float(close.index[0]) if len(close) else math.nan


def area_under(metrics: pd.DataFrame, metric: str = "aef") -> float:
    """Trapezoidal area under one run's ``metric`` over its iterations."""
    x = metrics["iteration"].to_numpy(dtype=float)
    y = metrics[metric].to_numpy(dtype=float)
    return float(np.trapezoid(y, x)) if len(x) > 1 else float(y.sum())


def summarise(runs: Sequence[Run]) -> pd.DataFrame:
    """One row per variant (finished runs only) with the summary numbers of the report."""
    rows = []
    done = [r for r in runs if r.complete]
    for variant in dict.fromkeys(r.variant for r in done):
        group = [r for r in done if r.variant == variant]
        final = [r.metrics.sort_values("iteration").iloc[-1] for r in group]
        aef, aef_ci = _mean_ci([float(f["aef"]) for f in final])
        steer, steer_ci = _mean_ci([float(f["aef_steer"]) for f in final])
        expert, _ = _mean_ci([float(f["expert_aef"]) for f in final])
        auc, auc_ci = _mean_ci([area_under(r.metrics) for r in group])
        fps, _ = _mean_ci(_status_number(group, "hypervector_fps"))
        wall, _ = _mean_ci(_status_number(group, "wall_seconds"))
        trainable = _status_number(group, "trainable_parameters")
        conv = _status_number(group, "conv_parameters")
        rows.append(
            {
                "variant": variant,
                **group[0].values,
                "runs": len(group),
                "iterations": int(max(len(r.metrics) for r in group)),
                "final_aef": aef,
                "final_aef_ci95": aef_ci,
                "final_aef_steer": steer,
                "final_aef_steer_ci95": steer_ci,
                "expert_aef": expert,
                "first_within_1.2x_expert": first_within(
                    curve(group, "aef")["mean"], curve(group, "expert_aef")["mean"]
                ),
                "auc_aef": auc,
                "auc_aef_ci95": auc_ci,
                "trainable_parameters": int(trainable[0]) if trainable else math.nan,
                "conv_parameters": int(conv[0]) if conv else math.nan,
                "hypervector_fps": fps,
                "wall_seconds": wall,
            }
        )
    return pd.DataFrame(rows)


def not_finished(runs: Sequence[Run]) -> list[Run]:
    """The runs that failed, were interrupted, are still running or left no status/metrics."""
    return [r for r in runs if not r.complete]


def check_reportable(runs: Sequence[Run]) -> None:
    """Refuse (UserError) a report with nothing in it: every run damaged (its metrics or status
    unreadable) or without a single metrics row. With at least one good run the damaged ones are
    listed in the report instead."""
    if any(r.state != DAMAGED and not r.metrics.empty for r in runs):
        return
    damaged = [r for r in runs if r.state == DAMAGED]
    first = damaged[0] if damaged else runs[0]
    why = first.status.get("error") or "no metrics.csv rows"
    more = f" (and {len(runs) - 1} other runs)" if len(runs) > 1 else ""
    raise UserError(
        f"no run could be reported: {first.path}: {why}{more}; restore the files or resume the run "
        "(imitcli train resume=RUN_DIR), then report again"
    )


def mixed_perception(runs: Sequence[Run]) -> dict[str, int]:
    """Variants whose finished runs used more than one perception checkpoint (e.g. a run resumed
    after the perception code changed), with the number of distinct checkpoints."""
    keys: dict[str, set[str]] = {}
    for r in runs:
        if r.complete and r.status.get("perception_key"):
            keys.setdefault(r.variant, set()).add(str(r.status["perception_key"]))
    return {variant: len(k) for variant, k in keys.items() if len(k) > 1}


# ------------------------------------------------------------------------------------------- write
@dataclass(frozen=True)
class Report:
    """What `imitcli report` wrote and found."""

    out: Path
    summary: pd.DataFrame
    unfinished: tuple[Run, ...]
    files: tuple[Path, ...]
    pairs: pd.DataFrame = field(default_factory=pd.DataFrame)
    warnings: tuple[str, ...] = ()
    power: str = ""


def _fmt(value: Any, ci: Any = None, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if isinstance(value, float) and value.is_integer() and ci is None and digits == 0:
        return f"{int(value):,}"
    text = f"{value:,.{digits}f}" if isinstance(value, float) else f"{value:,}"
    if ci is not None and not math.isnan(ci) and ci > 0:
        text += f" ± {ci:.{digits}f}"
    return text


def markdown(
    summary: pd.DataFrame,
    unfinished: Sequence[Run],
    title: str,
    mixed: dict[str, int] | None = None,
    paired: str = "",
    winner: str | None = None,
) -> str:
    """The summary table, the pairwise verdicts (``paired``; ``winner`` is starred) and the
    unfinished runs as Markdown."""
    head = (
        "| variant | runs | final AEF (Eq. 1) | final AEF (Eq. 2) | expert AEF | first i ≤ 1.2× expert "
        "| area under AEF | trainable params | conv params | hypervector fps | wall s |"
    )
    lines = [f"# {title}", "", "Mean ± 95% half-width over seeds (finished runs only).", "", head]
    lines.append("|" + "---|" * head.count(" | ") + "---|")
    for row in summary.to_dict("records"):
        first = row["first_within_1.2x_expert"]
        cells = [
            f"`{row['variant']}`" + (" ★" if row["variant"] == winner else ""),
            str(row["runs"]),
            _fmt(row["final_aef"], row["final_aef_ci95"]),
            _fmt(row["final_aef_steer"], row["final_aef_steer_ci95"]),
            _fmt(row["expert_aef"]),
            "never" if math.isnan(first) else str(int(first)),
            _fmt(row["auc_aef"], row["auc_aef_ci95"]),
            _fmt(row["trainable_parameters"], digits=0),
            _fmt(row["conv_parameters"], digits=0),
            _fmt(row["hypervector_fps"], digits=1),
            _fmt(row["wall_seconds"], digits=1),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    for variant, n in (mixed or {}).items():
        lines.append(f"\nWarning: the runs of `{variant}` used {n} different perception checkpoints.")
    if paired:
        lines += ["", paired.rstrip("\n")]
    lines += ["", f"## Failed, damaged or incomplete runs ({len(unfinished)})", ""]
    for run in unfinished:
        last = run.status.get("last_completed", 0)
        error = run.status.get("error") or ""
        if run.state == DAMAGED:
            lines.append(f"- `{run.path.name}`: damaged: {error}")
            continue
        lines.append(
            f"- `{run.path.name}`: {run.state}, last completed iteration {last}" + (f": {error}" if error else "")
        )
    if not unfinished:
        lines.append("none")
    return "\n".join(lines) + "\n"


def runs_table(runs: Sequence[Run]) -> pd.DataFrame:
    """One row per run: where it is, its variant, state, and final numbers when it has any."""
    rows = []
    for r in runs:
        last: dict[Any, Any] = {}
        if not r.metrics.empty:
            last = r.metrics.sort_values("iteration").iloc[-1].to_dict()
        rows.append(
            {
                "run": str(r.path),
                "variant": r.variant,
                "seed": r.value("seed"),
                "state": r.state,
                "iterations": len(r.metrics),
                "final_aef": last.get("aef", math.nan),
                "final_aef_steer": last.get("aef_steer", math.nan),
                "error": r.status.get("error") or "",
            }
        )
    return pd.DataFrame(rows)


def check_paths(paths: Sequence[Path]) -> None:
    """Refuse (one UserError line) a path that does not exist."""
    missing = [p for p in paths if not p.exists()]
    if missing:
        raise UserError(f"{missing[0]}: no such directory; pass a sweep directory or run directories")


def default_out(paths: Sequence[Path]) -> Path:
    """``<sweep dir>/report`` for one sweep directory, else ``report`` beside the run directories."""
    import os

    if len(paths) == 1 and not (paths[0] / ".hydra").is_dir():
        return paths[0] / "report"
    parents = [p.resolve().parent for p in paths]
    return Path(os.path.commonpath(parents)) / "report"


def write_report(
    paths: Sequence[Path], out: Path | None = None, power: float | None = None, margin: float | None = None
) -> Report:
    """Read the runs under ``paths`` and write figures, tables and the unfinished list to ``out``.

    Beside them: ``floor.png`` (AEF relative to the expert's on the same starts), the pairwise
    verdicts (``pairwise.csv`` and a section of ``summary.md``) and, with ``power`` (a difference
    in AEF), ``power.md``: the seeds and episodes needed to detect it. With ``margin`` (a difference
    in final AEF too small to matter), a pair whose interval lies within plus or minus it is
    ``equivalent``.

    Raises:
        UserError: a path is not a run or sweep directory, or no run could be read (all damaged
            or without a metrics row).
        DiskError: ``out`` cannot be written (read-only, forbidden, full).
    """
    from imitcli.report import pairwise as paired
    from imitcli.report.figures import plot_floor_relative, plot_metric

    for flag, value in (("--power", power), ("--margin", margin)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise UserError(f"{flag} {value}: give a difference in AEF above 0, e.g. {flag} 0.05")
    check_paths(paths)
    out = out or default_out(paths)
    check_writable(out, "--out DIR")  # a read-only or full place is one line, before any reading
    runs = load_runs(paths)
    check_reportable(runs)
    out.mkdir(parents=True, exist_ok=True)
    variants = name_variants(runs)
    summary = summarise(runs)
    unfinished = tuple(not_finished(runs))
    title = paths[0].resolve().name if len(paths) == 1 else f"{len(runs)} runs"
    files = []
    units = [paired.variant_units(runs, v) for v in variants if v in set(summary.get("variant", []))]
    pairs = paired.pairwise(units, margin)
    warnings = paired.wide_intervals(pairs) if len(pairs) else []
    winner = paired.best(pairs, [u.variant for u in units]) if len(pairs) else None
    section = paired.markdown(pairs, winner, warnings) if len(pairs) else ""
    if not summary.empty:
        for metric in ("aef", "aef_steer"):
            files.append(out / f"{metric}.png")
            plot_metric(runs, variants, metric, files[-1], f"{title}: mean and 95% band over seeds")
        files.append(out / "floor.png")
        plot_floor_relative(units, variants, files[-1], f"{title}: relative to the expert on the same starts")
    power_text = ""
    if power is not None and units:
        power_text = paired.power_markdown(paired.power(units, power), power, all(u.per_episode for u in units))
        write_text(out / "power.md", power_text)
        files.append(out / "power.md")
    write_text(out / "summary.csv", summary.to_csv(index=False))
    write_text(out / "runs.csv", runs_table(runs).to_csv(index=False))
    write_text(out / "pairwise.csv", pairs.to_csv(index=False))
    write_text(out / "summary.md", markdown(summary, unfinished, title, mixed_perception(runs), section, winner))
    files += [out / "summary.csv", out / "runs.csv", out / "pairwise.csv", out / "summary.md"]
    from imitcli.report.forgetting import write_forgetting  # sequential multi-scene runs only

    files += write_forgetting(runs, out)
    return Report(out, summary, unfinished, tuple(files), pairs, tuple(warnings), power_text)


def run_report(
    paths: Sequence[Path],
    out: Path | None = None,
    power: float | None = None,
    margin: float | None = None,
    records: Path | None = None,
) -> str:
    """`imitcli report`: write the report of ``paths`` (with ``records``, from the records made of
    them first: :mod:`imitcli.report.records`); returns what it prints."""
    if records is not None:
        from imitcli.report.records import record_and_report

        return record_and_report(list(paths), records, out, power, margin)
    return describe(write_report(paths, out, power, margin))


def describe(report: Report) -> str:
    """What `imitcli report` prints: where the files went and which runs did not finish."""
    lines = [f"report: {len(report.summary)} variants -> {report.out}"]
    lines += [f"  {p}" for p in report.files]
    lines += [f"report: {w}" for w in report.warnings]
    if report.power:
        lines.append(report.power.rstrip("\n"))
    lines.append(f"report: {len(report.unfinished)} failed or incomplete runs")
    lines += [f"  {r.path} [{r.state}] {r.status.get('error') or ''}".rstrip() for r in report.unfinished]
    return "\n".join(lines)
