"""Batch GP regression: posterior mean and std on many points, in chunks (paper eqs. 4-5)."""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_solve, lapack

from ..errors import InputError
from .kernels import Matern


class GPRegressor:
    """Exact GP regression with a fixed kernel; predictions in chunks so a 60 000-point grid fits in memory."""

    def __init__(self, kernel: Matern, noise_std: float, chunk_size: int = 4096) -> None:
        self.kernel = kernel
        self.noise_std = float(noise_std)
        self.chunk_size = int(chunk_size)
        self._X: np.ndarray | None = None

    def fit(self, X, y, noise_var=None) -> GPRegressor:
        """Condition on samples y at X; noise_var (n,) gives each sample its own noise variance (an average of
        several readings), else every sample has noise_std**2."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        y = np.asarray(y, dtype=float)
        if len(X) != len(y) or not (np.all(np.isfinite(X)) and np.all(np.isfinite(y))):
            raise InputError("GPRegressor.fit needs finite X (n, 2) and y (n,) of the same length")
        K = self.kernel(X)
        K[np.diag_indices_from(K)] += self.noise_std**2 if noise_var is None else np.asarray(noise_var, dtype=float)
        jitter = 0.0
        while True:
            L, info = lapack.dpotrf(K + jitter * np.eye(len(K)) if jitter else K, lower=1, clean=1)
            if info == 0:
                break
            jitter = max(10 * jitter, 1e-10 * self.kernel.variance)
        self._X, self._L = X, L
        self._alpha = cho_solve((L, True), y)
        return self

    def predict(self, Xs, return_std: bool = False):
        """Posterior mean at Xs (N, 2), and the std of the latent field if return_std."""
        if self._X is None:
            raise RuntimeError("GPRegressor.predict before fit")
        Xs = np.atleast_2d(np.asarray(Xs, dtype=float))
        mean = np.empty(len(Xs))
        std = np.empty(len(Xs)) if return_std else None
        for start in range(0, len(Xs), self.chunk_size):
            sl = slice(start, start + self.chunk_size)
            Ks = self.kernel(Xs[sl], self._X)
            mean[sl] = Ks @ self._alpha
            if return_std:
                V = lapack.dtrtrs(self._L, Ks.T, lower=1)[0]
                std[sl] = np.sqrt(np.maximum(self.kernel.variance - np.sum(V * V, axis=0), 0.0))
        return (mean, std) if return_std else mean
