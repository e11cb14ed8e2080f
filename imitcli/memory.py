"""The heads' memory (``head.memory=k``): a frame's hypervector with k before it, newest first.

The paper's heads see one frame and name the missing memory as future work: a robot returning
to its lane beside an obstacle that has left the camera's view no longer knows it is there.
With memory k the heads' input is ``[h_t, h_(t-s), ..., h_(t-ks)]`` (k + 1 hypervectors side by
side), s the stride (``head.memory_stride``, 1 by default: the k frames just before). At 10
frames/s and 0.3 m/s a frame is 3 cm of road, so k = 4 at stride 1 remembers 12 cm, and at
stride 8 about a metre: an obstacle being passed. At the start of an episode the missing ones
repeat its first frame's, so a frame is never mixed with another episode's. The perception
stays frozen and per frame: memory is only what the heads are fed, which training
(:meth:`imitcli.learn.dagger.Dataset.arrays`), every driving loop and the exported graph build
alike from this module. NumPy only: the torch-free robot runtime uses it too.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import numpy as np


def reach(memory: int, stride: int = 1) -> int:
    """How many frames before a frame its heads' input reaches back: ``memory * stride``."""
    return int(memory) * int(stride)


def stacked(H: np.ndarray, memory: int, stride: int = 1) -> np.ndarray:
    """Rows ``(n, D)`` of one episode in order -> ``(n, (memory + 1) D)``: each row with the ``memory``
    rows ``stride`` apart before it, newest first, the first row standing in before the start."""
    H = np.asarray(H, dtype=np.float32)
    if memory == 0 or len(H) == 0:
        return H
    index = np.arange(len(H))[:, None] - int(stride) * np.arange(memory + 1)[None, :]
    return H[np.maximum(index, 0)].reshape(len(H), -1)


def with_memory(h: np.ndarray, before: Sequence[np.ndarray], memory: int, stride: int = 1) -> np.ndarray:
    """The heads' input of a frame whose hypervector is ``h``, after an episode's hypervectors ``before``
    (oldest first; the last ``reach(memory, stride)`` are enough): ``h`` itself with memory 0."""
    if memory == 0:
        return np.asarray(h, dtype=np.float32)
    n = len(before)
    oldest = before[0] if n else h  # the episode's first frame, while the episode is shorter than the reach
    rows = [h, *(before[n - j * stride] if j * stride <= n else oldest for j in range(1, memory + 1))]
    return np.concatenate(rows).astype(np.float32)


class Recall:
    """The hypervectors of one stream of frames (a robot's camera, a drive) that its next frame's heads
    input reaches back to: the last ``reach(memory, stride)``."""

    def __init__(self, memory: int, stride: int = 1) -> None:
        self.memory, self.stride = int(memory), int(stride)
        self._rows: deque[np.ndarray] = deque(maxlen=max(reach(self.memory, self.stride), 1))

    def reset(self) -> None:
        """Forget everything: the next frame starts an episode."""
        self._rows.clear()

    def push(self, h: np.ndarray) -> np.ndarray:
        """Add a frame's hypervector ``(D,)``; the heads' input of that frame ``((memory + 1) D,)``."""
        h = np.asarray(h, dtype=np.float32)
        x = with_memory(h, self._rows, self.memory, self.stride)
        self._rows.append(h)
        return x

    @property
    def empty(self) -> bool:
        """Whether no frame has been pushed since the last reset."""
        return not self._rows

    def before_next(self, h: np.ndarray) -> np.ndarray:
        """The ``memory`` hypervectors the heads see beside a next frame whose own is ``h``, newest
        first ``(memory, D)`` (what an exported graph takes as its memory input); nothing is added."""
        return with_memory(h, self._rows, self.memory, self.stride)[h.shape[0] :].reshape(self.memory, h.shape[0])


def memory_stride(policy: object) -> int:
    """A learner's or policy's ``memory_stride`` (1 for one without: the k frames just before)."""
    return int(getattr(policy, "memory_stride", 1))
