"""Ridge regression read-out and R^2: how much scene state a hypervector holds."""

from __future__ import annotations

import numpy as np

CHUNK = 4096  # rows standardised at a time: the read-out never holds a float64 copy of every hypervector


def _chunks(n: int) -> list[slice]:
    return [slice(i, min(i + CHUNK, n)) for i in range(0, n, CHUNK)]


def fit_ridge(X: np.ndarray, Y: np.ndarray, penalty: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fit ``Y ~ standardise(X) @ W + b`` with an L2 penalty; returns (W, mean, scale) of the fit.

    The bias is the mean of ``Y`` (folded in by :func:`predict_ridge`), the features are
    standardised with the training rows' mean and std. The normal equations are summed over
    blocks of rows, so memory stays at a block however many rows there are.
    """
    n, d = X.shape
    Yd = np.asarray(Y, dtype=np.float64)
    bias = Yd.mean(axis=0)
    total = np.zeros(d)
    for b in _chunks(n):
        total += np.asarray(X[b], dtype=np.float64).sum(axis=0)
    mean = total / max(n, 1)
    gram, cross, squares = np.zeros((d, d)), np.zeros((d, Yd.shape[1])), np.zeros(d)
    for b in _chunks(n):
        C = np.asarray(X[b], dtype=np.float64) - mean
        gram += C.T @ C
        cross += C.T @ (Yd[b] - bias)
        squares += (C**2).sum(axis=0)
    scale = np.sqrt(squares / max(n, 1)) + 1e-8
    gram = gram / np.outer(scale, scale) + penalty * np.eye(d)
    W = np.linalg.solve(gram, cross / scale[:, None])
    return np.vstack([W, bias[None]]), mean, scale


def predict_ridge(fit: tuple[np.ndarray, np.ndarray, np.ndarray], X: np.ndarray) -> np.ndarray:
    """Predictions of a :func:`fit_ridge` result on rows ``X``."""
    W, mean, scale = fit
    out = np.empty((len(X), W.shape[1]))
    for b in _chunks(len(X)):
        out[b] = ((np.asarray(X[b], dtype=np.float64) - mean) / scale) @ W[:-1] + W[-1]
    return out


def r2_scores(y_true: np.ndarray, y_pred: np.ndarray) -> np.ndarray:
    """R^2 = 1 - SS_res / SS_tot per column (0 where the target is constant and matched)."""
    y_true = np.asarray(y_true, dtype=np.float64)
    ss_res = ((y_true - y_pred) ** 2).sum(axis=0)
    ss_tot = ((y_true - y_true.mean(axis=0)) ** 2).sum(axis=0)
    return np.where(ss_tot > 0, 1.0 - ss_res / np.maximum(ss_tot, 1e-12), 0.0)


def heldout_r2(
    X_train: np.ndarray, Y_train: np.ndarray, X_test: np.ndarray, Y_test: np.ndarray, penalty: float
) -> np.ndarray:
    """R^2 per target on held-out rows of a ridge read-out fitted on the training rows."""
    return r2_scores(Y_test, predict_ridge(fit_ridge(X_train, Y_train, penalty), X_test))


def select_penalty(X: np.ndarray, Y: np.ndarray, groups: np.ndarray, grid: tuple[float, ...]) -> float:
    """The penalty of ``grid`` with the best mean R^2 when each group (condition) is held out in turn.

    Only training rows are used, so the held-out conditions of the report stay unseen.
    """
    labels = np.unique(groups)
    if len(labels) < 2:
        return float(grid[len(grid) // 2])
    scores = []
    for penalty in grid:
        folds = [heldout_r2(X[groups != g], Y[groups != g], X[groups == g], Y[groups == g], penalty) for g in labels]
        scores.append(float(np.mean(folds)))
    return float(grid[int(np.argmax(scores))])
