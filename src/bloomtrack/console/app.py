"""The operator console's web app (Starlette on uvicorn): the page, the map layers, plan validation and
files, missions run by the engine at a speed-up of real time, operator commands, replays of logs, and
one WebSocket stream of telemetry per session that any number of viewers share.

Security: every request must name this machine (Host: loopback or the bound host); anything that
changes state (plans, missions, commands) needs the access token in the X-Bloomtrack-Token header
and a same-origin Origin (when the browser sends one); without the token a browser may only watch.
"""

from __future__ import annotations

import asyncio
import json
import math
import re
import secrets
import threading
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from urllib.parse import urlsplit

from starlette.applications import Starlette
from starlette.middleware import Middleware
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from ..mission.config import MissionConfig, MissionConfigError
from ..mission.plan import RouteCheck, RouteError, apply_plan, plan_document, route_summary, validate_route
from .layers import MapLayers
from .session import MAX_SPEEDUP, MIN_SPEEDUP, RECORD_FIELDS, MissionSession, ReplaySession, code_tables

STATIC = Path(__file__).with_name("static")
TOKEN_HEADER = "x-bloomtrack-token"
NAME_RE = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
COMMAND_KINDS = ("pause", "resume", "abort", "set_delta_ref", "set_gains", "set_plan", "speedup")
BATCH_MAX = 2000  # records per WebSocket message (a replay arrives in a few messages)
HEARTBEAT_S = 0.5  # a viewer hears of the session's state at least this often
MAX_BODY_BYTES = 1_000_000
LOOPBACK = ("127.0.0.1", "localhost", "::1")


