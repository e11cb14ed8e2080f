"""``load_or_pretrain``: the perception a config asks for, shipped with the package, from the cache
or freshly pretrained."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from imitcli.config import BackboneConfig, CameraConfig, ExpertConfig, PerceptionConfig, PoolingConfig
from imitcli.perception.backbones import OUT_CHANNELS
from imitcli.perception.checkpoint import (
    checkpoint_path,
    config_manifest,
    content_key,
    load_perception,
    save_perception,
)
from imitcli.perception.model import Perception
from imitcli.perception.shipped import provenance, shipped_path
from imitcli.perception.transfer import Log, pretrain

SOURCES = ("perception.checkpoint", "shipped", "cache", "pretrain")


@dataclass(frozen=True)
class Located:
    """Where a config's perception is: its path, whether the file is there, and which source
    (:data:`SOURCES`: ``pretrain`` means it is made on first use, into the cache path)."""

    path: Path
    exists: bool
    source: str
    key: str | None = None


def locate(
    backbone: BackboneConfig,
    pooling: PoolingConfig,
    cfg: PerceptionConfig,
    camera: CameraConfig,
    expert: ExpertConfig | None = None,
) -> Located:
    """An explicit ``perception.checkpoint`` wins; then the checkpoint shipped with the package under
    the content key; then the cache entry of the key (made by pretraining when missing)."""
    if cfg.checkpoint:
        path = Path(cfg.checkpoint).expanduser()
        return Located(path, path.is_file(), "perception.checkpoint")
    key = content_key(backbone, pooling, cfg, camera, expert)
    shipped = shipped_path(backbone.name, key)
    if shipped.is_file():
        return Located(shipped, True, "shipped", key)
    path = checkpoint_path(backbone, cfg, key)
    return Located(path, path.is_file(), "cache" if path.is_file() else "pretrain", key)


def find_checkpoint(cfg: Any) -> tuple[Path, bool]:
    """(checkpoint path, whether it exists) for an app config with backbone/pooling/perception/camera."""
    found = locate(cfg.backbone, cfg.pooling, cfg.perception, cfg.camera, getattr(cfg, "expert", None))
    return found.path, found.exists


def load_or_pretrain(cfg: Any, log: Log = print, force: bool = False, device: str | None = None) -> Perception:
    """The frozen perception of an app config (sections backbone, pooling, perception, camera, expert).
    A pretraining runs on ``device`` (a resolved one; None: the config's ``device``, where it has one)."""
    if device is None:
        from imitcli.device import resolve_device

        device = resolve_device(getattr(cfg, "device", "cpu"))
    return load_or_pretrain_sections(
        cfg.backbone, cfg.pooling, cfg.perception, cfg.camera, getattr(cfg, "expert", None), log, force, device
    )


def load_or_pretrain_sections(
    backbone: BackboneConfig,
    pooling: PoolingConfig,
    cfg: PerceptionConfig,
    camera: CameraConfig,
    expert: ExpertConfig | None = None,
    log: Log = print,
    force: bool = False,
    device: str = "cpu",
) -> Perception:
    """The frozen perception of these config sections.

    ``perception.checkpoint`` is used as is (after checking its manifest against the backbone and
    pooling config). Otherwise the shipped checkpoint of the content key, then the cache's; on a
    miss (or ``force``, which also passes the shipped file by)
    :func:`~imitcli.perception.transfer.pretrain` runs and its result is stored in the cache, with
    how it was made (:func:`~imitcli.perception.shipped.provenance`). The loaded perception is on
    the CPU; a pretraining runs on ``device``.
    """
    expected = config_manifest(backbone, pooling, OUT_CHANNELS[backbone.name])
    if cfg.checkpoint:
        return load_perception(cfg.checkpoint, expected)
    found = locate(backbone, pooling, cfg, camera, expert)
    key = str(found.key)
    if found.exists and not force:
        log(f"perception: {found.source} checkpoint {found.path}")
        return load_perception(found.path, {**expected, "perception_key": key})
    path = checkpoint_path(backbone, cfg, key)
    log(f"perception: no checkpoint for key {key[:16]}; pretraining ({backbone.name}, {backbone.input_size}px)")
    import torch

    made = provenance(torch.get_num_threads(), device)
    result = pretrain(backbone, pooling, cfg, camera, expert, log, device)
    result.perception.key = key
    result.perception.report["provenance"] = made
    save_perception(result.perception, path)
    log(f"perception: wrote {path}")
    return result.perception
