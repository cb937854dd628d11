"""The mission run by its behaviour tree, with simulated faults: it never crashes and always says why it ended.

Each 1 Hz step: the world and the faults give a chlorophyll reading and maybe a GPS fix; navigation
takes the fix (or dead-reckons from the last one, on heading and speed, when there is none or it
jumps); the loop writes these to the blackboard, ticks the tree (tree.py), and the tree's decision
(branch, course, reason) steers the vehicle.  The log has the mission log's columns plus the active
branch, a reason code per step (the table is in meta.json), the navigation position, fix age and
energy used.  An exception inside a step is caught, logged as the end reason, and ends the mission.
"""

from __future__ import annotations

import math
import time
import traceback
from pathlib import Path

import numpy as np
from matplotlib.path import Path as Polygon
from scipy.ndimage import distance_transform_edt
from threadpoolctl import threadpool_limits

from ..control import FrontTrackingLaw, LowPassGradient, WeightedMovingAverage
from ..estimators import GPGradientEstimator, LSQGradientEstimator
from ..field import Field
from ..missionlog import COLUMNS, MissionLogWriter
from ..vehicle import AUV3DOF, MODELS, KinematicVehicle
from .plan import MissionPlan, validate_against
from .simulation import _BlockLog, bearing_to_math_rad, current_vector
from .tree import NS, build_tree

BRANCHES = {"plan": 0, "track": 1, "abort": 2, "end": 3}
BT_COLUMNS = dict(COLUMNS, **{
    "branch": ("1", "active branch of the behaviour tree (see meta.json branches)"),
    "reason_code": ("1", "failure or event reason of the step (see meta.json reasons; 0: none)"),
    "fix_age": ("s", "age of the last accepted GPS fix"),
    "energy_wh": ("Wh", "energy used"),
})
_BT = {name: i for i, name in enumerate(BT_COLUMNS)}


def land_distance_grid(world: Field) -> np.ndarray:
    """Distance (m) from every grid cell to the nearest land cell (0 on land; large if there is none)."""
    land = world.land_mask if world.land_mask is not None else ~np.isfinite(world.values)
    if not land.any():
        return np.full(land.shape, 1e12)
    dx, dy = world.grid_spacing_m()
    return distance_transform_edt(~land, sampling=(dy, dx))


def _in_any(t: float, intervals: np.ndarray) -> np.ndarray | None:
    for row in intervals:
        if row[0] <= t < row[1]:
            return row
    return None


def current_at(faults: dict, t: float) -> tuple[float, float]:
    """The plan's current fault [speed, compass direction it flows to, tidal period] at time t."""
    c = faults.get("current")
    if c is None:
        return 0.0, 0.0
    return current_vector({"current_m_s": float(c[0]), "current_bearing_deg": float(c[1]) % 360.0,
                           "tidal_period_s": float(c[2])}, t)


def run_bt_mission(cfg: dict, plan: MissionPlan, outdir: str | Path, *, world: Field, kernel=None,
                   progress=None) -> tuple[str, int]:
    """Run the plan with the config's estimator, law, vehicle and sensor; returns (end reason, steps)."""
    import py_trees

    validate_against(plan, world)           # a start or waypoint on land: rejected before anything runs
    py_trees.blackboard.Blackboard.clear()  # the blackboard is process-wide: nothing carries over from a run
    with threadpool_limits(limits=1, user_api="blas"):
        return _run(cfg, plan, Path(outdir), world, kernel, progress)


