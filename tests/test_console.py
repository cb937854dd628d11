"""The operator console: its API in-process, and the page end to end in a real headless Chromium
(Debian's chromium, driven by Playwright), on the real 17 April 2021 OLCI day.  Every server binds to
127.0.0.1 and is stopped; every wait is bounded."""

from __future__ import annotations

import json
import os
import re
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from bloomtrack.console.session import RECORD_FIELDS
from bloomtrack.mission.config import load_config
from bloomtrack.netcdf import NETCDF_LOCK
from conftest import OLCI_KERNEL, REAL_DATA_DIR, open_page, records, wait_for

ROOT = Path(__file__).resolve().parents[1]
TOKEN = "test-token-0123456789abcdef"
WATER = [(20.93, 61.49), (20.97, 61.50)]  # lon, lat: sea off Pori
LAND = (21.70, 61.492)
ACROSS = [(21.45, 61.495), (21.58, 61.495)]  # at sea both, with land between (21.485-21.555 E)
ARTIFACTS = Path(os.environ.get("BLOOMTRACK_ARTIFACTS", ROOT / "out" / "test-artifacts"))


@pytest.fixture(scope="module")
def console(real_files, tmp_path_factory):
    from bloomtrack.console.app import build_console

    out = tmp_path_factory.mktemp("console")
    OLCI_KERNEL.save(out / "olci_kernel.json")
    cfg = load_config(
        ROOT / "configs" / "paper_mission.toml",
        [f'data.kernel="{out / "olci_kernel.json"}"', "limits.max_time_s=3600.0"],  # every test aborts it
    )
    con = build_console(cfg, out, data_dir=REAL_DATA_DIR, token=TOKEN)
    yield con
    con.stop_all()


@pytest.fixture
def client(console):
    from starlette.testclient import TestClient

    from bloomtrack.console.app import create_app

    with TestClient(create_app(console), headers={"X-Bloomtrack-Token": TOKEN}) as c:
        yield c
    console.stop_all()


def plan(start=WATER[0], waypoints=(), **kw) -> dict:
    return {"plan": {"start": list(start), "bearing_deg": 90.0, "waypoints": [list(w) for w in waypoints], **kw}}


# ------------------------------------------------------------------------------------------------ API
def test_info_and_layers(client, console):
    info = client.get("/api/info").json()
    assert info["mission_day"] == "2021-04-17" and info["days"][-1] == "2021-04-17"
    assert len(info["days"]) == 4 and info["control"] is True and info["level"] == 7.45
    (s, w), (n, e) = info["bounds"]
    assert 61.3 < s < 61.4 and 62.0 < n < 62.2 and 20.5 < w < 20.7 and 21.7 < e < 21.9
    png = client.get("/api/layer/2021-04-17.png")
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"
    assert client.get("/api/layer/2021-05-01.png").status_code == 404
    front = client.get("/api/front.geojson").json()
    coords = np.array([c for f in front["features"] for c in f["geometry"]["coordinates"]])
    assert len(coords) > 100 and np.all((coords[:, 0] > w) & (coords[:, 0] < e))
    # the front on the map is the world's own level set: the field there is delta_ref
    x, y = console.world.frame.to_xy(coords[::50, 0], coords[::50, 1])
    values = console.world.value(np.column_stack([x, y]))
    assert np.nanmedian(np.abs(values - 7.45)) < 0.05
    # the coastline: the land mask's edge, between land and water cells (within one 300 m cell of land)
    coast = client.get("/api/coastline.geojson").json()
    pts = np.array([c for f in coast["features"] for c in f["geometry"]["coordinates"]])
    assert len(coast["features"]) > 10 and len(pts) > 500
    chart = console.world.chart()
    near = [chart.distance_to_land(lon, lat) for lon, lat in pts[::20]]
    assert max(near) <= 450.0 and sum(chart.land_at_lonlat(lon, lat) == "water" for lon, lat in pts[::20]) > 5


def test_plan_rules_are_the_plan_files(client, console, tmp_path):
    ok = client.post("/api/plan/validate", json=plan(waypoints=WATER))
    assert ok.status_code == 200 and ok.json()["text"].startswith("plan accepted: 2 leg(s), ")
    route = ok.json()["route"]  # start, WATER[0], WATER[1]: the legs' length, time and energy at cruise speed
    assert len(route["legs_m"]) == 2 and route["time_s"] == pytest.approx(route["length_m"] / 1.0, rel=1e-3)
    land = client.post("/api/plan/validate", json=plan(waypoints=[WATER[0], LAND]))
    assert land.status_code == 422
    assert land.json()["error"] == f"plan.waypoints[1] = [{LAND[0]}, {LAND[1]}] is on land: the plan is rejected"
    assert land.json()["bad"] == {"kind": "point", "index": 2}  # start, waypoints[0], waypoints[1]
    across = client.post("/api/plan/validate", json=plan(waypoints=[ACROSS[0], ACROSS[1]]))
    assert across.status_code == 422 and across.json()["bad"] == {"kind": "leg", "index": 1}
    assert across.json()["error"].startswith("the leg plan.waypoints[0] -> plan.waypoints[1] is on land at [")
    bad = client.post("/api/plan/validate", json={"plan": {"start": [20.93, 61.49], "bogus": 1}})
    assert bad.status_code == 422 and "unknown key plan.bogus" in bad.json()["error"]
    area = client.post(
        "/api/plan/validate", json=plan(area=[[21.0, 61.48], [21.1, 61.48], [21.1, 61.55], [21.0, 61.55]])
    )
    assert area.status_code == 422 and "outside plan.area" in area.json()["error"]
    assert client.post("/api/plan/validate", content=b"{not json").status_code == 422
    # the world is the console's: a plan that would move the field is refused, one with a vehicle current is not
    drift = client.post("/api/plan/validate", json={**plan(), "environment": {"field_drift_m_s": 0.2}})
    assert drift.status_code == 422 and "environment.field_drift_m_s" in drift.json()["error"]
    current = client.post("/api/plan/validate", json={**plan(), "environment": {"current_m_s": 0.1}})
    assert current.status_code == 200
    # saved as a plan file that `bloomtrack mission --plan` reads back to the same route
    saved = client.post("/api/plans", json={"name": "two-legs", "plan": plan(waypoints=WATER, delta_ref=7.0)})
    assert saved.status_code == 200
    assert client.get("/api/plans").json()["plans"] == ["two-legs"]
    from bloomtrack.mission.plan import load_plan

    cfg = load_plan(console.out / "plans" / "two-legs.json", console.cfg)
    assert cfg.plan.waypoints == tuple(WATER) and cfg.control.delta_ref == 7.0
    back = client.get("/api/plans/two-legs").json()["plan"]["plan"]
    assert back["waypoints"] == [list(w) for w in WATER] and back["delta_ref"] == 7.0
    assert client.post("/api/plans", json={"name": "../evil", "plan": plan()}).status_code == 422
    assert client.get("/api/plans/..%2Fevil").status_code == 404


def test_control_needs_token_and_same_origin(client, console):
    from starlette.testclient import TestClient

    from bloomtrack.console.app import create_app

    before = set(console.sessions)
    with TestClient(create_app(console)) as anonymous:
        assert anonymous.get("/api/info").json()["control"] is False
        r = anonymous.post("/api/mission/start", json={"plan": plan(), "speedup": 10})
        assert r.status_code == 403 and "access token" in r.json()["error"]
        wrong = anonymous.post("/api/plans", json={"name": "p", "plan": plan()}, headers={"X-Bloomtrack-Token": "x"})
        assert wrong.status_code == 403
        assert anonymous.post("/api/plan/validate", json=plan()).status_code == 200  # a check changes nothing
        assert anonymous.get("/api/sessions").status_code == 200  # watching is open
    cross = client.post("/api/plan/validate", json=plan(), headers={"Origin": "http://evil.example"})
    assert cross.status_code == 403 and "cross-origin" in cross.json()["error"]
    assert client.get("/api/info", headers={"Host": "evil.example"}).status_code == 400  # DNS rebinding
    assert set(console.sessions) == before  # nothing was started


