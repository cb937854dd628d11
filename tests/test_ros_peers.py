"""bloomtrack against ROS software it did not write, on 127.0.0.1 only.

- Zenoh: a vehicle written on zenoh-ros2-sdk (an independent ROS 2-over-Zenoh implementation: its own key
  expressions, RIHS01 type hashes, attachments and liveliness tokens; only its message classes and CDR come
  from rosbags) flies the paper mission against `bloomtrack bridge`'s ZenohTransport, both directions, with
  SMaRC's ROS 2 types (profile smarc2); the track is the pure simulation's.
- DDS: a vehicle written as an rclpy node (tests/ros2/rclpy_vehicle.py, in the ROS 2 Jazzy wheels' venv) flies
  the mission with `bloomtrack bridge --transport rclpy`, two processes on Fast DDS, with SMaRC's types built
  by `bloomtrack ros2-interfaces`; and with bloomtrack's RosbridgeTransport through rosbridge-server-rs (a
  rosbridge server in Rust) in front of it, as on SAM.
- Bags: ROS 1's own rosbag library (rosbag-standalone) and Foxglove's mcap-ros2-support read bloomtrack's
  bags, and their definitions embedded.
The standard messages' .msg texts the SDK needs (std_msgs/Header, sensor_msgs/NavSatFix, ...) are ROS 2's
own, from the ROS 2 Jazzy wheels' venv (.ci/run makes it; BLOOMTRACK_ROS2_PYTHON names its Python).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bloomtrack.mission.config import load_config
from bloomtrack.mission.pipeline import load_world, run_pipeline
from bloomtrack.missionlog import read_log
from bloomtrack.ros.msgs import from_plain, to_plain
from bloomtrack.ros.profiles import BUILT_IN
from conftest import (
    OLCI_KERNEL,
    REAL_DATA_DIR,
    assert_flies_the_simulations_track,
    assert_the_vehicles_health_came,
    free_port,
)
from ros2.rosbridge_server_rs import bridge_with_a_vehicle, serving

ROOT = Path(__file__).resolve().parents[1]
SPEEDUP = 20.0
# the first 300 s of the paper's mission on smarc2 (whose vehicle gives its depth and, with a budget, its battery)
PAPER_300S = ["limits.max_time_s=300.0", "link.profile=smarc2", "limits.energy_wh=500.0"]
STANDARD = {  # what the SMaRC types and the vehicle's other topics use, from ROS 2's own packages
    "std_msgs": ["Header", "Bool", "Float32"],
    "builtin_interfaces": ["Time"],
    "sensor_msgs": ["NavSatFix", "NavSatStatus"],
    "geometry_msgs": ["PoseStamped", "Pose", "Point", "Quaternion"],
}


def ros2_python() -> Path:
    """The Python of the ROS 2 Jazzy wheels' venv (.ci/run makes it, with bloomtrack installed there too)."""
    python = os.environ.get("BLOOMTRACK_ROS2_PYTHON", "")
    if not python or not Path(python).exists():
        pytest.skip("needs the ROS 2 Jazzy wheels' venv (rclpy, the standard .msg texts): set BLOOMTRACK_ROS2_PYTHON")
    return Path(python).absolute()


def ros2_share() -> Path:
    return ros2_python().parents[1] / "share"  # the venv (its python is a symlink)


@pytest.fixture(scope="module")
def sdk_messages(tmp_path_factory):
    """A message directory for zenoh-ros2-sdk's registry: ROS 2's standard .msg files and the profile's own."""
    share = ros2_share()
    root = tmp_path_factory.mktemp("msgs")
    for pkg, names in STANDARD.items():
        (root / pkg / "msg").mkdir(parents=True)
        for name in names:
            shutil.copy(share / pkg / "msg" / f"{name}.msg", root / pkg / "msg" / f"{name}.msg")
    for msgtype, text in BUILT_IN["smarc2"].definitions.items():
        pkg, _, name = msgtype.split("/")
        (root / pkg / "msg").mkdir(parents=True, exist_ok=True)
        (root / pkg / "msg" / f"{name}.msg").write_text(text)
    return root


