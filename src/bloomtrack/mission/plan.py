"""The operator's mission plan (TOML or JSON): waypoints, operating area, limits, end action, faults.

```toml
[plan]
waypoints = [[20.93, 61.49], [21.00, 61.50]]   # lon, lat; or start + bearing_deg and no waypoints
start = [20.925, 61.492]                          # default: the first waypoint
bearing_deg = 90.0                                # compass, used when there are no waypoints
area = [[20.8, 61.4], [21.3, 61.4], [21.3, 61.7], [20.8, 61.7]]   # operating polygon, lon/lat
delta_ref = 7.45
end_action = "surface"                            # or "return_to_start"
waypoint_radius_m = 20.0

[limits]
max_time_s = 7200.0
min_land_distance_m = 200.0
max_distance_from_start_m = 20000.0
energy_wh = 500.0            # battery budget; consumption = hotel_w + drag_w_per_m3s3 * speed^3
hotel_w = 15.0
drag_w_per_m3s3 = 10.0
max_fix_age_s = 120.0
front_lost_s = 300.0         # tracking off the front this long -> fall back to the plan
front_band = 1.0             # mg m-3 around delta_ref that counts as "on the front"

[sanity]
valid_range = [0.0, 300.0]   # the sensor's valid range, mg m-3
stuck_s = 60.0               # identical readings this long -> abort
spike_window = 15            # samples in the running median
spike_threshold = 5.0        # mg m-3 off the running median -> the sample is skipped
gps_jump_m = 50.0            # a fix this far from dead reckoning is rejected

[faults]                     # simulated faults, for rehearsal and tests
chl_nan = [[600.0, 605.0]]          # [t0, t1] intervals (s) of NaN readings
chl_spike = [[900.0, 80.0]]         # [t, value] single spikes
chl_stuck = [[1200.0, 1300.0]]      # [t0, t1]: the reading freezes
gps_dropout = [[1500.0, 1530.0]]    # [t0, t1]: no fix
gps_jump = [[1600.0, 80.0, 0.0]]    # [t, dx_m, dy_m]: one fix off by (dx, dy)
current = [0.3, 45.0, 0.0]          # speed m/s, compass direction it flows towards, tidal period s (0: steady)
```
Validation errors name the field and the value.  `validate_against(plan, field)` rejects a start or
a waypoint on land (by the data's land mask) before the mission starts.
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config import MissionConfigError


class PlanError(MissionConfigError):
    """A mission plan that cannot be flown; the message names the field and the value."""


def _pairs(value, name, width=2):
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise PlanError(f"{name} = {value!r}: expected a list of [{', '.join(['number'] * width)}]") from None
    if arr.size == 0:
        return np.zeros((0, width))
    if arr.ndim != 2 or arr.shape[1] != width or not np.all(np.isfinite(arr)):
        raise PlanError(f"{name} = {value!r}: expected a list of [{', '.join(['number'] * width)}]")
    return arr


@dataclass
class MissionPlan:
    waypoints: np.ndarray                 # (K, 2) lon, lat
    start: tuple[float, float]            # lon, lat
    bearing_deg: float
    area: np.ndarray                      # (P, 2) lon, lat polygon (empty: no area check)
    delta_ref: float = 7.45
    end_action: str = "surface"
    waypoint_radius_m: float = 20.0
    limits: dict = field(default_factory=dict)
    sanity: dict = field(default_factory=dict)
    faults: dict = field(default_factory=dict)


LIMIT_DEFAULTS = {"max_time_s": 6 * 3600.0, "min_land_distance_m": 0.0, "max_distance_from_start_m": 1e9,
                  "energy_wh": 1e9, "hotel_w": 15.0, "drag_w_per_m3s3": 10.0, "max_fix_age_s": 120.0,
                  "front_lost_s": 300.0, "front_band": 1.0}
SANITY_DEFAULTS = {"valid_range": [0.0, 300.0], "stuck_s": 60.0, "spike_window": 15, "spike_threshold": 5.0,
                   "gps_jump_m": 50.0}
FAULT_KEYS = {"chl_nan": 2, "chl_spike": 2, "chl_stuck": 2, "gps_dropout": 2, "gps_jump": 3}


def plan_from_dict(raw: dict, source: str = "plan") -> MissionPlan:
    known = {"plan", "limits", "sanity", "faults"}
    for sec in raw:
        if sec not in known:
            raise PlanError(f"{source}: unknown section [{sec}]; known: {', '.join(sorted(known))}")
    p = dict(raw.get("plan", {}))
    plan_keys = {"waypoints", "start", "bearing_deg", "area", "delta_ref", "end_action", "waypoint_radius_m"}
    for k in p:
        if k not in plan_keys:
            raise PlanError(f"{source}: unknown key plan.{k} = {p[k]!r}; known: {', '.join(sorted(plan_keys))}")
    wps = _pairs(p.get("waypoints", []), "plan.waypoints")
    start = p.get("start")
    if start is None:
        if not len(wps):
            raise PlanError(f"{source}: plan.start is required when plan.waypoints is empty")
        start = wps[0]
    start = _pairs([start], "plan.start")[0]
    area = _pairs(p.get("area", []), "plan.area")
    if 0 < len(area) < 3:
        raise PlanError(f"{source}: plan.area = {p.get('area')!r}: a polygon needs at least 3 vertices")
    end_action = p.get("end_action", "surface")
    if end_action not in ("surface", "return_to_start"):
        raise PlanError(f"{source}: plan.end_action = {end_action!r}: expected 'surface' or 'return_to_start'")
    delta_ref = p.get("delta_ref", 7.45)
    if not isinstance(delta_ref, (int, float)) or delta_ref <= 0:
        raise PlanError(f"{source}: plan.delta_ref = {delta_ref!r}: expected a positive number")
    bearing = p.get("bearing_deg", 90.0)
    if not isinstance(bearing, (int, float)) or not 0 <= bearing < 360:
        raise PlanError(f"{source}: plan.bearing_deg = {bearing!r}: expected a compass bearing in [0, 360)")

    def merged(sec, defaults):
        out = dict(defaults)
        for k, v in raw.get(sec, {}).items():
            if k not in defaults:
                raise PlanError(f"{source}: unknown key {sec}.{k} = {v!r}; known: {', '.join(defaults)}")
            ok = isinstance(v, list) if isinstance(defaults[k], list) else (
                isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0)
            if not ok:
                raise PlanError(f"{source}: {sec}.{k} = {v!r}: expected "
                                f"{'a list' if isinstance(defaults[k], list) else 'a non-negative number'}")
            out[k] = v
        return out

    limits, sanity = merged("limits", LIMIT_DEFAULTS), merged("sanity", SANITY_DEFAULTS)
    faults = {}
    for k, v in raw.get("faults", {}).items():
        if k == "current":
            c = np.asarray(v, dtype=float) if isinstance(v, list) else None
            if c is None or c.shape != (3,) or c[0] < 0:
                raise PlanError(f"{source}: faults.current = {v!r}: expected [speed_m_s, direction_deg, tidal_period_s]")
            faults[k] = c
        elif k in FAULT_KEYS:
            faults[k] = _pairs(v, f"faults.{k}", FAULT_KEYS[k])
        else:
            raise PlanError(f"{source}: unknown fault faults.{k} = {v!r}; known: current, {', '.join(FAULT_KEYS)}")
    return MissionPlan(waypoints=wps, start=(float(start[0]), float(start[1])), bearing_deg=float(bearing),
                       area=area, delta_ref=float(delta_ref), end_action=end_action,
                       waypoint_radius_m=float(p.get("waypoint_radius_m", 20.0)),
                       limits=limits, sanity=sanity, faults=faults)


def load_plan(path: str | Path) -> MissionPlan:
    path = Path(path)
    if not path.exists():
        raise PlanError(f"{path}: no such mission plan")
    try:
        raw = json.loads(path.read_text()) if path.suffix == ".json" else tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise PlanError(f"{path}: not valid {'JSON' if path.suffix == '.json' else 'TOML'}: {exc}") from None
    return plan_from_dict(raw, str(path))


def validate_against(plan: MissionPlan, world) -> None:
    """Reject a start or a waypoint on land, off the data or outside the area, before the mission starts."""
    from matplotlib.path import Path as Polygon

    frame = world.frame
    poly = Polygon(plan.area) if len(plan.area) else None
    points = [("plan.start", plan.start)] + [(f"plan.waypoints[{k}]", tuple(w)) for k, w in enumerate(plan.waypoints)]
    for name, (lon, lat) in points:
        xy = np.array(frame.to_xy(lon, lat), dtype=float)
        if not bool(world.is_water(xy)):
            raise PlanError(f"{name} = [{lon}, {lat}] is on land or off the data's grid: the plan is rejected")
        if poly is not None and not poly.contains_point((lon, lat)):
            raise PlanError(f"{name} = [{lon}, {lat}] is outside plan.area: the plan is rejected")
