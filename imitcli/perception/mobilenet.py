"""MobileNet v1 (Howard et al., 2017), width 1.0, convolutional part only.

torchvision ships no v1, so it is written here. The layout follows the Keras
``MobileNet(include_top=False)`` the paper used: a 3x3 stem convolution and 13 depthwise-separable
blocks, every convolution without bias and followed by BatchNorm and ReLU6. The parameter count
matches Keras exactly: 3,206,976 weights plus 21,888 BatchNorm running statistics (Keras counts
those as non-trainable parameters, hence its 3,228,864).

Padding is Keras' (TensorFlow's ``same``): the stride-2 stem pads only the bottom and right when
the side is even (``(0, 1)``, as TensorFlow computes it), and each stride-2 depthwise convolution is
preceded by Keras' ``ZeroPadding2D(((0, 1), (0, 1)))`` and pads nothing itself, so converted Keras
weights (:mod:`imitcli.perception.keras_weights`) give Keras' activations. Files made before this
(without ``padding`` in their manifest) padded every 3x3 convolution by one on all sides; they are
rebuilt that way (``padding="symmetric"``) so they keep computing what they were trained on.

Checkpoint key layout (what ``weights=imagenet`` or a checkpoint path must hold): the state dict of
:class:`MobileNetV1`, i.e. ``layers.<i>.conv.weight``, ``layers.<i>.bn.{weight,bias,running_mean,
running_var,num_batches_tracked}`` for ``i`` in 0..26; layer 0 is the stem, then ``dw``/``pw`` pairs.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

PADDINGS = ("keras", "symmetric")

# (output channels, stride) of the pointwise/depthwise pair of each of the 13 blocks.
BLOCKS: tuple[tuple[int, int], ...] = (
    (64, 1),
    (128, 2),
    (128, 1),
    (256, 2),
    (256, 1),
    (512, 2),
    (512, 1),
    (512, 1),
    (512, 1),
    (512, 1),
    (512, 1),
    (1024, 2),
    (1024, 1),
)
STEM_CHANNELS = 32


class SamePad(nn.Module):
    """TensorFlow's ``same`` padding of a stride-2 3x3 convolution: the odd pixel goes bottom/right."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Pad (0, 1) on an even side, (1, 1) on an odd one."""
        h, w = int(x.shape[-2]), int(x.shape[-1])
        return F.pad(x, (w % 2, 1, h % 2, 1))


class ConvUnit(nn.Module):
    """One layer in the paper's sense: convolution (no bias), BatchNorm, ReLU6.

    ``pad`` is ``symmetric`` (``kernel // 2`` on every side, the convolution's own padding),
    ``same`` (:class:`SamePad`) or ``bottom_right`` (Keras' ``ZeroPadding2D(((0, 1), (0, 1)))``).
    """

    def __init__(
        self, c_in: int, c_out: int, kernel: int, stride: int, groups: int = 1, pad: str = "symmetric"
    ) -> None:
        super().__init__()
        own = kernel // 2 if pad == "symmetric" else 0
        self.pad: nn.Module = {"same": SamePad(), "bottom_right": nn.ZeroPad2d((0, 1, 0, 1))}.get(pad, nn.Identity())
        self.conv = nn.Conv2d(c_in, c_out, kernel, stride, padding=own, groups=groups, bias=False)
        # Keras' epsilon, so converted Keras weights give the same activations.
        self.bn = nn.BatchNorm2d(c_out, eps=1e-3)
        self.act = nn.ReLU6(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Pad, convolve, normalise, clip."""
        return self.act(self.bn(self.conv(self.pad(x))))


class MobileNetV1(nn.Module):
    """MobileNet v1 feature extractor: (N, 3, H, W) -> (N, 1024, H/32, W/32)."""

    out_channels = 1024

    def __init__(self, padding: str = "keras") -> None:
        super().__init__()
        if padding not in PADDINGS:
            raise ValueError(f"padding={padding!r}: one of {PADDINGS}")
        self.padding = padding
        keras = padding == "keras"
        units: list[nn.Module] = [ConvUnit(3, STEM_CHANNELS, 3, 2, pad="same" if keras else "symmetric")]
        c_in = STEM_CHANNELS
        for c_out, stride in BLOCKS:
            pad = "bottom_right" if keras and stride == 2 else "symmetric"
            units.append(ConvUnit(c_in, c_in, 3, stride, groups=c_in, pad=pad))  # depthwise
            units.append(ConvUnit(c_in, c_out, 1, 1))  # pointwise
            c_in = c_out
        self.layers = nn.Sequential(*units)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The last feature map."""
        return self.layers(x)

    def unit_list(self) -> list[nn.Module]:
        """The 27 layers in order (the unit of 'freeze all but the last k')."""
        return list(self.layers)