def test_mission_commands_abort_and_stream(client, console):
    r = client.post("/api/mission/start", json={"plan": plan(), "speedup": 1001})
    assert r.status_code == 422 and "speedup" in r.json()["error"]
    r = client.post("/api/mission/start", json={"plan": plan(), "speedup": 200})
    assert r.status_code == 200
    name = r.json()["session"]
    session = console.sessions[name]
    again = client.post("/api/mission/start", json={"plan": plan(), "speedup": 200})
    assert again.status_code == 422 and "already running" in again.json()["error"]
    wait_for(lambda: len(session.telemetry.records) > 20, what="20 steps")
    url = f"/api/sessions/{name}/command"
    refused = client.post(url, json={"kind": "set_delta_ref", "value": -1})
    assert refused.status_code == 409 and "delta_ref" in refused.json()["text"]
    assert client.post(url, json={"kind": "rm -rf"}).status_code == 422
    ok = client.post(url, json={"kind": "set_delta_ref", "value": 7.2})
    assert ok.status_code == 200 and ok.json()["text"] == "operator: delta_ref = 7.2"
    wait_for(
        lambda: session.telemetry.records[-1][RECORD_FIELDS.index("delta_ref")] == 7.2,
        what="the new delta_ref in the telemetry",
    )
    assert client.post(url, json={"kind": "set_gains", "value": {"alpha_seek": 20}}).status_code == 200
    assert client.post(url, json={"kind": "speedup", "value": 500}).json()["text"] == "operator: speed-up x500"
    # a viewer from the start, and one that resumes from record 10 after a reconnect
    with client.websocket_connect(f"/ws?session={name}&since=0") as ws:
        first = ws.receive_json()
    assert first["from"] == 0 and [r[0] for r in first["records"]] == list(range(len(first["records"])))
    with client.websocket_connect(f"/ws?session={name}&since=10") as ws:
        resumed = ws.receive_json()
    assert resumed["from"] == 10 and resumed["records"][0] == session.telemetry.records[10]
    abort = client.post(url, json={"kind": "abort"})
    assert abort.status_code == 200
    abort_t = next(e["t"] for e in session.events if e["command"] == "abort")
    # the vehicle stopped at once; then "finishing" (no command taken) while the report is written, then "ended"
    seen, t_end = [], time.monotonic() + 60.0
    while session.alive and time.monotonic() < t_end:
        if not seen or seen[-1] != session.state:
            seen.append(session.state)
            if seen[-1] == "finishing":
                assert client.post(url, json={"kind": "resume"}).status_code == 409
        time.sleep(0.001)
    session.join(60.0)
    assert "finishing" in seen and seen[seen.index("finishing") :] in (["finishing"], ["finishing", "ended"]), seen
    assert session.state == "ended"
    assert "operator abort" in session.end_reason
    last_t = session.telemetry.records[-1][1]
    assert last_t - abort_t <= console.cfg.dt_s  # the vehicle stops within one step
    events = [json.loads(line) for line in (session.logdir / "events.jsonl").read_text().splitlines()]
    assert any("operator abort" in e["text"] for e in events)
    assert any("delta_ref = 7.2" in e["text"] for e in events)  # operator commands are in the log
    assert client.post(url, json={"kind": "pause"}).status_code == 409  # the mission is over
    for f in ("trajectory.nc", "metrics.json", "report.md"):
        assert client.get(f"/api/sessions/{name}/download/{f}").status_code == 200
    assert name + "/log" in client.get("/api/logs").json()["logs"]


# ------------------------------------------------------------------------------------------------ browser
@pytest.fixture(scope="module")
def server(console):
    from bloomtrack.console.app import ServerThread, create_app

    with ServerThread(create_app(console)) as srv:
        yield srv
    console.stop_all()


def click_lonlat(page, lon: float, lat: float) -> None:
    pt = page.evaluate(
        f"(() => {{ const p = bloomtrack.map.latLngToContainerPoint([{lat}, {lon}]); return [p.x, p.y]; }})()"
    )
    box = page.locator("#map").bounding_box()
    x, y = box["x"] + pt[0], box["y"] + pt[1]
    under = page.evaluate(  # the class of a map control at that point ('' where the map itself is)
        "([x, y]) => { const c = document.elementFromPoint(x, y)?.closest('.leaflet-control'); "
        "return c ? c.className : ''; }",
        [x, y],
    )
    assert not under, f"[{lon}, {lat}] is under a map control ({under}), not on the map"
    page.mouse.click(x, y)


