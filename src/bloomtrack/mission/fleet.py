"""Several vehicles in one mission: each vehicle is the one simulation loop (simulate) with its own
tracker core, sensors, vehicle and log; a `FleetLink` (mission.fleet_link) in its StepHooks keeps the loops in lock step
and carries their messages over a simulated acoustic/radio link: every `fleet.link_period_s` a vehicle
broadcasts the samples it took since its last batch (where its navigation put each one, and the value);
a receiver in range (`fleet.link_range_m`, true distance at sending) gets the batch at the next period
boundary plus `fleet.link_delay_s`, unless it is lost (`fleet.link_loss`, per batch).  The loops wait
for each other only at the period boundaries.  A receiver's GP takes the samples (`fleet.share_samples`),
and its core keeps the sender's last position (before its first message: its start, from the deployment
plan) for spacing along the front and minimum separation (core._fleet_adjust), which keeps the farther
clear the older that position is (`fleet.separation_growth_m_s`).  The vehicles take turns in this process, or
run in forked processes, one per core, linked by pipes, each process taking its vehicles in turns
(`fleet.parallel`, fleet_parallelism); the tracks are the same bit for bit.

Outputs: `out/vehicle_<k>/log` (the one log schema, per vehicle, with `link.jsonl`: the samples and the others'
positions its link gave its core, a line per delivery, for replay) and `metrics.json`, `out/fleet.json` (per-vehicle
metrics and the fleet's: front length covered, its share, minimum separation), `out/fleet.png`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace
from pathlib import Path

from .config import MissionConfig, MissionConfigError
from .fleet_link import LINK_JOURNAL, FleetChannel, FleetHub, FleetLink
from .fleet_metrics import fleet_metrics, plot_fleet
from .plan import with_route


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

    def before_log_write(self) -> None:
        for h in self.hooks:
            if hasattr(h, "before_log_write"):
                h.before_log_write()


class _StopTogether:
    """StepHooks that end a vehicle's mission (as Ctrl-C does) once another vehicle's was interrupted: the fleet
    stops together, each log complete up to its last step."""

    def __init__(self, stopped) -> None:
        self.stopped = stopped  # a threading.Event, set when a vehicle's mission was interrupted

    def before_step(self, t: float, core) -> None:
        if self.stopped.is_set():
            raise KeyboardInterrupt

    def after_step(self, t: float, row: tuple, decision) -> None:
        pass


def fleet_starts(cfg: MissionConfig, frame) -> list[tuple[float, float]]:
    """Each vehicle's start (lon, lat): fleet.starts, else the config's start and the others
    fleet.start_spacing_m apart on the left of the start bearing."""
    fl = cfg.fleet
    if fl.starts:
        if len(fl.starts) != fl.vehicles:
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
    (vehicle 0 keeps the mission's seed).  A vehicle on an offset level seeks the fleet's front with the
    others, so not meeting its own level by plan.seek_prior_gradient_after_s says nothing about the prior
    front: it keeps the seek without that switch (with it, the wide formation's +0.5 vehicle ran along the
    low side of the front for the 2 hours instead of reaching its level at 2792 s)."""
    c = with_route(cfg, start=start)
    offsets = cfg.fleet.delta_ref_offsets
    if offsets:
        if len(offsets) != cfg.fleet.vehicles:
            raise MissionConfigError(
                f"fleet.delta_ref_offsets has {len(offsets)} values; fleet.vehicles = {cfg.fleet.vehicles}"
            )
        level = cfg.control.delta_ref + offsets[k]
        if level <= 0:
            raise MissionConfigError(f"fleet.delta_ref_offsets[{k}] = {offsets[k]}: delta_ref would be {level:g}")
        c = replace(c, control=replace(c.control, delta_ref=level))
        if offsets[k] != 0:  # it seeks the fleet's front, not its own level's: no sign the prior is off (below)
            c = replace(c, plan=replace(c.plan, seek_prior_gradient_after_s=None))
    return replace(c, run=replace(c.run, seed=cfg.run.seed + 1000 * k))


@dataclass
class FleetResult:
    out: Path
    logdirs: list[Path]
    end_reasons: list[str]
    metrics: dict
    wall_time_s: float