@dataclass
class Console:
    """What the app serves: the base config, the world and its layers, the kernel, where outputs go."""

    cfg: MissionConfig
    world: object
    layers: MapLayers
    kernel: object
    out: Path
    data_dir: Path | None = None
    token: str | None = None  # None: no token, control is open (loopback only)
    log_dirs: list[Path] = field(default_factory=list)  # recorded logs to offer for replay
    foxglove: object | None = None  # a foxglove_stream.FoxgloveStream: missions also go to Foxglove
    prior: object | None = None  # the previous days' mean (a Field): the live bloom map's prior mean
    base_map: object | None = None  # a basemap.BaseMap: an offline chart under the data's layers
    sessions: dict = field(default_factory=dict)
    bloom_maps: dict = field(default_factory=dict)  # session name -> console.bloom.SessionBloomMap
    _bloom_renders: dict = field(default_factory=dict)  # (session, layer) -> (records seen, bytes)
    _listeners: dict = field(default_factory=dict)  # session name -> set of asyncio.Event
    _lock: threading.Lock = field(default_factory=threading.Lock)

    # ------------------------------------------------------------------ plans
    def plan_config(self, doc: dict, source: str = "console plan") -> MissionConfig:
        """The base config with a plan document merged over it, validated against the chart."""
        return self.plan_check(doc, source)[0]

    def plan_check(self, doc: dict, source: str = "console plan") -> tuple[MissionConfig, RouteCheck]:
        """The base config with a plan document merged over it, and its route checked whole (validate_route)."""
        if not isinstance(doc, dict):
            raise MissionConfigError(f"{source}: expected a plan document {{plan: {{...}}, limits: {{...}}}}")
        from ..mission.pipeline import world_settings

        cfg = apply_plan(doc, self.cfg, source)
        old, new = world_settings(self.cfg)["environment"], world_settings(cfg)["environment"]
        changed = [k for k in new if new[k] != old[k]]
        if changed:  # the console's world was loaded once, at its start
            raise MissionConfigError(
                f"{source}: environment.{', '.join(changed)}: the console's world is loaded at its start; "
                "start the console with this setting (--set) to fly it"
            )
        return cfg, validate_route(cfg, self.world.chart(), source)

    def prior_value(self):
        """(x, y) in the world's frame -> the previous days' mean there (NaN off it), for the track coloured by
        measured vs prior; a prior in another frame is read through lon/lat."""
        prior, frame = self.prior, self.world.frame
        if prior is None:
            return None
        if prior.frame == frame:
            return prior.value_at
        return lambda x, y: prior.value_at(*prior.frame.to_xy_scalar(*frame.to_lonlat_scalar(x, y)))

    def plans_dir(self) -> Path:
        d = self.out / "plans"
        d.mkdir(parents=True, exist_ok=True)
        return d

    # ------------------------------------------------------------------ the live bloom map
    def bloom_layer(self, name: str, layer: str) -> bytes:
        """A session's bloom map as `layer` (BLOOM_LAYERS), rendered again only when samples came in."""
        from . import bloom

        session = self.sessions.get(name)
        if session is None:
            raise KeyError(f"no session {name!r}")
        if self.prior is None:
            raise MissionConfigError(f"{self.cfg.data.world}: no day before data.day: the bloom map has no prior")
        if self.kernel is None:
            raise MissionConfigError("the bloom map needs a kernel: set data.kernel (this config's estimator has none)")
        with self._lock:
            if name not in self.bloom_maps:
                base = self.world.base
                self.bloom_maps[name] = bloom.SessionBloomMap(
                    self.prior, self.kernel.kernel, self.cfg.sensor.noise_std, self.layers.bounds, base
                )
        records = session.telemetry.records
        n = len(records)
        seen = self._bloom_renders.get((name, layer))
        if seen is not None and seen[0] == n:
            return seen[1]
        bmap = self.bloom_maps[name].current(records[:n])
        level = self.layers.level
        if layer == "mean.png":
            data = bloom.mean_png(bmap, self.layers.scale)
        elif layer == "std.png":
            data = bloom.std_png(bmap, self.kernel.variance)
        elif layer == "front.geojson":
            data = json.dumps(bloom.front_of(bmap, level, self.world.frame, self.kernel.variance)).encode()
        else:
            data = bloom.netcdf_bytes(bmap, level)
        self._bloom_renders[(name, layer)] = (n, data)
        return data

    # ------------------------------------------------------------------ sessions
    def active_mission(self) -> MissionSession | None:
        for s in self.sessions.values():
            if isinstance(s, MissionSession) and s.alive:
                return s
        return None

    def start_mission(self, cfg: MissionConfig, speedup: float | None, loop) -> MissionSession:
        from ..mission.pipeline import run_pipeline

        with self._lock:
            if (active := self.active_mission()) is not None:
                raise MissionConfigError(_busy(active))
            name = time.strftime("mission-%Y%m%dT%H%M%S") + f"-{len(self.sessions):03d}"
            out = self.out / "missions" / name
            if cfg.fleet.vehicles > 1:  # a fleet: every vehicle's steps in one stream, by vehicle index
                from ..mission.fleet import run_fleet

                def run(session):
                    return run_fleet(cfg, out, data_dir=self.data_dir, kernel=self.kernel, world=self.world,
                                     vehicle_hooks=session.vehicle_hooks)  # fmt: skip

                logdir = out / "vehicle_0" / "log"
            else:

                def run(hooks):
                    return run_pipeline(
                        cfg, out, data_dir=self.data_dir, world=self.world, kernel=self.kernel, hooks=hooks
                    )

                logdir = out / "log"
            session = MissionSession(
                name,
                run,
                self.world.frame,
                lambda x, y: tuple(self.world.gradient([[x, y]])[0]),
                logdir,
                speedup=speedup,
                vehicles=cfg.fleet.vehicles,
                prior_value=self.prior_value(),
            )
            return self._begin(session, loop, cfg, out / "mission.mcap")

    def attach_live(self, name: str, run, logdir: Path, loop=None) -> MissionSession:
        """A mission on a live vehicle (a bridge) as a session: run(hooks) drives it (e.g. run_bridge(...,
        hooks=hooks)); the vehicle sets the pace, there is no truth; viewers and commands as for a simulation."""
        with self._lock:
            if (active := self.active_mission()) is not None:
                raise MissionConfigError(_busy(active))
            session = MissionSession(
                name, run, self.world.frame, None, logdir, speedup=None, live=True, prior_value=self.prior_value()
            )
            return self._begin(session, loop, self.cfg, Path(logdir).parent / "mission.mcap")

    def _begin(self, session: MissionSession, loop, cfg: MissionConfig, mcap: Path) -> MissionSession:
        from .session import route_document

        session.route = route_document(cfg)
        if self.foxglove is not None:  # the same records on the Foxglove server, and to the mission's MCAP
            mcap.parent.mkdir(parents=True, exist_ok=True)
            from .foxglove_stream import plan_geojson

            front_at = None
            if self.world.changes_in_time:  # a moving front: the stream sends it again every front step
                front_at = partial(front_of_time, self.world, self.layers.level)
            self.foxglove.begin(
                mcap, cfg.data.day, plan_geojson(cfg), self.layers.front, front_at, cfg.environment.field_front_step_s
            )
            session.telemetry.listeners.append(self.foxglove.record)
            session.on_end.append(self.foxglove.end)
        if loop is not None:  # else the first viewer's stream watches it (a session begun off the app's loop)
            self._watch(session, loop)
        self.sessions[session.name] = session
        session.start()
        return session

    def open_replay(self, key: str, loop) -> ReplaySession:
        logs = self.logs()
        if key not in logs:
            raise MissionConfigError(f"replay: no log {key!r}; known: {', '.join(sorted(logs)) or 'none'}")
        name = "replay-" + key.replace("/", "_")
        if name not in self.sessions:
            prior = None if self.prior is None else (self.cfg.data.world, self.cfg.data.day, self.prior)
            self.sessions[name] = ReplaySession(name, logs[key], prior=prior)
        return self.sessions[name]

    def logs(self) -> dict[str, Path]:
        """Finished logs (a trajectory.nc beside a meta.json), by a key relative to where they were found."""
        found = {}
        for base, prefix in [(self.out / "missions", "")] + [(d, f"{d.name}/") for d in self.log_dirs]:
            if not base.is_dir():
                continue
            for nc in sorted(base.glob("**/trajectory.nc")):
                if (nc.parent / "meta.json").exists() and len(nc.relative_to(base).parts) <= 4:
                    found[prefix + str(nc.parent.relative_to(base))] = nc.parent
        return found

    def _watch(self, session: MissionSession, loop) -> None:
        """Wake the session's viewers (on the event loop) when a record arrives, at most every 10 ms."""
        events: set = set()
        self._listeners[session.name] = events
        last = [0.0]

        def wake() -> None:
            for ev in list(events):
                ev.set()

        def on_append(_record) -> None:
            now = time.monotonic()
            if now - last[0] >= 0.01:  # a record left unannounced goes with the next heartbeat
                last[0] = now
                loop.call_soon_threadsafe(wake)

        session.telemetry.listeners.append(on_append)

    def stop_all(self) -> None:
        for s in self.sessions.values():
            if isinstance(s, MissionSession):
                s.stop()
        if self.foxglove is not None:
            self.foxglove.close()
            self.foxglove = None


