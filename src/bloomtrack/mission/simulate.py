"""The simulation driver: world + sensors + faults + vehicle model around the tracker core, logged as it goes.

Each step at the sample rate: the GPS gives a noisy fix or none (dropouts, jumps), the world gives the
true chlorophyll at the vehicle (in a field trial, trial.sensor_position = "navigation": where the
vehicle's navigation puts it, as SAM's look-up-table sensor read its map at sea), the sensor adds noise
and the configured faults (NaN, spikes, a stuck reading); the core decides (core.py); the vehicle model
flies the decision with the current. The simulation ends when the core ends the mission, or
(run.stop_on_leaving_data) when the vehicle is on land or off the grid: there is no truth to simulate.
Under a cloud of the image the world has no value either; there the sensor reads NaN (the tracker skips
it) and the vehicle goes on. Truth columns the step does not need (lon/lat, true gradient, distance to
the front) are computed in vectorised blocks at each flush, off the per-step path.
"""

from __future__ import annotations

import math
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from ..logschema import COL, DECISION_COLUMNS, REASON
from ..missionlog import MissionLogWriter, StepLog
from ..sensors import GPS, ChlorophyllSensor
from ..vehicle import AUV3DOF, MODELS, KinematicVehicle
from .config import EnvironmentConfig, MissionConfig
from .core import Decision, TrackerCore, bearing_to_math_rad, one_blas_thread
from .messages import Attitude, Fix, Sample

assert Decision._fields[1:24] == DECISION_COLUMNS  # a log row is driver values + d[1:24] + compute
NAN = math.nan


@dataclass
class MissionResult:
    logdir: Path
    steps: int
    end_reason: str
    wall_time_s: float
    inputs: list | None = None  # the messages fed to the core (record_inputs=True)
    decisions: list | None = None
    extra: dict = field(default_factory=dict)


def current_vector(env: EnvironmentConfig, t: float) -> tuple[float, float]:
    """(east, north) m/s of a steady current, or a tidal one reversing every half period."""
    speed = env.current_m_s
    if speed == 0.0:
        return 0.0, 0.0
    if env.tidal_period_s is not None:
        speed *= math.cos(2 * math.pi * t / env.tidal_period_s)
    a = bearing_to_math_rad(env.current_bearing_deg)
    return speed * math.cos(a), speed * math.sin(a)


def build_vehicle(cfg: MissionConfig, start_xy: tuple[float, float], heading0: float):
    veh = cfg.vehicle
    if veh.kind == "auv3dof":
        from dataclasses import replace

        params = MODELS[veh.model]
        if veh.carrot_m is not None:
            params = replace(params, carrot_m=veh.carrot_m)
        return AUV3DOF(params, start_xy, heading0, veh.speed_m_s, substep_hz=veh.substep_hz)
    turn = math.radians(veh.max_turn_rate_deg_s) if veh.max_turn_rate_deg_s is not None else None
    return KinematicVehicle(start_xy, heading0, veh.speed_m_s, turn)


def mission_meta(cfg: MissionConfig, world, kernel, core: TrackerCore, extra: dict | None = None) -> dict:
    """Every setting in force, for the log: the config, the kernel, the frame, the tree."""
    from .tree import ascii_tree

    return {
        "config": cfg.to_dict(),
        "frame_origin": [world.frame.lat0, world.frame.lon0],
        "world": world.attrs.get("source_file", ""),
        "dt_s": cfg.dt_s,
        "kernel": None
        if kernel is None
        else {"variance": kernel.variance, "lengthscales_m": list(kernel.lengthscales_m)},
        "estimator": type(core.estimator).__name__,
        "tree": ascii_tree(core.tree),
        "chart": core.chart is not None,
        # the prior front's point the seek heads for (prior knowledge, like the chart; replay needs it)
        "seek_target_xy": list(core.route.seek_target) if core.route.seek_target is not None else None,
        **(extra or {}),
    }


def senses_at_navigation(cfg: MissionConfig) -> bool:
    """A field trial whose virtual sensor reads the map at the vehicle's navigation position (trial.sensor_position)."""
    return cfg.trial.enabled and cfg.trial.sensor_position == "navigation"


