"""A mission run for the console: the engine's simulation loop in a thread, paced at a speed-up of
real time, with the operator's commands handed to the tracker core between steps, and every step
kept as a telemetry record that any number of viewers read from (and resume from after a reconnect).

A replay is the same records read from a finished log.  No algorithm here: the core decides, the
simulation loop flies, the log is the engine's.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..logschema import BRANCHES, COL, PHASES, REASONS
from ..mission.config import from_log_dict
from ..mission.core import Decision, TrackerCore
from ..mission.messages import Command

# one telemetry record: a step, by these names (what the page draws)
RECORD_FIELDS = (
    "step",
    "t",
    "lon",
    "lat",
    "heading",
    "chl_measured",
    "chl_filtered",
    "chl_true",
    "chl_prior",  # the previous days' mean (what the satellite said before the mission) where the vehicle is
    "delta_ref",
    "grad_est_x",
    "grad_est_y",
    "grad_true_x",
    "grad_true_y",
    "seek_x",
    "seek_y",
    "follow_x",
    "follow_y",
    "phase",
    "branch",
    "reason_code",
    # the vehicle's health: speed through the water and commanded, the GPS fix's age, the energy used
    "speed",
    "speed_cmd",
    "fix_age",
    "energy_wh",
    "wall",
    "vehicle",  # 0 for a single vehicle; a fleet's vehicle index
)
MIN_SPEEDUP, MAX_SPEEDUP = 1.0, 1000.0
COMMAND_WAIT_S = 5.0  # wall time a command waits for the loop's next step
STOP_WAIT_S = 60.0  # a stopped console waits this long for a mission's log to be finished


def _num(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


@dataclass
class Telemetry:
    """The records of one mission (or replay) and its alarms; appended by one thread, read by many."""

    records: list[list] = field(default_factory=list)
    alarms: list[dict] = field(default_factory=list)
    changed: threading.Condition = field(default_factory=threading.Condition)
    listeners: list[Callable[[list], None]] = field(default_factory=list)  # called with each record appended

    def append(self, record: list, alarms: list[dict] = ()) -> None:
        """Append a record and its step's alarms; its first field (the record index) is set here, under the
        lock (a fleet's vehicles append from their own threads)."""
        with self.changed:
            record[0] = len(self.records)
            for alarm in alarms:
                alarm["step"] = record[0]
            self.records.append(record)
            self.alarms += alarms
            self.changed.notify_all()
        for listener in self.listeners:
            listener(record)

    def since(self, k: int) -> tuple[list[list], int]:
        """Records from index k on, and the index after them."""
        n = len(self.records)
        return self.records[k:n], n

    def wait(self, k: int, timeout_s: float) -> bool:
        """Wait (at most timeout_s) until there is a record at index k or later."""
        with self.changed:
            return self.changed.wait_for(lambda: len(self.records) > k, timeout=timeout_s)


class MissionSession:
    """One mission, run in a thread at `speedup` x real time (None: as fast as it goes, or as a live
    vehicle's link delivers: live=True, a bridge).

    run(mission) is the engine: a callable that takes the hooks (this object) and runs the
    simulation to its end, e.g. `lambda hooks: simulate(cfg, world, est, logdir, ..., hooks=hooks)`.
    """

    def __init__(
        self,
        name: str,
        run: Callable[[MissionSession], object],
        frame,
        truth_gradient: Callable[[float, float], tuple[float, float]] | None,
        logdir: Path,
        speedup: float | None = 10.0,
        clock: Callable[[], float] = time.monotonic,
        live: bool = False,
        vehicles: int = 1,
        prior_value: Callable[[float, float], float] | None = None,
    ) -> None:
        self.name, self.logdir, self.frame = name, Path(logdir), frame
        self._prior_value = prior_value  # (x, y) -> the previous days' mean there (None: no prior)
        self.live = live  # a live vehicle (a bridge): it sets the pace; no truth
        self._run, self._truth_gradient = run, truth_gradient
        self.speedup = speedup
        self.clock = clock
        self.telemetry = Telemetry()
        self.state = "starting"  # starting | running | paused | finishing | ended | failed
        self.end_reason = ""
        self.events: list[dict] = []  # operator commands and their outcomes
        self._commands: queue.Queue = queue.Queue()
        # a fleet (vehicles > 1): one command queue per vehicle (vehicle_hooks)
        self._fleet_commands: list[queue.Queue] = [queue.Queue() for _ in range(vehicles)] if vehicles > 1 else []
        self._anchor: tuple[float, float] | None = None  # (wall, mission t) of the pacing
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._main, name=f"mission-{name}", daemon=True)
        self.result = None
        self.on_end: list[Callable[[], None]] = []  # called once the mission's thread is done
        self.route: dict | None = None  # the route flown (route_document), for every viewer's map
        self._link_stats = None  # a live vehicle's link counters (ros.bridge.LinkStats; watch_link)

    # ------------------------------------------------------------------ the thread
    def start(self) -> None:
        self._thread.start()

    def _main(self) -> None:
        try:
            self.state = "running"
            self.result = self._run(self)
            mission = getattr(self.result, "mission", self.result)  # a PipelineResult or a MissionResult
            if hasattr(mission, "end_reasons"):  # a FleetResult
                self.end_reason = "; ".join(f"vehicle {k}: {why}" for k, why in enumerate(mission.end_reasons))
            else:
                self.end_reason = getattr(mission, "end_reason", "") or self.end_reason
            self.state = "ended"
        except Exception as exc:  # the server goes on; the page shows why
            self.end_reason = f"error: {type(exc).__name__}: {exc}"
            self.state = "failed"
        finally:
            self._fail_pending("the mission is over")
            for callback in self.on_end:
                callback()
            with self.telemetry.changed:
                self.telemetry.changed.notify_all()

    def join(self, timeout_s: float | None = None) -> None:
        self._thread.join(timeout_s)

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def stop(self, wait_s: float = STOP_WAIT_S) -> None:
        """Abort and end the thread (server shutdown), waiting up to wait_s for the log to be finished (its
        metrics, report and maps)."""
        self._stop.set()
        if self.alive:
            self.command("abort", None, wait=False)
            self._thread.join(wait_s)

    # ------------------------------------------------------------------ StepHooks
    def vehicle_hooks(self, k: int) -> _FleetVehicleHooks:
        """The hooks of vehicle k of a fleet mission (one thread each): every vehicle gets every command,
        the first to apply it answers; records carry the vehicle's index."""
        if not 0 <= k < len(self._fleet_commands):
            raise InputError(f"vehicle {k}: this session was made for {max(len(self._fleet_commands), 1)} vehicle(s)")
        return _FleetVehicleHooks(self, k)

    def before_step(self, t: float, core: TrackerCore, commands: queue.Queue | None = None) -> None:
        self._pace(t)
        commands = commands if commands is not None else self._commands
        while True:
            try:
                kind, value, reply = commands.get_nowait()
            except queue.Empty:
                break
            if kind == "speedup":
                ok, text = self._set_speedup(value, t)
            else:
                ok, text = core.command(Command(t, kind, value))
            if ok and kind in ("pause", "resume"):
                self.state = "paused" if kind == "pause" else "running"
            if ok and kind == "set_plan" and self.route is not None:  # every viewer draws the new route
                self.route = {"plan": {**self.route["plan"], "waypoints": [list(map(float, w)) for w in value]}}
            self.events.append({"t": t, "command": kind, "value": value, "accepted": ok, "text": text})
            reply.put((ok, text))

    def watch_link(self, stats) -> None:
        """A live driver's link counters (ros.bridge.LinkStats), shown in the status while the mission flies."""
        self._link_stats = stats

    def after_step(self, t: float, row: tuple, d: Decision, vehicle: int = 0) -> None:
        x, y = row[COL.x], row[COL.y]
        lon, lat = self.frame.to_lonlat_scalar(x, y)
        gx = gy = math.nan
        if self._truth_gradient is not None:
            gx, gy = self._truth_gradient(x, y)
        prior = self._prior_value(x, y) if self._prior_value is not None else math.nan
        rec = [
            len(self.telemetry.records),
            t,
            float(lon),
            float(lat),
            _num(row[COL.heading]),
            _num(row[COL.chl_measured]),
            _num(d.chl_filtered),
            _num(row[COL.chl_true]),
            _num(prior),
            _num(d.delta_ref),
            _num(d.grad_est_x),
            _num(d.grad_est_y),
            _num(gx),
            _num(gy),
            _num(d.seek_x),
            _num(d.seek_y),
            _num(d.follow_x),
            _num(d.follow_y),
            int(d.phase),
            int(d.branch),
            int(d.reason_code),
            _num(row[COL.speed]),
            _num(d.speed_cmd),
            _num(d.fix_age),
            _num(d.energy_wh),
            time.time(),  # when the step was made (wall clock, for latency)
            vehicle,
        ]
        alarms = []
        # anything that happened: skipped samples, dead reckoning, commands, aborts, the end (every event of the step)
        for code, text in d.events:
            alarms.append({"t": t, "step": None, "code": REASONS[code], "text": text, "final": bool(d.done)})
            if self._fleet_commands:
                alarms[-1]["vehicle"] = vehicle
        if d.done and vehicle == 0:
            self.end_reason = d.detail
            if not self._fleet_commands:  # the vehicle has stopped; the log's metrics, report and maps are written
                self.state = "finishing"
        self.telemetry.append(rec, alarms)
        if self._stop.is_set() and not d.done:
            (self._fleet_commands[vehicle] if self._fleet_commands else self._commands).put(
                ("abort", None, queue.Queue())
            )

    # ------------------------------------------------------------------ pacing and commands
    def _pace(self, t: float) -> None:
        if self.speedup is None:
            return
        now = self.clock()
        if self._anchor is None:
            self._anchor = (now, t)
        wall0, t0 = self._anchor
        due = wall0 + (t - t0) / self.speedup
        while now < due and not self._stop.is_set():
            time.sleep(min(due - now, 0.05))
            if not self._commands.empty():  # an operator's command does not wait for the next step's time
                break
            now = self.clock()

    def _set_speedup(self, value, t: float) -> tuple[bool, str]:
        if self.live:
            return False, "speedup refused: a live vehicle sets its own pace"
        try:
            v = float(value)
        except (TypeError, ValueError):
            return False, f"speedup refused: expected a number, got {value!r}"
        if not (MIN_SPEEDUP <= v <= MAX_SPEEDUP):
            return False, f"speedup refused: {v:g} is outside [{MIN_SPEEDUP:g}, {MAX_SPEEDUP:g}]"
        self.speedup = v
        self._anchor = (self.clock(), t)
        return True, f"operator: speed-up x{v:g}"

    def command(self, kind: str, value=None, wait: bool = True) -> tuple[bool, str]:
        """Hand a command to the loop; it is applied before the next step.  Returns (accepted, text)."""
        if self.state in ("finishing", "ended", "failed") or not self.alive:
            return False, f"{kind} refused: the mission is over"
        reply: queue.Queue = queue.Queue()
        if self._fleet_commands:  # a fleet: every vehicle takes it; the first to apply it answers
            for q in self._fleet_commands:
                q.put((kind, value, reply))
        else:
            self._commands.put((kind, value, reply))
        if not wait:
            return True, "queued"
        try:
            return reply.get(timeout=COMMAND_WAIT_S)
        except queue.Empty:
            return False, f"{kind}: no step within {COMMAND_WAIT_S:g} s"

    def _fail_pending(self, why: str) -> None:
        for q in [self._commands, *self._fleet_commands]:
            while True:
                try:
                    kind, _, reply = q.get_nowait()
                except queue.Empty:
                    break
                reply.put((False, f"{kind} refused: {why}"))

    def status(self) -> dict:
        recs = self.telemetry.records
        return {
            "name": self.name,
            "kind": "mission",
            "live": self.live,
            "vehicles": max(len(self._fleet_commands), 1),
            "state": self.state,
            "end_reason": self.end_reason,
            "speedup": self.speedup,
            "steps": len(recs),
            "t": recs[-1][1] if recs else 0.0,
            "logdir": str(self.logdir),
            "plan": self.route,
            "link": link_counters(self._link_stats),
        }