class SdkTransport:
    """The Transport interface (ros.transport) on zenoh-ros2-sdk's publishers and subscribers: what a vehicle
    written on the SDK alone does with each topic of its profile."""

    def __init__(self, port: int, profile, messages_dir: Path) -> None:
        import zenoh_ros2_sdk

        zenoh_ros2_sdk.get_registry(str(messages_dir))  # the registry is the SDK's module singleton: set it first
        self.sdk, self.port, self.profile, self.ros1 = zenoh_ros2_sdk, port, profile, False
        self.messages_dir = messages_dir
        self.pubs: dict = {}
        self.subs: list = []
        # the SDK registers a type's message class but not its nested types': register every type used, the
        # nested ones first (its register_message_type, with the .msg texts)
        session = zenoh_ros2_sdk.ZenohSession.get_instance("127.0.0.1", port)
        order = ["builtin_interfaces/msg/Time", "std_msgs/msg/Header", "std_msgs/msg/Bool", "std_msgs/msg/Float32"]
        order += [f"geometry_msgs/msg/{n}" for n in ("Point", "Quaternion", "Pose", "PoseStamped")]
        order += ["sensor_msgs/msg/NavSatStatus", "sensor_msgs/msg/NavSatFix", *profile.definitions]
        for msgtype in order:
            session.register_message_type(self._definition(msgtype), msgtype)

    def _definition(self, msgtype: str) -> str:
        pkg, _, name = msgtype.split("/")
        return (self.messages_dir / pkg / "msg" / f"{name}.msg").read_text()

    def subscribe(self, kind: str, callback) -> None:
        msgtype = self.profile.msgtype(kind)
        self.subs.append(
            self.sdk.ROS2Subscriber(
                topic=self.profile.topic(kind),
                msg_type=msgtype,
                callback=lambda msg: callback(to_plain(msg)),
                msg_definition=self._definition(msgtype),
                node_name="sdk_vehicle",
                router_ip="127.0.0.1",
                router_port=self.port,
            )
        )

    def advertise(self, kind: str) -> None:
        if kind not in self.pubs:
            msgtype = self.profile.msgtype(kind)
            self.pubs[kind] = self.sdk.ROS2Publisher(
                topic=self.profile.topic(kind),
                msg_type=msgtype,
                msg_definition=self._definition(msgtype),
                node_name="sdk_vehicle",
                router_ip="127.0.0.1",
                router_port=self.port,
            )

    def publish(self, kind: str, message: dict) -> None:
        self.advertise(kind)
        pub = self.pubs[kind]
        msg = from_plain(pub.session_mgr.store, pub.msg_type, message)  # the SDK's own message classes
        pub.publish(**{f: getattr(msg, f) for f in msg.__dataclass_fields__})

    def check(self) -> None:
        pass

    def close(self) -> None:
        for p in self.pubs.values():
            p.close()
        for s in self.subs:
            s.close()


@pytest.fixture(scope="module")
def pure_300s(tmp_path_factory):
    """The first 300 s of the paper mission (profile smarc2) as the pure simulation flies it, and its config."""
    cfg = load_config(ROOT / "configs" / "paper_mission.toml", PAPER_300S)
    out = tmp_path_factory.mktemp("pure")
    return cfg, read_log(run_pipeline(cfg, out, data_dir=REAL_DATA_DIR, kernel=OLCI_KERNEL).mission.logdir)


