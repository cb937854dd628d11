"""The live bridge and the vehicle simulator on loopback (127.0.0.1 only), for each transport: Zenoh
(ROS 2, rmw_zenoh's layout) and rosbridge (roslibpy against the vehicle's rosbridge endpoint).  The
paper's mission on the real 17 April 2021 map, shortened to 5 minutes of mission time at x20."""

from __future__ import annotations

import contextlib
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from bloomtrack.logschema import REASON
from bloomtrack.mission.config import load_config
from bloomtrack.mission.pipeline import run_pipeline
from bloomtrack.missionlog import read_log
from bloomtrack.ros.transport import ZenohTransport, dds_type_name
from bloomtrack.ros.vehicle_sim import rehearse
from conftest import (
    OLCI_KERNEL,
    OLCI_KERNEL_FILE,
    REAL_DATA_DIR,
    assert_flies_the_simulations_track,
    assert_the_vehicles_health_came,
    free_port,
    open_page,
    records,
    wait_for,
)

ROOT = Path(__file__).resolve().parents[1]
SPEEDUP = 20.0


def fly(cfg, kind: str, out: Path, **vehicle_kw):
    return rehearse(cfg, kind, out, data_dir=REAL_DATA_DIR, kernel=OLCI_KERNEL, speedup=SPEEDUP, **vehicle_kw)


@pytest.fixture(scope="module")
def pure(real_files, tmp_path_factory):
    cfg = load_config(ROOT / "configs" / "paper_mission.toml", ["limits.max_time_s=300.0", "limits.energy_wh=500.0"])
    res = run_pipeline(cfg, tmp_path_factory.mktemp("pure"), data_dir=REAL_DATA_DIR, kernel=OLCI_KERNEL, report=False)
    return cfg, read_log(res.mission.logdir)


@pytest.mark.slow
@pytest.mark.parametrize("kind,profile", [("rosbridge", "smarc-2022")])
def test_bridge_and_vehicle_sim_fly_the_simulations_mission(pure, kind, profile, tmp_path):
    """ROS 1 through rosbridge with the 2022 trial's types (waypoints in UTM): the vehicle's tree takes every
    waypoint, and the track is the simulation's.  (ROS 2 on Zenoh with SMaRC's ROS 2 types, lat/lon waypoints:
    tests/test_ros_peers.py, the vehicle on zenoh-ros2-sdk.)"""
    from bloomtrack.ros.waypoints import smarc_bt_accepts, utm_zone

    cfg, sim_log = pure
    live, link, vehicle = fly(cfg, kind, tmp_path / "bridge", profile=profile)
    assert live.end_reason == "time limit reached (limits.max_time_s = 300)"
    assert vehicle.end_reason == "the tracker ended the mission (enable = false)"
    log = read_log(tmp_path / "bridge" / "log")
    # one step per sample of the vehicle, and a silence tick where a sample came over 2 s of mission time late (0.1 s
    # of wall at x20: a loaded machine's hiccup, met by the live driver's fault handling)
    ticks = int(np.isnan(log["chl_measured"].values).sum())
    assert ticks <= 3 and live.steps - ticks == sim_log.sizes["obs"] == len(vehicle.track)
    # the same track as the pure simulation (a waypoint that came late, a loaded machine's hiccup: within a step's run)
    assert_flies_the_simulations_track(vehicle.track, pure)
    # how many steps the waypoint came later than the step's 50 ms of wall time (vehicle.waited_steps) and the
    # latency are wall-clock figures of a shared machine: benchmarks/bench_bridge.py measures them, not this test
    # (rosbridge under load: 56 late steps of 301 in one CI run, with the track still the simulation's)
    # time never runs back: a sample that came after its silence tick is stepped at the tick's time (run_live)
    steps_dt = np.diff(log["time"].values)
    assert log.sizes["obs"] == live.steps and np.all(steps_dt >= 0) and np.sum(steps_dt == 0) <= ticks
    assert np.isfinite(log["fix_x"].values).mean() > 0.99  # every step had its fix
    assert link.stats.sent == live.steps - 1 and len(link.stats.latency_s) > 0.9 * live.steps
    # SAM's ROS 1 depth (std_msgs/Float64) and battery (sensor_msgs/BatteryState, a 0-1 fraction) as the console
    # shows them
    assert_the_vehicles_health_came(link.stats, len(vehicle.track))
    # the vehicle's behaviour tree (smarc_bt's A_ReadWaypoint rule, applied by the vehicle to every waypoint)
    # dropped none; the last one as sent, in the frame the profile's tree reads
    assert vehicle.rejected == 0
    wp = link.stats.last_waypoint
    assert smarc_bt_accepts(wp, utm_zone(wp["lon"], wp["lat"])) == (True, "")
    assert wp["pose"]["header"]["frame_id"] == link.profile.waypoint_frame
    # no SMaRC vehicle acknowledges waypoints: the log says so once, and nothing waits for acknowledgements
    assert "wp_ack" not in link.stats.received
    events = [json.loads(x) for x in (tmp_path / "bridge" / "log" / "events.jsonl").read_text().splitlines()]
    assert [e["code"] for e in events].count(REASON.link_has_no_acknowledgement) == 1
    assert json.loads((tmp_path / "bridge" / "log" / "meta.json").read_text())["profile"] == profile