@pytest.mark.slow
def test_console_in_chromium(browser, server, console):
    page, errors = open_page(browser, f"{server.url}/?token={TOKEN}")
    assert "token" not in page.url  # not left in the address bar
    page.wait_for_function("document.querySelector('#map img.leaflet-image-layer').complete", timeout=10_000)
    page.wait_for_timeout(300)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    shot = page.locator("#map").screenshot(path=str(ARTIFACTS / "console_map.png"))
    from io import BytesIO

    from matplotlib.image import imread

    rgb = (imread(BytesIO(shot), format="png")[..., :3] * 255).astype(int)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    algae = (g > r + 10) & (g > b + 10)  # cmocean algae: greens
    front = (r > 180) & (g < 90) & (b < 130)  # the front's #e6194b
    assert algae.mean() > 0.2, f"only {algae.mean():.1%} of the map is chlorophyll-coloured"
    assert front.sum() > 300, f"{front.sum()} front pixels"
    assert page.locator("#colorbar").inner_text().startswith("chlorophyll-a")
    assert "control" in page.locator("#access").inner_text()

    # a plan drawn by clicks is accepted; a waypoint on land is refused on screen
    page.click("#plan-clear")
    page.click("#mode-waypoints")
    for lon, lat in WATER:
        click_lonlat(page, lon, lat)
    page.wait_for_function(
        "document.querySelector('#plan-msg').textContent.startsWith('plan accepted')", timeout=10_000
    )
    assert page.evaluate("bloomtrack.plan.waypoints.length") == 2
    click_lonlat(page, *LAND)
    page.wait_for_function("document.querySelector('#plan-msg').textContent.includes('on land')", timeout=10_000)
    assert "err" in page.locator("#plan-msg").get_attribute("class")
    assert page.locator("#plan-msg").is_visible()
    page.click("#plan-clear")  # back to start + bearing (the config's), then fly it
    page.click("#mode-waypoints")
    page.wait_for_function(
        "document.querySelector('#plan-msg').textContent.startsWith('plan accepted')", timeout=10_000
    )

    # start: the track appears and grows; a second viewer (no token) watches the same stream
    page.fill("#speedup", "200")
    page.click("#start")
    track_points = lambda: page.evaluate("bloomtrack.track.getLatLngs().length")  # noqa: E731
    wait_for(lambda: track_points() > 30, what="the track drawn on the map")
    n1 = track_points()
    page.wait_for_timeout(1500)
    n2 = track_points()
    assert n2 > n1 > 0
    viewer, viewer_errors = open_page(browser, server.url + "/")
    assert "watch only" in viewer.locator("#access").inner_text()
    assert viewer.locator("#start").is_disabled() and viewer.locator("#abort").is_disabled()
    wait_for(lambda: records(viewer) > n2, what="the watcher's records")
    status = viewer.evaluate(
        "fetch('/api/sessions/' + bloomtrack.session + '/command', {method: 'POST', headers: "
        "{'Content-Type': 'application/json'}, body: JSON.stringify({kind: 'abort'})}).then(r => r.status)"
    )
    assert status == 403  # control without the token is refused

    # a dropped connection resumes where it was, without a reload and without duplicates
    page.evaluate("bloomtrack.ws.close()")
    wait_for(lambda: page.evaluate("bloomtrack.reconnects") == 1, what="a reconnect")
    k = records(page)
    wait_for(lambda: records(page) > k + 20, what="records after the reconnect")
    assert page.evaluate("bloomtrack.records.every((r, i) => r[0] === i)")
    # and the banner says so with the stream's first batch, not at the next ping
    assert page.evaluate("bloomtrack.link") == "connected" and page.inner_text("#link").startswith("link: connected")
    page.screenshot(path=str(ARTIFACTS / "console.png"))  # as it is (the docs' screenshot is taken on purpose)

    # the vehicle's health in the state table, updating with the stream
    table = page.inner_text("#state")
    assert all(k in table for k in ("energy used", "energy left", "GPS fix age", "heading", "speed")), table
    used = lambda: float(page.evaluate("bloomtrack.main.at(-1)[bloomtrack.F.energy_wh]"))  # noqa: E731
    e1 = used()
    wait_for(lambda: used() > e1, what="the energy used growing")
    # a command only while it can apply: running, Pause and not Resume
    assert page.locator("#resume").is_disabled() and not page.locator("#pause").is_disabled()
    # abort asks first: one click arms it (nothing sent), the second within 5 s sends it
    page.click("#abort")
    assert "Confirm abort" in page.inner_text("#abort") and "click Confirm abort" in page.inner_text("#cmd-msg")
    page.wait_for_timeout(300)
    assert console.sessions[page.evaluate("bloomtrack.session")].state == "running"
    # abort: within one step, with the reason in the log
    page.click("#abort")
    page.wait_for_function("document.querySelector('#cmd-msg').textContent === 'operator: abort'", timeout=10_000)
    name = page.evaluate("bloomtrack.session")
    session = console.sessions[name]
    session.join(60.0)
    abort_t = next(e["t"] for e in session.events if e["command"] == "abort")
    assert session.telemetry.records[-1][1] - abort_t <= console.cfg.dt_s
    from bloomtrack.missionlog import log_events, read_log

    log = read_log(session.logdir)
    assert any("operator abort" in e["text"] for e in log_events(log))
    # the abort is a fault in the alarms, highlighted until acknowledged
    fault = page.locator("#alarms li.sev-fault", has_text="operator_abort").first
    wait_for(lambda: fault.count() > 0, what="the abort among the alarms")
    assert "unacked" in fault.get_attribute("class") and "FAULT" in fault.inner_text()
    fault.locator("button.ack").click()
    assert "unacked" not in fault.get_attribute("class")
    page.wait_for_function("bloomtrack.status && bloomtrack.status.state === 'ended'", timeout=20_000)
    wait_for(lambda: all(page.locator(b).is_disabled() for b in ("#pause", "#abort", "#set-delta")),
             what="the mission's commands greyed out once it is over")  # fmt: skip

    # replay of the finished log: the slider puts the marker at the logged position
    page.wait_for_function(
        f"[...document.querySelectorAll('#log-list option')].some(o => o.value === '{name}/log')", timeout=10_000
    )
    page.select_option("#log-list", f"{name}/log")
    page.click("#replay-open")
    n = log.sizes["obs"]
    page.wait_for_function(  # the replay's session (the mission's has as many records)
        f"(bloomtrack.session || '').startsWith('replay-') && bloomtrack.records.length === {n} "
        "&& !document.querySelector('#slider').disabled",
        timeout=20_000,
    )
    k = n // 3
    page.locator("#slider").fill(str(k))
    lat, lon = page.evaluate("[bloomtrack.cursor.getLatLng().lat, bloomtrack.cursor.getLatLng().lng]")
    assert lon == pytest.approx(float(log["lon"].values[k]), abs=1e-9)
    assert lat == pytest.approx(float(log["lat"].values[k]), abs=1e-9)
    assert f"record {k}" in page.locator("#slider-label").inner_text()
    page.screenshot(path=str(ARTIFACTS / "console_replay.png"))
    assert errors == ["422 api/plan/validate"]  # the land waypoint, refused on screen
    assert viewer_errors == [f"403 api/sessions/{name}/command"]  # the abort without the token
    viewer.close()
    page.close()
    if os.environ.get("BLOOMTRACK_UPDATE_DOCS"):
        shutil.copy(ARTIFACTS / "console.png", ROOT / "docs" / "console.png")


def test_pause_resume_and_a_misbehaving_viewer(client, console):
    """Pause holds the vehicle, resume goes on; a viewer that sends garbage and drops does not stop anything."""
    r = client.post("/api/mission/start", json={"plan": plan(), "speedup": 300})
    name = r.json()["session"]
    session = console.sessions[name]
    url = f"/api/sessions/{name}/command"
    wait_for(lambda: len(session.telemetry.records) > 20, what="20 steps")
    assert client.post(url, json={"kind": "pause"}).json()["text"] == "operator: pause (hold position)"
    assert session.status()["state"] == "paused"
    k = len(session.telemetry.records)
    wait_for(lambda: len(session.telemetry.records) > k + 10, what="steps while paused")
    held = session.telemetry.records[-10:]
    assert len({(rec[2], rec[3]) for rec in held}) == 1  # holding: not moving
    with client.websocket_connect(f"/ws?session={name}&since=abc") as ws:
        ws.send_text("\\x00 not json {")
        ws.send_bytes(b"\\xff" * 1000)
        assert ws.receive_json()["type"] == "batch"  # a bad `since` is read as 0
    assert client.post(url, json={"kind": "resume"}).status_code == 200
    k = len(session.telemetry.records)
    wait_for(lambda: len(session.telemetry.records) > k + 10, what="steps after resume")
    moved = session.telemetry.records[-5:]
    assert len({(rec[2], rec[3]) for rec in moved}) == 5
    assert client.get("/api/info").status_code == 200
    assert client.post(url, json={"kind": "abort"}).status_code == 200
    session.join(60.0)
    assert session.state == "ended"


@pytest.mark.slow
def test_a_fleet_mission_in_the_console(browser, tmp_path):
    """`serve --set fleet.vehicles=3`: one stream of every vehicle's steps (by vehicle index), one track per
    vehicle on the map, plots of vehicle 0; a command goes to every vehicle and is in each one's log."""
    import httpx

    from bloomtrack.console.app import ServerThread, build_console, create_app
    from bloomtrack.missionlog import log_events, read_log
    from conftest import OLCI_KERNEL_FILE

    cfg = load_config(
        ROOT / "configs" / "paper_mission.toml",
        [f'data.kernel="{OLCI_KERNEL_FILE}"', "limits.max_time_s=900.0", "fleet.vehicles=3"],
    )
    con = build_console(cfg, tmp_path / "console", data_dir=REAL_DATA_DIR, token=TOKEN)
    try:
        with ServerThread(create_app(con)) as srv:
            page, errors = open_page(browser, f"{srv.url}/?token={TOKEN}")
            page.fill("#speedup", "100")
            page.click("#start")
            wait_for(lambda: page.evaluate("Object.keys(bloomtrack.fleet).length") == 2, what="two more tracks")
            wait_for(lambda: page.evaluate("bloomtrack.main.length") > 60, what="vehicle 0's steps")
            assert "simulated fleet of 3" in page.locator("#state").inner_text()
            api = httpx.Client(base_url=srv.url, headers={"X-Bloomtrack-Token": TOKEN}, timeout=10.0)
            name = page.evaluate("bloomtrack.session")
            ok = api.post(f"/api/sessions/{name}/command", json={"kind": "set_delta_ref", "value": 7.2})
            assert ok.status_code == 200 and ok.json()["text"] == "operator: delta_ref = 7.2"
            session = con.sessions[name]
            session.join(120.0)
            api.close()
            assert session.state == "ended"
            assert (
                session.end_reason.startswith("vehicle 0: time limit reached") and "vehicle 2: " in session.end_reason
            )
            page.wait_for_function("bloomtrack.status && bloomtrack.status.state === 'ended'", timeout=20_000)
            wait_for(lambda: records(page) == len(session.telemetry.records), what="every record in the page")
            per_vehicle = page.evaluate(
                "[0, 1, 2].map((v) => bloomtrack.records.filter((r) => (r[bloomtrack.F.vehicle] || 0) === v).length)"
            )
            lines = page.evaluate("Object.values(bloomtrack.fleet).map((f) => f.line.getLatLngs().length)")
            assert errors == [], errors
            page.close()
    finally:
        con.stop_all()
    recs = session.telemetry.records
    assert [r[0] for r in recs] == list(range(len(recs)))  # one index over the three vehicles' steps
    v = RECORD_FIELDS.index("vehicle")
    logs = [read_log(tmp_path / "console" / "missions" / name / f"vehicle_{k}" / "log") for k in range(3)]
    assert per_vehicle == [ds.sizes["obs"] for ds in logs] == [901, 901, 901]
    assert lines == [901, 901]
    lon = RECORD_FIELDS.index("lon")
    for k, ds in enumerate(logs):
        np.testing.assert_allclose([r[lon] for r in recs if r[v] == k], ds["lon"].values, rtol=0, atol=1e-9)
        assert any("delta_ref = 7.2" in e["text"] for e in log_events(ds)), f"vehicle {k}"