def truth_block(world, rows: np.ndarray, at_navigation: bool = False) -> None:
    """Fill the truth columns of a block of rows in place (vectorised): lon/lat of the vehicle, the true gradient
    (the world's derivative, and the paper's truth: field.PaperTruth) and front distance where the sensor read
    (the vehicle; at_navigation: its navigation position)."""
    xy = rows[:, [COL.x, COL.y]]
    lon, lat = world.frame.to_lonlat(xy[:, 0], xy[:, 1])
    rows[:, COL.lon] = lon
    rows[:, COL.lat] = lat
    t = rows[:, COL.time]  # a world that changes in time (moving.py): each row's truth at its own time
    lonlat = None if at_navigation else (lon, lat)  # the points' lon/lat, when they are the vehicle's
    if at_navigation:
        xy = rows[:, [COL.nav_x, COL.nav_y]]
    g = world.gradient_at_times(xy, t, lonlat=lonlat)
    rows[:, COL.grad_true_x] = g[:, 0]
    rows[:, COL.grad_true_y] = g[:, 1]
    p = world.paper_gradient_at_times(xy, t, lonlat=lonlat)
    rows[:, COL.grad_paper_x] = p[:, 0]
    rows[:, COL.grad_paper_y] = p[:, 1]
    levels = rows[:, COL.delta_ref]
    for level in np.unique(levels[np.isfinite(levels)]):
        sel = levels == level
        rows[sel, COL.front_dist] = world.distance_to_front_at_times(xy[sel], t[sel], float(level))


def simulate(
    cfg: MissionConfig,
    world,
    estimator,
    logdir: str | Path,
    *,
    kernel=None,
    progress: Callable[[float, float], None] | None = None,
    record_inputs: bool = False,
    meta_extra: dict | None = None,
    core: TrackerCore | None = None,
    prior=None,
    hooks: StepHooks | None = None,
) -> MissionResult:
    """Run one simulated mission; the log goes to logdir (see missionlog).  progress(t, fraction) every
    600 steps, fraction towards the nearest planned end (core.progress).  hooks: a driver that paces the
    loop, gives the core operator commands and watches each step (the console).  One BLAS thread
    (core.one_blas_thread): threads gain nothing on 200 x 200 matrices and, on a busy machine, stall
    waiting for a core."""
    with one_blas_thread():
        return _simulate(
            cfg, world, estimator, Path(logdir), kernel, progress, record_inputs, meta_extra, core, prior, hooks
        )


class StepHooks(Protocol):
    """What a driver of the simulation loop may do around each step."""

    def before_step(self, t: float, core: TrackerCore) -> None:
        """Before the core steps at mission time t: wait (real-time pacing), core.command(...)."""

    def after_step(self, t: float, row: tuple, decision: Decision) -> None:
        """After: the step's log row (driver columns + decision + compute; truth columns not yet filled)."""

    # optional: before_log_write() -> None, called just before the log writes its buffered rows to disk; a
    # driver's own record of the same steps (a fleet link's journal) goes to disk there, so a crash leaves
    # both at the same row
    # optional: watch_link(stats) -> None, called by a live driver (ros.bridge.run_bridge) with its link's counters
    # (ros.bridge.LinkStats), which the hooks may show (the console's session, in its status)