@pytest.mark.slow
def test_link_faults_are_handled_by_the_tree_and_logged(pure, tmp_path):
    cfg, _ = pure
    live, _, vehicle = fly(
        cfg,
        "zenoh",
        tmp_path / "bridge",
        mute={"chlorophyll_sampling": [(60.0, 90.0)], "gps": [(120.0, 150.0)]},
        silences=[(200.0, 215.0)],
    )
    assert live.end_reason == "time limit reached (limits.max_time_s = 300)"  # gaps under the limits: it goes on
    events = [json.loads(x) for x in (tmp_path / "bridge" / "log" / "events.jsonl").read_text().splitlines()]

    def codes(t0, t1):
        return {e["code"] for e in events if t0 <= e["t"] < t1}

    assert REASON.no_sample in codes(60, 91)  # no chlorophyll: steps on Ticks, logged
    # the link down 15 s both ways, and back: an outage with what it cost (a muted sensor alone is not one)
    (outage,) = [e for e in events if e["code"] == REASON.link_outage]
    assert 215 <= outage["t"] <= 217 and outage["text"].startswith("link outage of 1")
    assert "15 samples never came" in outage["text"] or "16 samples never came" in outage["text"], outage
    assert REASON.no_gps_fix_dead_reckoning in codes(120, 151)  # no fix: dead reckoning
    # the link down both ways: steps on Ticks, dead reckoning (a step logs one reason: navigation's)
    assert REASON.no_gps_fix_dead_reckoning in codes(201, 215)
    # outside the gaps, a step may still miss its fix when the fix comes more than the bridge's reorder wait
    # (5 ms of wall) after its sample: a loaded machine's hiccup (CI: one step at 152-199 s; three burners on two
    # cores here: 0-3 steps of 300), not a fault that leaked; a leak would be a run of tens of steps
    stray = [
        e
        for e in events
        if e["code"] in (REASON.no_sample, REASON.no_gps_fix_dead_reckoning)
        and not any(t0 <= e["t"] < t1 for t0, t1 in [(60, 95), (119, 152), (199, 217)])
    ]
    assert len(stray) <= 3, stray
    log = read_log(tmp_path / "bridge" / "log")
    t = log["time"].values
    assert np.diff(t[(t > 195) & (t < 220)]).max() < 3.5  # ticked through the silence (every 2 s)
    assert np.nanmax(log["fix_age"].values) >= 29  # dead reckoning through the GPS gap


