"""Camera input through OpenCV: a device index, a video file, or a GStreamer pipeline string.

The simulator's `imitcli drive` writes video files that serve as test cameras. Frames come out
as RGB uint8, resized to the frame size a policy was trained on when the aspect ratio agrees;
a camera whose aspect ratio differs is refused, since squeezing it would show the policy a world
it never saw.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from imitcli.errors import UserError


def _open(source: str) -> cv2.VideoCapture:
    if source.isdigit():
        return cv2.VideoCapture(int(source))
    if "!" in source:  # a GStreamer pipeline, e.g. a Jetson CSI camera through nvarguscamerasrc
        return cv2.VideoCapture(source, cv2.CAP_GSTREAMER)
    if not Path(source).is_file():
        raise UserError(f"camera {source}: no such video file; pass a device index (0), a file or a pipeline")
    return cv2.VideoCapture(source)


@dataclass
class Camera:
    """An open OpenCV capture that yields RGB frames of ``frame_shape`` (height, width)."""

    source: str
    capture: cv2.VideoCapture
    frame_shape: tuple[int, int] | None = None
    frames_read: int = 0

    @classmethod
    def open(cls, source: str, frame_shape: tuple[int, int] | None = None) -> Camera:
        """Open ``source``; refuse with one line when it gives no frame."""
        capture = _open(source)
        if not capture.isOpened():
            raise UserError(f"camera {source}: OpenCV cannot open it (check the index, file or pipeline)")
        return cls(source, capture, frame_shape)

    def read(self) -> np.ndarray | None:
        """The next RGB frame, or None at the end of a video."""
        ok, bgr = self.capture.read()
        if not ok:
            return None
        self.frames_read += 1
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        return self.fit(rgb)

    def fit(self, rgb: np.ndarray) -> np.ndarray:
        """Resize to the policy's frame shape; refuse a different aspect ratio."""
        if self.frame_shape is None or tuple(rgb.shape[:2]) == self.frame_shape:
            return rgb
        h, w = rgb.shape[:2]
        want_h, want_w = self.frame_shape
        if abs(h * want_w - w * want_h) > max(h, w):  # more than a pixel off the same aspect ratio
            raise UserError(
                f"camera {self.source} gives {w}x{h} frames but the policy was trained on {want_w}x{want_h}; "
                "use a camera mode with the same aspect ratio"
            )
        return cv2.resize(rgb, (want_w, want_h), interpolation=cv2.INTER_AREA)

    def close(self) -> None:
        """Release the capture."""
        self.capture.release()
