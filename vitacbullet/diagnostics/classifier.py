"""A small, fixed classifier for comparing tactile representations: pooled features + logistic regression.

Features: the image (h, w, C) is split into a ``grid`` × ``grid`` array of cells and each cell gives the mean
and the standard deviation of every channel (2·C·grid² numbers, ordered cell-major, then mean/std, then channel). The same recipe is applied to raw RGB,
flow and TMC so that only the representation differs. The model is multinomial logistic regression with L2
weight decay and class-balanced weights, fitted with L-BFGS (scipy) on standardised features.
Hyper-parameters are fixed (no search) so that nothing is tuned towards a result.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import minimize


def pooled_features(x: np.ndarray, grid: int = 4) -> np.ndarray:
    """(N, h, w[, C]) -> (N, 2·C·grid²) float64: per cell, the mean of every channel then their std."""
    x = np.asarray(x, np.float32)
    if x.ndim == 3:
        x = x[..., None]
    n, h, w, c = x.shape
    # crop to a multiple of the grid so cells are equal reshaped blocks (drops < grid px per side)
    hc, wc = h - h % grid, w - w % grid
    x = x[:, (h - hc) // 2:(h - hc) // 2 + hc, (w - wc) // 2:(w - wc) // 2 + wc]
    b = x.reshape(n, grid, hc // grid, grid, wc // grid, c).astype(np.float64)
    mean = b.mean((2, 4))  # (n, grid, grid, c)
    std = np.sqrt(np.maximum((b * b).mean((2, 4)) - mean * mean, 0.0))
    return np.stack([mean, std], 3).reshape(n, -1)


class LogisticRegression:
    def __init__(self, weight_decay: float = 1e-3, max_iter: int = 500):
        self.weight_decay, self.max_iter = weight_decay, max_iter

    def fit(self, X: np.ndarray, y: np.ndarray, n_classes: int | None = None) -> "LogisticRegression":
        X = np.asarray(X, np.float64)
        y = np.asarray(y, int)
        k = int(n_classes or y.max() + 1)
        self.mu, self.sd = X.mean(0), X.std(0) + 1e-8
        Z = (X - self.mu) / self.sd
        n, d = Z.shape
        counts = np.bincount(y, minlength=k).astype(np.float64)
        cw = np.where(counts > 0, n / (k * np.maximum(counts, 1)), 0.0)  # class-balanced
        sw = cw[y] / n
        Y = np.eye(k)[y]
        lam = self.weight_decay

        def loss_grad(theta):
            W, b = theta[: d * k].reshape(d, k), theta[d * k:]
            logits = Z @ W + b
            logits -= logits.max(1, keepdims=True)
            logp = logits - np.log(np.exp(logits).sum(1, keepdims=True))
            loss = -(sw * (Y * logp).sum(1)).sum() + 0.5 * lam * (W**2).sum()
            G = (np.exp(logp) - Y) * sw[:, None]
            return loss, np.concatenate([(Z.T @ G + lam * W).ravel(), G.sum(0)])

        res = minimize(loss_grad, np.zeros(d * k + k), jac=True, method="L-BFGS-B",
                       options={"maxiter": self.max_iter})
        self.W, self.b = res.x[: d * k].reshape(d, k), res.x[d * k:]
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        Z = (np.asarray(X, np.float64) - self.mu) / self.sd
        return np.argmax(Z @ self.W + self.b, 1)


def confusion(y_true, y_pred, k: int) -> np.ndarray:
    m = np.zeros((k, k), int)
    np.add.at(m, (np.asarray(y_true, int), np.asarray(y_pred, int)), 1)
    return m
