"""Sensor randomisation of pretraining frames: what a different camera would make of the same scene.

Applied after rendering, on top of a random look (:mod:`imitcli.sim.looks`): white balance (a gain
per channel), exposure and gamma, haze (a blend towards a light grey), blur and pixel noise. Only
pretraining images get it; the frames an agent drives on are rendered as they are.
"""

from __future__ import annotations

import cv2
import numpy as np


def sensor_jitter(frame: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One random camera response applied to an RGB uint8 frame; returns a new uint8 frame."""
    x = frame.astype(np.float32) / 255.0
    x = x * rng.uniform(0.8, 1.2, size=3).astype(np.float32)
    x = np.clip(x, 0.0, 1.0) ** np.float32(np.exp(rng.uniform(np.log(0.7), np.log(1.4))))
    if rng.random() < 0.3:
        alpha = np.float32(rng.uniform(0.05, 0.35))
        x = (1.0 - alpha) * x + alpha * np.float32(rng.uniform(0.7, 1.0))
    if rng.random() < 0.3:
        x = cv2.GaussianBlur(x, (3, 3), float(rng.uniform(0.3, 1.0)))
    sigma = float(rng.uniform(0.0, 0.03))
    if sigma > 0:
        x = x + rng.normal(0.0, sigma, size=x.shape).astype(np.float32)
    return np.asarray(np.clip(x * 255.0 + 0.5, 0, 255), dtype=np.uint8)