@pytest.mark.slow
def test_a_moving_front_in_the_console(browser, tmp_path):
    """A drifting field (0.5 m/s west): /api/front.geojson?t= is the front at that mission time (the day's
    front translated by the drift), and the page redraws the front as the mission's time passes."""
    import httpx

    from bloomtrack.console.app import ServerThread, build_console, create_app
    from conftest import OLCI_KERNEL_FILE

    cfg = load_config(
        ROOT / "configs" / "paper_mission.toml",
        [f'data.kernel="{OLCI_KERNEL_FILE}"', "limits.max_time_s=600.0", "environment.field_drift_m_s=0.5",
         "environment.field_drift_bearing_deg=270.0", "environment.field_front_step_s=60.0"],
    )  # fmt: skip
    con = build_console(cfg, tmp_path / "console", data_dir=REAL_DATA_DIR, token=TOKEN)

    def xy(geo):
        ll = np.array(geo["features"][0]["geometry"]["coordinates"])
        return np.column_stack(con.world.frame.to_xy(ll[:, 0], ll[:, 1]))

    try:
        with ServerThread(create_app(con)) as srv:
            api = httpx.Client(base_url=srv.url, timeout=30.0)
            assert api.get("/api/info").json()["front_step_s"] == 60.0
            at0, at300 = api.get("/api/front.geojson?t=0").json(), api.get("/api/front.geojson?t=300").json()
            assert at300["features"][0]["properties"]["t_s"] == 300.0
            shift = xy(at300) - xy(at0)  # 150 m west, to the GeoJSON's 1e-6 degrees (0.1 m)
            np.testing.assert_allclose(shift, np.tile([-150.0, 0.0], (len(shift), 1)), atol=0.2)
            bad = api.get("/api/front.geojson?t=soon")
            assert bad.status_code == 422 and "expected mission seconds" in bad.json()["error"]
            page, errors = open_page(browser, f"{srv.url}/?token={TOKEN}")
            page.fill("#speedup", "100")
            page.click("#start")
            wait_for(lambda: (page.evaluate("bloomtrack.frontT") or 0) >= 300, what="the front of t >= 300 s drawn")
            # the time and the line in one read: the page may redraw between two (a run here read them apart)
            t_drawn, drawn = page.evaluate(
                "[bloomtrack.frontT, bloomtrack.frontLayer.toGeoJSON().features[0].geometry.coordinates]"
            )
            want = api.get(f"/api/front.geojson?t={t_drawn}").json()
            np.testing.assert_allclose(np.array(drawn), want["features"][0]["geometry"]["coordinates"], atol=1e-6)
            api.close()
            assert errors == [], errors
            page.close()
    finally:
        con.stop_all()


def test_the_foxglove_stream_sends_a_moving_front_again_every_front_step(tmp_path):
    """In a world that changes in time the stream sends the front of each front step as the mission's
    records pass it (logged at that step's mission time), besides the one of t = 0; a frozen world's
    stream sends one front."""
    import json as _json

    from mcap.reader import make_reader

    from bloomtrack.console.foxglove_stream import FoxgloveStream
    from bloomtrack.console.session import code_tables

    def fronts(front_at, path):
        fox = FoxgloveStream("127.0.0.1", 0, codes=code_tables())
        try:
            fox.begin(path, "2021-04-17", {"type": "FeatureCollection", "features": []}, {"t": 0.0}, front_at, 60.0)
            for t in range(0, 301):
                rec = [0] * len(RECORD_FIELDS)
                rec[RECORD_FIELDS.index("t")] = float(t)
                rec[RECORD_FIELDS.index("lat")], rec[RECORD_FIELDS.index("lon")] = 61.5, 21.0
                fox.record(rec)
            fox.end()
        finally:
            fox.close()
        t0 = int(np.datetime64("2021-04-17T00:00:00", "ns").astype("int64"))
        with open(path, "rb") as f:
            return [
                ((message.log_time - t0) / 1e9, message.data)
                for _schema, channel, message in make_reader(f).iter_messages(topics=["/front"])
            ]

    moving = fronts(lambda t: {"t": t}, tmp_path / "moving.mcap")
    assert [t for t, _ in moving] == [0.0, 60.0, 120.0, 180.0, 240.0, 300.0]
    for t, data in moving:  # foxglove.GeoJSON (protobuf) with the front_at(t) text inside
        assert _json.dumps({"t": t}).encode() in data
    assert [t for t, _ in fronts(None, tmp_path / "frozen.mcap")] == [0.0]


