"""The console's missions for Foxglove: the same telemetry on a foxglove-sdk WebSocket server (Foxglove
opens ws://127.0.0.1:PORT live) and recorded to an MCAP file per mission (opened afterwards).

Topics: `/vehicle` (foxglove.LocationFix; frame_id `vehicle_<k>`), `/plan` and `/front` (foxglove.
GeoJSON: the start, waypoints and area; the delta_ref front, again every front step of mission time
in a world that changes in time), `/chlorophyll` (measured, filtered,
delta_ref, phase and branch) and `/gradient` (the estimated and, in simulation, true gradient as unit
east/north vectors, with the seek and follow terms), both JSON with a JSON schema.  Message times are
the mission's (UNIX ns from 00:00 UTC of the mission day plus mission time).
"""

from __future__ import annotations

import json
import math
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .session import RECORD_FIELDS

F = {name: k for k, name in enumerate(RECORD_FIELDS)}
_NUMBER = {"type": ["number", "null"]}
CHLOROPHYLL_SCHEMA = {
    "title": "bloomtrack.Chlorophyll",
    "type": "object",
    "properties": {
        "t_s": {"type": "number"},
        "vehicle": {"type": "integer"},
        "measured": _NUMBER,
        "filtered": _NUMBER,
        "delta_ref": _NUMBER,
        "phase": {"type": "string"},
        "branch": {"type": "string"},
    },
}
GRADIENT_SCHEMA = {
    "title": "bloomtrack.Gradient",
    "type": "object",
    "properties": {
        name: {"type": "object", "properties": {"east": _NUMBER, "north": _NUMBER}}
        for name in ("estimated", "true", "seek", "follow")
    }
    | {"t_s": {"type": "number"}, "vehicle": {"type": "integer"}},
}


def _schema(doc: dict):
    import foxglove

    return foxglove.Schema(name=doc["title"], encoding="jsonschema", data=json.dumps(doc).encode())


def plan_geojson(cfg) -> dict:
    """A mission plan as GeoJSON: the start, the waypoints (a line from the start) and the area."""
    p, features = cfg.plan, []
    start = (cfg.start.lon, cfg.start.lat)
    if None not in start:
        features.append(
            {
                "type": "Feature",
                "properties": {"name": "start"},
                "geometry": {"type": "Point", "coordinates": list(start)},
            }
        )
    if p.waypoints:
        line = ([list(start)] if None not in start else []) + [list(w) for w in p.waypoints]
        features.append(
            {
                "type": "Feature",
                "properties": {"name": "waypoints"},
                "geometry": {"type": "LineString", "coordinates": line},
            }
        )
    if p.area:
        ring = [list(v) for v in p.area] + [list(p.area[0])]
        features.append(
            {"type": "Feature", "properties": {"name": "area"}, "geometry": {"type": "Polygon", "coordinates": [ring]}}
        )
    return {"type": "FeatureCollection", "features": features}


def _vec(r, kx: str, ky: str) -> dict:
    return {"east": r[F[kx]], "north": r[F[ky]]}


