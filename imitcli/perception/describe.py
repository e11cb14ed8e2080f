"""`imitcli describe`: the composed model as a JSON-ready dict (no weights are loaded or trained)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from imitcli.learn.policy import Heads
from imitcli.perception.backbones import build_trunk, parameter_counts
from imitcli.perception.cache import locate
from imitcli.perception.transfer import trainable_layers


def describe_model(cfg: Any) -> dict[str, Any]:
    """Backbone, conv parameter counts, hypervector, head layout, trainable count, input, checkpoint.

    Args:
        cfg: a validated config with backbone, pooling, head, perception and camera sections.
    """
    trunk = build_trunk(cfg.backbone.name)
    counts = parameter_counts(trunk)
    heads = Heads(trunk.out_channels, cfg.head)
    found = locate(cfg.backbone, cfg.pooling, cfg.perception, cfg.camera, getattr(cfg, "expert", None))
    layers = trainable_layers(cfg.perception, cfg.backbone.name)
    start = trunk.split_index(min(layers, len(trunk.units)))
    return {
        "backbone": cfg.backbone.name,
        "weights": cfg.backbone.weights,
        "conv_parameters": counts["parameters"],
        "conv_parameters_with_bn_statistics": counts["parameters_with_bn_statistics"],
        "bn_statistics": counts["bn_statistics"],
        "layers": len(trunk.units),
        "pretrain_trainable_layers": layers,
        "pretrain_trainable_parameters": sum(p.numel() for u in trunk.units[start:] for p in u.parameters()),
        "pooling": cfg.pooling.kind,
        "hypervector_size": trunk.out_channels,
        "input_size": [cfg.backbone.input_size, cfg.backbone.input_size],
        "normalisation": {
            "kind": cfg.backbone.normalisation,
            "mean": list(cfg.backbone.mean),
            "std": list(cfg.backbone.std),
        },
        "head": {
            "layout": cfg.head.layout,
            "sizes": [trunk.out_channels, *heads.hidden, 1],
            "outputs": {"steer": "tanh [-1, 1]", "throttle": "sigmoid [0, 1]"},
            "trainable_parameters": heads.trainable_parameters,
        },
        "perception_checkpoint": str(found.path) if found.exists else None,
        "perception_checkpoint_expected": str(found.path),
        "perception_source": found.source,
        "perception_provenance": _provenance(found.path) if found.exists else None,
    }


def _provenance(path: Path) -> dict[str, Any] | None:
    """How a checkpoint was made (its command, commit, threads, ...), from the report beside it."""
    try:
        report = json.loads(path.with_suffix(".json").read_text()).get("report", {})
    except (OSError, ValueError, AttributeError):
        return None
    made = report.get("provenance") if isinstance(report, dict) else None
    return dict(made) if isinstance(made, dict) else None