@pytest.mark.slow
def test_missions_stream_to_foxglove_and_record_to_mcap(tmp_path):
    """serve --foxglove: a Foxglove client (the foxglove.sdk.v1 WebSocket protocol) sees the topics and
    gets the vehicle's fixes live; the mission's MCAP holds every step, the plan and the front."""
    import json as _json

    from mcap.reader import make_reader
    from starlette.testclient import TestClient
    from websockets.sync.client import connect

    from bloomtrack.console.app import build_console, create_app
    from bloomtrack.console.foxglove_stream import FoxgloveStream
    from bloomtrack.console.session import code_tables
    from conftest import OLCI_KERNEL_FILE

    cfg = load_config(
        ROOT / "configs" / "paper_mission.toml", [f'data.kernel="{OLCI_KERNEL_FILE}"', "limits.max_time_s=300.0"]
    )
    con = build_console(cfg, tmp_path / "console", data_dir=REAL_DATA_DIR, token=TOKEN)
    con.foxglove = FoxgloveStream("127.0.0.1", 0, codes=code_tables())
    try:
        with connect(con.foxglove.url, subprotocols=["foxglove.sdk.v1"], open_timeout=10) as fox:
            info = _json.loads(fox.recv(timeout=10))
            assert info["op"] == "serverInfo"
            topics = {}
            while set(topics) != {"/vehicle", "/plan", "/front", "/chlorophyll", "/gradient"}:
                msg = _json.loads(fox.recv(timeout=10))
                if msg["op"] == "advertise":
                    topics.update({c["topic"]: c for c in msg["channels"]})
            assert topics["/vehicle"]["schemaName"] == "foxglove.LocationFix"
            assert topics["/chlorophyll"]["schemaName"] == "bloomtrack.Chlorophyll"
            fox.send(
                _json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": topics["/vehicle"]["id"]}]})
            )
            with TestClient(create_app(con), headers={"X-Bloomtrack-Token": TOKEN}) as client:
                r = client.post("/api/mission/start", json={"plan": plan(), "speedup": 300})
                name = r.json()["session"]
                live = 0
                while live < 5:  # binary messageData frames of the subscribed channel
                    frame = fox.recv(timeout=10)
                    live += isinstance(frame, bytes) and frame[0] == 1
                session = con.sessions[name]
                session.join(60.0)
        assert session.state == "ended"
    finally:
        con.stop_all()
    mcap = tmp_path / "console" / "missions" / name / "mission.mcap"
    counts, chl, plan_bytes = {}, [], b""
    with open(mcap, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/chlorophyll":
                chl.append(_json.loads(message.data))
            if channel.topic == "/plan":
                plan_bytes = message.data  # foxglove.GeoJSON (protobuf): its GeoJSON text inside
    n = len(session.telemetry.records)
    assert counts == {"/plan": 1, "/front": 1, "/vehicle": n, "/chlorophyll": n, "/gradient": n}
    measured = RECORD_FIELDS.index("chl_measured")
    assert [c["measured"] for c in chl] == [r[measured] for r in session.telemetry.records]
    assert {c["phase"] for c in chl} <= {"seek", "track"}
    assert b'"name": "start"' in plan_bytes and b"20.93" in plan_bytes  # the plan's start point


def _listening(port: int) -> set[str]:
    """The local addresses (hex, as /proc/net/tcp writes them) listening on a TCP port of this machine."""
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        for line in open(table).read().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, p = local.rsplit(":", 1)
            if state == "0A" and int(p, 16) == port:  # LISTEN
                out.add(addr)
    return out


def test_the_foxglove_stream_stays_on_loopback_when_the_console_is_served_wider(tmp_path):
    """`--foxglove PORT` has no token: served beside a console on another address (127.0.0.2 here: tests bind
    loopback only), it stays on 127.0.0.1 unless --foxglove-host says otherwise, and the console says so."""
    import re
    import subprocess
    import sys
    import time

    from conftest import SYNTHETIC_KERNEL

    kernel = tmp_path / "kernel.json"
    SYNTHETIC_KERNEL.save(kernel)
    cmd = [sys.executable, "-c", "from bloomtrack.cli import app; app()", "serve", "-o", str(tmp_path / "con")]
    cmd += ["--host", "127.0.0.2"]
    cmd += ["--port", "0", "--token", "test-token-0123456789abc", "--foxglove", "0", "--set", f'data.kernel="{kernel}"']
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and not any("bloomtrack console on" in ln for ln in lines):
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
        text = "".join(lines)
        m = re.search(r"Foxglove: open ws://127\.0\.0\.1:(\d+)", text)
        assert m, text
        assert "the Foxglove stream stays on 127.0.0.1 (no token)" in text
        assert _listening(int(m.group(1))) == {"0100007F"}  # 127.0.0.1 only, not 0.0.0.0 nor 127.0.0.2
    finally:
        proc.terminate()
        proc.wait(timeout=30)


@pytest.mark.slow
def test_the_page_shows_a_lost_link_refuses_commands_and_rereads_the_state_when_it_comes_back(browser, console):
    """The console server stops mid-mission: within 5 s the page shows LINK LOST (a red banner), marks the state
    as stale, refuses Pause with a line that says why; served again, the banner is back to connected and the
    session's state is read again."""
    from bloomtrack.console.app import ServerThread, create_app

    app = create_app(console)
    srv = ServerThread(app).__enter__()
    port = int(srv.url.rsplit(":", 1)[1])
    # the mission it watches is its own: none left from the tests before (the page would watch that one)
    wait_for(lambda: console.active_mission() is None, timeout_s=60.0, what="the console idle")
    page, errors = open_page(browser, srv.url + f"/?token={TOKEN}")
    try:
        wait_for(lambda: "link: connected" in page.inner_text("#link"), what="the link connected")
        page.fill("#speedup", "20")
        page.click("#start")
        wait_for(lambda: records(page) > 5, what="the mission's records")
        assert page.evaluate("bloomtrack.status.state") == "running"
        t0 = time.monotonic()
        srv.__exit__(None, None, None)  # the server goes away
        wait_for(lambda: "LINK LOST" in page.inner_text("#link"), timeout_s=8.0, what="the lost-link banner")
        assert time.monotonic() - t0 < 5.0 + 2.0  # its own 3 s, and the server's shutdown
        assert "err" in page.get_attribute("#link", "class")
        wait_for(lambda: "as last heard" in page.inner_text("#state"), timeout_s=3.0, what="the state marked stale")
        # as last heard: running (the server is not taken for restarted while it has not answered)
        assert "running (as last heard" in page.inner_text("#state")
        page.click("#pause")
        wait_for(lambda: "pause refused" in page.inner_text("#cmd-msg"), timeout_s=3.0, what="the refusal")
        assert "link to the console server is lost" in page.inner_text("#cmd-msg")
        srv = ServerThread(app, port=port).__enter__()  # back, on the same address
        wait_for(lambda: "link: connected" in page.inner_text("#link"), timeout_s=10.0, what="the link back")
        wait_for(lambda: "as last heard" not in page.inner_text("#state"), timeout_s=5.0, what="the state read again")
        # while the server was away, Chromium logs each refused reconnection; nothing else went wrong
        assert not [e for e in errors if "ERR_CONNECTION_REFUSED" not in e], errors
    finally:
        page.close()
        console.stop_all()
        srv.__exit__(None, None, None)


def test_the_live_bloom_map_follows_the_samples_in_the_page(browser, console):
    """The bloom map layers, switched on in the page's layer control while a mission runs: the posterior and
    its uncertainty are drawn over the map and redrawn as samples arrive, the posterior's front is drawn, and
    the map downloads as CF NetCDF holding the samples so far (read by netCDF4)."""
    import netCDF4
    from starlette.testclient import TestClient

    from bloomtrack.console.app import ServerThread, create_app

    app = create_app(console)
    with ServerThread(app) as srv:
        page, errors = open_page(browser, srv.url + f"/?token={TOKEN}")
        try:
            # x300: the hour's mission lasts 12 s of wall time, long enough to see the map redrawn on a loaded machine
            page.fill("#speedup", "300")
            page.click("#start")
            wait_for(lambda: records(page) > 300, what="the mission's records")
            page.hover(".leaflet-control-layers")  # the layer switch opens under the pointer
            for label in ("prior + samples", "uncertainty", "front of the posterior"):
                page.locator(".leaflet-control-layers-overlays label", has_text=label).locator("input").check()
            wait_for(lambda: page.evaluate("bloomtrack.bloom.loaded.mean") >= 1, what="the posterior drawn")
            wait_for(lambda: page.evaluate("bloomtrack.bloom.loaded.std") >= 1, what="the uncertainty drawn")
            wait_for(lambda: page.evaluate("bloomtrack.bloom.loaded.front") >= 1, what="the posterior's front")
            images = lambda: page.evaluate(  # noqa: E731
                "[...document.querySelectorAll('#map img.leaflet-image-layer')].filter(i => i.src.includes('/bloom/'))"
                ".map(i => [i.src, i.naturalWidth, i.complete])"
            )
            assert {src.split("/bloom/")[1].split("?")[0] for src, _, _ in images()} == {"mean.png", "std.png"}
            # each a real image once loaded (a redraw may be on its way: a new one is loading in its place)
            wait_for(lambda: all(w > 100 and done for _, w, done in images()), what="both images loaded")
            first = page.evaluate("bloomtrack.bloom.records.mean")
            wait_for(lambda: page.evaluate("bloomtrack.bloom.records.mean") > first, timeout_s=10.0,
                     what="the posterior redrawn with more samples")  # fmt: skip
            # the posterior's front is drawn where the samples taught something: once the vehicle has met it
            wait_for(lambda: page.evaluate("bloomtrack.bloom.front.getLayers().length") > 0, timeout_s=30.0,
                     what="the posterior's front near the track")  # fmt: skip
            assert page.evaluate("bloomtrack.bloom.error") is None
            ARTIFACTS.mkdir(parents=True, exist_ok=True)
            page.wait_for_timeout(300)
            page.screenshot(path=str(ARTIFACTS / "console_bloom_map.png"))
            name = page.evaluate("bloomtrack.session")
            with TestClient(app) as c:
                r = c.get(f"/api/sessions/{name}/bloom/bloom_map.nc")
                assert r.status_code == 200 and r.headers["content-type"] == "application/x-netcdf"
                with NETCDF_LOCK, netCDF4.Dataset("bloom_map.nc", memory=r.content) as nc:  # the mission may be writing
                    assert nc.Conventions == "CF-1.8" and nc["chl_posterior"].units == "mg m-3"
                    assert 0 < nc.n_samples <= len(console.sessions[name].telemetry.records)
                    std = nc["chl_posterior_std"][:]
                    assert float(std.min()) < 0.5 * np.sqrt(console.kernel.variance)  # known along the track
                assert c.get(f"/api/sessions/{name}/bloom/nonsense.png").status_code == 404
                assert c.get("/api/sessions/no-such/bloom/mean.png").status_code == 404
            assert not errors, errors
        finally:
            page.close()
            console.stop_all()


def test_a_plan_is_checked_whole_in_the_page(browser, server):
    """Typed coordinates add waypoints; a leg across land is refused with that leg drawn in red; a point beyond
    the stop latitude (drawn on the map) is refused and marked; right-click deletes a waypoint, Undo brings it
    back; an accepted plan shows its length, time and energy before Start."""
    page, errors = open_page(browser, f"{server.url}/?token={TOKEN}")
    msg = lambda: page.inner_text("#plan-msg")  # noqa: E731
    try:
        wait_for(lambda: page.locator("path.plan-limit-max_lat").count() == 1, what="the stop latitude drawn")
        label = page.evaluate(
            "bloomtrack.planLayer.getLayers().find(l => (l.options.className || '').includes('plan-limit-max_lat'))"
            ".getTooltip().getContent()"
        )
        assert label == "limits.max_lat = 61.64: the mission stops here"
        page.click("#plan-clear")
        page.click("#mode-waypoints")
        page.fill("#plan-coords", f"{ACROSS[0][0]}, {ACROSS[0][1]}")
        page.press("#plan-coords", "Enter")
        wait_for(lambda: msg().startswith("plan accepted: 1 leg(s), "), what="one leg accepted")
        assert " km, " in msg() and " min at 1 m/s, " in msg() and msg().endswith(" Wh")
        assert page.locator("path.plan-bad-leg").count() == 0
        page.fill("#plan-coords", f"{ACROSS[1][0]} {ACROSS[1][1]}")
        page.click("#plan-add")
        wait_for(lambda: "is on land at" in msg(), what="the leg across land refused")
        assert msg().startswith("the leg plan.waypoints[0] -> plan.waypoints[1] is on land at [")
        assert page.locator("path.plan-bad-leg").count() == 1  # that leg, drawn in red on the map
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        page.evaluate(f"bloomtrack.map.setView([{ACROSS[0][1]}, {(ACROSS[0][0] + ACROSS[1][0]) / 2}], 11)")
        page.wait_for_timeout(300)
        page.screenshot(path=str(ARTIFACTS / "console_plan_check.png"))
        if os.environ.get("BLOOMTRACK_UPDATE_DOCS"):
            shutil.copy(ARTIFACTS / "console_plan_check.png", ROOT / "docs" / "console_plan_check.png")
        assert page.evaluate("bloomtrack.plan.waypoints.length") == 2
        page.locator('.leaflet-marker-icon[title="waypoint 1"]').click(button="right")  # delete it
        wait_for(lambda: msg().startswith("plan accepted: 1 leg(s)"), what="accepted without it")
        assert page.locator("path.plan-bad-leg").count() == 0
        page.click("#plan-undo")  # back, and refused again
        wait_for(lambda: "is on land at" in msg(), what="the waypoint back by Undo")
        assert page.evaluate("bloomtrack.plan.waypoints") == [list(ACROSS[0]), list(ACROSS[1])]
        page.click("#plan-undo")
        wait_for(lambda: msg().startswith("plan accepted: 1 leg(s)"), what="undone")
        page.fill("#plan-coords", "21.0, 61.70")  # north of the stop latitude
        page.press("#plan-coords", "Enter")
        wait_for(lambda: "beyond limits.max_lat = 61.64" in msg(), what="the point beyond the stop latitude")
        assert page.locator('.leaflet-marker-icon.bad[title="waypoint 1"]').count() == 1
        page.fill("#plan-coords", "21.0 north")
        page.press("#plan-coords", "Enter")
        assert 'expected "lon, lat" in degrees' in msg() and page.evaluate("bloomtrack.plan.waypoints.length") == 2
        assert errors == ["422 api/plan/validate"] * 3, errors  # each refusal, and nothing else
    finally:
        page.close()


def test_a_replay_is_reviewed_panel_by_panel_and_left_cleanly(browser, server, console):
    """A finished log replayed: its plan is drawn; at the slider's record the state table, the arrows (which
    stay there), the plots' cursors and the alarms (only those until then) follow it; Play moves it at the chosen
    pace and Pause stops it; Back to live and a new mission leave no cursor and no replayed plan behind."""
    from bloomtrack.mission import run_pipeline
    from bloomtrack.mission.plan import apply_plan
    from bloomtrack.missionlog import log_events, read_log

    faults = {"chl_nan": [[300.0, 302.0]], "chl_spike": [[600.0, 80.0]], "gps_dropout": [[1000.0, 1010.0]]}
    cfg = apply_plan(
        {"plan": {"waypoints": [list(w) for w in WATER]}, "limits": {"max_time_s": 1500.0}, "faults": faults},
        console.cfg,
    )
    run = run_pipeline(cfg, console.out / "missions" / "review", world=console.world, kernel=OLCI_KERNEL,
                       report=False)  # fmt: skip
    log = read_log(run.mission.logdir)
    n, t = log.sizes["obs"], log["time"].values
    page, errors = open_page(browser, f"{server.url}/?token={TOKEN}")
    try:
        page.wait_for_function("[...document.querySelectorAll('#log-list option')].some(o => o.value === 'review/log')")
        page.select_option("#log-list", "review/log")
        page.click("#replay-open")
        page.wait_for_function(
            f"(bloomtrack.session || '').startsWith('replay-') && bloomtrack.records.length === {n} "
            "&& !document.querySelector('#slider').disabled"
        )
        assert page.locator("path.review-route").count() == 1 and page.locator("path.review-point").count() == 3
        # a log of the console's world and day: each record has the prior there (the coloured track's)
        F = {name: i for i, name in enumerate(RECORD_FIELDS)}
        first = page.evaluate("bloomtrack.main[100]")
        want = console.prior.value_lonlat([first[F["lon"]]], [first[F["lat"]]])[0]
        assert first[F["chl_prior"]] == pytest.approx(float(want), rel=1e-9)
        k = 800  # after the NaN readings and the spike, before the GPS dropout and the end
        page.locator("#slider").fill(str(k))
        state = lambda: dict(  # noqa: E731
            page.evaluate("[...document.querySelectorAll('#state tr')].map(r => [...r.cells].map(c => c.textContent))")
        )
        assert state()["mission time"] == f"{t[k]:.0f} s"
        est = lambda: page.evaluate("bloomtrack.arrows.truth.getLatLngs()[0].map(p => [p.lat, p.lng])")  # noqa: E731
        assert est()[0] == pytest.approx([float(log["lat"].values[k]), float(log["lon"].values[k])], abs=1e-9)
        page.wait_for_timeout(1200)  # the stream's render keeps the reviewed record
        assert est()[0] == pytest.approx([float(log["lat"].values[k]), float(log["lon"].values[k])], abs=1e-9)
        assert state()["mission time"] == f"{t[k]:.0f} s"
        events = log_events(log)
        shown = page.evaluate("[...document.querySelectorAll('#alarms li')].filter(li => !li.hidden).length")
        assert shown == sum(1 for e in events if e["t"] <= t[k]) < len(events)
        cursor_x = page.evaluate("bloomtrack.plots.chl.posToVal(bloomtrack.plots.chl.cursor.left, 'x')")
        assert cursor_x == pytest.approx(t[k], abs=(t[-1] - t[0]) / 100)
        # Play at x600: the record moves on (about 600 s of mission a second), Pause holds it
        page.select_option("#replay-speed", "600")
        page.click("#replay-play")
        page.wait_for_timeout(1000)
        page.click("#replay-play")  # Pause
        k2 = int(page.locator("#slider").input_value())
        assert 200 < t[k2] - t[k] < 1100, (k, k2)
        page.wait_for_timeout(500)
        assert int(page.locator("#slider").input_value()) == k2 and "Play" in page.inner_text("#replay-play")
        assert f"record {k2} of {n}" in page.inner_text("#slider-label")
        # Back to live: no cursor, every alarm listed again; a new mission clears the replayed plan
        page.click("#replay-live")
        assert page.evaluate("bloomtrack.reviewK === null && !bloomtrack.map.hasLayer(bloomtrack.cursor)")
        assert page.evaluate("[...document.querySelectorAll('#alarms li')].every(li => !li.hidden)")
        page.fill("#speedup", "200")
        page.click("#start")
        wait_for(lambda: page.evaluate("(bloomtrack.session || '').startsWith('mission-')") and records(page) > 20,
                 what="the new mission's records")  # fmt: skip
        assert page.locator("path.review-route").count() == 0
        assert page.evaluate("!bloomtrack.map.hasLayer(bloomtrack.cursor)")
        assert not errors, errors
    finally:
        page.close()
        console.stop_all()


def test_the_map_reads_at_a_glance(browser, server, console):
    """Arrows with heads and their own styles (the truth dashed magenta, not the track's black) named in a legend;
    the vehicle drawn turned to its heading; an operator's new delta_ref redraws the front and its label; the
    pointer's coordinates shown; the range/bearing tool within 0.3 % / 0.2 deg of WGS84 geodesics (pyproj)."""
    import pyproj

    page, errors = open_page(browser, f"{server.url}/?token={TOKEN}")
    try:
        assert page.evaluate("document.querySelector('#legend').open") is False  # folded: it would cover the map
        page.click("#legend summary")
        legend = page.inner_text("#legend")
        for entry in ("track", "gradient estimate", "true gradient", "seek term", "follow term", "front", "vehicle",
                      "coastline"):  # fmt: skip
            assert entry in legend, legend
        assert page.evaluate("bloomtrack.map.hasLayer(bloomtrack.coastline)")
        assert page.evaluate("bloomtrack.coastline.getLayers().length") > 10
        page.fill("#speedup", "100")
        page.click("#start")
        wait_for(lambda: page.evaluate("(bloomtrack.session || '').startsWith('mission-')") and records(page) > 40,
                 what="the mission's records")  # fmt: skip
        wait_for(lambda: page.evaluate("bloomtrack.arrows.truth.getLatLngs().length") == 2, what="the true arrow")
        truth = page.locator("path.arrow-truth")
        assert truth.get_attribute("stroke") == "#d53f8c" and truth.get_attribute("stroke-dasharray") == "6 4"
        shaft, head = page.evaluate("bloomtrack.arrows.truth.getLatLngs().map(part => part.length)")
        assert (shaft, head) == (2, 3)  # a shaft and a head of two strokes meeting at the tip
        tip = page.evaluate("(([s, h]) => [s[1], h[1]].map(p => [p.lat, p.lng]))(bloomtrack.arrows.truth.getLatLngs())")
        assert tip[0] == tip[1]  # the head's strokes meet at the shaft's end
        # the vehicle turned to its heading: the last record's, as a compass bearing
        page.click("#pause")
        page.wait_for_timeout(600)
        heading = page.evaluate("bloomtrack.main.at(-1)[bloomtrack.F.heading]")
        shown = float(page.get_attribute(".vehicle-marker", "data-heading"))
        assert shown == pytest.approx((90.0 - np.degrees(heading)) % 360.0, abs=0.1)
        assert f"rotate({shown:.1f}deg)" in page.get_attribute(".vehicle-marker svg", "style")
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "console_map_reading.png"))
        if os.environ.get("BLOOMTRACK_UPDATE_DOCS"):
            shutil.copy(ARTIFACTS / "console_map_reading.png", ROOT / "docs" / "console_map_reading.png")
        # a new delta_ref: the front is drawn again at it, and so is its label
        before = page.evaluate("JSON.stringify(bloomtrack.frontLayer.toGeoJSON())")
        page.fill("#delta", "5.5")
        page.click("#set-delta")
        page.click("#resume")
        wait_for(lambda: "5.5" in page.inner_text("#front-label"), what="the front's label at the new delta_ref")
        assert page.evaluate("bloomtrack.frontLayer.toGeoJSON().features[0].properties.level_mg_m3") == 5.5
        assert page.evaluate("JSON.stringify(bloomtrack.frontLayer.toGeoJSON())") != before
        page.click("#pause")
        # the pointer's coordinates, and a range and bearing between two clicks
        a, b = (20.95, 61.45), (21.05, 61.52)
        pt = page.evaluate(
            f"(() => {{ const p = bloomtrack.map.latLngToContainerPoint([{a[1]}, {a[0]}]); return [p.x, p.y]; }})()"
        )
        box = page.locator("#map").bounding_box()
        page.mouse.move(box["x"] + pt[0], box["y"] + pt[1])
        under = page.evaluate(f"bloomtrack.map.containerPointToLatLng([{pt[0]}, {pt[1]}])")
        shown = re.fullmatch(r"([\d.]+)° N, ([\d.]+)° E", page.inner_text("#cursor-coords"))
        step = page.evaluate(f"bloomtrack.map.containerPointToLatLng([{pt[0]} + 1, {pt[1]} + 1])")
        px_lat, px_lon = abs(step["lat"] - under["lat"]), abs(step["lng"] - under["lng"])  # one pixel, in degrees
        assert abs(float(shown[1]) - under["lat"]) <= px_lat and abs(float(shown[2]) - under["lng"]) <= px_lon
        page.click("#measure")
        click_lonlat(page, *a)
        click_lonlat(page, *b)
        ends = page.evaluate("bloomtrack.measureDone[0].getLayers().filter(l => l.getLatLng).map(l => l.getLatLng())")
        (lat0, lon0), (lat1, lon1) = [(p["lat"], p["lng"]) for p in ends]
        az, _, dist = pyproj.Geod(ellps="WGS84").inv(lon0, lat0, lon1, lat1)
        text = page.inner_text("#measure-out")  # "8.92 km, bearing 37.7°"
        km, bearing = float(text.split(" km")[0]), float(text.split("bearing ")[1].rstrip("°"))
        assert km * 1000 == pytest.approx(dist, rel=3e-3) and bearing == pytest.approx(az % 360, abs=0.2)
        assert page.evaluate("bloomtrack.plan.waypoints.length") == 0 or not page.evaluate("bloomtrack.mode")
        assert not errors, errors
    finally:
        page.close()
        console.stop_all()