class FoxgloveStream:
    """A foxglove-sdk WebSocket server on host:port (port 0: any free one) for the console's missions."""

    def __init__(self, host: str = "127.0.0.1", port: int = 8766, codes: dict | None = None) -> None:
        import foxglove
        from foxglove.channels import GeoJsonChannel, LocationFixChannel

        self.ctx = foxglove.Context()
        self.server = foxglove.start_server(name="bloomtrack", host=host, port=port, context=self.ctx)
        self.host, self.port = host, self.server.port
        self.vehicle = LocationFixChannel("/vehicle", context=self.ctx)
        self.plan = GeoJsonChannel("/plan", context=self.ctx)
        self.front = GeoJsonChannel("/front", context=self.ctx)
        self.chl = foxglove.Channel(
            "/chlorophyll", schema=_schema(CHLOROPHYLL_SCHEMA), message_encoding="json", context=self.ctx
        )
        self.gradient = foxglove.Channel(
            "/gradient", schema=_schema(GRADIENT_SCHEMA), message_encoding="json", context=self.ctx
        )
        self.codes = codes or {}
        self._lock = threading.Lock()
        self._mcap = None
        self._t0_ns = 0
        self._front_at, self._front_step_s, self._next_front_s = None, 900.0, math.inf

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def begin(
        self,
        mcap_path: Path,
        day: str,
        plan: dict,
        front: dict,
        front_at: Callable[[float], dict] | None = None,
        front_step_s: float = 900.0,
    ) -> None:
        """A mission starts: record it to mcap_path; send the plan and the front.  front_at(t): the front
        (GeoJSON) at mission time t of a world that changes in time, sent again every front_step_s of
        mission time as the records pass it."""
        import foxglove

        with self._lock:
            self._end_locked()
            self._mcap = foxglove.open_mcap(str(mcap_path), context=self.ctx)
            self._t0_ns = int(np.datetime64((day or "1970-01-01")[:10] + "T00:00:00", "ns").astype("int64"))
            self._front_at, self._front_step_s, self._next_front_s = front_at, float(front_step_s), front_step_s
        from foxglove.messages import GeoJson

        self.plan.log(GeoJson(geojson=json.dumps(plan)), log_time=self._t0_ns)
        self.front.log(GeoJson(geojson=json.dumps(front)), log_time=self._t0_ns)

    def record(self, rec: list) -> None:
        """One telemetry record (console.session.RECORD_FIELDS) on every topic (and the front, when it moved)."""
        from foxglove.messages import GeoJson, LocationFix, Timestamp

        t_ns = self._t0_ns + int(round(rec[F["t"]] * 1e9))
        if self._front_at is not None and rec[F["t"]] >= self._next_front_s:
            t_front = math.floor(rec[F["t"]] / self._front_step_s) * self._front_step_s
            self._next_front_s = t_front + self._front_step_s
            self.front.log(
                GeoJson(geojson=json.dumps(self._front_at(t_front))), log_time=self._t0_ns + int(t_front * 1e9)
            )
        stamp = Timestamp(t_ns // 1_000_000_000, t_ns % 1_000_000_000)
        self.vehicle.log(
            LocationFix(
                timestamp=stamp,
                frame_id=f"vehicle_{rec[F['vehicle']]}",
                latitude=rec[F["lat"]],
                longitude=rec[F["lon"]],
            ),
            log_time=t_ns,
        )
        phases, branches = self.codes.get("phases", []), self.codes.get("branches", [])
        common = {"t_s": rec[F["t"]], "vehicle": rec[F["vehicle"]]}
        self.chl.log(
            common
            | {
                "measured": rec[F["chl_measured"]],
                "filtered": rec[F["chl_filtered"]],
                "delta_ref": rec[F["delta_ref"]],
                "phase": phases[rec[F["phase"]]] if rec[F["phase"]] < len(phases) else str(rec[F["phase"]]),
                "branch": branches[rec[F["branch"]]] if rec[F["branch"]] < len(branches) else str(rec[F["branch"]]),
            },
            log_time=t_ns,
        )
        self.gradient.log(
            common
            | {
                "estimated": _vec(rec, "grad_est_x", "grad_est_y"),
                "true": _vec(rec, "grad_true_x", "grad_true_y"),
                "seek": _vec(rec, "seek_x", "seek_y"),
                "follow": _vec(rec, "follow_x", "follow_y"),
            },
            log_time=t_ns,
        )

    def end(self) -> None:
        """The mission is over: close its MCAP file (the server stays up for the next)."""
        with self._lock:
            self._end_locked()

    def _end_locked(self) -> None:
        if self._mcap is not None:
            self._mcap.close()
            self._mcap = None

    def close(self) -> None:
        self.end()
        self.server.stop()