def _run(cfg, plan, outdir, world, kernel, progress):
    ctl, est_cfg, sen, veh = cfg["control"], cfg["estimator"], cfg["sensor"], cfg["vehicle"]
    rng = np.random.default_rng(cfg["run"]["seed"])
    chl_rng, gps_rng = rng.spawn(2)
    frame = world.frame
    if est_cfg["kind"] == "gp":
        if kernel is None:
            raise ValueError("a GP mission needs a kernel (bloomtrack train, or data.kernel in the config)")
        estimator = GPGradientEstimator(kernel.kernel, sen["noise_std"], window=est_cfg["window"])
    else:
        estimator = LSQGradientEstimator(window=est_cfg["lsq_window"])
    law = FrontTrackingLaw(ctl["alpha_seek"], ctl["alpha_follow"], plan.delta_ref, ctl["follow_side"])
    wma = WeightedMovingAverage(ctl["measurement_weights"]) if ctl["measurement_weights"] else None
    start_xy = np.array(frame.to_xy(*plan.start), dtype=float)
    wps_xy = [np.array(frame.to_xy(lon, lat), dtype=float) for lon, lat in plan.waypoints]
    bearing = bearing_to_math_rad(plan.bearing_deg)
    heading0 = math.atan2(*(wps_xy[0] - start_xy)[::-1]) if wps_xy and np.hypot(*(wps_xy[0] - start_xy)) > 1 else bearing
    dt = 1.0 / sen["rate_hz"]
    speed = veh["speed_m_s"]
    if veh["kind"] == "auv3dof":
        vehicle = AUV3DOF(MODELS[veh["model"]], start_xy, heading0, speed, substep_hz=veh["substep_hz"])
    else:
        vehicle = KinematicVehicle(start_xy, heading0, speed, np.radians(veh["max_turn_rate_deg_s"]) or None)
    root = build_tree(plan=plan, law=law, lowpass=LowPassGradient(ctl["gradient_alpha"]), estimator=estimator,
                      wma=wma, speed_m_s=speed, dt=dt, engage_fraction=ctl["engage_fraction"],
                      waypoints_xy=wps_xy, start_xy=start_xy, bearing_rad=bearing)
    root.setup_with_descendants()
    bb = py_trees_client()
    area = Polygon(plan.area) if len(plan.area) else None
    land_dist = land_distance_grid(world)
    lon_axis, lat_axis = world.lon, world.lat
    faults, lim, san = plan.faults, plan.limits, plan.sanity
    reasons: dict[str, int] = {"": 0}
    meta = {"config": cfg, "plan": _plan_meta(plan), "branches": BRANCHES, "phases": {"seek": 0, "track": 1},
            "frame_origin": [frame.lat0, frame.lon0], "world": world.attrs.get("source_file", ""), "dt_s": dt,
            "tree": __import__("py_trees").display.ascii_tree(root)}
    writer = MissionLogWriter(outdir, meta, flush_every_s=cfg["run"]["flush_every_s"], columns=BT_COLUMNS)
    # BT_COLUMNS extends COLUMNS at the end, so the plain loop's block log fills the truth columns alike
    log = _BlockLog(writer, world, plan.delta_ref, max(1, int(cfg["run"]["flush_every_s"] / dt)), len(BT_COLUMNS))

    nav = start_xy.copy()
    fix_age = 0.0
    energy = 0.0
    stuck_value = None
    n_max = int(lim["max_time_s"] / dt) + 2
    end_reason, steps = "", 0
    t_wall0 = time.perf_counter()
    try:
        for step in range(n_max):
            tic = time.perf_counter()
            t = step * dt
            xy = vehicle.xy
            # chlorophyll with faults
            true = world.value_at(xy[0], xy[1])
            measured = true + sen["noise_std"] * float(chl_rng.standard_normal())
            if "chl_stuck" in faults:
                hit = _in_any(t, faults["chl_stuck"])
                stuck_value = (measured if stuck_value is None else stuck_value) if hit is not None else None
                if stuck_value is not None:
                    measured = stuck_value
            if "chl_spike" in faults and np.any(np.abs(faults["chl_spike"][:, 0] - t) < 0.5 * dt):
                measured = float(faults["chl_spike"][np.argmin(np.abs(faults["chl_spike"][:, 0] - t)), 1])
            if "chl_nan" in faults and _in_any(t, faults["chl_nan"]) is not None:
                measured = math.nan
            # navigation: GPS fix with faults, else dead reckoning
            dr = nav + dt * speed * np.array([math.cos(vehicle.heading), math.sin(vehicle.heading)]) if step else nav
            fix = None
            if not ("gps_dropout" in faults and _in_any(t, faults["gps_dropout"]) is not None):
                fix = xy + (sen["gps_noise_m"] * gps_rng.standard_normal(2) if sen["gps_noise_m"] else 0.0)
                if "gps_jump" in faults:
                    for tj, jx, jy in faults["gps_jump"]:
                        if abs(tj - t) < 0.5 * dt:
                            fix = fix + np.array([jx, jy])
            event = ""
            if fix is not None and (step == 0 or np.hypot(*(fix - dr)) <= san["gps_jump_m"]):
                nav, fix_age = fix, 0.0
            else:
                event = "GPS fix rejected (jump): dead reckoning" if fix is not None else "no GPS fix: dead reckoning"
                nav, fix_age = dr, fix_age + (dt if step else 0.0)
            lon, lat = frame.to_lonlat_scalar(xy[0], xy[1])
            inside = area is None or area.contains_point((lon, lat))
            on_grid = lon_axis[0] <= lon <= lon_axis[-1] and lat_axis[0] <= lat <= lat_axis[-1]
            if on_grid:    # the nearest cell's distance to land
                i = int(round(float(np.interp(lon, lon_axis, np.arange(len(lon_axis))))))
                j = int(round(float(np.interp(lat, lat_axis, np.arange(len(lat_axis))))))
                land_m = float(land_dist[j, i])
            else:
                land_m = math.nan
            bb.t, bb.chl, bb.nav_xy, bb.fix_age_s, bb.energy_wh = t, measured, nav, fix_age, energy
            bb.inside_area, bb.land_distance_m = inside, land_m
            bb.distance_from_start_m = float(np.hypot(*(xy - start_xy)))
            bb.heading = vehicle.heading
            bb.seek = bb.follow = bb.grad_filtered = None
            root.tick_once()
            event = event or bb.sample_issue or ""
            reason = bb.reason if bb.done else event
            code = reasons.setdefault(reason, len(reasons))
            r = log.row()
            r[_BT["time"]] = t
            r[_BT["x"]], r[_BT["y"]] = xy
            r[_BT["heading"]] = vehicle.heading
            r[_BT["speed"]] = getattr(vehicle, "speed", speed) if veh["kind"] == "auv3dof" else speed
            r[_BT["chl_measured"]], r[_BT["chl_filtered"]], r[_BT["chl_true"]] = measured, bb.filtered, true
            if bb.grad_filtered is not None:
                r[_BT["grad_est_x"]], r[_BT["grad_est_y"]] = bb.grad_filtered
                r[_BT["seek_x"]], r[_BT["seek_y"]] = bb.seek
                r[_BT["follow_x"]], r[_BT["follow_y"]] = bb.follow
            r[_BT["phase"]] = 1 if bb.branch == "track" else 0
            r[_BT["branch"]] = BRANCHES[bb.branch]
            r[_BT["reason_code"]] = code
            r[_BT["nav_x"]], r[_BT["nav_y"]] = nav
            r[_BT["fix_age"]], r[_BT["energy_wh"]] = fix_age, energy
            r[_BT["compute_s"]] = time.perf_counter() - tic
            steps = step + 1
            if bb.done:
                end_reason = bb.reason
                break
            course = bb.course if math.isfinite(bb.course) else vehicle.heading
            vehicle.step(dt, course, current_at(faults, t))
            energy += (lim["hotel_w"] + lim["drag_w_per_m3s3"] * speed ** 3) * dt / 3600.0
            if progress is not None and step % 600 == 0:
                progress(t, lim["max_time_s"])
        else:
            end_reason = "step budget exhausted"   # pragma: no cover - Safety ends at max_time_s first
    except Exception as exc:
        end_reason = f"error: {type(exc).__name__}: {exc}"
        meta_tb = traceback.format_exc(limit=6)
    else:
        meta_tb = ""
    log.flush()
    writer.finish(end_reason, {"wall_time_s": time.perf_counter() - t_wall0, "steps": steps},
                  extra_meta={"reasons": {v: k for k, v in reasons.items()}, "traceback": meta_tb})
    return end_reason, steps


def py_trees_client():
    import py_trees

    bb = py_trees.blackboard.Client(name="mission loop", namespace=NS)
    from py_trees.common import Access

    for k in ("t", "chl", "nav_xy", "fix_age_s", "energy_wh", "inside_area", "land_distance_m",
              "distance_from_start_m", "heading", "seek", "follow", "grad_filtered"):
        bb.register_key(key=k, access=Access.WRITE)
    for k in ("done", "reason", "branch", "course", "filtered", "sample_issue"):
        bb.register_key(key=k, access=Access.READ)
    return bb


def _plan_meta(plan: MissionPlan) -> dict:
    return {"waypoints": plan.waypoints.tolist(), "start": list(plan.start), "bearing_deg": plan.bearing_deg,
            "area": plan.area.tolist(), "delta_ref": plan.delta_ref, "end_action": plan.end_action,
            "limits": plan.limits, "sanity": plan.sanity,
            "faults": {k: np.asarray(v).tolist() for k, v in plan.faults.items()}}
