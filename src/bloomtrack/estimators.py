"""Gradient estimators behind one small interface: update(xy, value) -> gradient, or None while filling;
step(x, y, value) -> (gx, gy) or None is the same in plain floats (the tracker core's per-step path).

- GPGradientEstimator: the gradient of the sliding-window GP's posterior mean (paper eqs. 9-10).
- LSQGradientEstimator: the least-squares baseline, a plane a x + b y + c fitted to the last n
  samples (default n = 20, as in the reference code); its gradient is (a, b).
Positions in metres of the local frame, values in mg m-3, gradients in mg m-3 per m.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from .gp.kernels import Matern32
from .gp.online import SlidingWindowGP


class GradientEstimator(Protocol):
    window: int

    def update(self, xy, value: float) -> np.ndarray | None: ...

    def step(self, x: float, y: float, value: float) -> tuple[float, float] | None: ...


class GPGradientEstimator:
    """GP mean gradient from the last `window` samples; None until the window is full."""

    def __init__(self, kernel: Matern32, noise_std: float, window: int = 200) -> None:
        self.window = int(window)
        self.gp = SlidingWindowGP(kernel, noise_std, window=self.window)

    def update(self, xy, value: float) -> np.ndarray | None:
        g = self.step(float(xy[0]), float(xy[1]), float(value))
        return None if g is None else np.array(g)

    def step(self, x: float, y: float, value: float) -> tuple[float, float] | None:
        g = self.gp.push_gradient(x, y, value)
        return g if self.gp.is_full else None


class LSQGradientEstimator:
    """Plane fit a x + b y + c to the last `window` samples by least squares; gradient (a, b)."""

    def __init__(self, window: int = 20) -> None:
        if window < 3:
            raise ValueError(f"LSQ needs a window of at least 3 samples; got {window}")
        self.window = int(window)
        self._xy = np.zeros((self.window, 2))
        self._v = np.zeros(self.window)
        self._count = 0

    def step(self, x: float, y: float, value: float) -> tuple[float, float] | None:
        g = self.update((x, y), value)
        return None if g is None else (float(g[0]), float(g[1]))

    def update(self, xy, value: float) -> np.ndarray | None:
        k = self._count % self.window
        self._xy[k] = xy
        self._v[k] = value
        self._count += 1
        if self._count < self.window:
            return None
        X = self._xy - self._xy.mean(axis=0)  # centring removes c and keeps the system well scaled
        v = self._v - self._v.mean()
        sxx, sxy, syy = float(X[:, 0] @ X[:, 0]), float(X[:, 0] @ X[:, 1]), float(X[:, 1] @ X[:, 1])
        sxv, syv = float(X[:, 0] @ v), float(X[:, 1] @ v)
        det = sxx * syy - sxy * sxy
        if det > 1e-10 * (sxx + syy) ** 2:  # the 2 x 2 normal equations, by Cramer's rule
            return np.array([(syy * sxv - sxy * syv) / det, (sxx * syv - sxy * sxv) / det])
        # samples (nearly) on a line: the across-track slope is undetermined; minimum-norm solution
        coef, *_ = np.linalg.lstsq(X, v, rcond=None)
        return coef
