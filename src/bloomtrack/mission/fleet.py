"""Several vehicles in one mission: each vehicle is the one simulation loop (simulate) with its own
tracker core, sensors, vehicle and log, run in its own thread; a `FleetHub` keeps them in lock step
(through the loop's StepHooks) and carries their messages over a simulated acoustic/radio link:
every `fleet.link_period_s` a vehicle broadcasts the samples it took since its last batch (where its
navigation put each one, and the value); a receiver in range (`fleet.link_range_m`, true distance at
sending) gets the batch at the next period boundary plus `fleet.link_delay_s`, unless it is lost
(`fleet.link_loss`, per batch).  The loops wait for each other only at the period boundaries.
A receiver's GP takes the samples (`fleet.share_samples`), and its core keeps the sender's last
position for spacing along the front and minimum separation (core._fleet_adjust).

Outputs: `out/vehicle_<k>/log` (the one log schema, per vehicle) and `metrics.json`, `out/fleet.json` (per-vehicle
metrics and the fleet's: front length covered, its share, minimum separation), `out/fleet.png`.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..logschema import COL
from .config import MissionConfig
from .plan import with_route

COVER_M = 500.0  # a front point within this of some vehicle's track is covered


class FleetHub:
    """Lock step and the link between the fleet's simulation loops (one thread each)."""

    def __init__(self, cfg: MissionConfig, n: int, start_xy: list[tuple[float, float]] | None = None) -> None:
        self.cfg, self.n, self.fl = cfg, n, cfg.fleet
        self.dt = cfg.dt_s
        self.period = max(1, int(round(self.fl.link_period_s / self.dt)))  # steps per batch
        self.outbox = [[] for _ in range(n)]  # the samples of the batch being filled
        self.cond = threading.Condition()
        self.done_steps = [0] * n
        self.active = [True] * n
        self.inbox = [[] for _ in range(n)]  # (deliver at, sender, boundary step, batch)
        self.known = [dict() for _ in range(n)]  # receiver -> {sender: (t, x, y, vx, vy) of its last batch}
        # each vehicle's true position at each batch boundary (the link's range is decided on them)
        start = list(start_xy) if start_xy is not None else [(math.nan, math.nan)] * n
        self.boundary_xy: list[dict[int, tuple[float, float]]] = [{0: xy} for xy in start]
        self.sent = self.delivered = self.lost = self.out_of_range = 0

    def hooks(self, k: int) -> _VehicleHooks:
        return _VehicleHooks(self, k)

    def finish(self, k: int) -> None:
        with self.cond:
            self.active[k] = False
            self.cond.notify_all()

    def _wait(self, k: int, step: int) -> None:
        """At a batch boundary: until every other active vehicle has sent the batch before it."""
        with self.cond:
            self.cond.wait_for(
                lambda: all(not self.active[j] or self.done_steps[j] >= step for j in range(self.n) if j != k)
            )

    def _routed(self, sender: int, receiver: int, step: int) -> bool:
        """Whether the batch `sender` sent at boundary `step` reaches `receiver`: in range (their true
        positions at that boundary) and not lost (a draw of its own per sender, receiver and boundary, so
        the outcome does not hang on the order in which the vehicles' threads run).  Counted once."""
        a = self.boundary_xy[sender].get(step)
        b = self.boundary_xy[receiver].get(step, self.boundary_xy[receiver].get(0))
        self.sent += 1
        if a is not None and b is not None and math.hypot(a[0] - b[0], a[1] - b[1]) > self.fl.link_range_m:
            self.out_of_range += 1
            return False
        if self.fl.link_loss > 0:
            draw = np.random.default_rng([self.cfg.run.seed, 7919, sender, receiver, step]).random()
            if draw < self.fl.link_loss:
                self.lost += 1
                return False
        return True

    def _deliver(self, k: int, t: float, core) -> None:
        with self.cond:
            box = self.inbox[k]
            due = sorted((m for m in box if m[0] <= t + 1e-9), key=lambda m: (m[0], m[1]))
            if due:
                self.inbox[k] = [m for m in box if m[0] > t + 1e-9]
                due = [m for m in due if self._routed(m[1], k, m[2])]
                self.delivered += len(due)
        here = (core.nav.x, core.nav.y)
        r = self.fl.share_radius_m
        for _, sender, _, batch in due:
            for ts, x, y, value in batch:
                if self.fl.share_samples and math.isfinite(value) and math.hypot(x - here[0], y - here[1]) <= r:
                    core.receive_sample(ts, x, y, value)
            if batch:
                self.known[k][sender] = last_fix_and_velocity(batch)
        known = [self.known[k][j] for j in sorted(self.known[k])]
        core.set_neighbours([predicted_xy(kn, t) for kn in known], [kn[1:3] for kn in known])

    def _record(self, k: int, t: float, row: tuple) -> None:
        """After a step: the sample into this vehicle's batch; at the batch's end, send it."""
        self.outbox[k].append((t, row[COL.nav_x], row[COL.nav_y], row[COL.chl_measured]))
        step = int(round(t / self.dt)) + 1
        if step % self.period == 0:
            self._send(k, t, (row[COL.x], row[COL.y]), step)

    def _send(self, k: int, t: float, xy: tuple[float, float], step: int) -> None:
        """The batch to every other vehicle's inbox; whether it arrives is decided on delivery (_routed)."""
        batch, self.outbox[k] = self.outbox[k], []
        deliver_at = t + self.dt + self.fl.link_delay_s  # the next step after the boundary, plus the delay
        keep = step - self.period * (2 + int(self.fl.link_delay_s / (self.period * self.dt)))
        with self.cond:
            here = self.boundary_xy[k]
            here[step] = xy
            for old in [s_ for s_ in here if 0 < s_ < keep]:  # boundaries no message can still be due from
                del here[old]
            for j in range(self.n):
                if j != k and self.active[j]:
                    self.inbox[j].append((deliver_at, k, step, batch))
            self.done_steps[k] = step
            self.cond.notify_all()


