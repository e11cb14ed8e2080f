"""Pooling of the last feature map into the hypervector (one vector per frame)."""

from __future__ import annotations

import torch
from torch import nn

POOLINGS: tuple[str, ...] = ("avg", "max")


class GlobalPool(nn.Module):
    """Global average or max pooling: (N, C, h, w) -> (N, C)."""

    def __init__(self, kind: str) -> None:
        super().__init__()
        if kind not in POOLINGS:
            raise ValueError(f"unknown pooling {kind!r}; one of {', '.join(POOLINGS)}")
        self.kind = kind

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Pool each channel over space."""
        if self.kind == "avg":
            return x.mean(dim=(2, 3))
        return x.amax(dim=(2, 3))