@pytest.mark.slow
def test_a_vehicle_on_zenoh_ros2_sdk_flies_the_mission_with_the_bridge(sdk_messages, pure_300s, tmp_path):
    """The SDK computes its own RIHS01 hashes from the .msg texts: were bloomtrack's keys (rosbags' hashes) not
    the same, no message would pass either way.  The vehicle's tree takes every waypoint (lat/lon, smarc2)."""
    from bloomtrack.ros.bridge import run_bridge
    from bloomtrack.ros.transport import ZenohTransport
    from bloomtrack.ros.vehicle_sim import VehicleSim
    from bloomtrack.ros.waypoints import smarc_bt_accepts, utm_zone

    cfg, _ = pure_300s
    port = free_port()
    bridge_t = ZenohTransport(f"tcp/127.0.0.1:{port}", listen=True, profile="smarc2")
    vehicle_t = SdkTransport(port, BUILT_IN["smarc2"], sdk_messages)
    world = load_world(cfg, REAL_DATA_DIR)
    sim = VehicleSim(cfg, world, vehicle_t, speedup=SPEEDUP)
    runs: dict = {}
    thread = threading.Thread(target=lambda: runs.update(vehicle=sim.run()), daemon=True)
    try:
        time.sleep(1.0)  # the SDK's subscriptions and the bridge's find each other (discovery over one link)
        live, link = run_bridge(
            cfg,
            bridge_t,
            tmp_path / "bridge",
            data_dir=REAL_DATA_DIR,
            kernel=OLCI_KERNEL,
            clock_rate=SPEEDUP,
            max_wall_s=cfg.limits.max_time_s / SPEEDUP + 60,
            on_ready=lambda _: thread.start(),
        )
    finally:
        sim.stop()
        thread.join(30)
        bridge_t.close()
        vehicle_t.close()
    vehicle = runs["vehicle"]
    assert live.end_reason == "time limit reached (limits.max_time_s = 300)", live.end_reason
    assert vehicle.end_reason == "the tracker ended the mission (enable = false)"
    assert vehicle.rejected == 0 and link.stats.sent >= live.steps - 3
    assert link.stats.received["chlorophyll_sampling"] == len(vehicle.track)
    assert_the_vehicles_health_came(link.stats, len(vehicle.track))
    assert_flies_the_simulations_track(vehicle.track, pure_300s)
    # the live log: a step per sample, and a silence tick where a sample came over 2 s of mission time late (0.1 s
    # of wall at x20: a loaded machine's hiccup); time never runs back (a sample after its tick is stepped at the
    # tick's time); every step had its fix; the last waypoint is one smarc_bt takes, in the profile's frame
    log = read_log(tmp_path / "bridge" / "log")
    ticks = int(np.isnan(log["chl_measured"].values).sum())
    assert ticks <= 3 and live.steps - ticks == len(vehicle.track) == log.sizes["obs"] - ticks
    steps_dt = np.diff(log["time"].values)
    assert np.all(steps_dt >= 0) and np.sum(steps_dt == 0) <= ticks
    assert np.isfinite(log["fix_x"].values).mean() > 0.99
    wp = link.stats.last_waypoint
    assert smarc_bt_accepts(wp, utm_zone(wp["lon"], wp["lat"])) == (True, "")
    assert wp["pose"]["header"]["frame_id"] == "latlon"
    # the SDK's own type hashes are rosbags' (both from the .msg texts)
    assert {p.msg_type: p.type_hash for p in vehicle_t.pubs.values()}["smarc_msgs/msg/ChlorophyllSample"] == (
        bridge_t.type_hash("smarc_msgs/msg/ChlorophyllSample")
    )


@pytest.fixture(scope="module")
def smarc2_types(tmp_path_factory) -> Path:
    """SMaRC's ROS 2 types (profile smarc2) built by `bloomtrack ros2-interfaces` in the ROS 2 venv: the prefix
    (.ci/run builds them once and names it in BLOOMTRACK_ROS2_INTERFACES)."""
    python = ros2_python()
    given = os.environ.get("BLOOMTRACK_ROS2_INTERFACES")
    if given:
        return Path(given)
    prefix = tmp_path_factory.mktemp("ros2_interfaces")
    cmd = [str(python.parent / "bloomtrack"), "ros2-interfaces", "--profile", "smarc2", "--prefix", str(prefix)]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout + run.stderr
    return prefix


def in_ros2(prefix: Path, *argv) -> list[str]:
    """argv run after sourcing the built types' setup.sh, as a user would."""
    return ["bash", "-c", f'source "{prefix}/setup.sh" && exec "$0" "$@"', *map(str, argv)]


@pytest.fixture
def dds_env() -> dict:
    """A ROS 2 domain of this test's own, on this machine only (discovery and Fast DDS's transport: 127.0.0.1)."""
    return os.environ | {
        "ROS_DOMAIN_ID": str(int.from_bytes(os.urandom(1)) % 100 + 100),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "FASTRTPS_DEFAULT_PROFILES_FILE": str(ROOT / "tests" / "ros2" / "fastdds_loopback.xml"),
    }


def rclpy_vehicle_argv(out: Path) -> list:
    """tests/ros2/rclpy_vehicle.py in the ROS 2 venv, flying the first 300 s of the paper mission (smarc2)."""
    script = ROOT / "tests" / "ros2" / "rclpy_vehicle.py"
    return [ros2_python(), script, ROOT / "configs" / "paper_mission.toml", REAL_DATA_DIR, out, SPEEDUP, *PAPER_300S]