PREDICT_MAX_S = 300.0  # a neighbour's position is carried forward at most this long after its last fix


def last_fix_and_velocity(batch: list) -> tuple[float, float, float, float, float]:
    """(t, x, y, vx, vy): a batch's last position and the velocity over the batch (0 from one sample)."""
    t0, x0, y0, _ = batch[0]
    t1, x1, y1, _ = batch[-1]
    dt = t1 - t0
    return (t1, x1, y1, (x1 - x0) / dt, (y1 - y0) / dt) if dt > 0 else (t1, x1, y1, 0.0, 0.0)


def predicted_xy(known: tuple[float, float, float, float, float], t: float) -> tuple[float, float]:
    """A neighbour's position at t, carried forward from its last fix at its velocity then (dead reckoning
    over the link's delay, up to PREDICT_MAX_S): what spacing and minimum separation act on."""
    t1, x, y, vx, vy = known
    age = min(max(t - t1, 0.0), PREDICT_MAX_S)
    return x + vx * age, y + vy * age


@dataclass
class _VehicleHooks:
    hub: FleetHub
    k: int

    def before_step(self, t: float, core) -> None:
        step = int(round(t / self.hub.dt))
        if step % self.hub.period == 0:
            self.hub._wait(self.k, step)
        self.hub._deliver(self.k, t, core)

    def after_step(self, t: float, row: tuple, decision) -> None:
        self.hub._record(self.k, t, row)


@dataclass
class _Chain:
    """Several StepHooks in order."""

    hooks: tuple

    def before_step(self, t: float, core) -> None:
        for h in self.hooks:
            h.before_step(t, core)

    def after_step(self, t: float, row: tuple, decision) -> None:
        for h in self.hooks:
            h.after_step(t, row, decision)