def link_counters(stats) -> dict | None:
    """A live link's counters for the page: messages in by topic, waypoints out, gradients out, outages; the
    vehicle's last depth (m) and battery (%) where its profile has them (None: it gives none)."""
    if stats is None:
        return None
    return {
        "received": dict(stats.received),
        "waypoints_sent": stats.sent,
        "gradients_sent": stats.gradients,
        "outages": len(stats.outages or []),
        "depth_m": stats.depth_m,
        "battery_percent": stats.battery_percent,
    }


def route_document(cfg) -> dict:
    """The route of a config as viewers draw it: {plan: {start, waypoints, area}} (lon, lat)."""
    return {
        "plan": {
            "start": [cfg.start.lon, cfg.start.lat],
            "waypoints": [list(map(float, w)) for w in cfg.plan.waypoints],
            "area": [list(map(float, a)) for a in cfg.plan.area],
        }
    }


@dataclass
class _FleetVehicleHooks:
    session: MissionSession
    k: int

    def before_step(self, t: float, core: TrackerCore) -> None:
        self.session.before_step(t, core, self.session._fleet_commands[self.k])

    def after_step(self, t: float, row: tuple, d: Decision) -> None:
        self.session.after_step(t, row, d, vehicle=self.k)


class ReplaySession:
    """A finished log as telemetry (all records at once): what the replay slider moves through."""

    def __init__(self, name: str, logdir: Path, prior=None) -> None:
        """prior: (world file name, day, Field) of the console: a log flown on that world and day gets the prior
        at each record (chl_prior, for the track coloured by measured vs prior); any other log none."""
        from ..missionlog import log_events, log_meta, read_log

        self.name, self.logdir = name, Path(logdir)
        ds = read_log(self.logdir)
        n = ds.sizes["obs"]
        self.telemetry = Telemetry()
        cols = {
            c: (ds[c].values if c in ds else np.full(n, np.nan))
            for c in RECORD_FIELDS
            if c not in ("step", "t", "wall", "vehicle")
        }
        data = from_log_dict(log_meta(ds).get("config", {}), f"{self.logdir}/meta.json").data
        if prior is not None and (data.world, data.day) == prior[:2]:
            cols["chl_prior"] = prior[2].value_lonlat(cols["lon"], cols["lat"])
        t = ds["time"].values
        for k in range(n):
            rec = [k, float(t[k])]
            for c in RECORD_FIELDS[2:-2]:
                v = float(cols[c][k])
                rec.append(int(v) if c in ("phase", "branch", "reason_code") and math.isfinite(v) else _num(v))
            rec += [None, 0]  # no wall time; one vehicle
            self.telemetry.records.append(rec)
        for ev in log_events(ds):
            code = ev.get("code")
            name = REASONS[code] if isinstance(code, int) and 0 <= code < len(REASONS) else str(code)
            self.telemetry.alarms.append({"t": ev.get("t"), "code": name, "text": ev.get("text", "")})
        self.state = "replay"
        self.end_reason = str(ds.attrs.get("end_reason", ""))
        self.plan = _logged_plan(log_meta(ds), self.logdir)

    def status(self) -> dict:
        recs = self.telemetry.records
        return {
            "name": self.name,
            "kind": "replay",
            "state": "replay",
            "end_reason": self.end_reason,
            "speedup": None,
            "steps": len(recs),
            "t": recs[-1][1] if recs else 0.0,
            "logdir": str(self.logdir),
            "plan": self.plan,
        }


def _logged_plan(meta: dict, logdir: Path) -> dict | None:
    """The route a log was flown with (its config's, route_document), for the replay's map; None without one."""
    from ..mission.config import MissionConfigError

    try:
        return route_document(from_log_dict(meta["config"], f"{logdir}/meta.json"))
    except (KeyError, TypeError, MissionConfigError):
        return None


def code_tables() -> dict:
    return {"phases": list(PHASES), "branches": list(BRANCHES), "reasons": list(REASONS)}
