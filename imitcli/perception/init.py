"""Signal-preserving random weights for an offline trunk (no ImageNet weights on disk).

A deep CNN with PyTorch's default random init mixes its input into features that no longer say
where things are: on scene frames, a ridge read-out of MobileNet v1's pooled hypervector explains
nothing of the lateral offset (R^2 < 0, even within one lighting condition). With a
*delta-orthogonal* init (Xiao et al., 2018, "Dynamical isometry and a mean field theory of CNNs")
every layer after the stem starts close to an isometry: a convolution's centre tap holds a random
orthogonal channel mixing and the other taps only small noise, a depthwise convolution starts
near the identity (a 3x3 box average where it strides, so subsampling does not alias), and the
stem keeps its default random filters as the trunk's feature detectors. The pooled hypervector
then keeps what the stem saw, and training the last layers has something to work with: on the
same frames the read-out reaches R^2 0.46 (lateral offset) and 0.69 (heading error) before any
training, against -0.64 and -0.39 with the default init (`python -m benchmarks.extract_speed` and
the pretrain report print the figures of a run).

The architecture and the parameter count are untouched; only the random draw differs.
"""

from __future__ import annotations

import torch
from torch import nn

INITS = ("delta_orthogonal", "default")
NOISE = 0.03  # std of the off-centre taps, relative to a unit centre tap


def _depthwise(conv: nn.Conv2d, generator: torch.Generator) -> None:
    w = torch.zeros_like(conv.weight)
    kh, kw = w.shape[-2:]
    if max(conv.stride) > 1:
        w[:] = 1.0 / (kh * kw)
    else:
        w[:, :, kh // 2, kw // 2] = 1.0
    conv.weight.copy_(w + NOISE * torch.randn(w.shape, generator=generator))


def _orthogonal(conv: nn.Conv2d, generator: torch.Generator) -> None:
    out_c, in_c, kh, kw = conv.weight.shape
    mixing = torch.empty(out_c, in_c)
    nn.init.orthogonal_(mixing, generator=generator)
    w = NOISE * torch.randn(conv.weight.shape, generator=generator) / (in_c**0.5)
    if max(conv.stride) > 1:
        w += mixing[:, :, None, None] / (kh * kw)  # spread over the taps: a low-pass before subsampling
    else:
        w[:, :, kh // 2, kw // 2] += mixing
    conv.weight.copy_(w)


@torch.no_grad()
def delta_orthogonal_(body: nn.Module, seed: int) -> None:
    """Re-draw every convolution after the first one in ``body`` with the delta-orthogonal init."""
    generator = torch.Generator().manual_seed(seed)
    convs = [m for m in body.modules() if isinstance(m, nn.Conv2d)]
    for conv in convs[1:]:
        if conv.groups > 1 and conv.groups == conv.in_channels == conv.out_channels:
            _depthwise(conv, generator)
        elif conv.groups == 1:
            _orthogonal(conv, generator)
