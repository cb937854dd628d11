"""Simulated sensors with noise and faults: the chlorophyll fluorometer and the GPS (config.Faults).

The chlorophyll reading is the true value + N(0, noise_std^2), then the faults: a stuck reading
(frozen at its first value in the interval), single spikes, NaN intervals.  The GPS fix is the true
position + an error of std noise_std_m per axis, none during a dropout, shifted by (dx, dy) at a jump.
A GPS receiver's error is not white: it wanders (multipath, atmosphere) with correlation times of
tens of seconds to minutes, so it is a first-order Gauss-Markov process, e[k] = phi e[k-1] +
sqrt(1 - phi^2) N(0, noise_std_m^2), phi = exp(-dt / tau_s); tau_s = 0 is white noise.
Every draw comes from the Generator passed in, so the same seed gives the same readings.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InputError


def _within(t: float, intervals) -> bool:
    return any(a <= t < b for a, b in intervals)


class ChlorophyllSensor:
    """read(t, true) -> the measured chlorophyll (mg m-3)."""

    def __init__(self, noise_std: float, rng: np.random.Generator, faults=None, dt_s: float = 1.0) -> None:
        if noise_std < 0:
            raise InputError(f"noise_std must be >= 0; got {noise_std}")
        self.noise_std = float(noise_std)
        self._normal = rng.standard_normal
        self.nan, self.spikes, self.stuck = (
            (faults.chl_nan, faults.chl_spike, faults.chl_stuck) if faults else ((), (), ())
        )
        self.faulty = bool(self.nan or self.spikes or self.stuck)
        self.half_dt = 0.5 * dt_s
        self._stuck_value: float | None = None

    def read(self, t: float, true: float) -> float:
        measured = true + self.noise_std * float(self._normal())
        if not self.faulty:
            return measured
        if self.stuck:
            if _within(t, self.stuck):
                if self._stuck_value is None:
                    self._stuck_value = measured
                measured = self._stuck_value
            else:
                self._stuck_value = None
        for ts, value in self.spikes:
            if abs(ts - t) < self.half_dt:
                measured = float(value)
        if self.nan and _within(t, self.nan):
            measured = math.nan
        return measured


class GPS:
    """fix(t, x, y) -> (east, north) in metres, or None during a dropout."""

    def __init__(
        self, noise_std_m: float, rng: np.random.Generator, faults=None, dt_s: float = 1.0, tau_s: float = 0.0
    ) -> None:
        if noise_std_m < 0 or tau_s < 0:
            raise InputError(f"noise_std_m and tau_s must be >= 0; got {noise_std_m}, {tau_s}")
        self.noise_std_m = float(noise_std_m)
        self._normal = rng.standard_normal
        self.dropouts, self.jumps = (faults.gps_dropout, faults.gps_jump) if faults else ((), ())
        self.half_dt = 0.5 * dt_s
        self.phi = float(np.exp(-dt_s / tau_s)) if tau_s > 0 else 0.0
        self._drive = float(np.sqrt(1.0 - self.phi**2))
        self._e: tuple[float, float] | None = None

    def fix(self, t: float, x: float, y: float) -> tuple[float, float] | None:
        if self.noise_std_m:
            n = self.noise_std_m
            wx, wy = n * float(self._normal()), n * float(self._normal())
            if self.phi and self._e is not None:  # Gauss-Markov: the error wanders
                wx = self.phi * self._e[0] + self._drive * wx
                wy = self.phi * self._e[1] + self._drive * wy
            self._e = (wx, wy)
            x, y = x + wx, y + wy
        if self.dropouts and _within(t, self.dropouts):
            return None
        for tj, jx, jy in self.jumps:
            if abs(tj - t) < self.half_dt:
                x, y = x + jx, y + jy
        return x, y
