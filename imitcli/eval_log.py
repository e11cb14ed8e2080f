"""The per-episode evaluation record of a run: ``eval_episodes.csv``, and the paths driven.

``metrics.csv`` keeps one mean per iteration; this file keeps what the mean is made of, one row per
(iteration, evaluation episode): its scene, the start pose, the pure agent's AEF (Eq. 1 and Eq. 2), its
collision frames and progress, and the expert's AEF and progress from the same start. Every variant
of a sweep draws its evaluation start poses from the seed alone, so episode ``k`` of seed ``s`` is
the same start for all of them: the report pairs variants on these (seed, episode) units.

The file is rewritten atomically (:mod:`imitcli.storage`) after each iteration, before the status
commits it; a resumed run keeps the rows of its completed iterations, read back as written, so it
ends byte-identical to an uninterrupted one.

``eval_paths/iter_<i>.npz`` keeps where each evaluation episode of iteration i went (x, y per frame,
one array per episode): ``trajectories.png`` is drawn from these at the end of a run, the
episodes that ``metrics.csv`` scored, instead of driving the policies again.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from imitcli.errors import RunDamaged
from imitcli.storage import NPZ_UNREADABLE, write_npz, write_text

EPISODES_FILE = "eval_episodes.csv"
PATHS_DIR = "eval_paths"
EPISODE_COLUMNS = (
    "iteration",
    "episode",
    "scene",
    "start_x",
    "start_y",
    "start_yaw",
    "condition",
    "aef",
    "aef_steer",
    "collision_frames",
    "progress",
    "expert_aef",
    "expert_collision_frames",
    "expert_progress",
)


def episode_rows(
    i: int, agent: Sequence[Any], expert: Sequence[Any], starts: Sequence[Any], scene: str, first: int = 0
) -> list[dict[str, Any]]:
    """The rows of iteration ``i`` in ``scene``: agent episode ``k`` beside the expert's episode ``k``
    from ``starts[k]``, numbered from ``first`` (a run over several scenes numbers its episodes on
    across them, scene after scene).

    ``agent`` and ``expert`` are :class:`imitcli.learn.rollout.Rollout` s; a start is a
    :class:`imitcli.sim.Pose` (or None where the episode started where the robot stood).
    """
    rows = []
    for k, (a, e, start) in enumerate(zip(agent, expert, starts, strict=True), start=first):
        rows.append(
            {
                "iteration": i,
                "episode": k,
                "scene": scene,
                "start_x": float("nan") if start is None else float(start.x),
                "start_y": float("nan") if start is None else float(start.y),
                "start_yaw": float("nan") if start is None else float(start.yaw),
                "condition": a.condition,
                "aef": a.aef(),
                "aef_steer": a.aef_steer(),
                "collision_frames": int(np.count_nonzero(a.errors[:, 0] > 0)),
                "progress": float(a.progress),
                "expert_aef": e.aef(),
                "expert_collision_frames": int(np.count_nonzero(e.errors[:, 0] > 0)),
                "expert_progress": float(e.progress),
            }
        )
    return rows


def read_episode_rows(root: Path, before: int, per_iteration: int) -> list[dict[str, str]]:
    """The rows of iterations ``1 .. before - 1`` as written (strings), for a resume; [] when none.

    Raises:
        RunDamaged: the file is unreadable or lacks rows of a completed iteration (one line).
    """
    path = root / EPISODES_FILE
    if not path.exists():  # a run made before this file existed
        return []
    cannot = "this run cannot be continued; start a new one in another folder"
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise RunDamaged(f"{path} is damaged (unreadable: {type(exc).__name__}); {cannot}") from None
    kept = [row for row in rows if (row.get("iteration") or "").isdigit() and int(row["iteration"]) < before]
    expected = (before - 1) * per_iteration
    if len(kept) != expected:
        raise RunDamaged(
            f"{path} is damaged (it has {len(kept)} episode rows of iterations 1..{before - 1}, "
            f"{expected} expected); {cannot}"
        )
    return kept


def write_episode_rows(root: Path, rows: Sequence[dict[str, Any]]) -> None:
    """Rewrite ``eval_episodes.csv`` atomically with ``rows``."""
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=list(EPISODE_COLUMNS), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _fmt(row.get(k, "")) for k in EPISODE_COLUMNS})  # a run from before a column: empty
    write_text(root / EPISODES_FILE, out.getvalue())


def _fmt(value: Any) -> str:
    if isinstance(value, float | np.floating):
        return f"{float(value):.6g}"
    return str(value)


def paths_file(root: Path, i: int) -> Path:
    """``<run>/eval_paths/iter_<i>.npz``: the paths of iteration ``i``'s evaluation episodes."""
    return root / PATHS_DIR / f"iter_{i:03d}.npz"


def write_paths(root: Path, i: int, episodes: Sequence[Any]) -> None:
    """Write where each evaluation episode (a :class:`~imitcli.learn.rollout.Rollout`) of iteration ``i`` went."""
    arrays: dict[str, Any] = {f"episode_{k}": np.asarray(ep.poses[:, :2]) for k, ep in enumerate(episodes)}
    write_npz(paths_file(root, i), **arrays)


def read_paths(root: Path, i: int, episodes: int) -> list[np.ndarray] | None:
    """The ``episodes`` paths (x, y per frame) of iteration ``i``; None where the file is missing (a
    run made before it existed), damaged or of another episode count."""
    try:
        with np.load(paths_file(root, i), allow_pickle=False) as data:
            paths = [np.asarray(data[f"episode_{k}"]) for k in range(episodes)]
            if len(data.files) != episodes:
                return None
    except NPZ_UNREADABLE:
        return None
    if any(p.ndim != 2 or p.shape[1] != 2 for p in paths):
        return None
    return paths
