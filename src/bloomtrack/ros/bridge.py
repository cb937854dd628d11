"""The live bridge: the vehicle's ROS topics into the tracker core, its decisions back as waypoints.

`BridgeLink` is a `mission.live.VehicleLink` over a `Transport` (Zenoh or rosbridge), with the topics and types
of the transport's vehicle profile (profiles.py).  In: the chlorophyll samples (a Sample at the sample's
position), `core/gps` (a Fix; a NavSatFix with status < 0 is no fix), `algae_tracking/lat_lon_offset`
(virtual = GPS - offset, the paper's trial set-up; zero by default); where the profile has them, the vehicle's
depth and battery (kept in LinkStats for the console's health table).  The vehicle's topics carry no heading,
so dead reckoning between fixes runs on the course and speed last commanded.  Mission time is the header
stamp minus the first stamp seen; between messages it runs on at `clock_rate` (the vehicle's time per wall
second: 1 at sea, the speed-up of a simulator).  Out, per decision: `smarc_bt/live_wp/enable` (true) then
`smarc_bt/live_wp/wp` (the carrot waypoint at the commanded speed, stamped with the decision's time, filled
as the profile's behaviour tree reads it: waypoints.fill), `algae_tracking/vp` (the virtual position), and
while tracking `algae_tracking/gradient` (unit length, SMaRC's per-degree lon/lat axes).  When the mission
ends: enable false (the vehicle stops following live waypoints).

A vehicle whose profile has a waypoint feedback topic (`wp_ack`; no SMaRC version has one, bloomtrack's
vehicle-sim can) is held to it: unacknowledged for 10 s is logged, for `limits.max_wp_ack_s` aborts; for one
without, the log says once that the link has no acknowledgement.  A silence on the link is a sequence of
Ticks (run_live): the core's limits decide (hold, fall back to the plan, or abort on
`limits.max_sample_gap_s` / `max_fix_age_s`); when messages come back after nothing for more than
`outage_s`, the log has a `link_outage` event with what it cost (its length, the samples that never came,
the waypoints sent into it).  A link that fails (the transport's `check`: a rosbridge server's error, a
closed connection) ends the mission with one line, `link_failed`, and a log that stays readable.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from ..logschema import PHASE, REASON
from ..mission.core import Decision
from ..mission.messages import Attitude, Fix, Sample, WaypointAck
from . import waypoints
from .msgs import stamp, stamp_s
from .profiles import KINDS_HEALTH, health_value
from .transport import LinkError


@dataclass
class LinkStats:
    received: dict
    sent: int = 0
    latency_s: list | None = None  # sample arrival -> waypoint sent, wall s
    gradients: int = 0  # gradient messages published (while tracking)
    last_gradient: dict | None = None
    last_waypoint: dict | None = None
    outages: list | None = None  # (start s, end s, samples missed, waypoints sent into it) of each outage
    depth_m: float | None = None  # the vehicle's last depth and battery, where its profile has them (KINDS_HEALTH)
    battery_percent: float | None = None


class BridgeLink:
    """A VehicleLink over a Transport, in a frame (the map's); see the module docstring."""

    def __init__(
        self,
        transport,
        frame,
        *,
        clock_rate: float = 1.0,
        clock=time.monotonic,
        reorder_s: float = 0.005,
        outage_s: float = 5.0,
        on_event=None,
    ) -> None:
        self.transport, self.frame = transport, frame
        self.profile = transport.profile
        self.reorder_s = reorder_s
        self.outage_s = outage_s
        self.on_event = on_event or (lambda t, code, text: None)  # (mission t, REASON code, text): the log
        self.failure = ""  # why the link failed (LinkError's text), or ""
        self._last_sample_t: float | None = None  # the newest sample's stamp (mission s)
        self._sample_dt: float | None = None  # the vehicle's sample period (its first two samples)
        self._last_heard_t: float | None = None  # the newest stamp of anything from the vehicle
        self._sent_since_heard = 0  # waypoints sent since then
        self._held: list = []
        self.clock_rate, self.clock = clock_rate, clock
        self.ros1 = getattr(transport, "ros1", False)
        self._q: queue.Queue = queue.Queue()
        self.t0_unix: float | None = None
        self._last = (0.0, clock())  # (mission t, wall) of the latest message
        self.offset = (0.0, 0.0)  # lon, lat: virtual = GPS - offset
        self._closed = threading.Event()
        self._arrival: dict[float, float] = {}  # sample t -> wall time it arrived
        self._attitude: Attitude | None = None
        self._zone: tuple[int, bool] | None = None  # the UTM zone of the vehicle's first position
        inputs = ("chlorophyll_sampling", "gps", "lat_lon_offset") + (("wp_ack",) if self.profile.acknowledges else ())
        inputs += tuple(k for k in KINDS_HEALTH if k in self.profile.topics)  # for the console: the core needs none
        self.stats = LinkStats(received=dict.fromkeys(inputs, 0), latency_s=[], outages=[])
        self._gradient_fields = {f for f, _ in self.profile.typestore().fielddefs[self.profile.msgtype("gradient")][1]}
        for kind in inputs:
            transport.subscribe(kind, lambda m, kind=kind: self._in(kind, m))
        for kind in ("wp_enable", "wp", "vp", "gradient"):
            transport.advertise(kind)

    def _in(self, kind: str, msg: dict) -> None:
        self._q.put((self.clock(), kind, msg))

    def _t(self, header: dict) -> float:
        t_unix = stamp_s(header)
        if self.t0_unix is None:
            self.t0_unix = t_unix
            self._last = (0.0, self.clock())
        return t_unix - self.t0_unix

    def _xy(self, lon: float, lat: float) -> tuple[float, float]:
        return self.frame.to_xy_scalar(lon - self.offset[0], lat - self.offset[1])

    # VehicleLink
    def now(self) -> float:
        """Mission time; NaN before the vehicle's first message (no time base yet: nothing to tick)."""
        if self.t0_unix is None:
            return math.nan
        t, wall = self._last
        return t + (self.clock() - wall) * self.clock_rate

    def receive(self, timeout_s: float) -> list:
        """The messages of the next step: what arrived up to and including a sample, in stamp order.
        Topics travel separately, so a fix may arrive just after the sample it goes with: after a
        sample, messages stamped no later than it are waited for up to `reorder_s` of wall time."""
        out = []
        try:
            self.transport.check()
        except LinkError as exc:  # the link failed: no more messages; the live driver ends on `closed`
            if not self.failure:
                self.failure = str(exc)
                self.on_event(
                    self.now() if self.t0_unix is not None else 0.0, REASON.link_failed, f"link failed: {exc}"
                )
            self.close()
            return out
        if self._attitude is not None:  # the motion commanded last step: dead reckoning's input
            out.append(self._attitude)
            self._attitude = None
        items = self._held
        self._held = []
        if not items and not out:
            try:  # timeout_s is mission time: the wall wait is shorter on a sped-up clock
                items = [self._q.get(timeout=max(timeout_s, 0.0) / self.clock_rate)]
            except queue.Empty:
                return out
        items += self._drain()
        msgs = [m for m in (self._convert(*it) for it in items) if m is not None]
        sample = next((m for m in msgs if isinstance(m, Sample)), None)
        if sample is not None:
            deadline = self.clock() + self.reorder_s
            while self.clock() < deadline:
                if any(isinstance(m, Fix) and m.t == sample.t for m in msgs):
                    break  # its fix is here: nothing else of this step is expected
                more = self._drain()
                if not more:
                    time.sleep(0.0005)
                    continue
                msgs += [m for m in (self._convert(*it) for it in more) if m is not None]
        msgs.sort(key=lambda m: (m.t, isinstance(m, Sample)))  # by stamp; a step's fix before its sample
        first_sample = next((k for k, m in enumerate(msgs) if isinstance(m, Sample)), None)
        if first_sample is not None:  # one step at a time: the rest waits for the next call
            self._held = [("converted", m) for m in msgs[first_sample + 1 :]]
            msgs = msgs[: first_sample + 1]
        for m in msgs:
            self._last = (m.t, self.clock())
        return out + msgs

    def _drain(self) -> list:
        got = []
        while True:
            try:
                got.append(self._q.get_nowait())
            except queue.Empty:
                return got

    def _convert(self, *item):
        if item[0] == "converted":  # held over from the last call
            return item[1]
        wall, kind, msg = item
        self.stats.received[kind] += 1
        if kind in KINDS_HEALTH:  # the last value, for the console's health table (depth m, battery %)
            value = health_value(self.profile.msgtype(kind), msg)
            if kind == "depth":
                self.stats.depth_m = value
            else:
                self.stats.battery_percent = value
            return None
        if kind == "lat_lon_offset":
            p = msg.get("position", {})
            self.offset = (float(p.get("longitude", 0.0)), float(p.get("latitude", 0.0)))
            self._heard(self._t(msg.get("header", {})))
            return None
        if kind == "wp_ack":  # stamped with the waypoint's header: the decision it answers
            if self.t0_unix is None:
                return None
            return WaypointAck(self.now(), stamp_s(msg.get("pose", {}).get("header", {})) - self.t0_unix)
        t = self._t(msg.get("header", {}))
        self._heard(t)
        if kind == "gps":
            if int(msg.get("status", {}).get("status", 0)) < 0:
                return None  # STATUS_NO_FIX
            lat, lon = float(msg["latitude"]), float(msg["longitude"])
            if not (math.isfinite(lat) and math.isfinite(lon)):
                return None
            return Fix(t, *self._xy(lon, lat))
        lat, lon = float(msg.get("lat", math.nan)), float(msg.get("lon", math.nan))
        x, y = self._xy(lon, lat) if math.isfinite(lat) and math.isfinite(lon) else (math.nan, math.nan)
        if self._zone is None and math.isfinite(lat) and math.isfinite(lon):
            self._zone = waypoints.utm_zone(lon, lat)
        self._arrival[round(t, 6)] = wall
        if self._last_sample_t is not None and self._sample_dt is None and t > self._last_sample_t:
            self._sample_dt = t - self._last_sample_t
        self._last_sample_t = t
        return Sample(t, float(msg.get("sample", math.nan)), x, y)

    def _heard(self, t: float) -> None:
        """Note a message from the vehicle stamped t; after nothing for over outage_s, log the outage and what
        it cost: its length, the samples that never came (at the vehicle's sample period), the waypoints sent."""
        last = self._last_heard_t
        if last is not None and t - last > self.outage_s:
            dt = self._sample_dt or 1.0
            missed = max(int(round((t - last) / dt)) - 1, 0)
            self.stats.outages.append((last, t, missed, self._sent_since_heard))
            self.on_event(
                t,
                REASON.link_outage,
                f"link outage of {t - last:.1f} s ({last:.1f}-{t:.1f} s): nothing from the vehicle, {missed} samples "
                f"never came, {self._sent_since_heard} waypoints sent into it",
            )
        if last is None or t > last:
            self._last_heard_t = t
        self._sent_since_heard = 0

    def send(self, d: Decision) -> None:
        unix = (self.t0_unix or 0.0) + d.t
        if math.isfinite(d.course):
            # SAM's topics carry no heading: dead reckoning runs on the course and speed commanded
            self._attitude = Attitude(d.t, d.course, d.speed_cmd)
        header = {"stamp": stamp(unix, self.ros1), "frame_id": "map"}
        if d.done or not (math.isfinite(d.wp_x) and math.isfinite(d.wp_y)):
            if d.done:
                self.transport.publish("wp_enable", {"data": False})
            return
        wlon, wlat = self.frame.to_lonlat_scalar(d.wp_x, d.wp_y)
        vlon, vlat = self.frame.to_lonlat_scalar(d.nav_x, d.nav_y)
        ox, oy = self.offset
        self.transport.publish("wp_enable", {"data": True})
        wp = waypoints.fill(self.profile, wlon + ox, wlat + oy, d.course, d.speed_cmd, header, "bloomtrack")
        self.transport.publish("wp", wp)
        self.stats.last_waypoint = wp
        self._sent_since_heard += 1
        arrived = self._arrival.pop(round(d.t, 6), None)
        if arrived is not None:
            self.stats.latency_s.append(self.clock() - arrived)
        self.stats.sent += 1
        self.transport.publish("vp", {"header": header, "position": {"latitude": vlat, "longitude": vlon}})
        if d.phase == PHASE.track and math.isfinite(d.grad_est_x):
            from ..geo import metres_per_degree_at

            mx, my = (float(v[0]) for v in metres_per_degree_at(vlon, vlat))
            gx, gy = d.grad_est_x * mx, d.grad_est_y * my  # per degree of lon and lat (SMaRC's axes)
            n = math.hypot(gx, gy)
            if n > 0:
                msg = {"header": header, "lat": vlat + oy, "lon": vlon + ox, "x": gx / n, "y": gy / n}
                if "theta" in self._gradient_fields:  # the 2023 message has it, the 2022 one not
                    msg["theta"] = math.atan2(gy, gx)
                self.transport.publish("gradient", msg)
                self.stats.gradients += 1
                self.stats.last_gradient = msg

    @property
    def closed(self) -> bool:
        return self._closed.is_set()

    def close(self) -> None:
        self._closed.set()


def run_bridge(
    cfg,
    transport,
    out: str | Path,
    *,
    data_dir: Path | None = None,
    kernel=None,
    clock_rate: float = 1.0,
    max_wall_s: float = 1e9,
    hooks=None,
    on_ready=None,
):
    """The tracker core on a live vehicle: world chart and prior front from the config's map, the kernel
    (given, or the config's, or trained), the core driven by run_live over a BridgeLink; the log in out/log.
    hooks: StepHooks around each step (the console's session).  on_ready(link): called once the core
    listens (start the vehicle then).  Returns (LiveResult, BridgeLink)."""
    from ..mission.assembly import assemble
    from ..mission.live import run_live
    from ..mission.simulate import mission_meta
    from ..missionlog import MissionLogWriter
    from ..outputs import check_output_dir

    out = check_output_dir(out)
    a = assemble(cfg, data_dir, kernel=kernel)
    core = a.core()
    profile = transport.profile
    meta = {"driver": "bridge", "profile": profile.name, "transport": type(transport).__name__}
    writer = MissionLogWriter(out / "log", mission_meta(cfg, a.world, a.mission_kernel, core, meta))
    link = BridgeLink(transport, a.frame, clock_rate=clock_rate, on_event=writer.event)
    if not profile.acknowledges:
        writer.event(
            0.0,
            REASON.link_has_no_acknowledgement,
            f"the vehicle's profile ({profile.name}) has no waypoint feedback topic: waypoints are not acknowledged",
        )
    watch = getattr(hooks, "watch_link", None)  # optional (StepHooks): the console shows the link's counters
    if watch is not None:
        watch(link.stats)
    if on_ready is not None:
        on_ready(link)
    try:
        result = run_live(core, link, writer, max_wall_s=max_wall_s, hooks=hooks, sample_timeout_s=None)
    finally:
        link.close()
    if link.failure:
        result.end_reason = f"link failed: {link.failure}"
    writer.finish(result.end_reason, {"steps": result.steps}, extra_meta={"tree_ticks": core.ticks})
    core.close()
    return result, link