@pytest.mark.slow
def test_a_rosbridge_server_that_goes_away_ends_the_mission_in_one_line(pure, tmp_path):
    """The vehicle's rosbridge server stops mid-mission: after reconnect_s without it, the bridge ends with
    `link failed`, one event, and a log readable up to its last step."""
    import threading
    import time

    from bloomtrack.mission.pipeline import load_world
    from bloomtrack.ros.bridge import run_bridge
    from bloomtrack.ros.vehicle_sim import VehicleSim, loopback_pair

    cfg, _ = pure
    world = load_world(cfg, REAL_DATA_DIR)
    vehicle_side, bridge_side = loopback_pair("rosbridge")
    bridge_t = bridge_side()
    bridge_t.reconnect_s = 2.0
    sim = VehicleSim(cfg, world, vehicle_side, speedup=SPEEDUP)

    def fly_then_stop():
        sim.run(max_steps=60)
        vehicle_side.close()  # the server goes away

    thread = threading.Thread(target=fly_then_stop, daemon=True)
    t0 = time.monotonic()
    try:
        live, link = run_bridge(
            cfg, bridge_t, tmp_path / "bridge", data_dir=REAL_DATA_DIR, kernel=OLCI_KERNEL, clock_rate=SPEEDUP,
            max_wall_s=60.0, on_ready=lambda _: thread.start(),
        )  # fmt: skip
    finally:
        thread.join(10)
        bridge_t.close()
    assert (
        live.end_reason.startswith("link failed: rosbridge at ws://127.0.0.1:")
        and "connection closed" in live.end_reason
    )
    assert time.monotonic() - t0 < 30.0
    log = read_log(tmp_path / "bridge" / "log")
    assert 55 <= log.sizes["obs"] <= 80 and log.attrs["end_reason"] == live.end_reason
    events = [json.loads(x) for x in (tmp_path / "bridge" / "log" / "events.jsonl").read_text().splitlines()]
    assert [e["code"] for e in events].count(REASON.link_failed) == 1


@pytest.mark.slow
def test_a_silence_beyond_the_limit_aborts(pure, tmp_path):
    cfg, _ = pure
    cfg = load_config(
        ROOT / "configs" / "paper_mission.toml", ["limits.max_time_s=300.0", "limits.max_sample_gap_s=20.0"]
    )
    live, _, vehicle = fly(cfg, "zenoh", tmp_path / "bridge", silences=[(50.0, 300.0)])
    assert live.end_reason.startswith("abort: no chlorophyll sample for")
    events = [json.loads(x) for x in (tmp_path / "bridge" / "log" / "events.jsonl").read_text().splitlines()]
    abort = [e for e in events if e["code"] == REASON.no_sample_timeout]
    assert len(abort) == 1 and 69 <= abort[0]["t"] <= 75


@pytest.mark.slow
def test_waypoints_not_acknowledged_are_logged_then_abort(pure, tmp_path):
    """A vehicle whose profile (a user's profile file) has a waypoint feedback topic is held to it."""
    cfg, _ = pure
    profile = tmp_path / "acking.toml"
    profile.write_text(
        'base = "smarc-ros1"\n[topics]\nwp_ack = ["smarc_bt/live_wp/ack", "smarc_bt/msg/GotoWaypoint"]\n'
    )
    cfg = cfg.set({"limits.max_wp_ack_s": 40.0, "link.profile": str(profile)})
    # the vehicle's waypoint behaviour stalls for 30 s, recovers, then stalls for good
    live, link, vehicle = fly(cfg, "rosbridge", tmp_path / "bridge", deaf=[(100.0, 130.0), (200.0, 400.0)])
    assert link.profile.name == "acking" and link.stats.received["wp_ack"] > 90
    assert live.end_reason.startswith("abort: waypoints not acknowledged for 4")
    events = [json.loads(x) for x in (tmp_path / "bridge" / "log" / "events.jsonl").read_text().splitlines()]
    t_of = {code: [e["t"] for e in events if e["code"] == code] for code in {e["code"] for e in events}}
    warned = t_of[REASON.waypoints_unacknowledged]
    # 10 s after the last acknowledged waypoint (sent a step or two before the stall began), then 40 s
    assert len(warned) == 2 and 106 <= warned[0] <= 114 and 206 <= warned[1] <= 214
    again = t_of[REASON.waypoints_acknowledged_again]
    assert len(again) == 1 and 130 <= again[0] <= 136
    assert len(t_of[REASON.waypoint_ack_timeout]) == 1 and 236 <= t_of[REASON.waypoint_ack_timeout][0] <= 244
    assert vehicle.end_reason == "the tracker ended the mission (enable = false)"


