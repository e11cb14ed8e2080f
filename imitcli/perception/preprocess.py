"""The one preprocessing of camera frames, used by pretraining, the simulator, evaluation and the robot."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from imitcli.config import NORMALISATIONS

# Floor of a frame's channel std (in [0, 1] pixel units) for ``per_frame``: a flat frame stays finite.
PER_FRAME_STD_FLOOR = 0.02


def preprocess_frames(
    frames: np.ndarray | torch.Tensor,
    input_size: int,
    mean: Sequence[float],
    std: Sequence[float],
    normalisation: str = "fixed",
) -> torch.Tensor:
    """Turn RGB uint8 frames into the network's input.

    Args:
        frames: ``(H, W, 3)`` or ``(N, H, W, 3)`` uint8 RGB.
        input_size: side of the square network input; frames are resized (bilinear, antialiased).
        mean: per-channel mean subtracted after scaling to [0, 1] (``fixed``).
        std: per-channel standard deviation divided by (``fixed``).
        normalisation: ``fixed`` uses ``mean`` and ``std``; ``per_frame`` standardises each
            channel of each (resized) frame by its own mean and std, so a change of brightness,
            contrast or colour cast (any per-channel gain and offset) gives the same input.

    Returns:
        float32 tensor ``(N, 3, input_size, input_size)``.

    Raises:
        ValueError: for frames that are not uint8 RGB.
    """
    x = torch.as_tensor(frames)
    if x.dtype != torch.uint8:
        raise ValueError(f"frames must be uint8 RGB, got {x.dtype}")
    if x.ndim == 3:
        x = x.unsqueeze(0)
    if x.ndim != 4 or x.shape[-1] != 3:
        raise ValueError(f"frames must be (N, H, W, 3) RGB, got shape {tuple(x.shape)}")
    if normalisation not in NORMALISATIONS:
        raise ValueError(f"normalisation must be one of {NORMALISATIONS}, got {normalisation!r}")
    x = x.permute(0, 3, 1, 2).float().div_(255.0)
    if x.shape[-2:] != (input_size, input_size):
        size = (input_size, input_size)
        x = F.interpolate(x, size=size, mode="bilinear", align_corners=False, antialias=True)
    if normalisation == "per_frame":
        m = x.mean(dim=(2, 3), keepdim=True)
        s = x.std(dim=(2, 3), keepdim=True).clamp_min_(PER_FRAME_STD_FLOOR)
        return (x - m) / s
    m = torch.tensor(mean, dtype=torch.float32).view(1, 3, 1, 1)
    s = torch.tensor(std, dtype=torch.float32).view(1, 3, 1, 1)
    return (x - m) / s
