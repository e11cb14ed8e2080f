"""The blocks of D on disk: one ``dataset/iter_<i>.npz`` per iteration (hypervectors, labels, per-frame
metadata), written by every kind of run (one scene, several, the robot) and read back on resume."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from imitcli.errors import RunDamaged
from imitcli.learn.rollout import Rollout
from imitcli.runs import write_npz

_BLOCK_KEYS = ("hypervectors", "expert", "agent", "executed", "errors", "poses", "expert_in_control")
_META = "meta_"  # prefix of the extra per-frame columns (the on-robot log) in a block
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
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise RunDamaged(
            f"{path} is damaged or missing ({type(exc).__name__}); this run cannot be continued; "
            "start a new one in another folder"
        ) from None


def load_block(path: Path) -> Rollout:
    """Read a block written by :func:`save_block`."""
    with np.load(path) as data:
        fields = {k: data[k] for k in _BLOCK_KEYS}
        frames = data["frames"] if "frames" in data.files else None
        meta = {k[len(_META) :]: data[k] for k in data.files if k.startswith(_META)}
    return Rollout(**fields, seconds=0.0, frames=frames, meta=meta)
