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
`validate_route(cfg, chart)` rejects a start or a waypoint on land, off the chart or outside the
area before anything expensive runs.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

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


def validate_route(cfg: MissionConfig, chart, source: str = "plan") -> None:
    """Reject a start or a waypoint on land, off the chart or outside plan.area, naming it."""
    from matplotlib.path import Path as Polygon

    if cfg.start.lon is None or cfg.start.lat is None:
        raise PlanError(f"{source}: no start position: set start.lat and start.lon (or plan.start)")
    poly = Polygon(np.asarray(cfg.plan.area)) if len(cfg.plan.area) else None
    for name, (lon, lat) in route_points(cfg):
        shown = "plan.start" if name == "start" else name
        where = chart.land_at_lonlat(lon, lat)
        if where != "water":
            what = "on land" if where == "land" else "off the chart (outside the data's grid)"
            raise PlanError(f"{shown} = [{lon}, {lat}] is {what}: the plan is rejected")
        if poly is not None and not poly.contains_point((lon, lat)):
            raise PlanError(f"{shown} = [{lon}, {lat}] is outside plan.area: the plan is rejected")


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
