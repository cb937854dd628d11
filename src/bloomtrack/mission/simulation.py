"""The simulated mission: sensor -> estimator -> law -> vehicle, one step per sample, logged as it goes.

Phases: the mission starts in `seek` on the initial bearing and switches to `track` once the
filtered measurement reaches engage_fraction * delta_ref and the estimator's window is full (as the
reference code does).  It ends at the first stop condition: duration, a latitude/longitude bound,
or leaving the data (the sensor reads NaN: off the grid, land or cloud).
Truth columns that the step does not need (true gradient, distance to the front, lon/lat) are
computed in vectorised blocks at each log flush, off the per-step path.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
from threadpoolctl import threadpool_limits

from ..control import FrontTrackingLaw, LowPassGradient, WeightedMovingAverage, at_norm
from ..data.loader import open_chlorophyll
from ..estimators import GPGradientEstimator, LSQGradientEstimator
from ..field import Field
from ..gp.training import KernelFit, train_kernel, training_days
from ..missionlog import COLUMNS, MissionLogWriter
from ..sensors import GPS, ChlorophyllSensor
from ..vehicle import AUV3DOF, MODELS, KinematicVehicle

PHASES = {"seek": 0, "track": 1}
_COL = {name: i for i, name in enumerate(COLUMNS)}


@dataclass
class MissionResult:
    logdir: Path
    steps: int
    end_reason: str
    wall_time_s: float
    kernel: KernelFit | None = None
    extra: dict = field(default_factory=dict)


def bearing_to_math_rad(bearing_deg: float) -> float:
    """Compass bearing (0 = north, clockwise) -> math angle (0 = east, counter-clockwise), radians."""
    return float(np.radians(90.0 - bearing_deg))


def resolve(path_text: str, data_dir: Path | None) -> Path:
    p = Path(path_text)
    if not p.is_absolute() and data_dir is not None:
        p = data_dir / p
    return p


def load_world(cfg: dict, data_dir: Path | None):
    """The world: the mission day's Field, or with [trial] enabled the scaled map placed at the start."""
    da = open_chlorophyll(resolve(cfg["data"]["world"], data_dir))
    field = Field.from_dataarray(da, day=cfg["data"]["day"])
    tr = cfg.get("trial", {})
    if not tr.get("enabled"):
        return field
    from ..trial import ScaledMapWorld
    from .config import MissionConfigError

    origin = (tr["origin_lon"], tr["origin_lat"])
    if not np.all(np.isfinite(origin)):
        origin = (float(field.lon[0]), float(field.lat[0]))
    anchor = (tr["anchor_lon"], tr["anchor_lat"])
    if not np.all(np.isfinite(anchor)):
        raise MissionConfigError(f"trial.anchor_lat/anchor_lon = {anchor[1]}, {anchor[0]}: needed when trial.enabled")
    return ScaledMapWorld(field, tr["scale"], origin, anchor, (cfg["start"]["lon"], cfg["start"]["lat"]))


def trial_kernel(fit: KernelFit, world) -> KernelFit:
    """A map-scale kernel shrunk to the trial: length scales times metres at sea per map metre."""
    from dataclasses import replace

    rx, ry = world.metres_ratio()
    return replace(fit, lengthscales_m=(fit.lengthscales_m[0] * rx, fit.lengthscales_m[1] * ry))


def current_vector(env: dict, t: float) -> tuple[float, float]:
    """(east, north) m/s of a steady current, or a tidal one reversing every half period."""
    speed = env.get("current_m_s", 0.0)
    if speed == 0.0:
        return 0.0, 0.0
    if env.get("tidal_period_s", 0.0) > 0:
        speed *= float(np.cos(2 * np.pi * t / env["tidal_period_s"]))
    a = bearing_to_math_rad(env["current_bearing_deg"])
    return speed * float(np.cos(a)), speed * float(np.sin(a))


def prepare_kernel(cfg: dict, data_dir: Path | None, world: Field,
                   progress: Callable | None = None) -> KernelFit:
    """The kernel: from cfg.data.kernel if given, else trained on the days before the mission day."""
    d = cfg["data"]
    if d["kernel"]:
        return KernelFit.load(resolve(d["kernel"], data_dir))
    train_da = open_chlorophyll(resolve(d["training"] or d["world"], data_dir))
    days, frame, _ = training_days(train_da, d["day"], days_before=d["days_before"],
                                   n_points=d["training_points"], frame=getattr(world, "map", world).frame,
                                   seed=cfg["run"]["seed"])
    return train_kernel(days, cfg["sensor"]["noise_std"], n_starts=d["training_starts"], seed=cfg["run"]["seed"],
                        workers=min(2, d["training_starts"]), frame=frame, progress=progress)


