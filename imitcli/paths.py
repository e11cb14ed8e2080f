"""Where the shipped configs and scenes live, in a source checkout and in an installed wheel."""

from __future__ import annotations

from pathlib import Path

_PKG = Path(__file__).resolve().parent


def _data_dir(name: str) -> Path:
    # An installed wheel carries conf/ and scenes/ under imitcli/_data; a checkout has them at the top.
    for candidate in (_PKG / "_data" / name, _PKG.parent / name):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"imitcli data folder '{name}' not found next to {_PKG}")


def conf_dir() -> Path:
    """The folder of the shipped Hydra config groups."""
    return _data_dir("conf")


def scenes_dir() -> Path:
    """The folder of the shipped track scene files."""
    return _data_dir("scenes")
