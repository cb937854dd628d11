"""The tracker core's input messages, time-stamped in seconds since the mission start, positions in metres
of the mission's local frame (east, north).  Drivers turn their sources (a simulation, a log, a ROS
topic, the console) into these; `TrackerCore.feed` takes them one at a time."""

from __future__ import annotations

import math
from typing import Any, NamedTuple


class Sample(NamedTuple):
    """A chlorophyll reading (mg m-3; NaN if the sensor gave none) and where it was taken (NaN: here)."""

    t: float
    value: float
    x: float = math.nan
    y: float = math.nan


class Fix(NamedTuple):
    """A position fix (GPS), metres east and north.  No Fix before a step is a step without a fix."""

    t: float
    x: float
    y: float


class Attitude(NamedTuple):
    """The vehicle's heading (rad, counter-clockwise from east) and speed through the water, for dead reckoning."""

    t: float
    heading_rad: float
    speed_m_s: float


class Tick(NamedTuple):
    """A step without a chlorophyll sample (the link brought none in time)."""

    t: float


class Shared(NamedTuple):
    """Another vehicle's sample as the fleet's link brought it (t: when it came): taken at sample_t at (x, y)."""

    t: float
    sample_t: float
    x: float
    y: float
    value: float


class Neighbours(NamedTuple):
    """The other vehicles as the fleet's link knows them at t, given when that changes (a delivery): each one's
    last fix and its velocity then, (t_fix, x, y, vx, vy), in vehicle order; the core carries them forward
    (TrackerCore.set_neighbours)."""

    t: float
    last: tuple


class WaypointAck(NamedTuple):
    """The vehicle took the waypoint of the decision at wp_t (a live vehicle's echo; t: when it came)."""

    t: float
    wp_t: float


COMMANDS = ("start", "pause", "resume", "abort", "set_delta_ref", "set_gains", "set_plan")


class Command(NamedTuple):
    """An operator command: start, pause, resume, abort; set_delta_ref (a number), set_gains
    ({alpha_seek, alpha_follow}), set_plan (a list of [lon, lat] waypoints)."""

    t: float
    kind: str
    value: Any = None


Message = Sample | Fix | Attitude | Tick | Command | WaypointAck | Shared | Neighbours
