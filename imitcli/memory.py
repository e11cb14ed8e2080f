"""The heads' memory (``head.memory=k``): a frame's hypervector with the k before it, newest first.

The paper's heads see one frame and name the missing memory as future work: a robot returning
to its lane beside an obstacle that has left the camera's view no longer knows it is there.
With memory k the heads' input is ``[h_t, h_(t-1), ..., h_(t-k)]`` (k + 1 hypervectors side by
side); at the start of an episode the missing ones repeat its first frame's, so a frame is never
mixed with another episode's. The perception stays frozen and per frame: memory is only what
the heads are fed, which training (:meth:`imitcli.learn.dagger.Dataset.arrays`), every driving
loop and the exported graph build alike from this module. NumPy only: the torch-free robot
runtime uses it too.
"""

from __future__ import annotations

from collections import deque

import numpy as np


def stacked(H: np.ndarray, memory: int) -> np.ndarray:
    """Rows ``(n, D)`` of one episode in order -> ``(n, (memory + 1) D)``: each row with the ``memory``
    rows before it, newest first, the first row standing in before the start."""
    H = np.asarray(H, dtype=np.float32)
    if memory == 0 or len(H) == 0:
        return H
    index = np.arange(len(H))[:, None] - np.arange(memory + 1)[None, :]
    return H[np.maximum(index, 0)].reshape(len(H), -1)


def with_memory(h: np.ndarray, before: list[np.ndarray], memory: int) -> np.ndarray:
    """The heads' input of a frame whose hypervector is ``h``, after an episode's hypervectors ``before``
    (oldest first): ``h`` itself with memory 0."""
    if memory == 0:
        return np.asarray(h, dtype=np.float32)
    rows = [h, *before[::-1][:memory]]
    rows += [rows[-1]] * (memory + 1 - len(rows))
    return np.concatenate(rows).astype(np.float32)


class Recall:
    """The last ``memory`` + 1 hypervectors of one stream of frames (a robot's camera, a drive)."""

    def __init__(self, memory: int) -> None:
        self.memory = int(memory)
        self._rows: deque[np.ndarray] = deque(maxlen=max(self.memory, 1))

    def reset(self) -> None:
        """Forget everything: the next frame starts an episode."""
        self._rows.clear()

    def push(self, h: np.ndarray) -> np.ndarray:
        """Add a frame's hypervector ``(D,)``; the heads' input of that frame ``((memory + 1) D,)``."""
        h = np.asarray(h, dtype=np.float32)
        x = with_memory(h, list(self._rows)[-self.memory :] if self.memory else [], self.memory)
        self._rows.append(h)
        return x

    @property
    def empty(self) -> bool:
        """Whether no frame has been pushed since the last reset."""
        return not self._rows

    def before_next(self, h: np.ndarray) -> np.ndarray:
        """The ``memory`` hypervectors the heads see beside a next frame whose own is ``h``, newest
        first ``(memory, D)`` (what an exported graph takes as its memory input); nothing is added."""
        before = list(self._rows)[-self.memory :] if self.memory else []
        return with_memory(h, before, self.memory)[h.shape[0] :].reshape(self.memory, h.shape[0])