def _busy(active: MissionSession) -> str:
    """Why a new mission cannot start: one is running, or the last one is still writing its log's outputs."""
    if active.state == "finishing":
        return f"the last mission ({active.name}) is still finishing: its report and maps are being written"
    return "a mission is already running: abort it or wait for its end"


# ---------------------------------------------------------------------------------------------- requests
def _error(status: int, text: str) -> JSONResponse:
    return JSONResponse({"ok": False, "error": text}, status_code=status)


def _same_origin(headers) -> bool:
    origin = headers.get("origin")
    if origin is None:  # not a browser's cross-site request (curl, a script, a same-origin GET)
        return True
    return urlsplit(origin).netloc == headers.get("host", "")


def _may_control(console: Console, request: Request, token: bool = True) -> str | None:
    """None if the request may change state (token: if it needs the token), else why not."""
    if not _same_origin(request.headers):
        return f"cross-origin request from {request.headers.get('origin')!r} refused"
    if console.token is None or not token:
        return None
    given = request.headers.get(TOKEN_HEADER, "")
    if not secrets.compare_digest(given.encode(), console.token.encode()):
        return "control needs the access token (the URL printed by 'bloomtrack serve'); this page may only watch"
    return None


async def _json_body(request: Request):
    body = await request.body()
    if len(body) > MAX_BODY_BYTES:
        raise MissionConfigError(f"request body of {len(body)} bytes: at most {MAX_BODY_BYTES}")
    try:
        return json.loads(body or b"null")
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise MissionConfigError(f"request body: not valid JSON ({exc})") from None


def _posted(token: bool):
    """A POST endpoint: origin (and with token=True the token) checked, bad input answered as 422 with the
    reason.  Everything that changes state needs the token; a check that changes nothing does not."""

    def wrap(handler):
        async def run(request: Request):
            console: Console = request.app.state.console
            why = _may_control(console, request, token)
            if why is not None:
                return _error(403, why)
            try:
                return await handler(request, console, await _json_body(request))
            except (MissionConfigError, ValueError, TypeError) as exc:
                return _error(422, str(exc))

        return run

    return wrap


