"""`imitcli verify RUN`: read back every file a run holds and name each damaged one in a line.

A resume reads only what it needs to go on, and a finished run was skipped without reading
anything: a truncated ``dataset/iter_002.npz`` went unnoticed until something read it. Here every
file is read the way its reader reads it: the saved config validated and held against
``identity.json``, ``status.json`` and ``metrics.csv`` parsed (one row per completed iteration),
``eval_episodes.csv`` counted per iteration, each policy's zip checked member by member against
its CRC, the arrays of each dataset block and each ``eval_paths`` file loaded, Hydra's two other
files parsed and held against each other, and each plot checked from its PNG signature to its end
chunk. Only ``hydra_app.log`` (free text) is not checked. `train resume=` of a finished run runs this first.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from imitcli.errors import RunDamaged, UserError
from imitcli.eval_log import EPISODES_FILE, PATHS_DIR
from imitcli.runs import RunDir, saved_config

PNG_START, PNG_END = b"\x89PNG\r\n\x1a\n", b"IEND\xaeB`\x82"
_NUMBERED = re.compile(r"^(?:pi_(\d+)\.(?:pt|onnx)|iter_(\d+)\.npz)$")


@dataclass(frozen=True)
class Problem:
    """One damaged or missing file: its path, the iteration it belongs to (None: the whole run), why."""

    path: Path
    iteration: int | None
    reason: str

    def line(self) -> str:
        """The problem as the one line verify prints."""
        of = f" (iteration {self.iteration})" if self.iteration is not None else ""
        return f"{self.path}{of}: {self.reason}"


@dataclass(frozen=True)
class Verdict:
    """What verify found: the files it read and the damaged ones, in the order a run writes them."""

    run: Path
    read: int
    problems: tuple[Problem, ...]
    last_completed: int

    def summary(self) -> str:
        """One line: intact, or how many files are damaged and which resume still works."""
        if not self.problems:
            return f"{self.run}: intact ({self.read} files read; {self.last_completed} iterations completed)"
        bad = f"{len(self.problems)} of {self.read} files are damaged (listed above)"
        needed = [p for p in self.problems if p.path.suffix != ".png"]  # a resume draws the plots again
        damaged = [p.iteration for p in needed if p.iteration is not None]
        if not needed:
            again = f"imitcli train resume={self.run} resume_from={self.last_completed}"
            return f"{self.run}: {bad}; only plots, which {again} draws again"
        if len(damaged) == len(needed):  # only iterations' files: the ones before them still hold
            good = max(min(damaged) - 1, 0)
            intact = f"iterations 1..{good} are intact" if good else "no iteration is intact"
            resume = f"imitcli train resume={self.run} resume_from={good}"
            return f"{self.run}: {bad}; {intact}: resume from there with {resume}"
        return f"{self.run}: {bad}; restore them from a copy, or start the run again in another folder"


def _caught(path: Path, check: Callable[[], Any]) -> Problem | None:
    """``check()``; a RunDamaged (or any UserError) it raises becomes the file's problem."""
    try:
        check()
    except UserError as exc:
        return Problem(path, None, _reason(str(exc), path))
    return None


def _reason(message: str, path: Path) -> str:
    # The readers' messages name the file and how to go on; the line names the file already.
    text = message.removeprefix(str(path)).lstrip(": ").split("; ")[0].removeprefix("is ")
    return text or "damaged"


def _config_problems(run: RunDir) -> list[Problem]:
    """The saved config: a YAML mapping that validates, with the identity the run was started with."""
    from imitcli.commands.hydra_app import check_saved_identity
    from imitcli.config import SCHEMAS, validate

    try:
        cfg = validate(saved_config(run.root, "verify "), SCHEMAS["train"])
    except UserError as exc:
        return [Problem(run.config_path, None, _reason(str(exc), run.config_path))]
    try:
        check_saved_identity(run, cfg)
    except UserError as exc:
        # identity.json unreadable, or readable and the config disagrees with it (the config's fault)
        path = run.identity_path if str(exc).startswith(str(run.identity_path)) else run.config_path
        return [Problem(path, None, _reason(str(exc), path))]
    return []


