"""Perception module: a frozen CNN (MobileNet v1, VGG19, InceptionV3) + pooling -> hypervector.

``build_perception`` makes one from a config; ``load_or_pretrain`` finds a transfer-learned
checkpoint by content key or makes it (BatchNorm re-estimation + training of the last layers on
scene-state targets); ``preprocess_frames`` is the one preprocessing of camera frames.
"""

from imitcli.perception.backbones import BACKBONES, Trunk, build_trunk, parameter_counts
from imitcli.perception.cache import find_checkpoint, load_or_pretrain, load_or_pretrain_sections
from imitcli.perception.checkpoint import check_manifest, content_key, load_perception, save_perception
from imitcli.perception.model import Perception, build_perception, perception_from_manifest
from imitcli.perception.preprocess import preprocess_frames
from imitcli.perception.transfer import PretrainResult, pretrain

__all__ = [
    "BACKBONES",
    "Perception",
    "PretrainResult",
    "Trunk",
    "build_perception",
    "build_trunk",
    "check_manifest",
    "content_key",
    "find_checkpoint",
    "load_or_pretrain",
    "load_or_pretrain_sections",
    "load_perception",
    "parameter_counts",
    "perception_from_manifest",
    "preprocess_frames",
    "pretrain",
    "save_perception",
]
