"""The seek + follow front-tracking law and its filters (paper eq. 12, after Fonseca et al. 2021).

u_seek   = alpha_seek (delta_ref - delta) g          (towards the front along the gradient)
u_follow = alpha_follow R(follow_side * 90 deg) g     (along the front)
u        = u_seek + u_follow, scaled to the commanded speed
with g the low-pass filtered unit gradient and delta the filtered measurement.  On the front
(delta = delta_ref) only follow acts; off it, seek grows with the distance in concentration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LawOutput:
    direction: np.ndarray    # unit vector of the commanded course (east, north)
    seek: np.ndarray         # seek component (before scaling)
    follow: np.ndarray       # follow component (before scaling)
    velocity: np.ndarray     # direction * speed (m/s)


@dataclass(frozen=True)
class FrontTrackingLaw:
    alpha_seek: float = 10.0
    alpha_follow: float = 1.0
    delta_ref: float = 7.45
    follow_side: int = 1     # +1: follow = R(+90 deg) g, the bloom (higher chl) on the right; -1: on the left

    def __post_init__(self) -> None:
        if self.follow_side not in (1, -1):
            raise ValueError(f"follow_side must be +1 or -1; got {self.follow_side}")

    def components(self, measurement: float, unit_gradient: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        g = np.asarray(unit_gradient, dtype=float)
        seek = self.alpha_seek * (self.delta_ref - measurement) * g
        s = self.follow_side
        follow = self.alpha_follow * np.array([-s * g[1], s * g[0]])   # R(s * 90 deg) g
        return seek, follow

    def command(self, measurement: float, unit_gradient: np.ndarray, speed_m_s: float) -> LawOutput:
        """The law's course and velocity for a measurement (mg m-3) and a unit gradient."""
        seek, follow = self.components(measurement, unit_gradient)
        u = seek + follow
        norm = float(np.hypot(u[0], u[1]))
        direction = u / norm if norm > 0 else np.array([1.0, 0.0])
        return LawOutput(direction=direction, seek=seek, follow=follow, velocity=direction * speed_m_s)


class WeightedMovingAverage:
    """Weighted average of the last len(weights) measurements, oldest weight first (paper: 0.2, 0.3, 0.5)."""

    def __init__(self, weights=(0.2, 0.3, 0.5)) -> None:
        w = np.asarray(weights, dtype=float)
        if w.ndim != 1 or len(w) == 0 or np.any(w < 0) or w.sum() <= 0:
            raise ValueError(f"weights must be non-negative with a positive sum; got {weights}")
        self.weights = w / w.sum()
        self._buf: list[float] = []

    def update(self, value: float) -> float:
        self._buf.append(float(value))
        if len(self._buf) > len(self.weights):
            self._buf.pop(0)
        w = self.weights[-len(self._buf):]
        return float(np.dot(w, self._buf) / w.sum())


class LowPassGradient:
    """First-order low-pass on unit gradients: g <- unit(alpha g + (1 - alpha) g_new) (paper alpha 0.97)."""

    def __init__(self, alpha: float = 0.97) -> None:
        if not 0.0 <= alpha < 1.0:
            raise ValueError(f"alpha must be in [0, 1); got {alpha}")
        self.alpha = float(alpha)
        self.value: np.ndarray | None = None

    def update(self, gradient) -> np.ndarray:
        g = np.asarray(gradient, dtype=float)
        n = float(np.hypot(g[0], g[1]))
        if n == 0.0 or not np.isfinite(n):
            return self.value.copy() if self.value is not None else np.array([1.0, 0.0])
        g = g / n
        if self.value is None:
            self.value = g
        else:
            mixed = self.alpha * self.value + (1.0 - self.alpha) * g
            m = float(np.hypot(mixed[0], mixed[1]))
            self.value = mixed / m if m > 0 else g
        return self.value.copy()
