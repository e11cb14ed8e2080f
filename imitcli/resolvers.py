"""OmegaConf resolvers the shipped configs use; registered when :mod:`imitcli.commands.hydra_app` is imported.

``${imitcli.dirname:...}`` turns Hydra's ``job.override_dirname`` into one safe folder name for a
sweep job (``conf/train.yaml``'s ``hydra.sweep.subdir``): an override whose value is a path
(``perception.cache_dir=/tmp/x``) would otherwise nest folders, and many overrides would pass the
255-byte limit of a file name.

``${imitcli.hydra_subdir:'.hydra'}`` (``hydra.output_subdir`` of the commands that write run
directories) is ``.hydra`` for a new run and null for a folder that already holds one, so Hydra
never rewrites the saved config of an existing run (a continued, skipped or refused one).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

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


def hydra_subdir(name: str) -> str | None:
    """``name``, or None when the job's output directory already holds ``name/config.yaml``."""
    from hydra.core.hydra_config import HydraConfig

    try:
        output_dir = str(HydraConfig.get().runtime.output_dir)
    except Exception:  # not inside a Hydra job (e.g. `--cfg hydra --resolve`): nothing to keep
        return name
    return None if (Path(output_dir) / name / "config.yaml").exists() else name


def register() -> None:
    """Register the resolvers (idempotent)."""
    if not OmegaConf.has_resolver("imitcli.dirname"):
        OmegaConf.register_new_resolver("imitcli.dirname", job_dirname)
    if not OmegaConf.has_resolver("imitcli.hydra_subdir"):
        OmegaConf.register_new_resolver("imitcli.hydra_subdir", hydra_subdir)
