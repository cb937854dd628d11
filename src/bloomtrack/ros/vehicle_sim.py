"""A simulated vehicle on the middleware: the bridge's test partner, and a rehearsal of a mission on the
real transport.  It publishes what SAM publishes (chlorophyll samples at the sensor's rate, GPS fixes,
the lat/lon offset) from the simulated world, with the simulation's sensors, faults and vehicle model,
and steers for the live waypoints it receives; enable = false ends its run.

Each step has dt / speedup of wall time: the vehicle publishes its sample, waits (at most to the end
of the step's wall time) for the waypoint that answers it, then moves dt along the bearing to the
latest waypoint it took: as SAM's behaviour tree reads it (waypoints.read: lat/lon with frame "latlon", else a
UTM pose in the vehicle's zone; an empty UTM waypoint dropped), counted in `rejected` when dropped.  With a
fast link this is the simulation's lock step, so the track is the pure simulation's; a slow or silent link
makes the vehicle carry on to its last waypoint, as at sea.
`silences`: intervals of mission time when the link is down both ways (nothing sent, nothing heard);
`deaf`: intervals when the vehicle's waypoint behaviour takes no waypoint (it neither follows nor
acknowledges them: a stalled behaviour tree).  Where the profile has a feedback topic (`wp_ack`; no SMaRC
version has one), each waypoint taken is echoed on it.

For rosbridge the vehicle side is the server (as SAM runs rosbridge_server): `RosbridgeServer`
(ros/rosbridge_server.py) on a WebSocket.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import InputError
from . import waypoints
from .msgs import stamp, stamp_s
from .profiles import DEFAULT_PROFILE, KINDS_HEALTH, VehicleProfile, health_message, load_profile
from .rosbridge_server import RosbridgeServer


# ------------------------------------------------------------------------------------------------ rosbridge
class RosbridgeServerTransport:
    """The Transport interface on the server side of rosbridge (the vehicle's end)."""

    def __init__(self, server: RosbridgeServer, profile: VehicleProfile | str = DEFAULT_PROFILE) -> None:
        self.server = server
        self.profile = load_profile(profile) if isinstance(profile, str) else profile
        self.ros1 = self.profile.ros == 1
        if server.store is None:  # the types the vehicle's ROS knows: its profile's and the standard ones
            server.store = self.profile.typestore()

    def subscribe(self, kind: str, callback) -> None:
        self.advertise(kind)
        self.server.on_publish(self.profile.topic(kind), callback)

    def publish(self, kind: str, message: dict) -> None:
        self.advertise(kind)
        self.server.publish(self.profile.topic(kind), message)

    def advertise(self, kind: str) -> None:
        self.server.declare(self.profile.topic(kind), self.profile.msgtype(kind))  # in the ROS graph

    def check(self) -> None:
        pass

    def close(self) -> None:
        self.server.close()


# ------------------------------------------------------------------------------------------------ the vehicle
@dataclass
class VehicleRun:
    track: pd.DataFrame  # t, x, y, lon, lat, chl_true, chl_measured, course, waypoint_age_steps
    end_reason: str
    waited_steps: int = 0  # steps whose waypoint did not come within the step's wall time
    sent: dict = field(default_factory=dict)
    rejected: int = 0  # waypoints the vehicle's behaviour tree dropped (waypoints.read)


def unix_day_start(day: str) -> float:
    return float(np.datetime64((day or "1970-01-01")[:10] + "T00:00:00", "s").astype("int64"))


class VehicleSim:
    """The simulated vehicle on a transport; `run()` until enable = false, max_steps or stop()."""

    def __init__(
        self,
        cfg,
        world,
        transport,
        *,
        speedup: float = 10.0,
        silences=(),
        mute=None,
        deaf=(),
        gps_per_step: int = 1,
    ) -> None:
        from ..mission.core import Navigator
        from ..mission.simulate import build_vehicle, current_vector
        from ..sensors import GPS, ChlorophyllSensor

        self.cfg, self.world, self.transport = cfg, world, transport
        self.speedup = speedup
        self.silences = [tuple(map(float, s)) for s in silences]
        self.deaf = [tuple(map(float, s)) for s in deaf]
        # kind -> [(t0, t1)]: that topic alone is not sent (a sensor or its driver gone quiet)
        self.mute = {k: [tuple(map(float, s)) for s in v] for k, v in (mute or {}).items()}
        self.gps_per_step = max(1, int(gps_per_step))
        self.ros1 = getattr(transport, "ros1", False)
        rng = np.random.default_rng(cfg.run.seed)
        chl_rng, gps_rng = rng.spawn(2)  # the simulation's streams: the same seed, the same readings
        dt = cfg.dt_s
        self.sensor = ChlorophyllSensor(cfg.sensor.noise_std, chl_rng, cfg.faults, dt)
        self.gps = GPS(cfg.sensor.gps_noise_m, gps_rng, cfg.faults, dt, tau_s=cfg.sensor.gps_noise_tau_s)
        x0, y0 = world.frame.to_xy_scalar(cfg.start.lon, cfg.start.lat)
        heading0 = math.radians(90.0 - cfg.start.bearing_deg)
        self.vehicle = build_vehicle(cfg, (x0, y0), heading0)
        # the vehicle's own navigation filter (GPS fused with dead reckoning, jumps rejected), as SAM's: the tracker
        # core's Navigator with the core's settings, fed the same fixes, heading and speed
        self.nav = Navigator((x0, y0), cfg.sanity.gps_jump_m, cfg.sensor.gps_noise_m)
        self.current = current_vector
        self.t0_unix = unix_day_start(cfg.data.day)
        self._wp: tuple | None = None  # (t answered, x, y, speed)
        self._wp_event = threading.Event()
        self._enabled = True
        self._stop = threading.Event()
        self.offset = (0.0, 0.0)
        self._t_now = 0.0  # mission time of the step being flown
        self.acknowledges = transport.profile.acknowledges
        self.zone = waypoints.utm_zone(cfg.start.lon, cfg.start.lat)  # the vehicle's UTM zone (SMaRC's /utm_zone)
        self.rejected = 0
        transport.subscribe("wp", self._on_wp)
        transport.subscribe("wp_enable", self._on_enable)
        # the health topics its profile has: depth (0 m: the simulated vehicle is at the surface) and the battery
        # left of limits.energy_wh (limits.power_w at the speed flown; none without a budget)
        has = transport.profile.topics
        self.health = [k for k in KINDS_HEALTH if k in has and (k != "battery" or cfg.limits.energy_wh)]
        self.energy_wh = 0.0
        for kind in ("lat_lon_offset", "gps", "chlorophyll_sampling", *self.health) + (
            ("wp_ack",) if self.acknowledges else ()
        ):
            transport.advertise(kind)

    def _silent(self, t: float) -> bool:
        return any(a <= t < b for a, b in self.silences)

    def _muted(self, kind: str, t: float) -> bool:
        return any(a <= t < b for a, b in self.mute.get(kind, ()))

    def _on_wp(self, msg: dict) -> None:
        if self._silent(self._t_now) or any(a <= self._t_now < b for a, b in self.deaf):
            return
        target = waypoints.read(msg, self.zone)  # as the vehicle's behaviour tree reads it
        if target is None:
            self.rejected += 1
            return
        x, y = self.world.frame.to_xy_scalar(target[0] - self.offset[0], target[1] - self.offset[1])
        t = stamp_s(msg.get("pose", {}).get("header", {})) - self.t0_unix
        speed = float(msg.get("travel_speed", 0.0)) or self.cfg.vehicle.speed_m_s
        self._wp = (t, x, y, speed)
        if self.acknowledges and not self._muted("wp_ack", self._t_now):
            self.transport.publish("wp_ack", msg)  # taken: echoed as it came
        self._wp_event.set()

    def _on_enable(self, msg: dict) -> None:
        if not self._silent(self._t_now) and not msg.get("data", True):
            self._enabled = False
            self._wp_event.set()

    def stop(self) -> None:
        self._stop.set()

    def _header(self, t: float, frame_id: str) -> dict:
        return {"stamp": stamp(self.t0_unix + t, self.ros1), "frame_id": frame_id}

    def run(self, max_steps: int | None = None) -> VehicleRun:
        from ..mission.simulate import senses_at_navigation

        cfg, world, veh = self.cfg, self.world, self.vehicle
        # a field trial's virtual sensor reads its map where the vehicle's navigation puts it, as SAM's did at sea
        # (its navigation filter: fixes fused with dead reckoning, a jump rejected), and sends that position with the
        # sample: the simulation driver's convention (trial.sensor_position)
        at_nav = senses_at_navigation(cfg)
        dt = cfg.dt_s
        n_max = max_steps if max_steps is not None else int(cfg.limits.max_time_s / dt) + 2
        wall0 = None  # the clock starts at the first step's messages: the simulator's own warm-up is not the link's
        rows, waited, end = [], 0, "max steps"
        course = veh.heading
        self._t_now = 0.0
        for k in range(n_max):
            t = k * dt
            self._t_now = t
            if self._stop.is_set():
                end = "stopped"
                break
            if not self._enabled:
                end = "the tracker ended the mission (enable = false)"
                break
            x, y = veh.position
            fix = self.gps.fix(t, x, y)  # the GPS and the sensor draw from streams of their own: order is free
            self.nav.update(t, fix, veh.heading, veh.speed)
            sx, sy = (self.nav.x, self.nav.y) if at_nav else (x, y)
            true = world.value_at(sx, sy)
            if true != true and not world.is_water(np.array([sx, sy])):
                end = "left the data (land or off the grid)"
                break
            measured = self.sensor.read(t, true)
            silent = self._silent(t)
            self._wp_event.clear()
            if not silent:
                self.transport.publish(
                    "lat_lon_offset",
                    {
                        "header": self._header(t, "map"),
                        "position": {"latitude": self.offset[1], "longitude": self.offset[0]},
                    },
                )
                for kind in self.health:  # before the sample: the bridge has them when the step comes
                    if not self._muted(kind, t):
                        left = 100.0 * (1.0 - self.energy_wh / cfg.limits.energy_wh) if kind == "battery" else 0.0
                        msgtype = self.transport.profile.msgtype(kind)
                        self.transport.publish(kind, health_message(msgtype, max(left, 0.0), self._header(t, "")))
                if fix is not None and not self._muted("gps", t):
                    lon, lat = world.frame.to_lonlat_scalar(*fix)
                    gps = {"header": self._header(t, "gps"), "status": {"status": 0, "service": 1}}
                    for _ in range(self.gps_per_step):
                        self.transport.publish(
                            "gps", dict(gps, latitude=lat + self.offset[1], longitude=lon + self.offset[0])
                        )
            if not silent and not self._muted("chlorophyll_sampling", t):
                lon, lat = world.frame.to_lonlat_scalar(self.nav.x, self.nav.y)  # where the vehicle believes it is
                self.transport.publish(
                    "chlorophyll_sampling",
                    {
                        "header": self._header(t, "map"),
                        "lat": lat + self.offset[1],
                        "lon": lon + self.offset[0],
                        "sample": measured,
                    },
                )
            wall0 = time.monotonic() if wall0 is None else wall0
            due = wall0 + (k + 1) * dt / self.speedup
            answered = False
            while not silent and not self._muted("chlorophyll_sampling", t):
                wp = self._wp
                if (wp is not None and abs(wp[0] - t) < 1e-6) or not self._enabled:
                    answered = True
                    break
                left = due - time.monotonic()
                if left <= 0:
                    break
                self._wp_event.wait(left)
                self._wp_event.clear()
            waited += not answered and not silent and not self._muted("chlorophyll_sampling", t)
            wp = self._wp
            speed = cfg.vehicle.speed_m_s
            if wp is not None:
                course = math.atan2(wp[2] - y, wp[1] - x)
                speed = wp[3]
            rows.append((t, x, y, true, measured, course, 0 if answered else 1))
            if not self._enabled:
                end = "the tracker ended the mission (enable = false)"
                break
            veh.step(dt, course, self.current(cfg.environment, t), speed)
            self.energy_wh += cfg.limits.power_w(speed) * dt / 3600.0
            left = due - time.monotonic()
            if left > 0:
                time.sleep(left)
        track = pd.DataFrame(rows, columns=["t", "x", "y", "chl_true", "chl_measured", "course", "unanswered"])
        lon, lat = world.frame.to_lonlat(track["x"].to_numpy(), track["y"].to_numpy())
        track["lon"], track["lat"] = lon, lat
        return VehicleRun(track=track, end_reason=end, waited_steps=waited, rejected=self.rejected)


def write_track(run: VehicleRun, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    run.track.to_csv(path, index=False, float_format="%.10g")
    return path


def loopback_pair(kind: str, port: int = 0, profile: VehicleProfile | str = DEFAULT_PROFILE):
    """(vehicle side, a factory of the bridge side) of one transport on 127.0.0.1, for one vehicle profile."""
    if kind == "zenoh":
        from .transport import ZenohTransport

        if not port:
            import socket

            with socket.socket() as s:
                s.bind(("127.0.0.1", 0))
                port = s.getsockname()[1]
        endpoint = f"tcp/127.0.0.1:{port}"
        vehicle = ZenohTransport(endpoint, listen=True, node_name="bloomtrack_vehicle_sim", profile=profile)
        return vehicle, lambda: ZenohTransport(endpoint, profile=profile)
    if kind == "rosbridge":
        from .transport import RosbridgeTransport

        server = RosbridgeServer("127.0.0.1", port)
        return RosbridgeServerTransport(server, profile), lambda: RosbridgeTransport(
            "127.0.0.1", server.port, profile=profile
        )
    raise InputError(f"transport {kind!r}: expected zenoh or rosbridge")


def rehearse(
    cfg,
    kind: str,
    out,
    *,
    data_dir=None,
    kernel=None,
    speedup: float = 10.0,
    profile: VehicleProfile | str | None = None,
    **vehicle_kw,
):
    """A mission rehearsed on the real middleware in one process, on loopback: the bridge (this thread)
    and the vehicle simulator (a thread) over one transport, both stopped at the end; the vehicle profile
    is the config's (link.profile) unless given.  Returns (LiveResult, BridgeLink, VehicleRun)."""
    from ..mission.pipeline import load_world
    from .bridge import run_bridge

    world = load_world(cfg, data_dir)
    vehicle_side, bridge_side = loopback_pair(kind, profile=profile or cfg.link.profile)
    bridge_t = bridge_side()
    sim = VehicleSim(cfg, world, vehicle_side, speedup=speedup, **vehicle_kw)
    runs: dict = {}
    thread = threading.Thread(target=lambda: runs.update(vehicle=sim.run()), name="vehicle-sim", daemon=True)
    try:
        live, link = run_bridge(
            cfg,
            bridge_t,
            out,
            data_dir=data_dir,
            kernel=kernel,
            clock_rate=speedup,
            max_wall_s=cfg.limits.max_time_s / speedup + 60,
            on_ready=lambda _: thread.start(),
        )
    finally:
        sim.stop()
        if thread.is_alive() or thread.ident is not None:
            thread.join(30)
        bridge_t.close()
        vehicle_side.close()
    return live, link, runs.get("vehicle")
