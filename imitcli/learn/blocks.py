"""The blocks of D on disk: one ``dataset/iter_<i>.npz`` per iteration (hypervectors, labels, per-frame
metadata), written by every kind of run (one scene, several, the robot) and read back on resume."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from imitcli.errors import RunDamaged, UserError
from imitcli.learn.rollout import Rollout
from imitcli.runs import RunDir, write_npz
from imitcli.storage import NPZ_UNREADABLE

_BLOCK_KEYS = ("hypervectors", "expert", "agent", "executed", "errors", "poses", "expert_in_control")
_META = "meta_"  # prefix of the extra per-frame columns (the on-robot log) in a block


def save_block(path: Path, D_i: Rollout) -> None:
    """Write one iteration's block of D (hypervectors, labels, per-frame metadata)."""
    arrays = {k: getattr(D_i, k) for k in _BLOCK_KEYS}
    if D_i.frames is not None:
        arrays["frames"] = D_i.frames
    arrays.update({f"{_META}{k}": v for k, v in D_i.meta.items()})
    write_npz(path, **arrays)


def load_block_for_resume(path: Path) -> Rollout:
    """:func:`load_block` for a resume: a missing or unreadable block is one line."""
    try:
        return load_block(path)
    except NPZ_UNREADABLE as exc:
        raise RunDamaged(
            f"{path} is damaged or missing ({type(exc).__name__}); this run cannot be continued; "
            "start a new one in another folder"
        ) from None


def prior_blocks(policy: Path) -> list[Rollout]:
    """The dataset blocks of the run a policy ``runs/<run>/policies/pi_N.pt`` comes from, iterations
    1..N: a driving prior's frames for ``init_data``. Missing or unreadable: one line."""
    policy = Path(policy).expanduser()
    name = policy.stem
    if policy.parent.name != "policies" or not name.startswith("pi_") or not name[3:].isdigit():
        raise UserError(f"init_data=true: {policy} is not a run's policy (runs/<run>/policies/pi_N.pt); pass one")
    prior = RunDir(policy.parent.parent)
    blocks = []
    for i in range(1, int(name[3:]) + 1):
        path = prior.dataset_path(i)
        try:
            blocks.append(load_block(path))
        except NPZ_UNREADABLE as exc:
            raise UserError(
                f"init_data=true: {path} is damaged or missing ({type(exc).__name__}); "
                "pass init_data=false to start from the heads only"
            ) from None
    return blocks


def starting_blocks(cfg: Any, run: RunDir, first: int) -> list[Rollout]:
    """What D holds before iteration ``first`` of a train run: the prior's blocks (``init_data``), then
    the run's own of iterations 1 .. first - 1 (a resume)."""
    prior = prior_blocks(Path(cfg.init)) if getattr(cfg, "init_data", False) and cfg.init else []
    return prior + [load_block_for_resume(run.dataset_path(i)) for i in range(1, first)]


def load_block(path: Path) -> Rollout:
    """Read a block written by :func:`save_block`."""
    with np.load(path) as data:
        fields = {k: data[k] for k in _BLOCK_KEYS}
        frames = data["frames"] if "frames" in data.files else None
        meta = {k[len(_META) :]: data[k] for k in data.files if k.startswith(_META)}
    return Rollout(**fields, seconds=0.0, frames=frames, meta=meta)