_controlled = _posted(token=True)


async def index(request: Request):
    return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})


async def info(request: Request):
    console: Console = request.app.state.console
    lay = console.layers
    return JSONResponse(
        {
            "mission_day": lay.mission_day,
            "days": lay.days,
            "bounds": lay.bounds,
            "scale": lay.scale,
            "level": lay.level,
            "plan": plan_document(console.cfg),
            "codes": code_tables(),
            "fields": list(RECORD_FIELDS),
            "speedup": {"min": MIN_SPEEDUP, "max": MAX_SPEEDUP},
            "control": _may_control(console, request) is None,
            "token_required": console.token is not None,
            "base_map": None
            if console.base_map is None
            else {"name": console.base_map.name, "bounds": console.base_map.bounds},
            # a front that moves (a drift, a tide, interpolated images): the page fetches it this often
            "front_step_s": console.cfg.environment.field_front_step_s if console.world.changes_in_time else None,
            # the vehicle's health limits: the battery budget (Wh; none: no budget) and the fix age that aborts
            "health": {
                "energy_wh": console.cfg.limits.energy_wh,
                "max_fix_age_s": console.cfg.limits.max_fix_age_s,
                "max_sample_gap_s": console.cfg.limits.max_sample_gap_s,
            },
        }
    )


async def base_map(request: Request):
    bm = request.app.state.console.base_map
    if bm is None:
        return _error(404, "no base map: bloomtrack serve --base-map IMAGE (a PNG or JPEG with its world file)")
    return Response(bm.data, media_type=bm.media_type, headers={"Cache-Control": "max-age=3600"})


async def layer_png(request: Request):
    lay: MapLayers = request.app.state.console.layers
    day = request.path_params["day"]
    if day not in lay.pngs:
        return _error(404, f"no layer for day {day!r}; days: {', '.join(lay.days)}")
    return Response(lay.pngs[day], media_type="image/png", headers={"Cache-Control": "max-age=3600"})


def front_of_time(world, level: float, t: float | None) -> dict:
    """The front (GeoJSON) at `level`; of a world that changes in time, at mission time t (on a copy: the running
    mission keeps its own time on the console's world)."""
    from .layers import front_geojson as to_geojson

    if t is not None and world.changes_in_time:
        world = world.copy()
        world.set_time(t)
    return to_geojson([line.lonlat for line in world.front(level)], level, t)


def _query_number(request: Request, key: str, low: float, high: float, wants: str) -> float | None:
    text = request.query_params.get(key)
    if text is None:
        return None
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and low <= v <= high):
        raise MissionConfigError(f"front.geojson: {key} = {text!r}; expected {wants}")
    return v


async def coastline_geojson(request: Request):
    """The coastline: the edge of the data's land mask (console.layers.coastline_geojson)."""
    return JSONResponse(request.app.state.console.layers.coastline)


async def front_geojson(request: Request):
    """The front (the world's level set) at the console's delta_ref, or ?level=MG_M3 (an operator's new
    delta_ref); ?t=SECONDS: at that mission time, for a world that changes in time."""
    console: Console = request.app.state.console
    try:
        t = _query_number(request, "t", 0.0, 10 * 86_400.0, "mission seconds in [0, 864000]")
        level = _query_number(request, "level", 1e-6, 1e4, "a chlorophyll level in mg m-3, in (0, 10000]")
    except MissionConfigError as exc:
        return _error(422, str(exc))
    moving = t is not None and console.world.changes_in_time
    if not moving and level in (None, console.layers.level):
        return JSONResponse(console.layers.front)
    level = console.layers.level if level is None else level
    return JSONResponse(await asyncio.to_thread(front_of_time, console.world, level, t if moving else None))


@_posted(token=False)
async def plan_validate(request: Request, console: Console, doc):
    """The plan checked whole: accepted with its legs' length, time and energy, or refused with the point or
    leg that cannot be flown ("bad": {kind, index}, index into the start-then-waypoints route)."""
    try:
        cfg, check = console.plan_check(doc)
    except RouteError as exc:
        return JSONResponse(
            {"ok": False, "error": str(exc), "bad": {"kind": exc.kind, "index": exc.index}}, status_code=422
        )
    summary = route_summary(cfg, check)
    return JSONResponse(
        {"ok": True, "plan": plan_document(cfg), "route": summary, "text": f"plan accepted: {summary['text']}"}
    )