def _bound_reached(bounds: list, lon: float, lat: float) -> str | None:
    """The name of the first stop bound (name, value, is_lat, is_max) that (lon, lat) reaches, or None."""
    for name, value, is_lat, is_max in bounds:
        v = lat if is_lat else lon
        if (v >= value) if is_max else (v <= value):
            return name
    return None


def _truth_block(world: Field, rows: np.ndarray, delta_ref: float) -> None:
    """Fill the truth columns of a block of rows in place (vectorised)."""
    xy = rows[:, [_COL["x"], _COL["y"]]]
    lon, lat = world.frame.to_lonlat(xy[:, 0], xy[:, 1])
    rows[:, _COL["lon"]] = lon
    rows[:, _COL["lat"]] = lat
    g = world.gradient(xy)
    rows[:, _COL["grad_true_x"]] = g[:, 0]
    rows[:, _COL["grad_true_y"]] = g[:, 1]
    rows[:, _COL["front_dist"]] = world.distance_to_front(xy, delta_ref)


class _BlockLog:
    """Collects rows in a preallocated block; at each flush fills truth columns and writes them."""

    def __init__(self, writer: MissionLogWriter, world: Field, delta_ref: float, block_rows: int,
                 n_columns: int = len(COLUMNS)) -> None:
        self.writer, self.world, self.delta_ref = writer, world, delta_ref
        self.block = np.full((block_rows, n_columns), np.nan)
        self.n = 0

    def row(self) -> np.ndarray:
        if self.n == len(self.block):
            self.flush()
        r = self.block[self.n]
        self.n += 1
        return r

    def flush(self) -> None:
        if self.n:
            rows = self.block[: self.n]
            _truth_block(self.world, rows, self.delta_ref)
            self.writer.append_rows(rows.copy())
            self.writer.flush()
            self.block[:] = np.nan
            self.n = 0


def run_mission(cfg: dict, outdir: str | Path, **kwargs) -> MissionResult:
    """Run one mission from a validated config; the log goes to outdir (see bloomtrack.missionlog).

    The loop's linear algebra is on 200 x 200 matrices, where threaded BLAS gains nothing and, on a
    busy machine, stalls for tens of milliseconds waiting for a core: it runs with one BLAS thread.
    """
    with threadpool_limits(limits=1, user_api="blas"):
        return _run_mission(cfg, outdir, **kwargs)


