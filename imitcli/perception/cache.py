"""``load_or_pretrain``: the perception a config asks for, from the cache or freshly pretrained."""

from __future__ import annotations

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
from imitcli.perception.transfer import Log, pretrain


def find_checkpoint(cfg: Any) -> tuple[Path, bool]:
    """(checkpoint path, whether it exists) for an app config with backbone/pooling/perception/camera.

    An explicit ``perception.checkpoint`` wins; otherwise it is the cache entry of the content key.
    """
    if cfg.perception.checkpoint:
        path = Path(cfg.perception.checkpoint).expanduser()
        return path, path.is_file()
    key = content_key(cfg.backbone, cfg.pooling, cfg.perception, cfg.camera, getattr(cfg, "expert", None))
    path = checkpoint_path(cfg.backbone, cfg.perception, key)
    return path, path.is_file()


def load_or_pretrain(cfg: Any, log: Log = print, force: bool = False) -> Perception:
    """The frozen perception of an app config (sections backbone, pooling, perception, camera, expert)."""
    return load_or_pretrain_sections(
        cfg.backbone, cfg.pooling, cfg.perception, cfg.camera, getattr(cfg, "expert", None), log, force
    )


def load_or_pretrain_sections(
    backbone: BackboneConfig,
    pooling: PoolingConfig,
    cfg: PerceptionConfig,
    camera: CameraConfig,
    expert: ExpertConfig | None = None,
    log: Log = print,
    force: bool = False,
) -> Perception:
    """The frozen perception of these config sections.

    ``perception.checkpoint`` is used as is (after checking its manifest against the backbone and
    pooling config). Otherwise the cache is looked up by content key, and on a miss (or ``force``)
    :func:`~imitcli.perception.transfer.pretrain` runs and its result is stored there.
    """
    expected = config_manifest(backbone, pooling, OUT_CHANNELS[backbone.name])
    if cfg.checkpoint:
        return load_perception(cfg.checkpoint, expected)
    key = content_key(backbone, pooling, cfg, camera, expert)
    path = checkpoint_path(backbone, cfg, key)
    if path.is_file() and not force:
        log(f"perception: cached checkpoint {path}")
        return load_perception(path, {**expected, "perception_key": key})
    log(f"perception: no checkpoint for key {key[:16]}; pretraining ({backbone.name}, {backbone.input_size}px)")
    result = pretrain(backbone, pooling, cfg, camera, expert, log)
    result.perception.key = key
    save_perception(result.perception, path)
    log(f"perception: wrote {path}")
    return result.perception
