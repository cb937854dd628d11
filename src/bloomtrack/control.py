"""The seek + follow front-tracking law and its filters (paper eq. 12, after Fonseca et al. 2021).

u_seek   = alpha_seek (delta_ref - delta) g          (towards the front along the gradient)
u_follow = alpha_follow R(follow_side * 90 deg) g     (along the front)
u        = u_seek + u_follow, scaled to the commanded speed
with g the low-pass filtered unit gradient and delta the filtered measurement.  Only g's direction
matters: the sum is scaled to the speed.  On the front
(delta = delta_ref) only follow acts; off it, seek grows with the distance in concentration.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .gp.online import nearest_psd_2x2


@dataclass(frozen=True)
class LawOutput:
    direction: np.ndarray  # unit vector of the commanded course (east, north)
    seek: np.ndarray  # seek component (before scaling)
    follow: np.ndarray  # follow component (before scaling)
    velocity: np.ndarray  # direction * speed (m/s)


@dataclass(frozen=True)
class FrontTrackingLaw:
    alpha_seek: float = 10.0
    alpha_follow: float = 1.0
    delta_ref: float = 7.45
    follow_side: int = 1  # +1: follow = R(+90 deg) g, the bloom (higher chl) on the right; -1: on the left

    def __post_init__(self) -> None:
        if self.follow_side not in (1, -1):
            raise InputError(f"follow_side must be +1 or -1; got {self.follow_side}")

    def components(self, measurement: float, unit_gradient: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(seek, follow) as arrays (east, north)."""
        _, _, sx, sy, fx, fy = self.command_xy(measurement, float(unit_gradient[0]), float(unit_gradient[1]))
        return np.array([sx, sy]), np.array([fx, fy])

    def command(self, measurement: float, unit_gradient: np.ndarray, speed_m_s: float) -> LawOutput:
        """The law's course and velocity for a measurement (mg m-3) and a unit gradient."""
        dx, dy, sx, sy, fx, fy = self.command_xy(measurement, float(unit_gradient[0]), float(unit_gradient[1]))
        direction = np.array([dx, dy])
        return LawOutput(
            direction=direction, seek=np.array([sx, sy]), follow=np.array([fx, fy]), velocity=direction * speed_m_s
        )

    def command_xy(self, measurement: float, gx: float, gy: float) -> tuple[float, float, float, float, float, float]:
        """command() in plain floats (the mission's per-step path): (direction, seek, follow), each (east, north)."""
        k = self.alpha_seek * (self.delta_ref - measurement)
        sx, sy = k * gx, k * gy
        a = self.alpha_follow * self.follow_side
        fx, fy = -a * gy, a * gx  # R(s * 90 deg) g
        ux, uy = sx + fx, sy + fy
        norm = math.hypot(ux, uy)
        if norm > 0:
            return ux / norm, uy / norm, sx, sy, fx, fy
        return 1.0, 0.0, sx, sy, fx, fy


class WeightedMovingAverage:
    """Weighted average of the last len(weights) measurements, oldest weight first (paper: 0.2, 0.3, 0.5)."""

    def __init__(self, weights=(0.2, 0.3, 0.5)) -> None:
        w = np.asarray(weights, dtype=float)
        if w.ndim != 1 or len(w) == 0 or np.any(w < 0) or w.sum() <= 0:
            raise InputError(f"weights must be non-negative with a positive sum; got {weights}")
        self.weights = w / w.sum()
        self._w = [float(v) for v in self.weights]
        self._full_sum = sum(self._w)
        self._buf: deque[float] = deque(maxlen=len(self._w))

    def update(self, value: float) -> float:
        """The filtered value; while fewer than len(weights) values are in, the newest weights renormalised."""
        buf = self._buf
        buf.append(float(value))
        if len(buf) == len(self._w):
            w, total = self._w, self._full_sum
        else:
            w = self._w[len(self._w) - len(buf) :]
            total = sum(w)
        acc = 0.0
        for wi, vi in zip(w, buf):
            acc += wi * vi
        return acc / total


def at_norm(vx: float, vy: float, norm: float) -> tuple[float, float]:
    """(vx, vy) rescaled to length `norm`: the logged estimate is the filtered direction at the raw
    estimate's norm.  A zero vector stays zero."""
    n = math.hypot(vx, vy)
    return (vx * norm / n, vy * norm / n) if n > 0 else (0.0, 0.0)