@_controlled
async def plan_save(request: Request, console: Console, body):
    if not isinstance(body, dict) or not NAME_RE.match(str(body.get("name", ""))):
        raise MissionConfigError("plan save: expected {name: letters, digits, '_', '-' or '.', plan: {...}}")
    cfg = console.plan_config(body.get("plan"))
    path = console.plans_dir() / f"{body['name']}.json"
    path.write_text(json.dumps(plan_document(cfg), indent=2))
    return JSONResponse({"ok": True, "text": f"saved {path.name}", "file": path.name})


async def plans_list(request: Request):
    console: Console = request.app.state.console
    return JSONResponse({"plans": sorted(p.stem for p in console.plans_dir().glob("*.json"))})


async def plan_load(request: Request):
    console: Console = request.app.state.console
    name = request.path_params["name"]
    path = console.plans_dir() / f"{name}.json"
    if not NAME_RE.match(name) or not path.exists():
        return _error(404, f"no saved plan {name!r}")
    from ..mission.plan import load_plan

    try:
        cfg = load_plan(path, console.cfg)
    except MissionConfigError as exc:
        return _error(422, str(exc))
    return JSONResponse({"ok": True, "plan": plan_document(cfg)})


@_controlled
async def mission_start(request: Request, console: Console, body):
    if not isinstance(body, dict):
        raise MissionConfigError("mission start: expected {plan: {...}, speedup: number}")
    cfg = console.plan_config(body.get("plan") or plan_document(console.cfg))
    speedup = float(body.get("speedup", 10.0))
    if not (MIN_SPEEDUP <= speedup <= MAX_SPEEDUP):
        raise MissionConfigError(f"speedup = {speedup:g}: expected {MIN_SPEEDUP:g} to {MAX_SPEEDUP:g}")
    session = console.start_mission(cfg, speedup, asyncio.get_running_loop())
    return JSONResponse({"ok": True, "session": session.name, "status": session.status()})


@_controlled
async def mission_command(request: Request, console: Console, body):
    session = console.sessions.get(request.path_params["name"])
    if not isinstance(session, MissionSession):
        return _error(404, f"no mission {request.path_params['name']!r}")
    if not isinstance(body, dict) or body.get("kind") not in COMMAND_KINDS:
        raise MissionConfigError(f"command: expected {{kind: one of {', '.join(COMMAND_KINDS)}, value}}")
    ok, text = await asyncio.to_thread(session.command, body["kind"], body.get("value"))
    return JSONResponse({"ok": ok, "accepted": ok, "text": text}, status_code=200 if ok else 409)


@_posted(token=False)  # watching a finished log changes nothing
async def replay_open(request: Request, console: Console, body):
    if not isinstance(body, dict) or not isinstance(body.get("log"), str):
        raise MissionConfigError("replay: expected {log: a key from /api/logs}")
    session = await asyncio.to_thread(console.open_replay, body["log"], asyncio.get_running_loop())
    return JSONResponse({"ok": True, "session": session.name, "status": session.status()})


async def sessions_list(request: Request):
    console: Console = request.app.state.console
    return JSONResponse({"sessions": [s.status() for s in console.sessions.values()]})


async def logs_list(request: Request):
    return JSONResponse({"logs": sorted(request.app.state.console.logs())})


async def session_records(request: Request):
    console: Console = request.app.state.console
    session = console.sessions.get(request.path_params["name"])
    if session is None:
        return _error(404, f"no session {request.path_params['name']!r}")
    try:
        since = max(0, int(request.query_params.get("since", "0")))
    except ValueError:
        return _error(422, "since: expected a record index")
    records, n = session.telemetry.since(since)
    return JSONResponse({"records": records, "next": n, "alarms": session.telemetry.alarms, "status": session.status()})


DOWNLOADS = {
    "trajectory.nc": ("log", "trajectory.nc"),
    "metrics.json": ("", "metrics.json"),
    "report.md": ("", "report.md"),
}


