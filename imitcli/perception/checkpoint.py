"""Perception checkpoints: a manifest, a content key, and the cache that finds them again.

A checkpoint is one file ``<cache_dir>/<backbone>-<key>.pt`` (loadable with ``weights_only``) with
the trunk's weights and a manifest, and a readable ``.json`` beside it with the pretrain report.
The key hashes everything the weights depend on: backbone config (with the bytes of a weights file),
pooling, the perception config (scenes, conditions, images, layers, optimiser, seed), camera,
expert, the scene files' contents and the code version; any change makes a new checkpoint.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch

import imitcli
from imitcli.config import BackboneConfig, CameraConfig, ExpertConfig, PerceptionConfig, PoolingConfig
from imitcli.errors import UserError
from imitcli.perception.model import Perception, perception_from_manifest
from imitcli.runs import atomic_path, write_text

CHECKPOINT_FORMAT = "imitcli-perception/1"
# Bump when a change to the pretraining code changes what the same config produces.
# 3: the obstacle targets of what the camera sees (imitcli.sim.targets) and procedural obstacles; the
#    expert config counts only where the autopilot drives between images (perception.drive_steps).
PRETRAIN_VERSION = 3
# The manifest keys a consumer of hypervectors depends on; a mismatch on any of them is refused.
CONTRACT_KEYS = (
    "backbone",
    "pooling",
    "input_size",
    "mean",
    "std",
    "normalisation",
    "hypervector_size",
    "perception_key",
)


def check_manifest(found: dict[str, Any], expected: dict[str, Any], source: str) -> None:
    """Refuse a policy/perception whose input contract differs from what this config expects.

    Raises:
        UserError: one line naming the first differing key, both values and the fix.
    """
    for key in CONTRACT_KEYS:
        if key not in expected or key not in found:
            continue
        a, b = found[key], expected[key]
        if key == "perception_key" and (not a or not b):
            continue
        if a != b:
            raise UserError(
                f"{source} was made for {key}={a!r} but this config has {key}={b!r}; "
                "use the matching config or train a new policy"
            )


def config_manifest(backbone: BackboneConfig, pooling: PoolingConfig, hypervector_size: int) -> dict[str, Any]:
    """The input contract a config asks for (compare with :func:`check_manifest`)."""
    return {
        "backbone": backbone.name,
        "pooling": pooling.kind,
        "input_size": backbone.input_size,
        "mean": [float(v) for v in backbone.mean],
        "std": [float(v) for v in backbone.std],
        "normalisation": backbone.normalisation,
        "hypervector_size": hypervector_size,
    }


def _file_digest(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _padding(backbone: BackboneConfig) -> dict[str, str]:
    return {"padding": "keras"} if backbone.name == "mobilenet" else {}


def content_key(
    backbone: BackboneConfig,
    pooling: PoolingConfig,
    cfg: PerceptionConfig,
    camera: CameraConfig,
    expert: ExpertConfig | None = None,
) -> str:
    """The hex content key of the perception these configs produce."""
    from imitcli.sim import load_scene

    weights = backbone.weights
    if weights not in ("random", "imagenet"):
        path = Path(weights).expanduser()
        weights = f"file:{_file_digest(path)}" if path.is_file() else f"missing:{weights}"
    perception = dataclasses.asdict(cfg)
    for local in ("checkpoint", "cache_dir", "render_processes", "runtime"):  # where and how, not what
        perception.pop(local)
    perception.pop("render_size")  # in the camera entry: the images' size is the camera's that renders them
    for option in ("mirror", "right_loops", "swa"):  # keys from before the options, for the same images and training
        if not perception[option]:
            perception.pop(option)
    # A scene file by its bytes; a procedural layout (layout:<seed>) is its name, the seed that makes it.
    paths = {name: Path(load_scene(name).path) for name in cfg.scenes}
    scenes = {name: _file_digest(path) if path.is_file() else name for name, path in paths.items()}
    payload = {
        "code": [imitcli.__version__, PRETRAIN_VERSION],
        # MobileNet's Keras padding changed what the same config computes: new keys for it only.
        "backbone": {**dataclasses.asdict(backbone), "weights": weights, **_padding(backbone)},
        "pooling": dataclasses.asdict(pooling),
        "perception": perception,
        "camera": dataclasses.asdict(cfg.images_camera(camera)),
        "scenes": scenes,
    }
    if cfg.drive_steps:  # the autopilot drives between the images only then: otherwise it draws nothing
        payload["expert"] = dataclasses.asdict(expert or ExpertConfig())
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def checkpoint_path(backbone: BackboneConfig, cfg: PerceptionConfig, key: str) -> Path:
    """Where the checkpoint of ``key`` lives in the cache."""
    return Path(cfg.cache_dir).expanduser() / f"{backbone.name}-{key[:16]}.pt"


def save_perception(perception: Perception, path: Path) -> Path:
    """Write a perception checkpoint (weights + manifest) and its report as JSON beside it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    manifest = perception.manifest()
    payload = {
        "format": CHECKPOINT_FORMAT,
        "manifest": json.dumps(manifest, sort_keys=True),
        "report": json.dumps(perception.report, sort_keys=True),
        "state_dict": perception.state_dict(),
    }
    # A per-process temporary name: parallel sweep jobs may pretrain the same key at once.
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    write_text(path.with_suffix(".json"), json.dumps({"manifest": manifest, "report": perception.report}, indent=2))
    return path