def test_a_laptops_1024_by_768_screen_holds_the_whole_console(browser, server):
    """At 1024 x 768: plot titles on one line, every plot and its legend above the fold, buttons 28 px tall or
    more, the map's legend folded (it opens on a click) and clear of the layer switch and the colour bar."""
    page = browser.new_page(viewport={"width": 1024, "height": 768})
    try:
        page.goto(f"{server.url}/?token={TOKEN}", timeout=20_000)
        page.wait_for_function("window.bloomtrack && bloomtrack.plots && bloomtrack.plots.branch", timeout=20_000)
        page.wait_for_timeout(300)
        box = lambda sel: page.evaluate(  # noqa: E731
            f"[...document.querySelectorAll('{sel}')].filter(e => e.offsetParent !== null)"
            ".map(e => { const r = e.getBoundingClientRect(); return [r.left, r.top, r.right, r.bottom]; })"
        )
        titles = box(".u-title")
        assert len(titles) == 3 and all(b - t <= 20 for _, t, _, b in titles), titles
        for sel in (".u-over", ".u-legend"):
            assert all(b <= 768 for _, _, _, b in box(sel)), (sel, box(sel))
        heights = page.evaluate(
            "[...document.querySelectorAll('#side button')].map(b => b.getBoundingClientRect().height)"
        )
        assert min(heights) >= 28, heights
        assert page.evaluate("document.querySelector('#legend').open") is False
        overlap = lambda a, b: a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]  # noqa: E731
        (legend,), (layers,), (bar,) = box("#legend"), box(".leaflet-control-layers"), box("#colorbar")
        assert not overlap(legend, layers) and not overlap(legend, bar) and not overlap(bar, layers)
        page.click("#legend summary")
        assert page.evaluate("document.querySelector('#legend').open") is True and "vehicle" in page.inner_text(
            "#legend"
        )
    finally:
        page.close()


