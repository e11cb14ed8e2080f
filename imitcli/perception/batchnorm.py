"""BatchNorm re-estimation on scene frames.

A randomly initialised CNN has running statistics of mean 0 and variance 1 in every BatchNorm. In
eval mode those do not normalise anything, the activations shrink layer after layer, and the
hypervector of a deep random trunk is nearly constant. Re-estimating the statistics on scene frames
(a cumulative average of batch statistics, layer by layer in one forward pass) restores the
variation; it changes no weight.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import nn


def batchnorm_layers(module: nn.Module) -> list[nn.modules.batchnorm._BatchNorm]:
    """Every BatchNorm layer inside ``module``."""
    return [m for m in module.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]


@torch.no_grad()
def reestimate_batchnorm(module: nn.Module, batches: Iterable[torch.Tensor]) -> int:
    """Replace the running statistics of every BatchNorm in ``module`` by those of ``batches``.

    Args:
        module: the network (left in eval mode afterwards).
        batches: preprocessed input batches ``(N, 3, H, W)``.

    Returns:
        The number of frames the statistics were estimated on (0 if there is no BatchNorm).
    """
    layers = batchnorm_layers(module)
    if not layers:
        return 0
    momenta = [bn.momentum for bn in layers]
    for bn in layers:
        bn.reset_running_stats()
        bn.momentum = None  # cumulative moving average: every batch counts the same
    module.eval()
    for bn in layers:
        bn.train()
    seen = 0
    try:
        for batch in batches:
            module(batch)
            seen += batch.shape[0]
    finally:
        for bn, momentum in zip(layers, momenta, strict=True):
            bn.momentum = momentum
        module.eval()
    return seen