def _hydra_problems(run: RunDir) -> list[Problem]:
    """``.hydra/overrides.yaml`` a list of strings equal to ``hydra.yaml``'s own record of them."""
    import yaml

    folder = run.config_path.parent
    overrides, hydra = folder / "overrides.yaml", folder / "hydra.yaml"
    loaded: dict[Path, Any] = {}
    problems = []
    for path in (hydra, overrides):
        if not path.exists():
            problems.append(Problem(path, None, "missing"))
            continue
        try:
            loaded[path] = yaml.safe_load(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
            problems.append(Problem(path, None, f"damaged (not YAML: {type(exc).__name__})"))
    recorded = None
    if hydra in loaded:
        try:
            recorded = loaded[hydra]["hydra"]["overrides"]["task"]
            loaded[hydra]["hydra"]["runtime"]["choices"].items()
        except (TypeError, KeyError, AttributeError):
            problems.append(Problem(hydra, None, "damaged (no hydra.overrides.task or hydra.runtime.choices)"))
    if overrides in loaded:
        listed = loaded[overrides]
        if not isinstance(listed, list) or not all(isinstance(o, str) for o in listed):
            problems.append(Problem(overrides, None, "damaged (not a list of overrides)"))
        elif recorded is not None and listed != recorded:
            problems.append(Problem(overrides, None, f"damaged (it lists {listed}, hydra.yaml records {recorded})"))
    return problems


def _metrics_problems(run: RunDir, last: int) -> list[Problem]:
    try:
        rows = len(run.read_metrics())
    except RunDamaged as exc:
        return [Problem(run.metrics_path, None, _reason(str(exc), run.metrics_path))]
    if rows < last:
        return [Problem(run.metrics_path, rows + 1, f"{rows} rows; the row of iteration {rows + 1} is missing")]
    if rows > last:
        return [Problem(run.metrics_path, None, f"{rows} rows, but status.json says {last} iterations completed")]
    return []


def _episode_problems(run: RunDir, last: int) -> list[Problem]:
    from imitcli.commands.resume import _episode_counts

    path = run.root / EPISODES_FILE
    counts = _episode_counts(run)
    if counts is None or last == 0:
        return []
    if not counts:
        return [Problem(path, None, "damaged (not a table of episodes)")]
    for i in range(1, last + 1):
        if counts.get(i, 0) == 0 or counts.get(i) != counts.get(1):
            rows = f"{counts.get(i, 0)} evaluation episode rows, {counts.get(1, 0)} of iteration 1"
            return [Problem(path, i, f"damaged ({rows})")]
    if max(counts) > last:
        return [Problem(path, None, f"rows of iteration {max(counts)}, but {last} iterations completed")]
    return []


def _png_problem(path: Path) -> str:
    data = path.read_bytes()
    if not data.startswith(PNG_START):
        return "damaged (not a PNG image)"
    if not data.endswith(PNG_END):
        return "damaged (cut short: no end chunk)"
    return ""


def _numbered(folder: Path) -> dict[int, list[Path]]:
    """The policies or dataset blocks in ``folder`` by iteration (temporaries left out)."""
    found: dict[int, list[Path]] = {}
    for path in sorted(folder.iterdir()) if folder.is_dir() else []:
        match = _NUMBERED.match(path.name)
        if match:
            found.setdefault(int(match.group(1) or match.group(2)), []).append(path)
    return found


def verify_run(run_dir: Path) -> Verdict:
    """Read every file of the run in ``run_dir``; the damaged ones, in the order the run writes them.

    Raises:
        UserError: ``run_dir`` holds no run (no ``.hydra/config.yaml`` and no ``status.json``).
    """
    from imitcli.commands.resume import _block_problem, _policy_problem

    run = RunDir(run_dir)
    if not run.config_path.exists() and not run.status_path.exists():
        raise UserError(f"{run_dir}: no run there (no .hydra/config.yaml, no status.json); pass a run directory")
    problems: list[Problem] = []
    read = 0

    def counted(found: list[Problem], *paths: Path) -> None:
        nonlocal read
        read += sum(p.exists() for p in paths)
        problems.extend(found)

    last = 0
    status_problem = _caught(run.status_path, run.status)
    if status_problem is None and not run.status_path.exists():
        status_problem = Problem(run.status_path, None, "missing")
    if status_problem is None:
        last = run.last_completed()
    counted([status_problem] if status_problem else [], run.status_path)
    counted(_config_problems(run), run.config_path, run.identity_path)
    hydra_folder = run.config_path.parent
    counted(_hydra_problems(run), hydra_folder / "hydra.yaml", hydra_folder / "overrides.yaml")
    counted(_metrics_problems(run, last) if status_problem is None else [], run.metrics_path)
    counted(_episode_problems(run, last) if status_problem is None else [], run.root / EPISODES_FILE)
    policies, blocks = _numbered(run.policy_path(0).parent), _numbered(run.dataset_path(1).parent)
    for i in range(0, max([last, *policies, *blocks]) + 1):
        wanted = [run.policy_path(i)] + ([run.dataset_path(i)] if i else [])
        present = {*policies.get(i, []), *blocks.get(i, [])}
        for path in sorted(present | {p for p in wanted if i <= last}):
            check = _policy_problem if path.parent == run.policy_path(0).parent else _block_problem
            reason = "missing" if not path.exists() else check(path)
            if path.suffix == ".pt" and path.with_suffix(".onnx") in present and not path.exists():
                reason = ""  # an on-robot run's policies are ONNX files
            reason = reason if reason in ("", "missing") else f"damaged ({reason})"
            counted([Problem(path, i, reason)] if reason else [], path)
    for i, found in sorted(_numbered(run.root / PATHS_DIR).items()):  # kept for the plot; an older run has none
        for path in found:
            reason = _block_problem(path)
            counted([Problem(path, i, f"damaged ({reason})")] if reason else [], path)
    for path in sorted((run.root / "plots").glob("*.png")):
        reason = _png_problem(path)
        counted([Problem(path, None, reason)] if reason else [], path)
    return Verdict(run.root, read, tuple(problems), last)


def check_finished(run: RunDir) -> None:
    """Refuse (RunDamaged) to call a finished run done when one of its files is damaged.

    For ``train resume=`` (or ``train`` into the folder) of a finished run: the lines go to stderr
    and the one error line says which resume still works.
    """
    import sys

    verdict = verify_run(run.root)
    if verdict.problems:
        for problem in verdict.problems:
            print(problem.line(), file=sys.stderr)
        raise RunDamaged(verdict.summary().replace("listed above", "listed above; the run is not done"))


def run_verify(run_dir: Path) -> str:
    """`imitcli verify RUN`: each damaged file on a line of stdout, then the verdict.

    Returns:
        The verdict line of an intact run.

    Raises:
        RunDamaged: a file is damaged (the lines were printed; the message says what still works).
    """
    verdict = verify_run(run_dir)
    for problem in verdict.problems:
        print(problem.line())
    if verdict.problems:
        raise RunDamaged(verdict.summary())
    return verdict.summary()