def _run_mission(cfg: dict, outdir: str | Path, *, data_dir: Path | None = None, world: Field | None = None,
                kernel: KernelFit | None = None, progress: Callable[[float, float], None] | None = None,
                meta_extra: dict | None = None, estimator=None) -> MissionResult:
    outdir = Path(outdir)
    rng = np.random.default_rng(cfg["run"]["seed"])
    world = world or load_world(cfg, data_dir)
    ctl, est_cfg, sen, veh, stop = cfg["control"], cfg["estimator"], cfg["sensor"], cfg["vehicle"], cfg["stop"]
    env = cfg.get("environment", {})
    if estimator is not None:
        pass   # injected (benchmarks compare estimators through the same loop)
    elif est_cfg["kind"] == "gp":
        kernel = kernel or prepare_kernel(cfg, data_dir, world)
        if cfg.get("trial", {}).get("enabled"):
            kernel = trial_kernel(kernel, world)
        estimator = GPGradientEstimator(kernel.kernel, sen["noise_std"], window=est_cfg["window"])
    else:
        estimator = LSQGradientEstimator(window=est_cfg["lsq_window"])
    law = FrontTrackingLaw(ctl["alpha_seek"], ctl["alpha_follow"], ctl["delta_ref"], ctl["follow_side"])
    wma = WeightedMovingAverage(ctl["measurement_weights"]) if ctl["measurement_weights"] else None
    lowpass = LowPassGradient(ctl["gradient_alpha"])
    chl_rng, gps_rng = rng.spawn(2)
    sensor = ChlorophyllSensor(world, sen["noise_std"], chl_rng)
    gps = GPS(sen["gps_noise_m"], gps_rng)
    start_x, start_y = world.frame.to_xy(cfg["start"]["lon"], cfg["start"]["lat"])
    heading0 = bearing_to_math_rad(cfg["start"]["bearing_deg"])
    turn = np.radians(veh["max_turn_rate_deg_s"]) or None
    if veh["kind"] == "auv3dof":
        params = MODELS[veh["model"]]
        if veh.get("carrot_m"):
            from dataclasses import replace as _replace

            params = _replace(params, carrot_m=veh["carrot_m"])
        vehicle = AUV3DOF(params, (float(start_x), float(start_y)), heading0, veh["speed_m_s"],
                          substep_hz=veh["substep_hz"])
    else:
        vehicle = KinematicVehicle((float(start_x), float(start_y)), heading0, veh["speed_m_s"], turn)
    dt = 1.0 / sen["rate_hz"]
    n_steps = int(np.floor(stop["duration_s"] / dt))
    engage_level = ctl["engage_fraction"] * ctl["delta_ref"]
    # (name, value, True for a lat bound, True for a max bound)
    bounds = [(k, stop[k], k.endswith("lat"), k.startswith("max"))
              for k in ("max_lat", "min_lat", "max_lon", "min_lon") if np.isfinite(stop[k])]
    steady_current = current_vector(env, 0.0) if not env.get("tidal_period_s", 0.0) > 0 else None

    meta = {
        "config": cfg, "phases": PHASES, "frame_origin": [world.frame.lat0, world.frame.lon0],
        "world": world.attrs.get("source_file", ""), "dt_s": dt,
        "kernel": None if kernel is None else {"variance": kernel.variance, "lengthscales_m": kernel.lengthscales_m},
        **(meta_extra or {}),
    }
    writer = MissionLogWriter(outdir, meta, flush_every_s=cfg["run"]["flush_every_s"], fsync=cfg["run"]["fsync"])
    block = _BlockLog(writer, world, ctl["delta_ref"], max(1, int(cfg["run"]["flush_every_s"] / dt)))
    to_lonlat = world.frame.to_lonlat_scalar
    track = PHASES["track"]
    phase = PHASES["seek"]
    course = heading0
    end_reason = "duration reached"
    c = _COL
    t_wall0 = time.perf_counter()
    step = 0
    try:
        for step in range(n_steps):
            tic = time.perf_counter()
            t = step * dt
            xy = vehicle.xy
            measured, true = sensor.measure(xy)
            if not math.isfinite(true):
                end_reason = "left the data (off the grid, land or cloud)"
                if stop["on_leaving_data"]:
                    break
            filtered = wma.update(measured) if wma is not None else measured
            fix = gps.fix(xy)
            grad = estimator.update(fix, measured) if math.isfinite(measured) else None
            if phase != track and grad is not None and filtered >= engage_level:
                phase = track
            r = block.row()
            if phase == track and grad is not None:
                gx, gy = float(grad[0]), float(grad[1])
                ux, uy = lowpass.update_xy(gx, gy)
                dx, dy, r[c["seek_x"]], r[c["seek_y"]], r[c["follow_x"]], r[c["follow_y"]] = \
                    law.command_xy(filtered, ux, uy)
                course = math.atan2(dy, dx)
                r[c["grad_est_x"]], r[c["grad_est_y"]] = at_norm(ux, uy, math.hypot(gx, gy))
            r[c["time"]] = t
            r[c["x"]], r[c["y"]] = xy
            r[c["nav_x"]], r[c["nav_y"]] = fix
            r[c["heading"]] = vehicle.heading
            r[c["speed"]] = vehicle.speed
            r[c["chl_measured"]] = measured
            r[c["chl_filtered"]] = filtered
            r[c["chl_true"]] = true
            r[c["phase"]] = phase
            vehicle.step(dt, course, steady_current or current_vector(env, t))
            if bounds:
                hit = _bound_reached(bounds, *to_lonlat(*vehicle.xy))
                if hit:
                    end_reason = f"reached stop.{hit} = {stop[hit]}"
                    r[c["compute_s"]] = time.perf_counter() - tic
                    step += 1
                    break
            r[c["compute_s"]] = time.perf_counter() - tic
            if progress is not None and step % 600 == 0:
                progress(t, stop["duration_s"])
        else:
            step = n_steps
        block.flush()
        wall = time.perf_counter() - t_wall0
        writer.finish(end_reason, {"wall_time_s": wall, "steps": step})
    except BaseException:
        block.flush()          # keep every record computed before the failure
        writer.close()
        raise
    return MissionResult(logdir=outdir, steps=step, end_reason=end_reason, wall_time_s=wall, kernel=kernel)