def test_zenoh_key_expressions_are_rmw_zenohs():
    t = ZenohTransport(f"tcp/127.0.0.1:{free_port()}", listen=True)
    humble = ZenohTransport(f"tcp/127.0.0.1:{free_port()}", listen=True, distro="humble", profile="smarc2")
    try:
        key = t.key("gps")
        assert key.startswith("0/sam/core/gps/sensor_msgs::msg::dds_::NavSatFix_/RIHS01_")
        assert len(key.rsplit("_", 1)[1]) == 64
        assert dds_type_name("smarc_msgs/msg/ChlorophyllSample") == "smarc_msgs::msg::dds_::ChlorophyllSample_"
        assert t.key("wp", "*").endswith("/smarc_bt/live_wp/wp/smarc_msgs::msg::dds_::GotoWaypoint_/*")
        # Humble's rmw_zenoh has no type hashes in its keys; smarc2's waypoint type
        assert humble.key("gps") == "0/sam/core/gps/sensor_msgs::msg::dds_::NavSatFix_/TypeHashNotSupported"
        assert humble.key("wp").endswith("/smarc_mission_msgs::msg::dds_::GotoWaypoint_/TypeHashNotSupported")
        assert humble.key("chlorophyll_sampling").startswith("0/sam/algae_tracking/measurement/")
    finally:
        t.close()
        humble.close()


def test_each_zenoh_publisher_has_its_own_gid_and_sequence():
    """rmw_zenoh counts the gaps in each publisher's sequence numbers (per gid) as lost messages: each of
    the bridge's publishers numbers its own messages from 1, under a gid of its own."""
    import struct
    import time

    port = free_port()
    vehicle = ZenohTransport(f"tcp/127.0.0.1:{port}", listen=True)
    bridge = ZenohTransport(f"tcp/127.0.0.1:{port}")
    got: dict[str, list] = {"vp": [], "wp_enable": []}
    subs = []
    try:
        for kind in got:
            on = lambda s, kind=kind: got[kind].append(s.attachment.to_bytes())  # noqa: E731
            subs.append(vehicle.session.declare_subscriber(vehicle.key(kind, "*"), on))
        time.sleep(0.5)
        for _ in range(3):
            bridge.publish("wp_enable", {"data": True})
            bridge.publish("vp", {"position": {"latitude": 59.3, "longitude": 18.7}})
        deadline = time.monotonic() + 10.0
        while min(len(v) for v in got.values()) < 3 and time.monotonic() < deadline:
            time.sleep(0.05)
        seq = {k: [struct.unpack("<q", a[:8])[0] for a in v] for k, v in got.items()}
        gid = {k: {a[17:] for a in v} for k, v in got.items()}
        assert seq == {"vp": [1, 2, 3], "wp_enable": [1, 2, 3]}
        assert all(len(g) == 1 and len(next(iter(g))) == 16 for g in gid.values()) and gid["vp"] != gid["wp_enable"]
        assert all(a[16] == 16 for v in got.values() for a in v)  # the gid's length, as rmw_zenoh writes it
    finally:
        for sub in subs:
            sub.undeclare()
        bridge.close()
        vehicle.close()