def run_fleet(
    cfg: MissionConfig,
    out,
    *,
    data_dir=None,
    kernel=None,
    world=None,
    report: bool = True,
    figures: bool = True,
    vehicle_hooks=None,
) -> FleetResult:
    """The fleet mission end to end: world, kernel (trained once), one simulation loop per vehicle in lock
    step, then (report) the fleet's metrics and (figures) its figure.  vehicle_hooks(k): more StepHooks for
    vehicle k (the console's), run after the fleet's own."""
    import threading
    import time

    from ..outputs import check_output_dir
    from .assembly import assemble
    from .plan import PlanError, validate_route
    from .worlds import load_world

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
    fleet = assemble(cfg, data_dir, world=world, kernel=kernel, save_kernel_to=out / "kernel.json")
    n = len(cfgs)
    start_xy = [world.frame.to_xy_scalar(*s) for s in starts]

    stopped = threading.Event()  # Ctrl-C in one vehicle's loop ends every vehicle's mission

    def fly(k: int, channel) -> tuple:
        """Vehicle k's mission: (MissionResult, its link's counts)."""
        w = world.copy()  # a world that changes in time keeps a time: a view each (a frozen one is its own)
        logdir = out / f"vehicle_{k}" / "log"
        link = FleetLink(cfg, k, start_xy, channel, logdir / LINK_JOURNAL)  # the fleet's seed draws the losses
        hooks = (link, _StopTogether(stopped)) + ((vehicle_hooks(k),) if vehicle_hooks is not None else ())
        try:
            result = fleet.for_vehicle(cfgs[k], w).simulate(
                logdir, hooks=_Chain(hooks), meta_extra={"fleet_vehicle": k, "fleet_size": n}
            )
            if result.end_reason.startswith("interrupted"):
                stopped.set()
        finally:
            link.flush()
        return result, link.counts

    parallel = fleet_parallelism(cfg, vehicle_hooks)
    if parallel == "processes":
        runs = _fly_processes(fly, n, min(n, usable_cores()))
    else:
        by_vehicle = _fly_turns(fly, list(range(n)), on_interrupt=stopped.set)
        runs = [by_vehicle[k] for k in range(n)]
    results = [r if isinstance(r, BaseException) else r[0] for r in runs]
    errors = [r for r in results if isinstance(r, BaseException)]
    if errors:  # an error; or Ctrl-C outside a vehicle's loop (its log readable up to its last flush)
        raise errors[0]
    logdirs = [r.logdir for r in results]
    sim_wall = time.perf_counter() - t0
    if not report:
        return FleetResult(out, logdirs, [r.end_reason for r in results], {}, sim_wall)
    metrics = fleet_metrics(logdirs, world, cfg.control.delta_ref)
    metrics["link"] = {key: sum(r[1][key] for r in runs) for key in ("sent", "delivered", "lost", "out_of_range")}
    metrics["parallel"] = parallel
    from ..missionlog import dumps

    (out / "fleet.json").write_text(dumps(metrics, indent=2))
    for d, m in zip(logdirs, metrics["per_vehicle"]):  # each vehicle's, as a single mission writes them
        (d.parent / "metrics.json").write_text(dumps(m, indent=2))
    figure = Path(plot_fleet(logdirs, world, cfg, out / "fleet.png")) if figures else None
    from .report import write_fleet_report

    write_fleet_report(out, metrics, [r.end_reason for r in results], figure)
    return FleetResult(out, logdirs, [r.end_reason for r in results], metrics, time.perf_counter() - t0)


