"""Several vehicles in one mission: each vehicle is the one simulation loop (simulate) with its own
tracker core, sensors, vehicle and log; a `_VehicleLink` in its StepHooks keeps the loops in lock step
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

import json
import math
import os
from dataclasses import dataclass, replace
from operator import itemgetter
from pathlib import Path

import numpy as np

from ..logschema import COL
from .config import MissionConfig, MissionConfigError
from .messages import Neighbours, Shared
from .plan import with_route

COVER_M = 500.0  # a front point within this of some vehicle's track is covered
LINK_JOURNAL = "link.jsonl"  # in a vehicle's log directory: the samples and positions its link gave its core
_SAMPLE_OF_ROW = itemgetter(COL.nav_x, COL.nav_y, COL.chl_measured)  # what a vehicle shares of a step's log row


class FleetHub:
    """The link's exchange and the lock step among the vehicles of one process (they take turns: _fly_turns):
    each boundary's batch of a member goes to the other members' queues; a member goes past boundary b once
    every other active member has sent its batch of b."""

    def __init__(self, members: list[int]) -> None:
        self.done_steps = dict.fromkeys(members, 0)
        self.active = dict.fromkeys(members, True)
        self.queues: dict[int, list] = {k: [] for k in members}
        self.changes = 0  # counts every submit and finish: a round of turns that changes nothing is a deadlock

    def submit(self, k: int, step: int, message: tuple | None) -> None:
        if message is not None:
            for j, active in self.active.items():
                if j != k and active:
                    self.queues[j].append(message)
        self.done_steps[k] = max(self.done_steps[k], step)
        self.changes += 1

    def ready(self, k: int, step: int) -> bool:
        return all(not self.active[j] or self.done_steps[j] >= step for j in self.active if j != k)

    def take(self, k: int) -> list:
        out, self.queues[k] = self.queues[k], []
        return out

    def finish(self, k: int) -> None:
        self.active[k] = False
        self.changes += 1


class _Channel:
    """Vehicle k's link to the others, for its _VehicleLink: the members of its own process through the
    hub (waiting for them is a turn given up: scheduler.switch()), the vehicles of other processes through
    a one-way pipe to and from each.  At each boundary it sends every other active vehicle one item (this
    boundary's batch, or None) and, once the members have sent theirs, reads one from each pipe (every
    member's items of this boundary are out by then, so no process waits on one that waits on it); a
    vehicle that ends sends "end" (its last batch first)."""

    def __init__(self, k: int, hub: FleetHub, scheduler, outgoing: dict, incoming: dict) -> None:
        self.k, self.hub, self.scheduler = k, hub, scheduler
        self.outgoing, self.incoming = outgoing, incoming

    def _send(self, item) -> None:
        for j, conn in list(self.outgoing.items()):
            try:
                conn.send(item)
            except (BrokenPipeError, OSError):  # that vehicle's process is gone
                del self.outgoing[j]

    def submit(self, step: int, message: tuple) -> None:
        self.hub.submit(self.k, step, message)
        self._send(message)

    def exchange(self, step: int, message: tuple | None) -> list:
        """At boundary step: this vehicle's batch of it (if any) out, then, once every other active vehicle
        has sent its own, what they sent."""
        self.submit(step, message)
        while not self.hub.ready(self.k, step):
            self.scheduler.switch()  # the other members' turns, up to this boundary
        got = self.hub.take(self.k)
        for j, conn in list(self.incoming.items()):
            if not conn.poll(FLEET_STALL_S):
                raise RuntimeError(f"fleet vehicle {self.k}: no word from vehicle {j} for {FLEET_STALL_S:g} s")
            try:
                item = conn.recv()
            except EOFError:
                item = "end"
            if item == "end":
                del self.incoming[j]
                self.outgoing.pop(j, None)
            elif item is not None:
                got.append(item)
        return got

    def close(self) -> None:
        self.hub.finish(self.k)
        self._send("end")
        for conn in [*self.outgoing.values(), *self.incoming.values()]:
            conn.close()


class _VehicleLink:
    """One vehicle's end of the link, as StepHooks of its simulation loop.  After each step its sample
    (where its navigation put it, and the value) goes into the batch; every `fleet.link_period_s` the
    batch is sent with the vehicle's true position.  A message from boundary b is due at b + the link's
    delay; whether it arrives is decided then (_routed): in range (both vehicles' true positions at b)
    and not lost (a draw of its own per seed, sender, receiver and boundary), so a fleet mission does
    not hang on the order in which its vehicles run.  Due messages are taken in (time, sender) order."""

    def __init__(
        self,
        cfg: MissionConfig,
        k: int,
        starts_xy: list[tuple[float, float]],
        channel,
        journal: Path | None = None,
    ) -> None:
        self.cfg, self.fl, self.k, self.channel = cfg, cfg.fleet, k, channel
        self.journal_path, self._journal = journal, None  # what the link gave the core (LINK_JOURNAL), for replay
        start_xy = starts_xy[k]
        self.dt = cfg.dt_s
        self.period = max(1, int(round(self.fl.link_period_s / self.dt)))  # steps per batch
        self.outbox: list = []  # the samples of the batch being filled
        self.unsent: tuple | None = None  # the batch of the boundary ahead
        self.inbox: list = []  # (deliver at, sender, boundary step, sender's true xy, batch)
        self.next_due = math.inf  # the earliest "deliver at" in the inbox
        # sender -> (t, x, y, vx, vy) of its last batch; before any, its start at t = 0 (the deployment plan)
        self.known: dict = {j: (0.0, *xy, 0.0, 0.0) for j, xy in enumerate(starts_xy) if j != k}
        self._told = False  # whether the core has been given what the link knows now (a Neighbours message)
        self.boundary_xy: dict[int, tuple[float, float]] = {0: start_xy}  # this vehicle's true position
        self.counts = {"sent": 0, "delivered": 0, "lost": 0, "out_of_range": 0}

    def before_step(self, t: float, core) -> None:
        step = int(round(t / self.dt))
        if step % self.period == 0:  # lock step: this boundary's batch out, every other one's in
            message, self.unsent = self.unsent, None
            self.receive(self.channel.exchange(step, message))
        if self.journal_path is not None and self._journal is None:  # the log's directory exists by now
            # a line per delivery, to disk whenever the log writes its rows (before_log_write): after a crash
            # the journal holds every step's messages up to the log's last row (replay needs them); a new
            # mission in the same directory starts it anew
            self._journal = open(self.journal_path, "w")
            self._write(0.0, known=self.known)
        if self.next_due <= t + 1e-9:
            self._deliver(t, core)
        if not self._told and self.known:  # the core carries the others forward itself between deliveries
            core.feed(Neighbours(t, known_in_order(self.known)))
            self._told = True

    def receive(self, messages: list) -> None:
        """Messages from the others (inbox items), each to be delivered when due."""
        if messages:
            self.inbox += messages
            self.next_due = min(self.next_due, *(m[0] for m in messages))

    def after_step(self, t: float, row: tuple, decision) -> None:
        self.outbox.append((t, *_SAMPLE_OF_ROW(row)))
        step = int(round(t / self.dt)) + 1
        if step % self.period == 0:
            self._send(t, (row[COL.x], row[COL.y]), step)

    def before_log_write(self) -> None:
        """The log is about to write its rows: the journal's lines of the same steps go to disk first."""
        if self._journal is not None:
            self._journal.flush()

    def _send(self, t: float, xy: tuple[float, float], step: int) -> None:
        batch, self.outbox = self.outbox, []
        deliver_at = t + self.dt + self.fl.link_delay_s  # the next step after the boundary, plus the delay
        self.boundary_xy[step] = xy
        keep = step - self.period * (2 + int(self.fl.link_delay_s / (self.period * self.dt)))
        for old in [s_ for s_ in self.boundary_xy if 0 < s_ < keep]:  # no message can still be due from these
            del self.boundary_xy[old]
        self.unsent = (deliver_at, self.k, step, xy, batch)  # goes out at the boundary (before_step)

    def flush(self) -> None:
        """At the mission's end: the batch of the boundary it ended on, if not yet out; the journal closed."""
        if self.unsent is not None:
            self.channel.submit(self.unsent[2], self.unsent)
            self.unsent = None
        if self._journal is not None:
            self._journal.close()
            self._journal = None

    def _write(self, t: float, **record) -> None:
        if self._journal is not None:
            self._journal.write(json.dumps({"t": t, **record}) + "\n")

    def _deliver(self, t: float, core) -> None:
        due = sorted((m for m in self.inbox if m[0] <= t + 1e-9), key=lambda m: (m[0], m[1]))
        self.inbox = [m for m in self.inbox if m[0] > t + 1e-9]
        self.next_due = min((m[0] for m in self.inbox), default=math.inf)
        hx, hy = core.nav.x, core.nav.y
        r = self.fl.share_radius_m
        shared: list = []  # what this step's deliveries gave the core: one journal line
        known: dict = {}
        for _, sender, step, sender_xy, batch in due:
            if not self._routed(sender, step, sender_xy):
                continue
            self.counts["delivered"] += 1
            for ts, x, y, value in batch if self.fl.share_samples else ():
                if math.isfinite(value) and math.hypot(x - hx, y - hy) <= r:
                    core.feed(Shared(t, ts, x, y, value))
                    shared.append((ts, x, y, value))
            if batch:
                self.known[sender] = known[sender] = last_fix_and_velocity(batch)
        if known:
            self._told = False
        record = {name: v for name, v in (("shared", shared), ("known", known)) if v}
        if record:
            self._write(t, **record)

    def _routed(self, sender: int, step: int, a: tuple[float, float]) -> bool:
        b = self.boundary_xy.get(step, self.boundary_xy[0])
        self.counts["sent"] += 1
        if math.hypot(a[0] - b[0], a[1] - b[1]) > self.fl.link_range_m:
            self.counts["out_of_range"] += 1
            return False
        if self.fl.link_loss > 0:
            draw = np.random.default_rng([self.cfg.run.seed, 7919, sender, self.k, step]).random()
            if draw < self.fl.link_loss:
                self.counts["lost"] += 1
                return False
        return True


def known_in_order(known: dict) -> tuple:
    """What a link knows of the others (vehicle -> (t, x, y, vx, vy) of its last batch), in vehicle order: a
    Neighbours message's `last`."""
    return tuple(known[j] for j in sorted(known))


def read_link_journal(path: Path) -> tuple[dict[float, list], dict[float, dict]]:
    """A fleet vehicle's link journal (LINK_JOURNAL): the Shared messages delivered at each step's time, and
    the link's knowledge of the others where it changed ({t: {vehicle: (t, x, y, vx, vy)}}: what the core was
    told then, in a Neighbours message).  A last line cut short by a crash is dropped; any other line that is
    not JSON is an error."""
    shared: dict[float, list] = {}
    known: dict[float, dict] = {}
    lines = Path(path).read_text().splitlines()
    for n, line in enumerate(lines, start=1):
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            if n == len(lines):
                break
            raise ValueError(f"{path}: line {n} is not JSON") from None
        t = float(rec["t"])
        if "shared" in rec:
            shared.setdefault(t, []).extend(Shared(t, *sample) for sample in rec["shared"])
        if "known" in rec:
            known.setdefault(t, {}).update({int(j): tuple(v) for j, v in rec["known"].items()})
    return shared, known


def last_fix_and_velocity(batch: list) -> tuple[float, float, float, float, float]:
    """(t, x, y, vx, vy): a batch's last position and the velocity over the batch (0 from one sample)."""
    t0, x0, y0, _ = batch[0]
    t1, x1, y1, _ = batch[-1]
    dt = t1 - t0
    return (t1, x1, y1, (x1 - x0) / dt, (y1 - y0) / dt) if dt > 0 else (t1, x1, y1, 0.0, 0.0)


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
    if kernel is None and cfg.needs_kernel():
        kernel = prepare_kernel(cfg, data_dir, world)
        kernel.save(out / "kernel.json")
    n = len(cfgs)
    start_xy = [world.frame.to_xy_scalar(*s) for s in starts]

    stopped = threading.Event()  # Ctrl-C in one vehicle's loop ends every vehicle's mission

    def fly(k: int, channel) -> tuple:
        """Vehicle k's mission: (MissionResult, its link's counts)."""
        w = world.copy() if hasattr(world, "set_time") else world  # a moving world keeps a time: a view each
        logdir = out / f"vehicle_{k}" / "log"
        link = _VehicleLink(cfg, k, start_xy, channel, logdir / LINK_JOURNAL)  # the fleet's seed draws the losses
        hooks = (link, _StopTogether(stopped)) + ((vehicle_hooks(k),) if vehicle_hooks is not None else ())
        try:
            result = simulate(
                cfgs[k],
                w,
                build_estimator(cfgs[k], kernel, w),
                logdir,
                kernel=mission_kernel(cfgs[k], kernel, w) if kernel is not None else None,
                prior=prior,
                hooks=_Chain(hooks),
                meta_extra={"fleet_vehicle": k, "fleet_size": n},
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


FLEET_STALL_S = 600.0  # no word from any vehicle's process for this long: the fleet mission is stopped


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
        channel = _Channel(k, hub, scheduler, (outgoing or {}).get(k, {}), (incoming or {}).get(k, {}))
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
    from ..plots import draw_chlorophyll_map, draw_front_at_end, mission_bbox, save_figure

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
    return save_figure(fig, out)