def test_zenoh_liveliness_tokens_are_rmw_zenohs():
    """The bridge's node, publishers and subscriptions announce themselves as rmw_zenoh does (what
    `ros2 node list` / `ros2 topic list` read): tokens under @ros2_lv, in rmw_zenoh's layout."""
    import time

    port = free_port()
    vehicle = ZenohTransport(f"tcp/127.0.0.1:{port}", listen=True, node_name="bloomtrack_vehicle_sim")
    bridge = ZenohTransport(f"tcp/127.0.0.1:{port}")
    try:
        bridge.subscribe("gps", lambda m: None)
        bridge.advertise("wp")
        zid = str(bridge.session.info.zid())

        def tokens() -> list[str]:
            return [str(r.ok.key_expr) for r in vehicle.session.liveliness().get("@ros2_lv/0/**", timeout=2.0) if r.ok]

        deadline = time.monotonic() + 10.0
        while len([k for k in tokens() if f"/{zid}/" in k]) < 3 and time.monotonic() < deadline:
            time.sleep(0.1)
        order = {"NN": 0, "MP": 1, "MS": 2}
        node, pub, sub = sorted((k for k in tokens() if f"/{zid}/" in k), key=lambda k: order[k.split("/")[5]])
        assert node == f"@ros2_lv/0/{zid}/0/0/NN/%/%sam/bloomtrack"
        parts = pub.split("/")
        assert len(parts) == 13 and parts[5] == "MP" and parts[6:9] == ["%", "%sam", "bloomtrack"]
        assert (
            parts[9:12]
            == [
                "%sam%smarc_bt%live_wp%wp",
                "smarc_msgs::msg::dds_::GotoWaypoint_",
                bridge.store.hash_rihs01("smarc_msgs/msg/GotoWaypoint"),
            ]
            and parts[12] == "::,10:,:,:,,"  # keep last 10 (rmw_zenoh's own default depth is 42)
        )
        assert sub.split("/")[5] == "MS" and sub.split("/")[9] == "%sam%core%gps"
        assert all(p for p in sub.split("/"))  # rmw_zenoh refuses a token with an empty part
        bridge.close()  # a closed transport withdraws its tokens
        deadline = time.monotonic() + 10.0
        while [k for k in tokens() if f"/{zid}/" in k] and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [k for k in tokens() if f"/{zid}/" in k]
        assert any("/NN/%/%sam/bloomtrack_vehicle_sim" in k for k in tokens())  # the other node's are still there
    finally:
        bridge.close()
        vehicle.close()


@pytest.mark.slow
def test_tracking_over_the_bridge_publishes_the_gradient_in_the_vehicles_axes(real_files, tmp_path):
    """From a start on the front (engaged once the estimator has a gradient, at 199 s) the bridge tracks, and
    publishes the gradient topic: unit length, per degree of lon and lat, at the virtual position."""
    from bloomtrack.geo import metres_per_degree_at

    cfg = load_config(
        ROOT / "configs" / "paper_mission.toml",
        ["limits.max_time_s=330.0", "start.lon=21.1190", "start.lat=61.51412"],
    )
    live, link, vehicle = fly(cfg, "zenoh", tmp_path / "bridge")
    log = read_log(tmp_path / "bridge" / "log")
    tracking = log["phase"].values == 1
    assert tracking.sum() > 100 and live.end_reason.startswith("time limit")
    assert link.stats.gradients == int(np.sum(tracking & np.isfinite(log["grad_est_x"].values)))
    g = link.stats.last_gradient
    assert math.hypot(g["x"], g["y"]) == pytest.approx(1.0)
    assert "theta" not in g  # the 2022 trial's AlgaeFrontGradient (the default profile's) had no theta
    mx, my = (float(v[0]) for v in metres_per_degree_at(g["lon"], g["lat"]))
    last = np.flatnonzero(tracking & np.isfinite(log["grad_est_x"].values))[-1]  # the last one published
    east, north = log["grad_est_x"].values[last], log["grad_est_y"].values[last]
    assert math.atan2(g["y"] / my, g["x"] / mx) == pytest.approx(math.atan2(north, east), abs=1e-9)


BRIDGE_TOKEN = "test-token-0123456789abcdef"


@contextlib.contextmanager
def bridged_console(cfg, tmp_path, log_dirs=(), **vehicle_kw):
    """A bridged mission as a console's live session on loopback: the console served, the bridge (Zenoh) to a
    simulated vehicle (vehicle_kw: its faults) at x SPEEDUP; yields (console, server url, session); all stopped."""
    import threading

    from bloomtrack.console.app import ServerThread, build_console, create_app
    from bloomtrack.ros.bridge import run_bridge
    from bloomtrack.ros.vehicle_sim import VehicleSim, loopback_pair

    con = build_console(cfg, tmp_path / "console", data_dir=REAL_DATA_DIR, token=BRIDGE_TOKEN, log_dirs=list(log_dirs))
    vehicle_side, bridge_side = loopback_pair("zenoh", profile=cfg.link.profile)
    bridge_t = bridge_side()
    sim = VehicleSim(cfg, con.world, vehicle_side, speedup=SPEEDUP, **vehicle_kw)
    vehicle = threading.Thread(target=sim.run, name="vehicle-sim", daemon=True)

    def fly(hooks):
        return run_bridge(
            cfg, bridge_t, tmp_path / "bridge", data_dir=REAL_DATA_DIR, kernel=con.kernel, clock_rate=SPEEDUP,
            max_wall_s=60.0, hooks=hooks, on_ready=lambda _: vehicle.start(),
        )  # fmt: skip

    try:
        with ServerThread(create_app(con)) as srv:
            yield con, srv.url, con.attach_live("bridge", fly, tmp_path / "bridge" / "log")
    finally:
        sim.stop()
        if vehicle.ident is not None:
            vehicle.join(30)
        bridge_t.close()
        vehicle_side.close()
        con.stop_all()