def test_a_second_tab_draws_the_running_missions_route(browser, server, console):
    """The route the operator started is drawn by a viewer that opens later without the token, and again when
    the operator sends a new plan under way."""
    page, errors = open_page(browser, f"{server.url}/?token={TOKEN}")
    viewer = None
    try:
        page.click("#plan-clear")
        page.click("#mode-waypoints")
        for lon, lat in WATER:
            page.fill("#plan-coords", f"{lon}, {lat}")
            page.press("#plan-coords", "Enter")
        wait_for(lambda: page.inner_text("#plan-msg").startswith("plan accepted: 2 leg(s)"), what="the plan")
        page.fill("#speedup", "20")
        page.click("#start")
        wait_for(lambda: records(page) > 5, what="the mission's records")
        viewer, viewer_errors = open_page(browser, server.url + "/")
        wait_for(lambda: viewer.locator("path.review-point").count() == 3, what="the route in the second tab")
        assert viewer.locator("path.review-route").count() == 1
        name = page.evaluate("bloomtrack.session")
        ok = page.evaluate(
            """(token) => fetch('/api/sessions/' + bloomtrack.session + '/command', {method: 'POST',
                headers: {'Content-Type': 'application/json', 'X-Bloomtrack-Token': token},
                body: JSON.stringify({kind: 'set_plan', value: [[20.95, 61.495]]})}).then(r => r.status)""",
            TOKEN,
        )
        assert ok == 200
        wait_for(lambda: viewer.locator("path.review-point").count() == 2, what="the new route in the second tab")
        assert console.sessions[name].status()["plan"]["plan"]["waypoints"] == [[20.95, 61.495]]
        assert not errors and not viewer_errors, (errors, viewer_errors)
    finally:
        page.close()
        if viewer is not None:
            viewer.close()
        console.stop_all()