def load_tensors(path: Path) -> Any:
    """``torch.load`` of tensors and plain containers only (no pickled code runs), its warnings hushed.

    Raises whatever torch raises for a truncated, foreign or code-carrying file; callers name it.
    """
    with warnings.catch_warnings():  # torch warns about foreign pickle protocols before refusing them
        warnings.simplefilter("ignore")
        return torch.load(path, map_location="cpu", weights_only=True)


def read_payload(path: Path, fmt: str, what: str, hint: str) -> dict[str, Any]:
    """The dict saved in an imitcli file of format ``fmt``, read without running pickled code.

    Raises:
        UserError: one line for a missing file, a file that is not ``what`` (a foreign or
            malicious pickle, a truncated file) or one of another format; ``hint`` says what to pass.
    """
    if not path.is_file():
        raise UserError(f"{what} {path} not found; {hint}")
    try:
        payload = load_tensors(path)
    except Exception as exc:  # not ours, truncated, or pickled objects we do not execute
        raise UserError(f"cannot read {what} {path} ({type(exc).__name__}); {hint}") from None
    if not isinstance(payload, dict) or payload.get("format") != fmt:
        raise UserError(f"{path} is not an imitcli {what} ({fmt}); {hint}")
    return payload


MANIFEST_FIX = "the file was edited or damaged; export or train it again"


def read_manifest(payload: dict[str, Any], path: Path, what: str) -> dict[str, Any]:
    """The manifest of a payload from :func:`read_payload`: a JSON object, its sizes positive.

    Raises:
        UserError: one line for a manifest that is missing, not a JSON object, or holds a size
            that is not a positive whole number (such a file fails only later, mid-inference).
    """
    text = payload.get("manifest")
    try:
        manifest = json.loads(text) if isinstance(text, str) else None
    except ValueError:
        manifest = None
    if not isinstance(manifest, dict):
        problem = "none" if text is None else "not a JSON object"
        raise UserError(f"{what} {path} has a damaged manifest ({problem}); {MANIFEST_FIX}")
    for key in ("input_size", "hypervector_size"):
        value = manifest.get(key)
        if key in manifest and not (type(value) is int and value > 0):
            raise UserError(
                f"{what} {path} has a damaged manifest ({key}={value!r} is not a positive whole number); {MANIFEST_FIX}"
            )
    return manifest


@contextlib.contextmanager
def damaged_file(path: Path, what: str) -> Iterator[None]:
    """Building a model from a file's manifest and weights: what a damaged or edited file raises
    there (a missing key, a value of the wrong type) becomes one UserError line naming the file."""
    try:
        yield
    except UserError:
        raise
    except KeyError as exc:
        missing = exc.args[0] if exc.args else "?"
        raise UserError(f"{what} {path} has a damaged manifest or weights (no {missing!r}); {MANIFEST_FIX}") from None
    except (TypeError, ValueError, AttributeError) as exc:
        first = (str(exc).splitlines() or [""])[0][:160]
        raise UserError(
            f"{what} {path} has a damaged manifest or weights ({type(exc).__name__}: {first}); {MANIFEST_FIX}"
        ) from None


def load_perception(path: str | Path, expected: dict[str, Any] | None = None) -> Perception:
    """Read a perception checkpoint, refusing one whose manifest differs from ``expected``."""
    path = Path(path).expanduser()
    payload = read_payload(
        path, CHECKPOINT_FORMAT, "perception checkpoint", "set perception.checkpoint=... or null to pretrain"
    )
    manifest = read_manifest(payload, path, "perception checkpoint")
    if expected is not None:
        check_manifest(manifest, expected, f"perception checkpoint {path}")
    with damaged_file(path, "perception checkpoint"):
        perception = perception_from_manifest(manifest, f"perception checkpoint {path}")
        try:
            perception.load_state_dict(payload["state_dict"])
        except RuntimeError as exc:
            first = str(exc).splitlines()[0]
            raise UserError(f"perception checkpoint {path} does not fit its manifest: {first}") from None
        perception.report = json.loads(payload.get("report", "{}"))
    return perception.freeze()