def fleet_starts(cfg: MissionConfig, frame) -> list[tuple[float, float]]:
    """Each vehicle's start (lon, lat): fleet.starts, else the config's start and the others
    fleet.start_spacing_m apart on the left of the start bearing."""
    fl = cfg.fleet
    if fl.starts:
        if len(fl.starts) != fl.vehicles:
            from .config import MissionConfigError

            raise MissionConfigError(f"fleet.starts has {len(fl.starts)} points; fleet.vehicles = {fl.vehicles}")
        return [tuple(map(float, s)) for s in fl.starts]
    x0, y0 = frame.to_xy_scalar(cfg.start.lon, cfg.start.lat)
    a = math.radians(90.0 - cfg.start.bearing_deg) + math.pi / 2  # left of the bearing
    out = [(cfg.start.lon, cfg.start.lat)]
    for k in range(1, fl.vehicles):
        d = k * fl.start_spacing_m
        out.append(frame.to_lonlat_scalar(x0 + d * math.cos(a), y0 + d * math.sin(a)))
    return out


def vehicle_config(cfg: MissionConfig, k: int, start: tuple[float, float]) -> MissionConfig:
    """Vehicle k's config: its start, its delta_ref (a formation's offset), its own random streams
    (vehicle 0 keeps the mission's seed)."""
    c = with_route(cfg, start=start)
    offsets = cfg.fleet.delta_ref_offsets
    if offsets:
        if len(offsets) != cfg.fleet.vehicles:
            from .config import MissionConfigError

            raise MissionConfigError(
                f"fleet.delta_ref_offsets has {len(offsets)} values; fleet.vehicles = {cfg.fleet.vehicles}"
            )
        level = cfg.control.delta_ref + offsets[k]
        if level <= 0:
            from .config import MissionConfigError

            raise MissionConfigError(f"fleet.delta_ref_offsets[{k}] = {offsets[k]}: delta_ref would be {level:g}")
        c = replace(c, control=replace(c.control, delta_ref=level))
    return replace(c, run=replace(c.run, seed=cfg.run.seed + 1000 * k))


@dataclass
class FleetResult:
    out: Path
    logdirs: list[Path]
    end_reasons: list[str]
    metrics: dict
    wall_time_s: float


def run_fleet(
    cfg: MissionConfig, out, *, data_dir=None, kernel=None, world=None, report: bool = True, vehicle_hooks=None
) -> FleetResult:
    """The fleet mission end to end: world, kernel (trained once), one simulation loop per vehicle in lock
    step, then (report) the fleet's metrics and figure.  vehicle_hooks(k): more StepHooks for vehicle k
    (the console's), run after the fleet's own."""
    import time

    from ..outputs import check_output_dir
    from .pipeline import build_estimator, load_world, mission_kernel, prepare_kernel, prior_knowledge
    from .plan import PlanError, validate_route
    from .simulate import simulate

    t0 = time.perf_counter()
    out = check_output_dir(out)
    world = world if world is not None else load_world(cfg, data_dir)
    starts = fleet_starts(cfg, world.frame)
    cfgs = [vehicle_config(cfg, k, s) for k, s in enumerate(starts)]
    for k, c in enumerate(cfgs):
        try:
            validate_route(c, world.chart(), f"fleet vehicle {k}")
        except PlanError as exc:
            raise PlanError(f"fleet vehicle {k} (fleet.starts[{k}]): {exc}") from None
    prior = prior_knowledge(cfg, data_dir, world)
    needs_kernel = cfg.estimator.kind == "gp" or cfg.control.gradient_filter == "kalman"
    if kernel is None and needs_kernel:
        kernel = prepare_kernel(cfg, data_dir, world)
        kernel.save(out / "kernel.json")
    hub = FleetHub(cfg, len(cfgs), [world.frame.to_xy_scalar(*s) for s in starts])
    results: list = [None] * len(cfgs)

    def fly(k: int) -> None:
        w = world
        if hasattr(world, "set_time"):  # a moving world keeps a time: one view of it per vehicle
            w = world.copy()
        try:
            results[k] = simulate(
                cfgs[k],
                w,
                build_estimator(cfgs[k], kernel, w),
                out / f"vehicle_{k}" / "log",
                kernel=mission_kernel(cfgs[k], kernel, w) if kernel is not None else None,
                prior=prior,
                hooks=hub.hooks(k) if vehicle_hooks is None else _Chain((hub.hooks(k), vehicle_hooks(k))),
                meta_extra={"fleet_vehicle": k, "fleet_size": len(cfgs)},
            )
        except Exception as exc:  # the others go on; the log says why this one stopped
            results[k] = exc
        finally:
            hub.finish(k)

    threads = [threading.Thread(target=fly, args=(k,), name=f"vehicle-{k}") for k in range(len(cfgs))]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    errors = [r for r in results if isinstance(r, Exception)]
    if errors:
        raise errors[0]
    logdirs = [r.logdir for r in results]
    sim_wall = time.perf_counter() - t0
    if not report:
        return FleetResult(out, logdirs, [r.end_reason for r in results], {}, sim_wall)
    metrics = fleet_metrics(logdirs, world, cfg.control.delta_ref)
    metrics["link"] = {"sent": hub.sent, "delivered": hub.delivered, "lost": hub.lost, "out_of_range": hub.out_of_range}
    from ..missionlog import dumps

    (out / "fleet.json").write_text(dumps(metrics, indent=2))
    for d, m in zip(logdirs, metrics["per_vehicle"]):  # each vehicle's, as a single mission writes them
        (d.parent / "metrics.json").write_text(dumps(m, indent=2))
    figure = plot_fleet(logdirs, world, cfg, out / "fleet.png")
    from .report import write_fleet_report

    write_fleet_report(out, metrics, [r.end_reason for r in results], Path(figure))
    return FleetResult(out, logdirs, [r.end_reason for r in results], metrics, time.perf_counter() - t0)


