"""The one world interface: what a simulation (and the truth columns of a log) asks of the sea.

Implemented by the gridded field (`field.Field`), the scaled field-trial world (`trial.ScaledMapWorld`),
and the worlds that change in time (`moving.MovingWorld`: a drifting field; `moving.ImageSeriesWorld`:
images interpolated in time).  Positions are metres of the world's local frame (east, north).  A driver
asks a World only what this protocol says (no `hasattr`): the frozen worlds share `StaticWorld`'s answers
to the time-dependent questions.  The tracker core never sees a World: it gets the world's chart (land
only, prior knowledge).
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
    field_trial: bool  # a field trial's map scaled and placed at sea (trial.ScaledMapWorld)
    changes_in_time: bool  # set_time moves it (a drift, an image series)
    drifts: bool  # its field drifts (lagrangian: the water's own frame)

    @property
    def base(self):
        """The world at rest (its grid, land, frame): itself, or a drifting world's field at t = 0."""

    @property
    def source_map(self):
        """The gridded map it is built on, in that map's frame (a field trial's map, far from the trial)."""

    def copy(self):
        """A view with its own time (one per vehicle of a fleet); a frozen world is its own."""

    def set_time(self, t: float) -> None:
        """The world at mission time t (s) for value_at, value, gradient, front; a frozen world ignores it."""

    def at_sea(self, map_lines: list) -> list:
        """Front lines of source_map placed where this world is (a field trial's scaled to the trial)."""

    def lagrangian(self, xy, t) -> np.ndarray:
        """Points (N, 2) at times t (N,) in the field's own frame (a drifting world's; else the points)."""

    def value_at_times(self, xy, t) -> np.ndarray:
        """Chlorophyll at points (N, 2), each at its own time t (N,)."""

    def gradient_at_times(self, xy, t, lonlat=None) -> np.ndarray:
        """The exact gradient at points (N, 2), each at its own time t (N,)."""

    def paper_gradient_at_times(self, xy, t, lonlat=None) -> np.ndarray:
        """The paper's truth of the gradient direction (field.PaperTruth) at points (N, 2) at times t (N,)."""

    def distance_to_front_at_times(self, xy, t, level: float) -> np.ndarray:
        """distance_to_front of points (N, 2), each at its own time t (N,)."""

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


class StaticWorld:
    """The World protocol's answers for a world that does not change in time (field.Field,
    trial.ScaledMapWorld): its own base, copy and source map; set_time does nothing; each time-dependent
    question is the static one."""

    field_trial = False
    changes_in_time = False
    drifts = False

    @property
    def base(self):
        return self

    @property
    def source_map(self):
        return self

    def copy(self):
        return self

    def set_time(self, t: float) -> None:
        pass

    def at_sea(self, map_lines: list) -> list:
        return map_lines

    def lagrangian(self, xy, t) -> np.ndarray:
        return np.asarray(xy, dtype=float)

    def value_at_times(self, xy, t) -> np.ndarray:
        return self.value(xy)

    def gradient_at_times(self, xy, t, lonlat=None) -> np.ndarray:
        return self.gradient(xy, lonlat=lonlat)

    def paper_gradient_at_times(self, xy, t, lonlat=None) -> np.ndarray:
        return self.paper_gradient(xy, lonlat=lonlat)

    def distance_to_front_at_times(self, xy, t, level: float) -> np.ndarray:
        return self.distance_to_front(xy, level)
