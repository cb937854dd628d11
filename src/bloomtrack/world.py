"""The one world interface: what a simulation (and the truth columns of a log) asks of the sea.

Implemented by the gridded field (`field.Field`) and the scaled field-trial world
(`trial.ScaledMapWorld`); positions are metres of the world's local frame (east, north).
The tracker core never sees a World: it gets the world's chart (land only, prior knowledge).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from .chart import LandChart
from .geo import LocalFrame


@runtime_checkable
class World(Protocol):
    frame: LocalFrame
    attrs: dict

    def value(self, xy) -> np.ndarray:
        """Chlorophyll (mg m-3) at points (N, 2) or one point (2,); NaN off the data, on land, under cloud."""

    def value_at(self, x: float, y: float) -> float:
        """value() of one point as a float (the simulation's per-step path)."""

    def gradient(self, xy, lonlat=None) -> np.ndarray:
        """The exact gradient of value() (mg m-3 per m, east and north); lonlat: the points' lon/lat if known."""

    def is_water(self, xy) -> np.ndarray:
        """True on the grid and not land (clouds count as water)."""

    def distance_to_land(self, xy) -> np.ndarray:
        """Metres to the nearest land cell (0 on land); NaN off the grid."""

    def distance_to_front(self, xy, level: float) -> np.ndarray:
        """Metres to the nearest point of the level set {value == level}; inf if there is none."""

    def chart(self) -> LandChart:
        """The land of this world as the vehicle's chart (no chlorophyll values)."""