def front_coverage(xy: np.ndarray, t: np.ndarray, world, level: float) -> tuple[float, float]:
    """(front length within COVER_M of some track point, front length within the tracks' bounding box + 2 km),
    in metres.  The front is the level set of the world's field, densified to 25 m.  In a drifting world
    (one with `lagrangian`: a steady drift, a tide, a current) the track points are taken into the water's
    frame of t = 0 and compared with that front, so a vehicle that stays on a moving front covers it; a
    world whose images change in time (and no drift) gives the front of the tracks' middle time."""
    from scipy.spatial import cKDTree

    from ..field import densified

    xy, t = np.asarray(xy, dtype=float), np.asarray(t, dtype=float)
    if hasattr(world, "lagrangian"):
        xy, front_world = world.lagrangian(xy, t), world.base
    elif hasattr(world, "set_time"):
        front_world = world.copy()
        front_world.set_time(0.5 * (float(t.min()) + float(t.max())))
    else:
        front_world = world
    dense = [densified(line.xy, 25.0) for line in front_world.front(level) if len(line.xy) >= 2]
    if not dense:
        return 0.0, 0.0
    pts = np.vstack([0.5 * (d[1:] + d[:-1]) for d in dense])  # the 25-m pieces' midpoints and lengths
    seg = np.concatenate([np.hypot(*np.diff(d, axis=0).T) for d in dense])
    lo, hi = xy.min(axis=0) - 2000.0, xy.max(axis=0) + 2000.0
    region = np.all((pts >= lo) & (pts <= hi), axis=1)
    covered = cKDTree(xy).query(pts[region], distance_upper_bound=COVER_M)[0] <= COVER_M
    return float(seg[region][covered].sum()), float(seg[region].sum())