@pytest.mark.slow
def test_the_console_shows_and_commands_a_bridged_mission(pure, browser, tmp_path):
    """The bridge as the console's live session, in Chromium: the page follows it (no truth, the vehicle's
    pace; a smarc2 vehicle's depth and battery in the state table); the operator's delta_ref reaches the tracker
    core over the vehicle's link and is logged."""
    import httpx

    from bloomtrack.console.session import RECORD_FIELDS

    cfg, _ = pure
    cfg = cfg.set(
        {"limits.max_time_s": 120.0, "data.kernel": str(OLCI_KERNEL_FILE), "link.profile": "smarc2",
         "limits.energy_wh": 500.0}
    )  # fmt: skip
    token = BRIDGE_TOKEN
    with bridged_console(cfg, tmp_path, log_dirs=[tmp_path]) as (con, base, session):
        page, errors = open_page(browser, f"{base}/?token={token}")  # it follows the running mission
        wait_for(lambda: records(page) > 20, what="the bridged mission's steps in the page")
        # the state panel follows the session's status, which may come after the first records
        wait_for(lambda: "live (bridge)" in page.locator("#state").inner_text(), what="the live state in the page")
        assert "the vehicle's pace" in page.locator("#state").inner_text()
        state = page.locator("#state").inner_text()  # smarc/depth and smarc/battery_percent, as the vehicle gave them
        assert re.search(r"depth \(vehicle\)\s+0\.0 m", state), state
        assert re.search(r"battery \(vehicle\)\s+(99|100) %", state), state
        assert page.locator("#set-speedup").is_disabled()
        api = httpx.Client(base_url=base, headers={"X-Bloomtrack-Token": token}, timeout=10.0)
        status = next(s for s in api.get("/api/sessions").json()["sessions"] if s["name"] == "bridge")
        assert status["live"] is True and status["speedup"] is None
        url = "/api/sessions/bridge/command"
        refused = api.post(url, json={"kind": "speedup", "value": 50})
        assert refused.status_code == 409 and "own pace" in refused.json()["text"]
        ok = api.post(url, json={"kind": "set_delta_ref", "value": 7.2})
        assert ok.status_code == 200 and ok.json()["text"] == "operator: delta_ref = 7.2"
        session.join(60.0)
        assert session.state == "ended" and session.end_reason == "time limit reached (limits.max_time_s = 120)"
        page.wait_for_function("bloomtrack.status && bloomtrack.status.state === 'ended'", timeout=20_000)
        wait_for(lambda: records(page) == len(session.telemetry.records), what="every step in the page")
        assert page.evaluate("bloomtrack.track.getLatLngs().length") == records(page)
        recs = api.get("/api/sessions/bridge/records").json()["records"]
        api.close()
        assert errors == [], errors
        page.close()
    log = read_log(tmp_path / "bridge" / "log")
    assert len(recs) == log.sizes["obs"]  # every step in the page and in the log
    # one per sample of the 120 s, and any silence tick of a loaded machine (a CI run had one: 122 steps); ticks
    # at the end can reach the time limit before the last samples come (runs here: 120 and 117 samples, then
    # ticks): samples are missing only there, no more than the time the ticks ran ahead of the last one
    sampled = np.isfinite(log["chl_measured"].values)
    t = log["time"].values
    missing = 121 - int(sampled.sum())
    assert (~sampled).sum() <= 3 and missing >= 0
    assert missing == 0 or (not sampled[-1] and t[-1] >= 120 and missing <= t[-1] - t[sampled][-1] + 1)
    f = {name: RECORD_FIELDS.index(name) for name in ("lon", "delta_ref", "chl_true", "grad_true_x")}
    np.testing.assert_allclose([r[f["lon"]] for r in recs], log["lon"].values, rtol=0, atol=1e-9)
    assert all(r[f["chl_true"]] is None and r[f["grad_true_x"]] is None for r in recs)  # a live vehicle: no truth
    changed = next(k for k, r in enumerate(recs) if r[f["delta_ref"]] == 7.2)
    assert all(r[f["delta_ref"]] == 7.2 for r in recs[changed:]) and changed > 10
    events = [json.loads(x) for x in (tmp_path / "bridge" / "log" / "events.jsonl").read_text().splitlines()]
    assert any(e["code"] == REASON.operator_set and "delta_ref = 7.2" in e["text"] for e in events)


