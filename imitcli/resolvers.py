"""OmegaConf resolvers the shipped configs use; registered when :mod:`imitcli.commands.hydra_app` is imported.

``${imitcli.dirname:...}`` turns Hydra's ``job.override_dirname`` into one safe folder name for a
sweep job (``conf/train.yaml``'s ``hydra.sweep.subdir``): an override whose value is a path
(``perception.cache_dir=/tmp/x``) would otherwise nest folders, and many overrides would pass the
255-byte limit of a file name.
"""

from __future__ import annotations

import hashlib

from omegaconf import OmegaConf

MAX_DIRNAME = 150


def job_dirname(override_dirname: str, limit: int = MAX_DIRNAME) -> str:
    """A single folder name from ``override_dirname``: ``/`` becomes ``_``; over ``limit`` characters
    it is cut and ends in a short hash of the whole, so different grids never share a folder."""
    name = override_dirname.replace("/", "_").replace("\\", "_")
    if len(name) <= limit:
        return name
    digest = hashlib.sha1(override_dirname.encode()).hexdigest()[:10]
    return f"{name[: limit - len(digest) - 1]}-{digest}"


def register() -> None:
    """Register the resolvers (idempotent)."""
    if not OmegaConf.has_resolver("imitcli.dirname"):
        OmegaConf.register_new_resolver("imitcli.dirname", job_dirname)
