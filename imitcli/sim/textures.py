"""Procedural textures for the scene surfaces, generated deterministically and written as PNG files.

pybullet only loads textures from files; the images are made with a fixed seed per kind, so the
same texture kind always gives the same pixels (and the same rendered frames).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

SIZE = 64


def texture_image(kind: str) -> np.ndarray:
    """An RGB uint8 (SIZE, SIZE, 3) image for a texture kind; 'plain' is uniform white.

    Textures multiply the surface colour, so they stay near white and only modulate brightness.
    """
    rng = np.random.default_rng(abs(hash_kind(kind)))
    yy, xx = np.mgrid[0:SIZE, 0:SIZE]
    if kind == "plain":
        grey = np.full((SIZE, SIZE), 1.0)
    elif kind == "noise":
        grey = 0.75 + 0.25 * rng.random((SIZE, SIZE))
    elif kind == "gravel":
        coarse = cv2.resize(rng.random((SIZE // 8, SIZE // 8)), (SIZE, SIZE), interpolation=cv2.INTER_NEAREST)
        grey = 0.6 + 0.25 * coarse + 0.15 * rng.random((SIZE, SIZE))
    elif kind == "checker":
        grey = np.where(((xx // 8) + (yy // 8)) % 2 == 0, 1.0, 0.7)
    elif kind == "stripes":
        grey = np.where((xx // 4) % 2 == 0, 1.0, 0.78)
    else:
        raise ValueError(f"unknown texture kind {kind!r}")
    return np.repeat((np.clip(grey, 0.0, 1.0) * 255).astype(np.uint8)[:, :, None], 3, axis=2)


def hash_kind(kind: str) -> int:
    """A stable (not per-process salted) integer for a texture name."""
    return sum((i + 1) * ord(ch) for i, ch in enumerate(kind))


def write_texture(folder: Path, kind: str) -> Path:
    """Write the texture image of ``kind`` into ``folder`` and return its path."""
    path = folder / f"texture_{kind}.png"
    if not path.exists():
        cv2.imwrite(str(path), cv2.cvtColor(texture_image(kind), cv2.COLOR_RGB2BGR))
    return path
