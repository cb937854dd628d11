"""Gradient estimators behind one small interface: update(xy, value) -> gradient, or None while filling;
step(x, y, value) -> (gx, gy) or None is the same in plain floats (the tracker core's per-step path).

- GPGradientEstimator: the gradient of the sliding-window GP's posterior mean (paper eqs. 9-10).
- LSQGradientEstimator: the least-squares baseline, a plane a x + b y + c fitted to the last n
  samples (default n = 20, as in the reference code); its gradient is (a, b).
Positions in metres of the local frame, values in mg m-3, gradients in mg m-3 per m.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from typing import Protocol

import numpy as np

from .errors import InputError
from .gp.kernels import Matern
from .gp.online import SlidingWindowGP
from .gp.training import fit_local_kernel


class GradientEstimator(Protocol):
    window: int

    def update(self, xy, value: float) -> np.ndarray | None: ...

    def step(self, x: float, y: float, value: float) -> tuple[float, float] | None: ...

    def value(self) -> float:
        """The estimator's chlorophyll at the last step's position (mg m-3), once step gave a gradient (what the
        law reads with control.measurement = "estimate"; an estimator without it cannot be run so)."""
        ...


class NoiseLevel:
    """The sensor's noise std, learned from its own samples: the second differences of consecutive
    samples, y[k+1] - 2 y[k] + y[k-1], are white noise of variance 6 s^2 plus the field's curvature over
    a metre or two (negligible: about 1e-5 mg m-3 on this data against noise of 1e-3 and more); a robust
    scale of them (the median absolute deviation over the last `window`) gives s."""

    def __init__(self, window: int = 200) -> None:
        self.d: deque[float] = deque(maxlen=int(window))
        self.prev: deque[float] = deque(maxlen=2)
        self._abs_sorted: list[float] = []  # |d| in order, kept as d slides: the median without sorting
        self._not_finite = 0  # such d in the window: then the median is numpy's (NaN propagates)

    def add(self, value: float) -> None:
        p = self.prev
        if len(p) == 2:
            if len(self.d) == self.d.maxlen:
                old = abs(self.d[0])
                if math.isfinite(old):
                    del self._abs_sorted[bisect.bisect_left(self._abs_sorted, old)]
                else:
                    self._not_finite -= 1
            d = value - 2.0 * p[1] + p[0]
            self.d.append(d)
            if math.isfinite(d):
                bisect.insort(self._abs_sorted, abs(d))
            else:
                self._not_finite += 1
        p.append(value)

    @property
    def std(self) -> float | None:
        """The noise std, or None before 20 second differences."""
        if len(self.d) < 20:
            return None
        s, n = self._abs_sorted, len(self._abs_sorted)
        if self._not_finite:
            mad = float(np.median(np.abs(np.asarray(self.d))))
        else:  # what np.median gives: the middle one, or the mean of the middle two
            mad = s[n // 2] if n % 2 else (s[n // 2 - 1] + s[n // 2]) / 2.0
        return mad / 0.6745 / np.sqrt(6.0)


class GPGradientEstimator:
    """GP mean gradient from the last `window` samples; None until the window is full.

    noise_std: the GP's noise std, fixed; None: learned from the samples (NoiseLevel).
    position_noise_m: the std of the positions (GPS): a position error dx makes a value error about
    grad . dx, so the GP's noise becomes sqrt(s^2 + position_noise^2 |grad|^2), the noisy-input GP's
    first-order correction (McHutchon and Rasmussen 2011) with one noise level for the window.
    A noise level that moves by more than 25 % is taken at the GP's next scheduled rebuild.
    refit_every: re-fit the kernel by maximum likelihood every this many own samples (0: never) on the last
    `refit_samples` samples, own and received (another vehicle's): a formation's samples, spread across the
    front, tell the local length scales and variance, which one vehicle's track (a line) cannot; the fit
    (at most `refit_points` of them, drawn at random) also gives the GP a constant mean, their average.
    Only samples within `refit_radius_m` of the vehicle count; a refit happens only when at least a tenth
    of them were received and their spread allows it (gp.training.fit_local_kernel).
    """

    def __init__(
        self,
        kernel: Matern,
        noise_std: float | None,
        window: int = 200,
        position_noise_m: float = 0.0,
        refit_every: int = 0,
        refit_samples: int = 600,
        refit_points: int = 200,
        refit_radius_m: float = 1000.0,
    ) -> None:
        self.window = int(window)
        self.fixed_noise = noise_std
        self.learned = NoiseLevel() if noise_std is None else None
        self.position_noise_m = float(position_noise_m)
        self.sensor_noise = float(noise_std) if noise_std is not None else 1e-3  # until learned
        self.gp = SlidingWindowGP(kernel, self.sensor_noise, window=self.window)
        self._grad_norm = 0.0
        self._pos_now = self.position_noise_m
        self._k = 0
        self.refit_every, self.refit_points, self.refit_radius_m = int(refit_every), int(refit_points), refit_radius_m
        self._pool: deque[tuple[float, float, float, bool]] = deque(maxlen=int(refit_samples))  # x, y, value, own
        self.mean_value = 0.0  # the GP's constant mean (0: the paper's zero-mean GP; set by a refit)
        self._mean_at_push = 0.0
        self.refits = 0

    def update(self, xy, value: float) -> np.ndarray | None:
        g = self.step(float(xy[0]), float(xy[1]), float(value))
        return None if g is None else np.array(g)

    def set_position_noise(self, std_m: float) -> None:
        """The positions' std now (the navigation filter's), capped by the configured one."""
        self._pos_now = min(std_m, self.position_noise_m)

    def noise_std(self) -> float:
        """The noise the GP uses now: the sensor's (fixed or learned) and the positions' share."""
        s, p = self.sensor_noise, self._pos_now * self._grad_norm
        return float(np.sqrt(s * s + p * p))

    def _retune(self) -> None:
        if self.learned is not None:
            s = self.learned.std
            if s is not None:
                self.sensor_noise = max(s, 1e-6)
        target = self.noise_std()
        if abs(target - self.gp.noise_std) > 0.25 * self.gp.noise_std:
            self.gp.set_noise(target, defer=True)  # at the next scheduled rebuild (every 50 samples): free

    def step(self, x: float, y: float, value: float) -> tuple[float, float] | None:
        g = self.gp.push_gradient(x, y, value - self.mean_value)
        self._mean_at_push = self.mean_value
        if self.refit_every:
            self._pool.append((x, y, value, True))
        if self.learned is not None:
            self.learned.add(value)
        if self.position_noise_m > 0.0:
            self._grad_norm = (
                0.9 * self._grad_norm + 0.1 * float(np.hypot(g[0], g[1])) if self._k else float(np.hypot(g[0], g[1]))
            )
        self._k += 1
        if (self.learned is not None or self.position_noise_m > 0.0) and self._k % 25 == 0:
            self._retune()
        if self.refit_every and self._k % self.refit_every == 0:
            self._refit(x, y)
        return g if self.gp.is_full else None

    def value(self) -> float:
        """The GP's posterior mean of the chlorophyll at the last step's position, that sample included (eq. 4)."""
        return self.gp.value_at_last()[0] + self._mean_at_push

    def _refit(self, x: float, y: float) -> None:
        """Re-fit at own position (x, y): only the samples near it describe the field here."""
        pool = np.array(self._pool)
        pool = pool[np.hypot(pool[:, 0] - x, pool[:, 1] - y) <= self.refit_radius_m]
        received = np.count_nonzero(pool[:, 3] == 0.0)  # column 3: 1 for own samples, 0 for received ones
        if received < 0.1 * len(pool):
            return
        if len(pool) > self.refit_points:  # a random subset (seeded: the same on every run); a stride would alias
            pick = np.random.default_rng(self._k).choice(len(pool), self.refit_points, replace=False)
            pool = pool[np.sort(pick)]
        fit = fit_local_kernel(pool[:, :2], pool[:, 2], self.noise_std(), self.gp.kernel)
        if fit is not None:
            kernel, mean = fit  # of the GP's own nu
            self.gp.set_kernel(kernel, value_shift=self.mean_value - mean)
            self.mean_value = mean
            self.refits += 1

    def covariance(self) -> tuple[float, float, float]:
        """(c00, c01, c11): the last gradient's posterior covariance (SlidingWindowGP.gradient_covariance)."""
        return self.gp.gradient_covariance()

    def receive(self, x: float, y: float, value: float) -> None:
        """Another vehicle's sample: into the window, no gradient (the next own sample's uses it)."""
        self.gp.add(x, y, value - self.mean_value)
        if self.refit_every:
            self._pool.append((x, y, value, False))


