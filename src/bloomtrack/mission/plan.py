"""The operator's mission plan (TOML or JSON), merged over the mission config.

```toml
[plan]
waypoints = [[20.93, 61.49], [21.00, 61.50]]   # lon, lat; or start + bearing_deg and no waypoints
start = [20.925, 61.492]                          # default: the first waypoint       -> start.lon, start.lat
bearing_deg = 90.0                                # compass, used when there are no waypoints -> start.bearing_deg
area = [[20.8, 61.4], [21.3, 61.4], [21.3, 61.7], [20.8, 61.7]]   # operating polygon, lon/lat
delta_ref = 7.45                                  # -> control.delta_ref
end_action = "surface"                            # or "return_to_start"
waypoint_radius_m = 20.0

[limits]                     # any key of the config's [limits] (see config.Limits)
max_time_s = 7200.0
min_land_distance_m = 200.0
energy_wh = 500.0            # battery budget; consumption = hotel_w + drag_w_per_m3s3 * speed^3
front_lost_s = 300.0         # tracking off the front this long -> fall back to the plan

[sanity]                     # any key of config.Sanity
spike_threshold = 5.0

[faults]                     # simulated faults, for rehearsal and tests (config.Faults)
chl_nan = [[600.0, 605.0]]          # [t0, t1] intervals (s) of NaN readings
chl_spike = [[900.0, 80.0]]         # [t, value] single spikes
chl_stuck = [[1200.0, 1300.0]]      # [t0, t1]: the reading freezes
gps_dropout = [[1500.0, 1530.0]]    # [t0, t1]: no fix
gps_jump = [[1600.0, 80.0, 0.0]]    # [t, dx_m, dy_m]: one fix off by (dx, dy)

[environment]                # the simulated current (config.EnvironmentConfig)
current_m_s = 0.3
current_bearing_deg = 45.0
```
A plan's `start`, `bearing_deg` and `delta_ref` set the config's `start.*` and `control.delta_ref`:
each setting has one owner.  Errors name the plan file, the field and the value.
`validate_route(cfg, chart)` rejects a start, a waypoint or a leg between them on land, off the chart,
outside the area or beyond the [limits] lon/lat bounds before anything expensive runs, naming it;
`route_summary` gives the legs' length, time and energy at the cruise speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pyproj

from .config import (  # noqa: F401 - the plan file's parser is the config's (one parser); its names are here too
    MissionConfig,
    MissionConfigError,
    PlanError,
    apply_plan,
    load_plan,
    plan_document,
    plan_sections,
)


def route_points(cfg: MissionConfig) -> list[tuple[str, tuple[float, float]]]:
    """The named points the vehicle must reach: the start and every waypoint (lon, lat)."""
    pts = []
    if cfg.start.lon is not None and cfg.start.lat is not None:
        pts.append(("start", (cfg.start.lon, cfg.start.lat)))
    pts += [(f"plan.waypoints[{k}]", (float(w[0]), float(w[1]))) for k, w in enumerate(cfg.plan.waypoints)]
    return pts


class RouteError(PlanError):
    """A route that cannot be flown, with what is wrong: `kind` "point" or "leg", `index` into
    `RouteCheck.points` (a leg k runs from point k to point k + 1)."""

    def __init__(self, text: str, kind: str, index: int) -> None:
        super().__init__(text)
        self.kind, self.index = kind, index


@dataclass(frozen=True)
class RouteCheck:
    """A route checked whole: its points and legs, what would stop it, and what it costs."""

    points: list[tuple[str, tuple[float, float]]]  # route_points, then the start again with return_to_start
    legs_m: list[float]  # the length of each leg (WGS84 geodesic)
    problem: RouteError | None  # the first point or leg that cannot be flown (None: the route can be flown)
    warnings: list[str]  # what can be flown but ends the mission early (the limits' checks at sea)
    speed_m_s: float  # the cruise speed
    power_w: float  # the draw at that speed (Limits.power_w)

    @property
    def length_m(self) -> float:
        return float(sum(self.legs_m))

    @property
    def time_s(self) -> float:
        return self.length_m / self.speed_m_s

    @property
    def energy_wh(self) -> float:
        return self.power_w * self.time_s / 3600.0


def _named(name: str) -> str:
    return "plan.start" if name == "start" else name


def _outside_limits(limits, lon: float, lat: float) -> str | None:
    """The [limits] bound (lon/lat box) a point lies beyond, said as the mission would end there."""
    for key, beyond in (
        ("max_lat", lat > (limits.max_lat if limits.max_lat is not None else math.inf)),
        ("min_lat", lat < (limits.min_lat if limits.min_lat is not None else -math.inf)),
        ("max_lon", lon > (limits.max_lon if limits.max_lon is not None else math.inf)),
        ("min_lon", lon < (limits.min_lon if limits.min_lon is not None else -math.inf)),
    ):
        if beyond:
            return f"beyond limits.{key} = {getattr(limits, key)} (the mission stops there)"
    return None


def check_route(cfg: MissionConfig, chart, source: str = "plan", here=None) -> RouteCheck:
    """Every point and every leg of the route against the chart's land, the chart's edge, plan.area and the
    [limits] lon/lat bounds; a leg is checked at half-cell steps (LandChart.along_segment).  A leg that passes
    nearer land than limits.min_land_distance_m is a warning (the safety check would surface the vehicle).
    `here` (lon, lat): a plan changed under way, whose first leg starts at the vehicle, not at the start."""
    from matplotlib.path import Path as Polygon

    if cfg.start.lon is None or cfg.start.lat is None:
        raise PlanError(f"{source}: no start position: set start.lat and start.lon (or plan.start)")
    points = route_points(cfg)
    if cfg.plan.end_action == "return_to_start" and len(points) > 1:
        points.append(points[0])
    if here is not None:
        points[0] = ("the vehicle", (float(here[0]), float(here[1])))
    poly = Polygon(np.asarray(cfg.plan.area)) if len(cfg.plan.area) else None
    geod = pyproj.Geod(ellps="WGS84")
    problem, warnings, legs_m = None, [], []

    def first_problem(lon: float, lat: float) -> str | None:
        where = chart.land_at_lonlat(lon, lat)
        if where != "water":
            return "on land" if where == "land" else "off the chart (outside the data's grid)"
        if poly is not None and not poly.contains_point((lon, lat)):
            return "outside plan.area"
        return _outside_limits(cfg.limits, lon, lat)

    for k, (name, (lon, lat)) in enumerate(points):
        what = first_problem(lon, lat)
        if what is not None and problem is None:
            problem = RouteError(f"{_named(name)} = [{lon}, {lat}] is {what}: the plan is rejected", "point", k)
    for k in range(len(points) - 1):
        (a, (lon0, lat0)), (b, (lon1, lat1)) = points[k], points[k + 1]
        legs_m.append(float(geod.inv(lon0, lat0, lon1, lat1)[2]))
        leg = f"the leg {_named(a)} -> {_named(b)}"
        along = chart.along_segment(lon0, lat0, lon1, lat1)
        for lon, lat in along[1:-1]:
            what = first_problem(float(lon), float(lat))
            if what is not None:
                if problem is None:
                    problem = RouteError(f"{leg} is {what} at [{lon:.5f}, {lat:.5f}]: the plan is rejected", "leg", k)
                break
        near_m = min(chart.distance_to_land(float(lon), float(lat)) for lon, lat in along)
        if near_m < cfg.limits.min_land_distance_m:
            warnings.append(
                f"{leg} passes {near_m:.0f} m from land, nearer than limits.min_land_distance_m = "
                f"{cfg.limits.min_land_distance_m:g}: the safety check would surface the vehicle there"
            )
    speed = cfg.vehicle.speed_m_s
    check = RouteCheck(points, legs_m, problem, warnings, speed, cfg.limits.power_w(speed))
    if cfg.limits.energy_wh is not None and check.energy_wh > cfg.limits.energy_wh:
        warnings.append(
            f"the legs need {check.energy_wh:.0f} Wh, more than limits.energy_wh = {cfg.limits.energy_wh:g}"
        )
    if check.time_s > cfg.limits.max_time_s:
        warnings.append(f"the legs take {check.time_s:.0f} s, more than limits.max_time_s = {cfg.limits.max_time_s:g}")
    return check


def route_summary(cfg: MissionConfig, check: RouteCheck) -> dict:
    """What the operator is told before Start: the legs' length, time and energy at the cruise speed."""
    if not check.legs_m:
        text = f"no legs: from the start on bearing {cfg.start.bearing_deg:g} deg (seek: {cfg.plan.seek})"
    else:
        h, m = divmod(round(check.time_s / 60.0), 60)
        budget = f" of {cfg.limits.energy_wh:g} Wh" if cfg.limits.energy_wh is not None else ""
        text = (
            f"{len(check.legs_m)} leg(s), {check.length_m / 1000:.2f} km, {h} h {m:02d} min at "
            f"{cfg.vehicle.speed_m_s:g} m/s, {check.energy_wh:.0f} Wh{budget}"
        )
    return {
        "text": text,
        "legs_m": [round(v, 1) for v in check.legs_m],
        "length_m": round(check.length_m, 1),
        "time_s": round(check.time_s, 1),
        "energy_wh": round(check.energy_wh, 2),
        "energy_budget_wh": cfg.limits.energy_wh,
        "warnings": check.warnings,
    }


def validate_route(cfg: MissionConfig, chart, source: str = "plan", here=None) -> RouteCheck:
    """Reject a route with a point or a leg on land, off the chart, outside plan.area or beyond the [limits]
    lon/lat bounds (a RouteError naming it); the check otherwise."""
    check = check_route(cfg, chart, source, here)
    if check.problem is not None:
        raise check.problem
    return check


def with_route(cfg: MissionConfig, waypoints=None, start=None, bearing_deg=None) -> MissionConfig:
    """A copy with a new route (console and operator commands)."""
    plan = (
        cfg.plan if waypoints is None else replace(cfg.plan, waypoints=tuple(tuple(map(float, w)) for w in waypoints))
    )
    st = cfg.start
    if start is not None:
        st = replace(st, lon=float(start[0]), lat=float(start[1]))
    if bearing_deg is not None:
        st = replace(st, bearing_deg=float(bearing_deg))
    return replace(cfg, plan=plan, start=st)