@pytest.mark.slow
def test_the_console_says_when_the_bridged_vehicle_falls_silent(pure, browser, tmp_path):
    """The vehicle sends nothing for 40 s of mission time (the bridge ticks on): the console's vehicle-link
    banner turns to VEHICLE SILENT with the abort limit, and back to receiving when the samples come again."""
    cfg, _ = pure
    cfg = cfg.set({"limits.max_time_s": 110.0, "data.kernel": str(OLCI_KERNEL_FILE)})
    banner = lambda: page.inner_text("#vehicle-link")  # noqa: E731
    with bridged_console(cfg, tmp_path, silences=[(30.0, 70.0)]) as (con, base, session):
        page, errors = open_page(browser, f"{base}/?token={BRIDGE_TOKEN}")
        wait_for(lambda: "vehicle link: receiving" in banner(), what="the vehicle link receiving")
        state = lambda: page.inner_text("#state")  # noqa: E731 - the link's counters, counting up
        wait_for(lambda: "link in" in state() and "link outages" in state(), what="the link's counters")
        counted = lambda: int(re.search(r"chlorophyll_sampling (\d+)", state())[1])  # noqa: E731
        n0 = counted()
        wait_for(lambda: counted() > n0 + 5, what="the samples counted")
        wait_for(lambda: "VEHICLE SILENT" in banner(), timeout_s=20.0, what="the silence on screen")
        assert "aborts at 120 s (limits.max_sample_gap_s)" in banner()
        assert "err" in page.get_attribute("#vehicle-link", "class")
        wait_for(lambda: "vehicle link: receiving" in banner(), timeout_s=20.0, what="the samples back")
        wait_for(lambda: re.search(r"link outages\s+1", state()), timeout_s=20.0, what="the outage counted")
        session.join(60.0)
        assert session.end_reason == "time limit reached (limits.max_time_s = 110)"
        assert not errors, errors
        page.close()


@pytest.mark.slow
def test_bridge_command_with_console_flies_and_reports(pure, tmp_path):
    """`bloomtrack bridge --console 0` against a vehicle simulator on loopback: the mission flies, the
    console's URL is printed, the log is written; the console closes after the mission (--console-linger 0)."""
    import threading

    from typer.testing import CliRunner

    from bloomtrack.cli import app
    from bloomtrack.mission.pipeline import load_world
    from bloomtrack.ros.transport import ZenohTransport
    from bloomtrack.ros.vehicle_sim import VehicleSim

    cfg, _ = pure
    port = free_port()
    vehicle_side = ZenohTransport(f"tcp/127.0.0.1:{port}", listen=True)
    # the vehicle runs until the bridge ends the mission (enable false), however long the bridge takes to start
    long = cfg.set({"limits.max_time_s": 1800.0})
    sim = VehicleSim(long, load_world(long, REAL_DATA_DIR), vehicle_side, speedup=SPEEDUP)
    vehicle = threading.Thread(target=sim.run, name="vehicle-sim", daemon=True)
    vehicle.start()  # the bridge's clock starts at the first message it hears
    try:
        result = CliRunner().invoke(
            app,
            [
                "bridge", str(ROOT / "configs" / "paper_mission.toml"), "--data-dir", str(REAL_DATA_DIR),
                "--transport", "zenoh", "--endpoint", f"tcp/127.0.0.1:{port}", "--clock-rate", str(SPEEDUP),
                "--set", f'data.kernel="{OLCI_KERNEL_FILE}"', "--set", "limits.max_time_s=60",
                "--console", "0", "--console-linger", "0", "--max-wall", "60", "-o", str(tmp_path / "br"),
            ],
        )  # fmt: skip
    finally:
        sim.stop()
        vehicle.join(30)
        vehicle_side.close()
    assert result.exit_code == 0, result.output
    assert "console on http://127.0.0.1:" in result.output and "?token=" in result.output
    assert "time limit reached (limits.max_time_s = 60); the log is in" in result.output
    log = read_log(tmp_path / "br" / "log")
    assert log.sizes["obs"] > 30 and log["time"].values[-1] == pytest.approx(60.0, abs=1.0)