def usable_cores() -> int:
    """How many cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def fleet_parallelism(cfg: MissionConfig, vehicle_hooks=None) -> str:
    """How the fleet's vehicles run (fleet.parallel): "turns", all in this process, taking turns (the default,
    which works anywhere); or "processes", forked, one per core (no more than there are vehicles), each taking
    its share of the vehicles in turns, where forking is safe: no per-vehicle hooks from the caller (the
    console's live in this process), not inside a daemon process (a Dask worker's).  Which is faster depends
    on whether the machine's cores are free: on this project's shared 2-core machines 2 processes were 1.4x
    faster than turns one day and 1.2x slower another (benchmarks/bench_fleet_turns.py, README).  "auto" and
    "threads", the names of earlier versions, are "turns"."""
    import multiprocessing as mp

    if cfg.fleet.parallel != "processes" or cfg.fleet.vehicles == 1:
        return "turns"
    why_not = ""
    if "fork" not in mp.get_all_start_methods():
        why_not = "this system cannot fork"
    elif vehicle_hooks is not None:
        why_not = "the caller watches each vehicle's steps in this process"
    elif mp.current_process().daemon:
        why_not = "this is a daemon process (e.g. a Dask worker), which may not have children"
    if why_not:
        raise MissionConfigError(f"fleet.parallel = 'processes' is not possible here: {why_not}")
    return "processes"


def _fly_turns(
    fly, members: list[int], outgoing: dict | None = None, incoming: dict | None = None, on_interrupt=None
) -> dict:
    """The members' fly(k, channel) in this thread, taking turns (a greenlet each): a vehicle runs until, at a
    link boundary, it waits for a member behind it, which runs next.  No thread or process switch between
    them (as threads, what the vehicles were before, the interpreter's lock switching them every 5 ms took
    1.5x the CPU time; processes in lock step pay the system's switches at every boundary).  outgoing[k],
    incoming[k]: member k's pipes to and from the vehicles of other processes.  An exception is its
    vehicle's result (the others go on; its log says why it stopped).  Ctrl-C between turns: on_interrupt()
    (every vehicle then ends at its next step, as if the Ctrl-C had come in its own loop)."""
    from greenlet import getcurrent, greenlet

    from .core import one_blas_thread

    hub, scheduler, runs = FleetHub(members), getcurrent(), {}

    def one(k: int) -> None:
        channel = FleetChannel(k, hub, scheduler, (outgoing or {}).get(k, {}), (incoming or {}).get(k, {}))
        try:
            runs[k] = fly(k, channel)
        except Exception as exc:
            runs[k] = exc
        except KeyboardInterrupt as exc:  # Ctrl-C in this vehicle's greenlet, outside its mission loop
            runs[k] = exc
            if on_interrupt is not None:
                on_interrupt()
        finally:
            channel.close()

    turns = {k: greenlet(one, parent=scheduler) for k in members}
    with one_blas_thread():  # for all members at once: one vehicle ending must not lift the others' limit
        while turns:
            changes = hub.changes
            try:
                for k, g in list(turns.items()):
                    g.switch(k)  # starts one(k), or resumes it where it gave up its turn
                    if g.dead:
                        del turns[k]
            except KeyboardInterrupt:
                if on_interrupt is None:
                    raise
                on_interrupt()
                continue
            if turns and hub.changes == changes:  # pragma: no cover - the member furthest behind always goes on
                raise RuntimeError(f"fleet: vehicles {sorted(turns)} wait on each other")
    return runs


def _load_before_fork() -> None:
    """Import here, once, what every vehicle's process would otherwise import on its own: py_trees (the core's
    tree) and dask.distributed, which xarray's NetCDF writer looks up for its scheduler.  In a fresh process
    that was 0.5 s of a 2-hour three-vehicle mission of 4.6 s (1.12x; benchmarks/bench_fleet_start.py)."""
    from xarray.backends.locks import get_dask_scheduler

    from . import tree  # noqa: F401

    get_dask_scheduler()


def _fly_processes(fly, n: int, processes: int) -> list:
    """The vehicles' fly(k, channel) in `processes` forked processes (the world, kernel and prior are
    inherited, not copied), vehicle k in process k % processes, taking turns there (_fly_turns); a one-way
    pipe from each vehicle to each vehicle of another process.  This process waits for their results.  An
    exception, or a process that dies, is its vehicles' result."""
    import multiprocessing as mp
    from multiprocessing.connection import wait

    _load_before_fork()
    ctx = mp.get_context("fork")
    groups = [list(range(g, n, processes)) for g in range(processes)]
    group_of = {k: g for g, members in enumerate(groups) for k in members}
    pipes = {(j, k): ctx.Pipe(duplex=False) for j in range(n) for k in range(n) if group_of[j] != group_of[k]}
    results = [ctx.Pipe(duplex=False) for _ in groups]  # (read, write) per process: its vehicles' results
    runs: list = [None] * n

    def child(g: int) -> None:
        members = groups[g]
        for (j, i), (r, w) in pipes.items():  # keep this process's ends only (a peer that dies is then seen)
            if i not in members:
                r.close()
            if j not in members:
                w.close()
        for i, (r, w) in enumerate(results):
            r.close()
            if i != g:
                w.close()
        outgoing = {k: {i: w for (j, i), (_, w) in pipes.items() if j == k} for k in members}
        incoming = {k: {j: r for (j, i), (r, _) in pipes.items() if i == k} for k in members}
        out = results[g][1]
        try:
            for k, run in _fly_turns(fly, members, outgoing, incoming).items():
                try:
                    out.send((k, run))
                except Exception:  # an exception that cannot be pickled: its text
                    out.send((k, RuntimeError(f"{type(run).__name__}: {run}")))
        finally:
            out.close()

    procs = [
        ctx.Process(target=child, args=(g,), name=f"bloomtrack-vehicles-{g}", daemon=True) for g in range(len(groups))
    ]
    for p in procs:
        p.start()
    for r, w in pipes.values():
        r.close()
        w.close()
    waiting = {}
    for g, (r, w) in enumerate(results):
        w.close()
        waiting[r] = g
    try:
        while waiting:
            for conn in wait(list(waiting)):
                try:
                    k, run = conn.recv()
                    runs[k] = run
                except EOFError:  # the process has said all it will
                    g = waiting.pop(conn)
                    for k in groups[g]:
                        if runs[k] is None:
                            runs[k] = RuntimeError(f"fleet vehicle {k}: its process ended without a result")
                    conn.close()
    finally:
        for p in procs:
            p.join(timeout=10.0)
            if p.is_alive():
                p.kill()
                p.join()
    return runs
