"""The perception module: preprocessing, a frozen CNN trunk and pooling, frame -> hypervector."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from imitcli.config import BackboneConfig, PoolingConfig
from imitcli.errors import ConfigError
from imitcli.perception.backbones import MIN_INPUT, Trunk, build_trunk
from imitcli.perception.init import delta_orthogonal_
from imitcli.perception.pooling import GlobalPool
from imitcli.perception.preprocess import preprocess_frames
from imitcli.perception.weights import check_preprocessing, load_weights


class Perception(nn.Module):
    """Frame batch -> hypervectors ``(N, D)``: preprocessing, CNN trunk, global pooling.

    Attributes:
        trunk: the convolutional part, split into units.
        pool: global average or max pooling.
        input_size: side of the square network input.
        mean: per-channel normalisation mean.
        std: per-channel normalisation std.
        normalisation: ``fixed`` (mean and std) or ``per_frame`` (see :func:`preprocess_frames`).
        weights: where the trunk's weights came from (``random``, a file).
        preprocessing: what those weights expect (``torchvision_imagenet``, ``minus_one_one``; ``""``:
            whatever the config says, for random or pretrained weights).
        key: content key of the perception checkpoint (empty when not from a checkpoint).
    """

    def __init__(
        self,
        trunk: Trunk,
        pooling: str,
        input_size: int,
        mean: Sequence[float],
        std: Sequence[float],
        weights: str = "random",
        normalisation: str = "fixed",
        preprocessing: str = "",
    ) -> None:
        super().__init__()
        self.trunk = trunk
        self.pool = GlobalPool(pooling)
        self.input_size = int(input_size)
        self.mean = [float(v) for v in mean]
        self.std = [float(v) for v in std]
        self.weights = weights
        self.normalisation = normalisation
        self.preprocessing = preprocessing
        self.key = ""
        self.report: dict[str, Any] = {}

    @property
    def hypervector_size(self) -> int:
        """D, the number of channels of the last feature map."""
        return self.trunk.out_channels

    @property
    def backbone(self) -> str:
        """Backbone name."""
        return self.trunk.name

    def preprocess(self, frames: np.ndarray | torch.Tensor) -> torch.Tensor:
        """uint8 frames ``(N, H, W, 3)`` or ``(H, W, 3)`` -> network input ``(N, 3, S, S)``."""
        return preprocess_frames(frames, self.input_size, self.mean, self.std, self.normalisation)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Preprocessed input -> hypervectors."""
        return self.pool(self.trunk(x))

    @torch.inference_mode()
    def features(self, frames: np.ndarray | torch.Tensor, batch_size: int = 64) -> np.ndarray:
        """uint8 frames -> float32 hypervectors ``(N, D)``, in eval mode, without gradients."""
        if self.training:  # eval() walks every module: ~1 ms a frame at batch 1 if done each call
            self.eval()
        x = torch.as_tensor(frames if isinstance(frames, np.ndarray | torch.Tensor) else np.asarray(frames))
        if x.ndim == 3:
            x = x.unsqueeze(0)
        device = self.device
        out = [self(self.preprocess(x[i : i + batch_size]).to(device)) for i in range(0, x.shape[0], batch_size)]
        if not out:
            return np.zeros((0, self.hypervector_size), dtype=np.float32)
        return torch.cat(out).cpu().numpy().astype(np.float32, copy=False)

    @property
    def device(self) -> torch.device:
        """Where the weights are (``cpu`` unless a command's ``device`` put them on a GPU)."""
        return next(self.parameters()).device

    def input_batches(self, frames: Any, batch_size: int) -> Iterator[torch.Tensor]:
        """Preprocessed batches of ``frames`` on the perception's device (for BatchNorm re-estimation and caching)."""
        device = self.device
        for i in range(0, len(frames), batch_size):
            yield self.preprocess(frames[i : i + batch_size]).to(device)

    def freeze(self) -> Perception:
        """Eval mode and no gradients: the perception never changes during imitation."""
        self.eval()
        self.requires_grad_(False)
        return self

    def manifest(self) -> dict[str, Any]:
        """What a policy made on these hypervectors depends on."""
        extra = {"padding": self.trunk.body.padding} if self.backbone == "mobilenet" else {}
        return {
            **extra,
            "backbone": self.backbone,
            "pooling": self.pool.kind,
            "input_size": self.input_size,
            "mean": list(self.mean),
            "std": list(self.std),
            "normalisation": self.normalisation,
            "hypervector_size": self.hypervector_size,
            "weights": self.weights,
            "preprocessing": self.preprocessing,
            "perception_key": self.key,
        }


def build_perception(backbone: BackboneConfig, pooling: PoolingConfig, seed: int = 0) -> Perception:
    """The perception module of a config, with its weights loaded (random ones seeded by ``seed``).

    BatchNorm statistics are those of the weights; :func:`imitcli.perception.load_or_pretrain`
    re-estimates them on scene frames and applies transfer learning.
    """
    if backbone.input_size < MIN_INPUT[backbone.name]:
        raise ConfigError(
            f"config error: backbone.input_size={backbone.input_size}: {backbone.name} needs at least "
            f"{MIN_INPUT[backbone.name]} pixels"
        )
    trunk = build_trunk(backbone.name, seed)
    loaded = load_weights(trunk, backbone.weights, backbone.download)
    check_preprocessing(
        loaded.preprocessing,
        backbone.mean,
        backbone.std,
        backbone.normalisation,
        f"backbone.weights={backbone.weights}",
    )
    if loaded.source == "random" and backbone.init == "delta_orthogonal":
        delta_orthogonal_(trunk.body, seed)
    return Perception(
        trunk,
        pooling.kind,
        backbone.input_size,
        backbone.mean,
        backbone.std,
        loaded.source,
        backbone.normalisation,
        loaded.preprocessing,
    )


def perception_from_manifest(manifest: dict[str, Any], source: str = "the manifest") -> Perception:
    """An empty (random) perception with the architecture and input contract of ``manifest``.

    Raises:
        UserError: a manifest whose mean, std or normalisation contradict its weights' preprocessing.
    """
    # MobileNet files from before Keras' padding carry no "padding": they padded symmetrically.
    trunk = build_trunk(str(manifest["backbone"]), 0, str(manifest.get("padding", "symmetric")))
    preprocessing = str(manifest.get("preprocessing", ""))
    normalisation = str(manifest.get("normalisation", "fixed"))  # files from before the option: fixed
    fix = "the file was edited or damaged; export or train it again"
    check_preprocessing(preprocessing, manifest["mean"], manifest["std"], normalisation, source, fix)
    perception = Perception(
        trunk,
        str(manifest["pooling"]),
        int(manifest["input_size"]),
        manifest["mean"],
        manifest["std"],
        str(manifest.get("weights", "random")),
        normalisation,
        preprocessing,
    )
    perception.key = str(manifest.get("perception_key", ""))
    return perception
