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

import json
from dataclasses import fields, replace
from pathlib import Path

import numpy as np

from .config import MissionConfig, MissionConfigError, PlanConfig, merge, read_toml


class PlanError(MissionConfigError):
    """A mission plan that cannot be flown; the message names the field and the value."""


# every [plan] setting of the config, and the three a plan moves to their owners
PLAN_KEYS = {f.name for f in fields(PlanConfig)} | {"start", "bearing_deg", "delta_ref"}
PLAN_SECTIONS = {"plan", "limits", "sanity", "faults", "environment"}


def plan_sections(raw: dict, source: str = "plan") -> dict:
    """A plan document as config sections ([plan] start/bearing/delta_ref moved to their owners)."""
    for sec in raw:
        if sec not in PLAN_SECTIONS:
            raise PlanError(f"{source}: unknown section [{sec}]; known: {', '.join(sorted(PLAN_SECTIONS))}")
    p = dict(raw.get("plan", {}))
    for k in p:
        if k not in PLAN_KEYS:
            raise PlanError(f"{source}: unknown key plan.{k} = {p[k]!r}; known: {', '.join(sorted(PLAN_KEYS))}")
    if "current" in raw.get("faults", {}):
        raise PlanError(
            f"{source}: faults.current = {raw['faults']['current']!r}: the current is set in "
            "[environment] (current_m_s, current_bearing_deg, tidal_period_s)"
        )
    out = {sec: dict(v) for sec, v in raw.items() if sec != "plan"}
    start = p.pop("start", None)
    waypoints = p.get("waypoints", [])
    first = waypoints[0] if isinstance(waypoints, list) and waypoints else None
    if start is None and isinstance(first, (list, tuple)) and len(first) == 2:
        start = first  # the default start: the first waypoint
    if start is None and first is None:
        raise PlanError(f"{source}: plan.start is required when plan.waypoints is empty")
    if start is not None:
        if not (isinstance(start, (list, tuple)) and len(start) == 2):
            raise PlanError(f"{source}: plan.start = {start!r}: expected [lon, lat]")
        out.setdefault("start", {}).update(lon=start[0], lat=start[1])
    if "bearing_deg" in p:
        out["start"]["bearing_deg"] = p.pop("bearing_deg")
    if "delta_ref" in p:
        out.setdefault("control", {})["delta_ref"] = p.pop("delta_ref")
    p.setdefault("waypoints", [])
    out["plan"] = p
    return out


def apply_plan(raw: dict, cfg: MissionConfig, source: str = "plan") -> MissionConfig:
    """cfg with a plan document merged over it; errors say 'plan.<key>' as written in the plan file."""
    sections = plan_sections(raw, source)
    try:
        return merge(cfg, sections, source)
    except MissionConfigError as exc:
        text = str(exc).replace("start.lon", "plan.start").replace("start.lat", "plan.start")
        text = text.replace("start.bearing_deg", "plan.bearing_deg").replace("control.delta_ref", "plan.delta_ref")
        raise PlanError(text) from None


def load_plan(path: str | Path, cfg: MissionConfig | None = None) -> MissionConfig:
    """The config (default: the defaults) with the plan file at path merged over it."""
    path = Path(path)
    if path.suffix == ".json":
        if not path.exists():
            raise PlanError(f"{path}: no such mission plan")
        try:
            raw = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise PlanError(f"{path}: not valid JSON: {exc}") from None
    else:
        try:
            raw = read_toml(path, "mission plan")
        except MissionConfigError as exc:
            raise PlanError(str(exc)) from None
    if not isinstance(raw, dict):
        raise PlanError(f"{path}: expected a table of sections ([plan], [limits], ...)")
    return apply_plan(raw, cfg or MissionConfig(), str(path))


def plan_document(cfg: MissionConfig) -> dict:
    """The plan file a config corresponds to (for saving a plan drawn in the console)."""
    d = cfg.to_dict()
    plan = dict(
        d["plan"],
        start=[d["start"]["lon"], d["start"]["lat"]],
        bearing_deg=d["start"]["bearing_deg"],
        delta_ref=d["control"]["delta_ref"],
    )
    return {"plan": plan, "limits": {k: v for k, v in d["limits"].items() if v is not None}, "sanity": d["sanity"]}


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
