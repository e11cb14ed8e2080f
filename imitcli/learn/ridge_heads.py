"""Closed-form, incremental retraining of the linear heads on the aggregated dataset D.

DAgger only ever appends to D, so the sufficient statistics of a least-squares fit grow by the
new rows alone: G = sum z z^T and r = sum z y^T over the normalised hypervectors z = [(x - mean) /
scale, 1]. Retraining both heads is then one (D+1) x (D+1) solve, whatever |D| is:

    [w; b] = (G + l2 * |D| * I') ^-1 r,      I' = I without the bias entry

with the targets in pre-activation space, y = (atanh(steer), logit(throttle)), the labels clipped
to (-1 + e, 1 - e) and (e, 1 - e) so both are finite. This is ridge regression on the heads'
pre-activations, an approximation of the soft-label cross-entropy that :func:`imitcli.learn.policy.
train_heads` minimises by L-BFGS; it costs O(f D^2 + D^3) per iteration instead of O(|D| D) per
L-BFGS step times ~100 steps.

The statistics are summed over fixed chunks of rows counted from the first row of D, so the
result does not depend on how the rows arrived (one iteration at a time, or all of D at once
after a resume): a resumed run retrains to bit-identical heads.

:class:`RidgeStats` is that arithmetic in numpy alone (the torch-free robot trains its numpy heads
with it, :mod:`imitcli.deploy.numpy_heads`); :class:`RidgeHeads` applies it to the torch
:class:`~imitcli.learn.policy.Heads`. torch is imported only there, so this module loads without it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from imitcli.learn.policy import Heads, HeadTrainStats

CHUNK = 256
MAE_ROWS = 1024
EPS = 5e-3


def is_linear(heads: Heads) -> bool:
    """Whether both heads are a single linear layer (the paper's 1024 -> 1)."""
    return not heads.hidden


def targets(steer: np.ndarray, throttle: np.ndarray) -> np.ndarray:
    """Labels in pre-activation space: (atanh(steer), logit(throttle)), clipped to be finite."""
    s = np.clip(np.asarray(steer, dtype=np.float64), -1 + EPS, 1 - EPS)
    u = np.clip(np.asarray(throttle, dtype=np.float64), EPS, 1 - EPS)
    return np.column_stack([np.arctanh(s), np.log(u / (1 - u))])


def normalisation(X: np.ndarray) -> tuple[np.ndarray, float]:
    """(per-feature mean ``(D,)`` float32, one global scale): the heads' input scaling, in numpy.

    The scale is the RMS of the centred rows, E|x|^2 - |mean|^2 over D, as the torch heads compute it.
    """
    x = np.asarray(X, dtype=np.float32)
    mean = x.mean(axis=0, dtype=np.float32)
    var = (float(np.square(x).sum(axis=1).mean()) - float(np.square(mean).sum())) / x.shape[1]
    return mean, max(np.sqrt(max(var, 0.0)), 1e-6)


def solve_numpy(A: np.ndarray, r: np.ndarray) -> np.ndarray:
    """A^-1 r for the symmetric positive definite A of the normal equations (Cholesky; lstsq if singular)."""
    try:
        L = np.linalg.cholesky(A)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(A, r, rcond=None)[0]
    return np.linalg.solve(L.T, np.linalg.solve(L, r))


@dataclass
class RidgeStats:
    """The running sums of D for one pair of linear heads, and their closed-form solution.

    ``fit`` returns ``W`` ``(D + 1, 2)``: column 0 the steering head, column 1 the throttle head,
    the last row their biases, on the normalised hypervectors ``(x - mean) / scale``.
    """

    chunks: int = 0  # full chunks of CHUNK rows summed into gram/rhs, in row order
    gram: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    rhs: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    def reset(self) -> None:
        """Forget the sums (a new normalisation makes them stale)."""
        self.chunks = 0

    @staticmethod
    def _stats(mean: np.ndarray, scale: float, X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        Z = design(mean, scale, X)
        return Z.T @ Z, Z.T @ Y

    def fit(
        self,
        mean: np.ndarray,
        scale: float,
        X: np.ndarray,
        steer: np.ndarray,
        throttle: np.ndarray,
        l2: float,
        solve: Callable[[np.ndarray, np.ndarray], np.ndarray] = solve_numpy,
        prior: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """``W`` of both heads on all rows of D = (X, steer, throttle), reusing earlier rows' sums.

        ``prior`` (A, b): a quadratic penalty w^T A w - 2 w^T b on the stacked [weights; bias] of
        both heads, added to the normal equations (the EWC-style anchor of :mod:`imitcli.learn.anchor`).
        """
        n = len(X)
        mean = np.asarray(mean, dtype=np.float64)
        dim = len(mean) + 1
        if self.chunks == 0:
            self.gram, self.rhs = np.zeros((dim, dim)), np.zeros((dim, 2))
        Y = targets(steer, throttle)
        full = n // CHUNK
        for c in range(self.chunks, full):
            g, y = self._stats(mean, scale, X[c * CHUNK : (c + 1) * CHUNK], Y[c * CHUNK : (c + 1) * CHUNK])
            self.gram += g
            self.rhs += y
        self.chunks = full
        G, r = self.gram, self.rhs
        if n > full * CHUNK:
            g, y = self._stats(mean, scale, X[full * CHUNK :], Y[full * CHUNK :])
            G, r = G + g, r + y
        ridge = np.full(dim, l2 * n)
        ridge[-1] = 0.0  # the biases are not penalised
        A = G + np.diag(ridge)
        if prior is not None:
            A, r = A + prior[0], r + prior[1]
        return solve(A, r)


def design(mean: np.ndarray, scale: float, X: np.ndarray) -> np.ndarray:
    """[(x - mean) / scale, 1]: the normalised hypervectors with a bias column."""
    z = (np.asarray(X, dtype=np.float64) - mean) / scale
    return np.hstack([z, np.ones((len(z), 1))])


class RidgeHeads:
    """:class:`RidgeStats` for the torch heads: :meth:`fit` retrains them in place."""

    def __init__(self) -> None:
        self.stats = RidgeStats()

    @property
    def chunks(self) -> int:
        """Full chunks of rows summed so far."""
        return self.stats.chunks

    def fit(
        self,
        heads: Heads,
        X: np.ndarray,
        steer: np.ndarray,
        throttle: np.ndarray,
        l2: float,
        prior: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> HeadTrainStats:
        """Retrain ``heads`` in place on all rows of D = (X, steer, throttle), reusing earlier rows' sums.

        ``prior``: the anchor's penalty (see :meth:`RidgeStats.fit`).
        """
        import torch

        from imitcli.learn.policy import HeadTrainStats

        t0 = time.perf_counter()
        if not is_linear(heads):
            raise ValueError("the closed-form solver needs linear heads (head.hidden=[])")
        n = len(X)
        if not bool(heads.fitted):
            # Normalisation from the first training, kept for every later one (as train_heads does).
            x = torch.as_tensor(np.asarray(X, dtype=np.float32))
            mean = x.mean(dim=0)
            var = (x.pow(2).sum(dim=1).mean() - mean.pow(2).sum()) / heads.input_size
            heads.x_mean.copy_(mean)
            heads.x_scale.copy_(var.clamp_min(0.0).sqrt().clamp_min(1e-6))
            heads.fitted.fill_(True)
            self.stats.reset()
        mean_np = heads.x_mean.numpy().astype(np.float64)
        W = self.stats.fit(mean_np, float(heads.x_scale), X, steer, throttle, l2, solve=_solve, prior=prior)
        with torch.no_grad():
            for k, head in enumerate((heads.steer, heads.throttle)):
                linear = head[0]
                assert isinstance(linear, torch.nn.Linear)
                linear.weight.copy_(torch.as_tensor(W[:-1, k], dtype=torch.float32)[None])
                linear.bias.fill_(float(W[-1, k]))
            # The fit's error on the newest rows (a pass over all of D would cost more than the solve).
            recent = slice(max(0, n - MAE_ROWS), n)
            s_hat, u_hat = heads(torch.as_tensor(np.asarray(X[recent], dtype=np.float32)))
        return HeadTrainStats(
            rows=n,
            seconds=time.perf_counter() - t0,
            iterations=1,
            loss_steer=float("nan"),
            loss_throttle=float("nan"),
            mae_steer=float(np.abs(s_hat.numpy() - steer[recent]).mean()),
            mae_throttle=float(np.abs(u_hat.numpy() - throttle[recent]).mean()),
        )


def _solve(A: np.ndarray, r: np.ndarray) -> np.ndarray:
    """A^-1 r by torch's Cholesky (the torch heads' solve since they were written; lstsq if singular)."""
    import torch

    At, rt = torch.as_tensor(A), torch.as_tensor(r)
    L, info = torch.linalg.cholesky_ex(At)
    if int(info) == 0:
        return torch.cholesky_solve(rt, L).numpy()
    return np.linalg.lstsq(A, r, rcond=None)[0]