@pytest.mark.parametrize("sensor_position", ["navigation", "actual"])
def test_the_vehicle_sim_reads_a_trial_map_where_the_simulation_driver_does(real_files, sensor_position):
    """A field trial's virtual sensor on the simulated vehicle reads the map at the vehicle's navigation (its GPS
    fixes fused with dead reckoning, a jump rejected, the position it also sends with the sample), as SAM's did and
    as the simulation driver does; with trial.sensor_position = "actual", at the vehicle's true position.  Either
    way the sample carries the navigation position, which a 100-m GPS jump at 20 s does not move."""
    from bloomtrack.mission.pipeline import load_world
    from bloomtrack.ros.profiles import load_profile
    from bloomtrack.ros.vehicle_sim import VehicleSim

    class Recorder:  # a transport that keeps what is published and answers nothing
        def __init__(self) -> None:
            self.sent: list[tuple[str, dict]] = []
            self.profile = load_profile("smarc-2022")

        def subscribe(self, kind, callback) -> None:
            pass

        def advertise(self, kind) -> None:
            pass

        def publish(self, kind, msg) -> None:
            self.sent.append((kind, msg))

    cfg = load_config(
        ROOT / "configs" / "field_trial.toml",
        [f"trial.sensor_position={sensor_position}", "faults.gps_jump=[[20.0, 100.0, 0.0]]"],
    )
    world = load_world(cfg, REAL_DATA_DIR)
    transport = Recorder()
    run = VehicleSim(cfg, world, transport, speedup=1e6).run(max_steps=40)
    samples = [m for kind, m in transport.sent if kind == "chlorophyll_sampling"]
    assert len(samples) == len(run.track) == 40
    fixes = np.array([world.frame.to_xy_scalar(m["longitude"], m["latitude"]) for k, m in transport.sent if k == "gps"])
    tagged = np.array([world.frame.to_xy_scalar(m["lon"], m["lat"]) for m in samples])
    assert np.hypot(*(fixes[20] - fixes[19])) > 90.0  # the fix jumps ...
    assert np.hypot(*np.diff(tagged, axis=0).T).max() < 3.0  # ... the navigation does not
    truth = run.track[["x", "y"]].to_numpy()
    assert np.hypot(*(tagged - truth).T).max() < 3.0 and np.abs(tagged - fixes).max() > 1e-3  # filtered, not the fix
    at_sample = np.array([world.value_at(*world.frame.to_xy_scalar(m["lon"], m["lat"])) for m in samples])
    at_true = np.array([world.value_at(x, y) for x, y in zip(run.track["x"], run.track["y"])])
    read = run.track["chl_true"].to_numpy()
    assert np.all(np.isfinite(read))
    if sensor_position == "navigation":
        np.testing.assert_allclose(read, at_sample, rtol=0, atol=1e-9)
        assert np.abs(read - at_true).max() > 1e-6  # 1 m of GPS noise on a map scaled to metres: it shows
    else:
        np.testing.assert_array_equal(read, at_true)
        assert np.abs(read - at_sample).max() > 1e-6