async def download(request: Request):
    console: Console = request.app.state.console
    session = console.sessions.get(request.path_params["name"])
    what = request.path_params["file"]
    if session is None or what not in DOWNLOADS:
        return _error(404, f"no download {what!r}; files: {', '.join(DOWNLOADS)}")
    sub, fname = DOWNLOADS[what]
    path = (session.logdir if sub == "log" else session.logdir.parent) / fname
    if not path.exists():
        return _error(404, f"{fname} is not written yet (it is, at the end of the mission)")
    return FileResponse(path, filename=f"{session.name}-{fname}")


BLOOM_LAYERS = {
    "mean.png": "image/png",
    "std.png": "image/png",
    "front.geojson": "application/geo+json",
    "bloom_map.nc": "application/x-netcdf",
}


async def bloom_layer(request: Request):
    """A session's live bloom map: the posterior (mean.png), its std (std.png), its front (front.geojson), or
    all of it as CF NetCDF (bloom_map.nc)."""
    console: Console = request.app.state.console
    name, layer = request.path_params["name"], request.path_params["layer"]
    if layer not in BLOOM_LAYERS:
        return _error(404, f"no bloom map layer {layer!r}; layers: {', '.join(BLOOM_LAYERS)}")
    try:
        data = await asyncio.to_thread(console.bloom_layer, name, layer)
    except KeyError as e:
        return _error(404, str(e.args[0]))
    except MissionConfigError as e:
        return _error(409, str(e))
    headers = {"Cache-Control": "no-store"}
    if layer == "bloom_map.nc":
        headers["Content-Disposition"] = f'attachment; filename="{name}-bloom_map.nc"'
    return Response(data, media_type=BLOOM_LAYERS[layer], headers=headers)


async def stream(ws: WebSocket):
    """Telemetry of one session from record `since` on, then as it comes; a heartbeat of status."""
    console: Console = ws.app.state.console
    if not _same_origin(ws.headers):
        await ws.close(code=1008)
        return
    await ws.accept()
    name = ws.query_params.get("session", "")
    session = console.sessions.get(name)
    if session is None:
        await ws.send_json({"type": "error", "error": f"no session {name!r}"})
        await ws.close()
        return
    try:
        k = max(0, int(ws.query_params.get("since", "0")))
    except ValueError:
        k = 0
    alarms_sent = 0
    event = asyncio.Event()
    if name not in console._listeners and isinstance(session, MissionSession):
        console._watch(session, asyncio.get_running_loop())
    listeners = console._listeners.get(name)
    if listeners is not None:
        listeners.add(event)
    receiver = asyncio.create_task(_drain(ws))  # notices a closed socket; ignores what the client says
    try:
        while not receiver.done():
            records, n = session.telemetry.since(k)
            alarms = session.telemetry.alarms[alarms_sent:]
            for j in range(0, max(len(records), 1), BATCH_MAX):
                await ws.send_json(
                    {
                        "type": "batch",
                        "from": k + j,
                        "records": records[j : j + BATCH_MAX],
                        "alarms": alarms if j == 0 else [],
                        "status": session.status(),
                    }
                )
            k, alarms_sent = n, alarms_sent + len(alarms)
            event.clear()
            if len(session.telemetry.records) > k:
                continue
            waiter = asyncio.ensure_future(event.wait())
            await asyncio.wait({waiter, receiver}, timeout=HEARTBEAT_S, return_when=asyncio.FIRST_COMPLETED)
            waiter.cancel()
    except (WebSocketDisconnect, RuntimeError, ConnectionError):
        pass  # the viewer went away; the mission goes on
    finally:
        receiver.cancel()
        if listeners is not None:
            listeners.discard(event)


async def _drain(ws: WebSocket) -> None:
    try:
        while True:
            msg = await ws.receive()
            if msg["type"] == "websocket.disconnect":
                return
    except (WebSocketDisconnect, RuntimeError):
        return