class LSQGradientEstimator:
    """Plane fit a x + b y + c to the last `window` samples by least squares; gradient (a, b)."""

    def __init__(self, window: int = 20) -> None:
        if window < 3:
            raise InputError(f"LSQ needs a window of at least 3 samples; got {window}")
        self.window = int(window)
        self._xy = np.zeros((self.window, 2))
        self._v = np.zeros(self.window)
        self._count = 0
        self._cov = (np.inf, 0.0, np.inf)
        self._value = math.nan

    def step(self, x: float, y: float, value: float) -> tuple[float, float] | None:
        g = self.update((x, y), value)
        return None if g is None else (float(g[0]), float(g[1]))

    def receive(self, x: float, y: float, value: float) -> None:
        """Another vehicle's sample: into the window (the next fit uses it)."""
        k = self._count % self.window
        self._xy[k] = (x, y)
        self._v[k] = value
        self._count += 1

    def update(self, xy, value: float) -> np.ndarray | None:
        k = self._count % self.window
        self._xy[k] = xy
        self._v[k] = value
        self._count += 1
        if self._count < self.window:
            return None
        X = self._xy - self._xy.mean(axis=0)  # centring removes c and keeps the system well scaled
        mean_v = self._v.mean()
        v = self._v - mean_v
        sxx, sxy, syy = float(X[:, 0] @ X[:, 0]), float(X[:, 0] @ X[:, 1]), float(X[:, 1] @ X[:, 1])
        sxv, syv = float(X[:, 0] @ v), float(X[:, 1] @ v)
        det = sxx * syy - sxy * sxy
        if det > 1e-10 * (sxx + syy) ** 2:  # the 2 x 2 normal equations, by Cramer's rule
            a, b = (syy * sxv - sxy * syv) / det, (sxx * syv - sxy * sxv) / det
            r = v - a * X[:, 0] - b * X[:, 1]
            s2 = float(r @ r) / max(self.window - 3, 1)  # residual variance: the fit's own noise estimate
            self._cov = (s2 * syy / det, -s2 * sxy / det, s2 * sxx / det)
            self._value = float(mean_v + a * X[k, 0] + b * X[k, 1])
            return np.array([a, b])
        # samples (nearly) on a line: the across-track slope is undetermined; minimum-norm solution
        coef, *_ = np.linalg.lstsq(X, v, rcond=None)
        self._cov = (np.inf, 0.0, np.inf)
        self._value = float(mean_v + X[k] @ coef)
        return coef

    def value(self) -> float:
        """The plane's chlorophyll at the last sample's position."""
        return self._value

    def covariance(self) -> tuple[float, float, float]:
        """(c00, c01, c11): the last gradient's covariance, residual variance times (X^T X)^-1 (inf on a line)."""
        return self._cov
