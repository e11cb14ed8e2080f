"""An EWC-style anchor for the linear heads of sequential multi-scene training.

Elastic weight consolidation keeps the weights that mattered to a finished task near their
values at its end: a penalty lambda (w - w_j)^T F_j (w - w_j) per finished task j, F_j its Fisher
information. For the linear heads on the ridge solver (:mod:`imitcli.learn.ridge_heads`) both
are exact and cheap: the fit is least squares on the pre-activations, so the Fisher information
of task j is its Gram matrix F_j = Z_j^T Z_j over the normalised hypervectors z = [(x - mean) /
scale, 1] of the task's rows, a (D+1) x (D+1) matrix, and the penalty adds
``lambda * sum_j F_j`` to the normal equations' matrix and ``lambda * sum_j F_j w_j`` to their
right-hand side. With lambda = 1 a finished task pulls on the heads twice: through its rows in D
(which sequential training keeps) and through the anchor to the weights it ended with.

Why this and not per-task sample weights: with one D throughout and N iterations per scene,
every finished scene holds as many rows of D as the scene being trained once its stage ends, so
weights that balance the scenes' shares change nothing where the forgetting matrix is read
(the stage ends), and the ridge solution does not depend on the path to it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from imitcli.learn.policy import Heads
from imitcli.learn.ridge_heads import design


def head_matrix(heads: Heads) -> np.ndarray:
    """The linear heads as one (D+1, 2) matrix: a column per head, weights then bias."""
    columns = []
    for head in (heads.steer, heads.throttle):
        linear = head[0]
        assert isinstance(linear, torch.nn.Linear)
        w = linear.weight.detach().numpy().astype(np.float64)[0]
        b = float(linear.bias.detach()[0])
        columns.append(np.append(w, b))
    return np.stack(columns, axis=1)


@dataclass
class Anchor:
    """The sum over finished tasks of lambda F_j and lambda F_j w_j, handed to the ridge solver."""

    strength: float  # lambda
    tasks: list[str] = field(default_factory=list)
    A: np.ndarray | None = None
    b: np.ndarray | None = None

    def finish(self, task: str, heads: Heads, X_task: np.ndarray) -> None:
        """Anchor the heads as they stand to the rows ``X_task`` of the task that just ended."""
        Z = design(heads.x_mean.numpy().astype(np.float64), float(heads.x_scale), X_task)
        F = Z.T @ Z
        A, b = self.strength * F, self.strength * F @ head_matrix(heads)
        self.A = A if self.A is None else self.A + A
        self.b = b if self.b is None else self.b + b
        self.tasks.append(task)

    @property
    def prior(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(A, b) for :meth:`RidgeHeads.fit`, or None before any task has ended (or at lambda 0)."""
        if self.A is None or self.b is None or self.strength == 0:
            return None
        return self.A, self.b