def create_app(console: Console, host: str = "127.0.0.1") -> Starlette:
    """The ASGI app for a console."""
    routes = [
        Route("/", index),
        Route("/api/info", info),
        Route("/api/layer/{day}.png", layer_png),
        Route("/api/basemap", base_map),
        Route("/api/front.geojson", front_geojson),
        Route("/api/coastline.geojson", coastline_geojson),
        Route("/api/plan/validate", plan_validate, methods=["POST"]),
        Route("/api/plans", plans_list),
        Route("/api/plans", plan_save, methods=["POST"]),
        Route("/api/plans/{name}", plan_load),
        Route("/api/mission/start", mission_start, methods=["POST"]),
        Route("/api/sessions", sessions_list),
        Route("/api/sessions/{name}/records", session_records),
        Route("/api/sessions/{name}/command", mission_command, methods=["POST"]),
        Route("/api/sessions/{name}/download/{file}", download),
        Route("/api/sessions/{name}/bloom/{layer}", bloom_layer),
        Route("/api/logs", logs_list),
        Route("/api/replay", replay_open, methods=["POST"]),
        WebSocketRoute("/ws", stream),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ]
    # the Host header must name this server (no DNS rebinding); bound to every address, any name of it
    hosts = ["*"] if host in ("0.0.0.0", "::") else sorted({*LOOPBACK, host, "testserver"})
    app = Starlette(routes=routes, middleware=[Middleware(TrustedHostMiddleware, allowed_hosts=hosts)])
    app.state.console = console
    return app


class ServerThread:
    """uvicorn serving an app in a thread (tests, benchmarks): `with ServerThread(app) as srv: srv.url`."""

    def __init__(self, app, host: str = "127.0.0.1", port: int = 0) -> None:
        import uvicorn

        self.server = uvicorn.Server(uvicorn.Config(app, host=host, port=port, log_level="warning"))
        self.thread = threading.Thread(target=self.server.run, name="console-server", daemon=True)
        self.host = host

    def __enter__(self) -> ServerThread:
        self.thread.start()
        deadline = time.monotonic() + 20.0
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("the console server did not start")
            time.sleep(0.02)
        return self

    @property
    def url(self) -> str:
        port = self.server.servers[0].sockets[0].getsockname()[1]
        return f"http://{self.host}:{port}"

    def __exit__(self, *exc) -> None:
        self.server.should_exit = True
        self.thread.join(15.0)


def access_token(token: str | None, no_token: bool = False, host: str = "127.0.0.1") -> str | None:
    """The console's access token: the one given (16 characters at least), none with no_token (on loopback only),
    else a random one."""
    import secrets

    if no_token and token:
        raise MissionConfigError("--token and --no-token: give one of them")
    if no_token and host not in LOOPBACK:
        raise MissionConfigError(
            f"--host {host} with --no-token: a console reachable from other machines needs a token"
        )
    if token is not None and len(token) < 16:
        raise MissionConfigError("--token: at least 16 characters")
    return None if no_token else (token or secrets.token_urlsafe(24))


def build_console(
    cfg: MissionConfig,
    out: Path,
    *,
    data_dir: Path | None = None,
    token: str | None = None,
    log_dirs: list[Path] | None = None,
    progress=None,
    base_map: Path | None = None,
) -> Console:
    """Load the world, its layers and the kernel (trained once, here, when the config names none); base_map: an
    offline chart (console.basemap: a PNG or JPEG in lon/lat with its world file) under the layers."""
    from ..data.loader import open_chlorophyll
    from ..mission.assembly import kernel_for
    from ..mission.pipeline import load_world, resolve
    from ..mission.worlds import prior_mean
    from ..outputs import check_output_dir
    from .basemap import load_base_map
    from .layers import build_layers

    out = check_output_dir(out)
    chart = load_base_map(base_map) if base_map is not None else None  # a bad image fails before the world loads
    if cfg.trial.enabled:
        raise MissionConfigError("the console runs simulated missions on a map: trial.enabled must be false")
    world = load_world(cfg, data_dir)
    validate_route(cfg, world.chart(), "start and plan")
    da = open_chlorophyll(resolve(cfg.data.world, data_dir))
    day = cfg.data.day or str(da["time"].values[-1])[:10]
    lines = [line.lonlat for line in world.front(cfg.control.delta_ref)]
    layers = build_layers(da, day, lines, cfg.control.delta_ref)
    # the missions' kernel, and the bloom map's: the config's whenever it names one
    kernel = kernel_for(
        cfg, data_dir, world, needed=cfg.needs_kernel() or bool(cfg.data.kernel), save_to=out / "kernel.json",
        on_kernel=(lambda stage, p: progress(*p) if stage == "fit" else None) if progress else None,
    )  # fmt: skip
    prior = prior_mean(cfg, data_dir, world)  # the live bloom map's prior (None: no earlier day in the file)
    return Console(
        cfg, world, layers, kernel, out, data_dir=data_dir, token=token, log_dirs=list(log_dirs or []), prior=prior,
        base_map=chart,
    )  # fmt: skip