class LowPassGradient:
    """First-order low-pass on unit gradients (the paper's direction filter, alpha 0.97):

        g(t) = alpha g(t - 1) + (1 - alpha) unit(grad(t))

    g is not renormalised, as in the paper and the reference code: when the direction turns, g
    shortens, so the new direction weighs more until it settles.  (Renormalising every step makes a
    slower filter; on the paper's mission it raised the tracking RMS from 0.020 to 0.027.)
    """

    def __init__(self, alpha: float = 0.97) -> None:
        if not 0.0 <= alpha < 1.0:
            raise InputError(f"alpha must be in [0, 1); got {alpha}")
        self.alpha = float(alpha)
        self._g: tuple[float, float] | None = None

    @property
    def value(self) -> np.ndarray | None:
        """The filtered gradient g (norm <= 1), None before the first usable input."""
        return None if self._g is None else np.array(self._g)

    def update(self, gradient) -> np.ndarray:
        return np.array(self.update_xy(float(gradient[0]), float(gradient[1])))

    def update_xy(self, gx: float, gy: float) -> tuple[float, float]:
        """update() in plain floats; a zero or non-finite gradient leaves the filter as it was."""
        n = math.hypot(gx, gy)
        if n == 0.0 or not math.isfinite(n):
            return self._g if self._g is not None else (1.0, 0.0)
        gx, gy = gx / n, gy / n
        if self._g is not None:
            a, b = self.alpha, 1.0 - self.alpha
            mx, my = a * self._g[0] + b * gx, a * self._g[1] + b * gy
            if mx != 0.0 or my != 0.0:  # exactly opposite inputs cancel: keep the new direction
                gx, gy = mx, my
        self._g = (gx, gy)
        return self._g


class GradientKalman:
    """A Kalman filter on the gradient vector, weighting each estimate by its confidence.

    State: the gradient g (mg m-3 per m, east and north) and its covariance P.  Between estimates the
    true gradient drifts as a random walk in the distance travelled, with the increments of the field's
    own kernel: for Matern 3/2, E|dg_i|^2 = 12 sqrt(3) variance / l_i^3 per metre (small lags; the
    gradient of a Matern 3/2 field is continuous but not differentiable).  Each estimate is a
    measurement with the estimator's own covariance (the GP's posterior, LSQ's fit) times `inflation`
    (consecutive estimates share most of their window, so they are not independent).  Low noise ->
    small covariance -> the estimate is taken nearly as it is; high noise -> the filter averages.
    `update_xy` returns the filtered gradient, whose direction the law uses.  The 3/2's increments serve the
    Matern 5/2 GP too: the 5/2's own (growing as ds^2) made the filter too stiff and steered worse (README).
    """

    def __init__(self, variance: float, lengthscales_m: tuple[float, float], inflation: float = 1.0) -> None:
        l0, l1 = (float(v) for v in lengthscales_m)
        k = 12.0 * math.sqrt(3.0) * float(variance)
        self.q = (k / l0**3, k / l1**3)
        self.inflation = float(inflation)
        self._g: tuple[float, float] | None = None
        self._P = (0.0, 0.0, 0.0)

    def update_xy(self, gx: float, gy: float, cov: tuple[float, float, float], ds_m: float) -> tuple[float, float]:
        """One estimate (gx, gy) with covariance cov = (c00, c01, c11), ds_m metres after the previous one."""
        c00, c01, c11 = cov
        if math.isfinite(c00) and math.isfinite(c01) and math.isfinite(c11):
            c00, c01, c11 = nearest_psd_2x2(c00, c01, c11)
        if not (math.isfinite(gx) and math.isfinite(gy)):
            return self._g if self._g is not None else (1.0, 0.0)
        if self._g is None or not (math.isfinite(c00) and math.isfinite(c11)):
            if self._g is None:
                self._g = (gx, gy)
                big = max(c00, c11) if math.isfinite(c00) and math.isfinite(c11) else 0.0
                self._P = (big, 0.0, big)
            return self._g
        p00, p01, p11 = self._P
        p00 += self.q[0] * ds_m
        p11 += self.q[1] * ds_m
        k = self.inflation
        s00, s01, s11 = p00 + k * c00, p01 + k * c01, p11 + k * c11  # innovation covariance S = P + R
        det = s00 * s11 - s01 * s01
        if not det > 0:
            return self._g
        i00, i01, i11 = s11 / det, -s01 / det, s00 / det  # S^-1
        k00, k01 = p00 * i00 + p01 * i01, p00 * i01 + p01 * i11  # gain K = P S^-1
        k10, k11 = p01 * i00 + p11 * i01, p01 * i01 + p11 * i11
        ex, ey = gx - self._g[0], gy - self._g[1]
        self._g = (self._g[0] + k00 * ex + k01 * ey, self._g[1] + k10 * ex + k11 * ey)
        # P = (I - K) P, symmetrised (and positive semi-definite again where rounding left it indefinite)
        n00 = (1 - k00) * p00 - k01 * p01
        n01 = 0.5 * ((1 - k00) * p01 - k01 * p11 + (-k10 * p00 + (1 - k11) * p01))
        n11 = -k10 * p01 + (1 - k11) * p11
        self._P = nearest_psd_2x2(n00, n01, n11)
        return self._g