def fleet_metrics(logdirs: list[Path], world, level: float) -> dict:
    """Per-vehicle metrics; the front length within COVER_M of some track (front_coverage: in the water's
    frame for a drifting world), per hour and as a share of the front within the tracks' region (their
    bounding box + 2 km); the smallest distance between two vehicles at the same time."""
    from ..metrics import compute_metrics
    from ..missionlog import read_log

    logs = [read_log(d) for d in logdirs]
    per = [compute_metrics(ds) for ds in logs]
    tracks = np.vstack([np.column_stack([ds["x"].values, ds["y"].values]) for ds in logs])
    times = np.concatenate([ds["time"].values for ds in logs])
    hours = max(float(ds["time"].values[-1]) for ds in logs) / 3600.0
    covered_m, region_m = front_coverage(tracks, times, world, level)
    sep = math.inf
    for a in range(len(logs)):
        for b in range(a + 1, len(logs)):
            n = min(logs[a].sizes["obs"], logs[b].sizes["obs"])
            d = np.hypot(
                logs[a]["x"].values[:n] - logs[b]["x"].values[:n], logs[a]["y"].values[:n] - logs[b]["y"].values[:n]
            )
            sep = min(sep, float(d.min()))
    grad = np.concatenate([_grad_errors(ds) for ds in logs])
    n_track = np.array([m.get("tracking_steps") or 0 for m in per], dtype=float)
    rms = np.array([m.get("tracking_rms") if m.get("tracking_rms") is not None else np.nan for m in per], dtype=float)
    ok = (n_track > 0) & np.isfinite(rms)
    return {
        "vehicles": len(logs),
        "vehicle_hours": float(sum(float(ds["time"].values[-1]) for ds in logs) / 3600.0),
        "front_covered_m": covered_m,
        "front_covered_m_per_h": covered_m / hours if hours > 0 else math.nan,
        "front_share_covered": covered_m / region_m if region_m > 0 else math.nan,
        "min_separation_m": sep if len(logs) > 1 else None,
        "gradient_median_rad": float(np.median(grad)) if grad.size else None,
        # every vehicle's tracking steps together (the RMS of all of them)
        "tracking_rms": float(np.sqrt(np.sum(n_track[ok] * rms[ok] ** 2) / n_track[ok].sum())) if ok.any() else None,
        "tracking_steps": int(n_track.sum()),
        "reached_front": [bool(m.get("reached_front")) for m in per],
        "per_vehicle": per,
    }


def _grad_errors(ds) -> np.ndarray:
    from ..logschema import PHASE
    from ..metrics import angle_between

    track = ds["phase"].values == PHASE.track
    est = np.column_stack([ds["grad_est_x"].values, ds["grad_est_y"].values])[track]
    true = np.column_stack([ds["grad_true_x"].values, ds["grad_true_y"].values])[track]
    e = angle_between(est, true)
    return e[np.isfinite(e)]


def plot_fleet(logdirs: list[Path], world, cfg: MissionConfig, out: Path) -> Path:
    """The mission day's field and front with every vehicle's track (and, for a front that moves, the front
    at the mission's end, dashed)."""
    import matplotlib.pyplot as plt

    from ..data.loader import day_slice, open_chlorophyll
    from ..missionlog import read_log
    from ..plots import _save, draw_chlorophyll_map, draw_front_at_end, mission_bbox

    base = getattr(world, "base", world)
    logs = [read_log(d) for d in logdirs]
    lon = np.concatenate([ds["lon"].values for ds in logs])
    lat = np.concatenate([ds["lat"].values for ds in logs])
    w, s, e, n = mission_bbox(lon, lat)
    da = open_chlorophyll(base.attrs.get("source_file")) if base.attrs.get("source_file") else None
    fig, ax = plt.subplots(figsize=(8, 7), constrained_layout=True)
    if da is not None:
        image = day_slice(da, cfg.data.day) if cfg.data.day else da.isel(time=-1)
        image = image.sel(lon=slice(w, e), lat=slice(s, n))
        lines = [line.lonlat for line in base.front(cfg.control.delta_ref)]
        mesh = draw_chlorophyll_map(ax, image, level=cfg.control.delta_ref, front_lines=lines)
        fig.colorbar(mesh, ax=ax, label="chlorophyll-a (mg m$^{-3}$)", shrink=0.8)
        ax.set_xlim(w, e)
        ax.set_ylim(s, n)
    if hasattr(world, "set_time"):  # a front that moves: where it is at the mission's end (dashed)
        end = world.copy()
        end.set_time(max(float(ds["time"].values[-1]) for ds in logs if ds.sizes["obs"]))
        draw_front_at_end(ax, [line.lonlat for line in end.front(cfg.control.delta_ref)])
    colours = plt.cm.tab10.colors
    for k, ds in enumerate(logs):
        c = colours[k % len(colours)]
        ax.plot(ds["lon"].values, ds["lat"].values, color=c, lw=1.2, label=f"vehicle {k}")
        ax.plot(ds["lon"].values[0], ds["lat"].values[0], marker="*", ms=12, color=c, mec="black", ls="none")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(f"fleet of {len(logs)}: tracks (start: star)")
    return _save(fig, out)
