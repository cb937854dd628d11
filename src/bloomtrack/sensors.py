"""Simulated sensors: chlorophyll-a (the Field plus Gaussian noise) and GPS (position plus noise)."""

from __future__ import annotations

import numpy as np

from .field import Field


class ChlorophyllSensor:
    """Chlorophyll at the vehicle's position (mg m-3) + N(0, noise_std^2); NaN where the field has none."""

    def __init__(self, field: Field, noise_std: float = 1e-3, rng: np.random.Generator | None = None) -> None:
        if noise_std < 0:
            raise ValueError(f"noise_std must be >= 0; got {noise_std}")
        self.field = field
        self.noise_std = float(noise_std)
        self.rng = rng if rng is not None else np.random.default_rng()

    def truth(self, xy) -> float:
        return self.field.value_at(xy[0], xy[1])

    def measure(self, xy) -> tuple[float, float]:
        """(measured, true) chlorophyll at xy."""
        true = self.truth(xy)
        return true + self.noise_std * float(self.rng.standard_normal()), true


class GPS:
    """Position fix = true position + N(0, noise_std_m^2) per axis."""

    def __init__(self, noise_std_m: float = 0.0, rng: np.random.Generator | None = None) -> None:
        if noise_std_m < 0:
            raise ValueError(f"noise_std_m must be >= 0; got {noise_std_m}")
        self.noise_std_m = float(noise_std_m)
        self.rng = rng if rng is not None else np.random.default_rng()

    def fix(self, xy) -> tuple[float, float]:
        """(east, north) in metres."""
        if self.noise_std_m == 0.0:
            return float(xy[0]), float(xy[1])
        n = self.rng.standard_normal(2)
        return float(xy[0]) + self.noise_std_m * float(n[0]), float(xy[1]) + self.noise_std_m * float(n[1])