def test_the_track_coloured_by_measured_against_the_satellite_prior(browser, server, console):
    """Each record carries the previous days' mean where the vehicle is (the prior the bloom map starts from);
    the layer colours the track by measured / prior, each run of one class drawn in that class's colour."""
    page, errors = open_page(browser, f"{server.url}/?token={TOKEN}")
    try:
        page.fill("#speedup", "200")
        page.click("#start")
        wait_for(lambda: (page.evaluate("bloomtrack.session") or "").startswith("mission-") and records(page) > 300,
                 what="the mission's records")  # fmt: skip
        page.click("#pause")
        page.hover(".leaflet-control-layers")
        page.locator(".leaflet-control-layers-overlays label", has_text="measured vs the previous").locator(
            "input"
        ).check()
        page.wait_for_timeout(500)
        # the records drawn so far and their runs, read at once (the stream may still be delivering)
        recs, runs, colors = page.evaluate(
            "[bloomtrack.main.slice(0, bloomtrack.dev.upto), bloomtrack.dev.runs,"
            " bloomtrack.dev.layer.getLayers().map(l => l.options.color)]"
        )
        assert len(recs) > 300
        F = {name: k for k, name in enumerate(RECORD_FIELDS)}
        for r in recs[:: max(len(recs) // 20, 1)]:  # the prior at the vehicle: the console's, as the bloom map's
            want = console.prior.value_lonlat([r[F["lon"]]], [r[F["lat"]]])[0]
            assert r[F["chl_prior"]] == pytest.approx(float(want), rel=1e-9)
        ratio = np.log10([r[F["chl_measured"]] / r[F["chl_prior"]] for r in recs])
        cls = np.searchsorted([-0.3, -0.1, -0.03, 0.03, 0.1, 0.3], ratio, side="right")
        assert runs and sum(run["k1"] - run["k0"] + 1 for run in runs) == len(recs)
        for run in runs:
            assert set(cls[run["k0"] : run["k1"] + 1]) == {run["cls"]}, run
        palette = ["#2166ac", "#67a9cf", "#d1e5f0", "#bdbdbd", "#fddbc7", "#ef8a62", "#b2182b"]
        assert colors == [palette[run["cls"]] for run in runs]
        assert page.evaluate("bloomtrack.map.hasLayer(bloomtrack.dev.layer)")
        assert not errors, errors
    finally:
        page.close()
        console.stop_all()


def _gdal_chart(path: Path, west: float, south: float, east: float, north: float, size=(300, 150)) -> Path:
    """A north-up RGB chart in EPSG:4326 written by GDAL (rasterio), with GDAL's own world file beside it."""
    import rasterio
    from rasterio.transform import from_bounds

    w, h = size
    rgb = np.zeros((3, h, w), dtype=np.uint8)
    rgb[0] = np.linspace(0, 255, w, dtype=np.uint8)[None, :]  # a gradient, so that it is an image
    rgb[2] = 180
    with rasterio.open(
        path, "w", driver="PNG", width=w, height=h, count=3, dtype="uint8", crs="EPSG:4326",
        transform=from_bounds(west, south, east, north, w, h), WORLDFILE="YES",
    ) as dst:  # fmt: skip
        dst.write(rgb)
    return path


def test_an_offline_base_map_is_placed_by_its_world_file(tmp_path):
    """console.basemap reads the world file GDAL writes beside a PNG (rasterio, WORLDFILE=YES): the image's bounds
    are GDAL's to 1e-9 deg.  A rotated image, one in metres, one without a world file and a JPEG named .png are
    refused, naming the file and what was expected."""
    from bloomtrack.console.basemap import BaseMapError, load_base_map

    chart = _gdal_chart(tmp_path / "chart.png", 21.30, 61.45, 21.60, 61.60)
    world = next(p for p in tmp_path.iterdir() if p.suffix.lower() in (".pgw", ".wld", ".pngw"))  # GDAL's name
    bm = load_base_map(chart)
    assert bm.media_type == "image/png" and bm.data == chart.read_bytes()
    np.testing.assert_allclose(np.array(bm.bounds), [[61.45, 21.30], [61.60, 21.60]], atol=1e-9)
    lines = world.read_text().split()
    world.write_text("\n".join([lines[0], "0.0001", *lines[2:]]))  # D: rotated
    with pytest.raises(BaseMapError, match=f"{world.name}.*rotated"):
        load_base_map(chart)
    world.write_text("\n".join(["30.0", "0", "0", "-30.0", "250000.0", "6820000.0"]))  # metres (UTM)
    with pytest.raises(BaseMapError, match="not lon/lat degrees.*EPSG:4326"):
        load_base_map(chart)
    world.unlink()
    with pytest.raises(BaseMapError, match="no world file beside it"):
        load_base_map(chart)
    from PIL import Image

    Image.new("RGB", (4, 4)).save(tmp_path / "photo.png", format="JPEG")
    with pytest.raises(BaseMapError, match="a JPEG image named .png"):
        load_base_map(tmp_path / "photo.png")


def test_the_base_map_lies_under_the_data_in_the_page(browser, server, console, tmp_path):
    """With a base map, the page draws it (loaded from /api/basemap, in a pane under the data's layers, where its
    world file puts it) and lists it in the layer switch; without one it asks for none."""
    from bloomtrack.console.basemap import load_base_map

    (s, w), (n, e) = console.layers.bounds
    chart = _gdal_chart(tmp_path / "coast.png", w - 0.1, s - 0.05, e + 0.1, n + 0.05)
    console.base_map = load_base_map(chart)
    try:
        page, errors = open_page(browser, f"{server.url}/?token={TOKEN}")
        try:
            wait_for(lambda: page.evaluate("bloomtrack.baseMap && bloomtrack.baseMap.getElement().complete"),
                     what="the base map's image")  # fmt: skip
            got = page.evaluate(
                """(() => { const img = bloomtrack.baseMap.getElement(); const b = bloomtrack.baseMap.getBounds();
                    return [img.naturalWidth, img.naturalHeight, img.src, getComputedStyle(img.parentElement).zIndex,
                            b.getSouth(), b.getWest(), b.getNorth(), b.getEast()]; })()"""
            )
            assert got[:2] == [300, 150] and got[2].endswith("/api/basemap"), got
            assert int(got[3]) < 400  # below Leaflet's overlay pane (400): under the data's image and lines
            np.testing.assert_allclose(got[4:], [s - 0.05, w - 0.1, n + 0.05, e + 0.1], atol=1e-9)
            page.hover(".leaflet-control-layers")
            assert "base map: coast.png (offline)" in page.inner_text(".leaflet-control-layers")
            assert not errors, errors
        finally:
            page.close()
    finally:
        console.base_map = None
    page, errors = open_page(browser, f"{server.url}/?token={TOKEN}")
    try:
        assert page.evaluate("bloomtrack.baseMap === undefined") and not errors, errors
    finally:
        page.close()