def check_the_rclpy_vehicles_flight(out: Path, live, pure_300s) -> None:
    """What the rclpy vehicle saw and flew (its vehicle.json and track): the pure simulation's track (as
    assert_flies_the_simulations_track checks it), no waypoint dropped by smarc_bt's rule, and every waypoint as
    rclpy read it off the wire with frame latlon, a unit quaternion and a position in the mission area."""
    seen = json.loads((out / "vehicle.json").read_text())
    assert seen["end_reason"] == "the tracker ended the mission (enable = false)" and seen["rejected"] == 0
    track = pd.read_csv(out / "vehicle_track.csv")
    said = assert_flies_the_simulations_track(track, pure_300s)
    assert seen["waited"] == int(track["unanswered"].sum()), said
    wps = seen["waypoints"]
    assert len(wps) >= live.sizes["obs"] - 3, (len(wps), live.sizes["obs"])
    assert {w["frame_id"] for w in wps} == {"latlon"}
    assert all(abs(w["quaternion_norm"] - 1.0) < 1e-9 and 61 < w["lat"] < 62 and 20 < w["lon"] < 22 for w in wps)


@pytest.mark.slow
def test_a_vehicle_as_an_rclpy_node_flies_the_mission_with_the_bridge_over_dds(
    smarc2_types, pure_300s, dds_env, tmp_path
):
    """`bloomtrack bridge --transport rclpy` and a vehicle written as an rclpy node (tests/ros2/rclpy_vehicle.py),
    two processes on Fast DDS (loopback only), with SMaRC's own types as ROS 2's generators build them from the
    profile's .msg texts: the track is the pure simulation's, and every waypoint, read off the wire as rclpy's
    message object, is one smarc_bt takes (frame latlon, a unit quaternion)."""

    config = ROOT / "configs" / "paper_mission.toml"
    bridge_argv = [ros2_python().parent / "bloomtrack", "bridge", config, "--transport", "rclpy"]
    bridge_argv += ["--data-dir", REAL_DATA_DIR, "--clock-rate", SPEEDUP, "--max-wall", 90, "-o", tmp_path / "bridge"]
    bridge_argv += [a for kv in PAPER_300S for a in ("--set", kv)]
    bridge = subprocess.Popen(
        in_ros2(smarc2_types, *bridge_argv), env=dds_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(bridge.stdout), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 60.0
        while not any("listening" in line for line in lines) and bridge.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        assert any("listening" in line for line in lines), "".join(lines)
        vehicle = subprocess.run(
            in_ros2(smarc2_types, *rclpy_vehicle_argv(tmp_path)), env=dds_env, capture_output=True, text=True,
            timeout=120,
        )  # fmt: skip
        assert vehicle.returncode == 0, vehicle.stdout + vehicle.stderr
        bridge.wait(timeout=60)
    finally:
        if bridge.poll() is None:
            bridge.kill()
            bridge.wait()
        reader.join(5)
    assert bridge.returncode == 0, "".join(lines)
    live = read_log(tmp_path / "bridge" / "log")
    assert live.attrs["end_reason"] == "time limit reached (limits.max_time_s = 300)"
    check_the_rclpy_vehicles_flight(tmp_path, live, pure_300s)
    # the hash ROS 2's own generator gave the built type is the one bloomtrack's Zenoh keys carry
    description = json.loads((smarc2_types / "share" / "smarc_msgs" / "msg" / "ChlorophyllSample.json").read_text())
    assert description["type_hashes"][0]["hash_string"] == (
        BUILT_IN["smarc2"].typestore().hash_rihs01("smarc_msgs/msg/ChlorophyllSample")
    )


@pytest.fixture
def rosbridge_server_rs(smarc2_types, dds_env, tmp_path):
    """rosbridge-server-rs on 127.0.0.1 serving the built SMaRC types on this test's DDS domain (tests/ros2/
    rosbridge_server_rs.py says how it is started): (port, its log)."""
    with serving(ros2_python(), smarc2_types, dds_env, tmp_path) as (port, log):
        yield port, log


@pytest.mark.slow
def test_the_bridge_flies_the_mission_through_rosbridge_server_rs_to_an_rclpy_vehicle(
    smarc2_types, pure_300s, dds_env, rosbridge_server_rs, tmp_path
):
    """SAM's layout: the vehicle's ROS 2 (an rclpy node on Fast DDS), a rosbridge server on it that this project
    did not write (rosbridge-server-rs), and bloomtrack's RosbridgeTransport (roslibpy) over its WebSocket.  The
    track is the pure simulation's; then a type the server cannot load ends the link in one line, the server's."""
    from bloomtrack.ros.transport import LinkError, RosbridgeTransport

    cfg, _ = pure_300s
    port, log = rosbridge_server_rs
    live, bridged, code, out = bridge_with_a_vehicle(
        cfg, RosbridgeTransport("127.0.0.1", port, profile="smarc2"), tmp_path / "bridge",
        in_ros2(smarc2_types, *rclpy_vehicle_argv(tmp_path)), dds_env, vehicle_timeout_s=60,
        data_dir=REAL_DATA_DIR, kernel=OLCI_KERNEL, clock_rate=SPEEDUP, max_wall_s=cfg.limits.max_time_s / SPEEDUP + 60,
    )  # fmt: skip
    assert code == 0, out
    assert live.end_reason == "time limit reached (limits.max_time_s = 300)", live.end_reason
    assert bridged.stats.received["chlorophyll_sampling"] >= 299
    assert_the_vehicles_health_came(bridged.stats, 299)
    check_the_rclpy_vehicles_flight(tmp_path, read_log(tmp_path / "bridge" / "log"), pure_300s)
    # a type the server cannot load: its status error, which roslibpy itself drops, is the link's one line
    topics = dict(BUILT_IN["smarc2"].topics) | {"wp": ("smarc_bt/live_wp/wp", "nonexistent_msgs/msg/Nope")}
    wrong = replace(BUILT_IN["smarc2"], topics=topics)
    bad = RosbridgeTransport("127.0.0.1", port, profile=wrong)
    try:
        bad.advertise("wp")
        bad.publish("wp", {"name": "a waypoint the server cannot type"})
        deadline = time.monotonic() + 10.0
        while not bad.errors and time.monotonic() < deadline:
            time.sleep(0.05)
        with pytest.raises(LinkError, match="nonexistent_msgs/msg/Nope"):
            bad.check()
    finally:
        bad.close()


def test_ros1s_rosbag_and_foxglove_mcap_read_bloomtracks_bags(real_files, tmp_path):
    """rosbag-standalone (ROS 1's rosbag Python library) reads the .bag, mcap-ros2-support the .mcap: the same
    values, decoded with the definitions the bags embed (the 2022 trial's AlgaeFrontGradient has no theta)."""
    import rosbag
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from bloomtrack.ros.bags import export_bag, read_bag

    cfg = load_config(ROOT / "configs" / "field_trial.toml")  # 11 minutes: it tracks, and publishes gradients
    logdir = run_pipeline(cfg, tmp_path / "trial", data_dir=REAL_DATA_DIR, kernel=OLCI_KERNEL, report=False)
    ours, _ = read_bag(export_bag(logdir.mission.logdir, tmp_path / "t.bag"))
    with rosbag.Bag(str(tmp_path / "t.bag")) as bag:
        info = bag.get_type_and_topic_info().topics
        samples = [m.sample for _, m, _ in bag.read_messages(topics=["/sam/algae_tracking/chlorophyll_sampling"])]
        grads = [m for _, m, _ in bag.read_messages(topics=["/sam/algae_tracking/gradient"])]
        wps = [m for _, m, _ in bag.read_messages(topics=["/sam/smarc_bt/live_wp/wp"])]
    assert info["/sam/algae_tracking/gradient"].msg_type == "smarc_msgs/AlgaeFrontGradient"
    np.testing.assert_array_equal(samples, ours["chlorophyll_sampling"]["sample"].to_numpy())
    assert grads and not hasattr(grads[0], "theta") and math.hypot(grads[0].x, grads[0].y) == pytest.approx(1.0)
    assert wps[0].pose.header.frame_id == "utm" and wps[0].pose.pose.position.x > 300_000
    export_bag(logdir.mission.logdir, tmp_path / "t.mcap", profile="smarc2")
    back, _ = read_bag(tmp_path / "t.mcap")
    got = {"samples": [], "theta": [], "qos": set()}
    with open(tmp_path / "t.mcap", "rb") as f:
        for _, channel, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            if channel.topic.endswith("/algae_tracking/measurement"):
                got["samples"].append(msg.sample)
                got["qos"].add(channel.metadata.get("offered_qos_profiles", ""))
            elif channel.topic.endswith("/algae_tracking/gradient"):
                got["theta"].append(math.atan2(msg.y, msg.x) - msg.theta)
    np.testing.assert_array_equal(got["samples"], back["chlorophyll_sampling"]["sample"].to_numpy())
    assert got["theta"] and np.abs(got["theta"]).max() < 1e-12
    (qos,) = got["qos"]
    assert "reliability: 1" in qos and "depth: 10" in qos and "durability: 2" in qos


# what a client sends a rosbridge server, one after another, from two clients (a and b); None: a pause for the
# server's own discovery of the topics advertised and subscribed (rosbridge-server-rs goes through DDS)
PROBES = [
    ("a", "{not json"),
    ("a", {"op": "frobnicate", "id": "p2"}),
    ("a", {"op": "publish", "topic": "/nobody", "msg": {"data": True}, "id": "p3"}),
    ("a", {"op": "advertise", "topic": "/x", "type": "no_msgs/msg/None", "id": "p4"}),
    ("a", {"op": "call_service", "service": "/nope", "args": {}, "id": "p5"}),
    ("b", {"op": "subscribe", "topic": "/unknown_topic", "id": "p6"}),
    ("b", {"op": "subscribe", "topic": "/relay", "type": "std_msgs/msg/Bool", "id": "s1"}),
    ("a", {"op": "advertise", "topic": "/relay", "type": "std_msgs/msg/Bool", "id": "a1"}),
    None,
    ("a", {"op": "publish", "topic": "/relay", "msg": {"data": True}}),  # to b, not back to a
    ("a", {"op": "advertise", "topic": "/relay", "type": "std_msgs/msg/String", "id": "a2"}),
    ("b", {"op": "subscribe", "topic": "/relay", "type": "std_msgs/msg/String", "id": "s2"}),
    ("a", {"op": "publish", "topic": "/relay", "msg": {"nonfield": 3}, "id": "p9"}),
]


def probe_answers(port: int) -> list[set]:
    """Per probe, what came back to either client within a bounded wait, as (client, op, level or result, id)."""
    from websockets.sync.client import connect

    with connect(f"ws://127.0.0.1:{port}") as a, connect(f"ws://127.0.0.1:{port}") as b:
        clients = {"a": a, "b": b}
        out = []
        for probe in PROBES:
            if probe is None:
                time.sleep(1.5)
                continue
            who, msg = probe
            clients[who].send(msg if isinstance(msg, str) else json.dumps(msg))
            got: set = set()
            relay = isinstance(msg, dict) and msg.get("op") == "publish" and "id" not in msg
            deadline = time.monotonic() + (2.0 if relay else 0.3)
            while time.monotonic() < deadline:  # both clients, in turns of 20 ms; 0.1 s more after an answer
                for name, ws in clients.items():
                    try:
                        answer = json.loads(ws.recv(timeout=0.02))
                    except TimeoutError:
                        continue
                    got.add((name, answer["op"], answer.get("level", answer.get("result")), answer.get("id")))
                    deadline = min(deadline, time.monotonic() + 0.1)
            out.append(got)
        return out


def test_vehicle_sims_rosbridge_server_answers_as_rosbridge_server_rs_does(smarc2_types, dds_env, tmp_path):
    """The same probes (bad JSON, an unknown op, an unknown topic or type, a type mismatch, an unknown field, a
    service call, a publish relayed between two clients) to rosbridge-server-rs and to the vehicle simulator's own
    server: the same kinds of answer, to the same client, for each."""
    from bloomtrack.ros.rosbridge_server import RosbridgeServer

    with serving(ros2_python(), smarc2_types, dds_env, tmp_path) as (port, log):
        theirs = probe_answers(port)
    ours_server = RosbridgeServer("127.0.0.1", 0, store=BUILT_IN["smarc2"].typestore())
    try:
        ours = probe_answers(ours_server.port)
    finally:
        ours_server.close()
    assert theirs[8] == {("b", "publish", None, None)}  # the relay, as the reference gives it
    steps = [p for p in PROBES if p is not None]
    for probe, t, o in zip(steps, theirs, ours, strict=True):
        assert o == t, (probe, "rosbridge-server-rs:", t, "ours:", o)
