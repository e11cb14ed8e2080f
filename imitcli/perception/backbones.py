"""The three backbones of the paper as ordered lists of layers ("units").

A :class:`Trunk` keeps the original module (``body``) so that checkpoints keep their source key
layout (torchvision's for VGG19 and InceptionV3, :mod:`imitcli.perception.mobilenet`'s for MobileNet),
and a list of units that partitions its forward pass. The units are what "freeze every layer but the
last k" counts: a conv+BN+ReLU6 for MobileNet (27), a conv+ReLU (with its max-pool) for VGG19 (16),
a stem convolution or a Mixed block for InceptionV3 (16).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from imitcli.perception.mobilenet import MobileNetV1

BACKBONES: tuple[str, ...] = ("mobilenet", "vgg19", "inceptionv3", "nature_cnn")
OUT_CHANNELS: dict[str, int] = {"mobilenet": 1024, "vgg19": 512, "inceptionv3": 2048, "nature_cnn": 512}
# perception.trainable_layers: null trains this many last units: the last three depthwise-separable
# blocks of MobileNet (and as many units of VGG19/InceptionV3), every layer of the small NatureCNN.
DEFAULT_TRAINABLE: dict[str, int] = {"mobilenet": 6, "vgg19": 6, "inceptionv3": 6, "nature_cnn": 4}
# perception.epochs: null trains this many epochs (a whole NatureCNN from its random init needs more).
DEFAULT_EPOCHS: dict[str, int] = {"mobilenet": 6, "vgg19": 6, "inceptionv3": 6, "nature_cnn": 10}
MIN_INPUT: dict[str, int] = {"mobilenet": 32, "vgg19": 32, "inceptionv3": 75, "nature_cnn": 36}


class Trunk(nn.Module):
    """A convolutional feature extractor split into units: (N, 3, H, W) -> (N, C, h, w)."""

    def __init__(self, name: str, body: nn.Module, units: Sequence[nn.Module], out_channels: int) -> None:
        super().__init__()
        self.name = name
        self.body = body
        # A plain list: the units reuse body's modules, so registering them would duplicate keys.
        self.units: list[nn.Module] = list(units)
        self.out_channels = out_channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Run every unit."""
        return self.run_units(x, 0, len(self.units))

    def run_units(self, x: torch.Tensor, start: int, stop: int) -> torch.Tensor:
        """Run units ``start`` .. ``stop - 1`` on ``x``."""
        for unit in self.units[start:stop]:
            x = unit(x)
        return x

    def split_index(self, trainable_layers: int) -> int:
        """Index of the first trainable unit when the last ``trainable_layers`` units train."""
        if not 0 <= trainable_layers <= len(self.units):
            raise ValueError(f"trainable_layers={trainable_layers} not in [0, {len(self.units)}]")
        return len(self.units) - trainable_layers

    def unit_parameter_names(self, start: int) -> set[str]:
        """Names (in ``body``'s state dict) of the parameters of units ``start`` and later."""
        ids = {id(p) for unit in self.units[start:] for p in unit.parameters()}
        return {name for name, p in self.body.named_parameters() if id(p) in ids}


def _vgg19() -> Trunk:
    from torchvision import models  # here, not at the top: importing torchvision costs ~2 s of every command's start

    # Only the convolutional part: building all of vgg19() would initialise 120M classifier weights.
    features = models.vgg.make_layers(models.vgg.cfgs["E"], batch_norm=False)
    for module in features.modules():
        if isinstance(module, nn.Conv2d):  # torchvision's VGG initialisation
            nn.init.kaiming_normal_(module.weight, mode="fan_out", nonlinearity="relu")
            if module.bias is not None:
                nn.init.zeros_(module.bias)
    units: list[nn.Module] = []
    current: list[nn.Module] = []
    for module in features:
        if isinstance(module, nn.Conv2d) and current:
            units.append(nn.Sequential(*current))
            current = []
        current.append(module)
    units.append(nn.Sequential(*current))
    return Trunk("vgg19", features, units, OUT_CHANNELS["vgg19"])


def _inceptionv3() -> Trunk:
    from torchvision import models

    net = models.inception_v3(weights=None, aux_logits=False, init_weights=True)
    # The classifier is not part of the perception module.
    del net.fc
    del net.dropout
    del net.avgpool
    units: list[nn.Module] = [
        net.Conv2d_1a_3x3,
        net.Conv2d_2a_3x3,
        nn.Sequential(net.Conv2d_2b_3x3, net.maxpool1),
        net.Conv2d_3b_1x1,
        nn.Sequential(net.Conv2d_4a_3x3, net.maxpool2),
    ]
    for name in ("5b", "5c", "5d", "6a", "6b", "6c", "6d", "6e", "7a", "7b", "7c"):
        units.append(getattr(net, f"Mixed_{name}"))
    return Trunk("inceptionv3", net, units, OUT_CHANNELS["inceptionv3"])


def _mobilenet(padding: str = "keras") -> Trunk:
    net = MobileNetV1(padding)
    return Trunk("mobilenet", net, net.unit_list(), OUT_CHANNELS["mobilenet"])


def _conv_bn_relu(c_in: int, c_out: int, kernel: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, kernel, stride, bias=False), nn.BatchNorm2d(c_out), nn.ReLU())


def _nature_cnn() -> Trunk:
    """The DQN/NatureCNN layout (Mnih et al. 2015; the pixel policy of SB3 and of the imitation
    library) with BatchNorm, made a pooling trunk: 8x8/4 (32), 4x4/2 (64), 3x3/1 (64), then the
    map is average-pooled to 4x4 and a 4x4 convolution (512) covers all of it, so the output is a
    1x1 map and the hypervector keeps where things are in the frame (global pooling of a 1x1 map is
    the identity, whichever pooling is set). Small enough to train every layer on a CPU in
    pretraining (:mod:`imitcli.perception.transfer`), which the random MobileNet trunk is not.
    """
    units: list[nn.Module] = [
        _conv_bn_relu(3, 32, 8, 4),
        _conv_bn_relu(32, 64, 4, 2),
        _conv_bn_relu(64, 64, 3, 1),
        nn.Sequential(nn.AdaptiveAvgPool2d(4), _conv_bn_relu(64, OUT_CHANNELS["nature_cnn"], 4, 1)),
    ]
    return Trunk("nature_cnn", nn.Sequential(*units), units, OUT_CHANNELS["nature_cnn"])


def build_trunk(name: str, seed: int = 0, mobilenet_padding: str = "keras") -> Trunk:
    """A randomly initialised trunk, reproducible for ``seed``, without touching the global RNG.

    ``mobilenet_padding="symmetric"`` rebuilds the MobileNet of files made before Keras' padding.
    """
    builders = {"vgg19": _vgg19, "inceptionv3": _inceptionv3, "nature_cnn": _nature_cnn}
    if name not in (*builders, "mobilenet"):
        raise ValueError(f"unknown backbone {name!r}; one of {', '.join(BACKBONES)}")
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return _mobilenet(mobilenet_padding) if name == "mobilenet" else builders[name]()


def parameter_counts(trunk: Trunk) -> dict[str, int]:
    """Parameters, and parameters plus BatchNorm running statistics (the Keras-style count)."""
    params = sum(p.numel() for p in trunk.body.parameters())
    stat_names = ("running_mean", "running_var")
    stats = sum(b.numel() for n, b in trunk.body.named_buffers() if n.endswith(stat_names))
    return {"parameters": params, "bn_statistics": stats, "parameters_with_bn_statistics": params + stats}