def _simulate(cfg, world, estimator, logdir, kernel, progress, record_inputs, meta_extra, core, prior, hooks):
    rng = np.random.default_rng(cfg.run.seed)
    chl_rng, gps_rng = rng.spawn(2)
    core = core or TrackerCore(
        cfg,
        estimator,
        world.chart(),
        world.frame,
        kernel=kernel.kernel if kernel is not None else None,
        prior=prior,
    )
    vehicle = build_vehicle(cfg, core.start_xy, core.heading0)
    dt = cfg.dt_s
    sensor = ChlorophyllSensor(cfg.sensor.noise_std, chl_rng, cfg.faults, dt)
    gps = GPS(cfg.sensor.gps_noise_m, gps_rng, cfg.faults, dt, tau_s=cfg.sensor.gps_noise_tau_s)
    env = cfg.environment
    steady = current_vector(env, 0.0) if env.tidal_period_s is None else None
    n_max = int(cfg.limits.max_time_s / dt) + 2
    writer = MissionLogWriter(logdir, mission_meta(cfg, world, kernel, core, meta_extra), fsync=cfg.run.fsync)
    at_nav = senses_at_navigation(cfg)  # where the sensor reads: core.navigation_position, or the vehicle
    before_write = getattr(hooks, "before_log_write", None)

    def fill(rows: np.ndarray) -> None:
        truth_block(world, rows, at_nav)
        if before_write is not None:
            before_write()

    log = StepLog(writer, int(cfg.run.flush_every_s / dt), fill=fill)
    inputs: list | None = [] if record_inputs else None
    decisions: list | None = [] if record_inputs else None
    value_at, read, gps_fix = world.value_at, sensor.read, gps.fix
    set_time = world.set_time if world.changes_in_time else None  # a world that changes in time (moving.py)
    end_reason, steps = "", 0
    log_s = 0.0  # wall time spent logging (rows, truth columns, journal, NetCDF)
    t_wall0 = time.perf_counter()
    traceback_text = ""

    try:
        for step in range(n_max):
            t = step * dt
            x, y = vehicle.position
            if set_time is not None:
                set_time(t)
            fix = gps_fix(t, x, y)
            heading, speed = vehicle.heading, vehicle.speed
            sx, sy = core.navigation_position(t, fix, heading, speed) if at_nav else (x, y)
            true = value_at(sx, sy)
            if true != true:  # NaN: no truth here; under a cloud the sensor reads nothing, on land the mission ends
                if cfg.run.stop_on_leaving_data and not world.is_water(np.array([sx, sy])):
                    end_reason = "left the data (land or off the grid)"
                    writer.event(t, REASON.left_the_data, end_reason)
                    break
            measured = read(t, true)
            if hooks is not None:
                hooks.before_step(t, core)
            tic = time.perf_counter()
            d = core.step(t, measured, fix, heading, speed)
            compute = time.perf_counter() - tic
            if inputs is not None:
                if fix is not None:
                    inputs.append(Fix(t, fix[0], fix[1]))
                inputs += [Attitude(t, heading, speed), Sample(t, measured)]
                decisions.append(d)
            tl = time.perf_counter()
            fx, fy = fix if fix is not None else (NAN, NAN)
            # logschema.DRIVER_COLUMNS: time x y lon lat heading speed chl_true grad_true_x grad_true_y
            # grad_paper_x grad_paper_y front_dist chl_measured fix_x fix_y (truth_block fills lon, lat, the true
            # gradients and the front distance)
            row = (t, x, y, NAN, NAN, heading, speed, true, NAN, NAN, NAN, NAN, NAN, measured, fx, fy)
            row = row + d[1:24] + (compute,)
            log.add(row)
            for code, text in d.events:
                writer.event(t, code, text)
            if hooks is not None:
                hooks.after_step(t, row, d)
            log_s += time.perf_counter() - tl
            steps = step + 1
            if d.done:
                end_reason = d.detail
                break
            vehicle.step(dt, d.course, steady or current_vector(env, t), d.speed_cmd)
            if progress is not None and step % 600 == 0:
                progress(t, core.progress(t))
        else:
            end_reason = "step budget exhausted"  # pragma: no cover - the core ends at max_time_s first
    except KeyboardInterrupt:  # Ctrl-C: the mission ends here, its log complete up to the last step flown
        end_reason = f"interrupted (Ctrl-C) after {steps * dt:g} s of mission time"
        writer.event(steps * dt, REASON.interrupted, end_reason)
    except Exception as exc:
        end_reason = f"error: {type(exc).__name__}: {exc}"
        traceback_text = traceback.format_exc(limit=8)
        writer.event(steps * dt, REASON.error, end_reason)
        log.flush()
        writer.finish(
            end_reason,
            {"wall_time_s": time.perf_counter() - t_wall0, "steps": steps},
            extra_meta={"traceback": traceback_text, "tree_ticks": core.ticks},
        )
        core.close()
        raise
    tl = time.perf_counter()
    log.flush()
    wall = time.perf_counter() - t_wall0
    writer.finish(end_reason, {"wall_time_s": wall, "steps": steps}, extra_meta={"tree_ticks": core.ticks})
    log_s += time.perf_counter() - tl
    wall = time.perf_counter() - t_wall0
    core.close()
    if progress is not None:
        progress(steps * dt, 1.0)
    return MissionResult(
        logdir=logdir,
        steps=steps,
        end_reason=end_reason,
        wall_time_s=wall,
        inputs=inputs,
        decisions=decisions,
        extra={"log_s": log_s},
    )
