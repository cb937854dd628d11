"""Vehicle profiles: each SMaRC version's message definitions pinned by their MD5 sums (ROS 1) and RIHS01 hashes
(ROS 2), checked against implementations this project did not write (genpy's md5 for ROS 1; ROS 2 Jazzy's own
rosidl_adapter and rosidl_generator_type_description for RIHS01); user profile files; waypoints as smarc_bt's
A_ReadWaypoint reads them."""

from __future__ import annotations

import json
import math
import os
import subprocess
from pathlib import Path

import pytest

from bloomtrack.ros.profiles import BUILT_IN, ProfileError, load_profile
from bloomtrack.ros.waypoints import fill, heading_quaternion, lonlat_to_utm, read, smarc_bt_accepts, utm_zone

HERE = Path(__file__).resolve().parent

# the SMaRC messages of each profile: ROS 1 MD5 sums, ROS 2 RIHS01 hashes
PINNED = {
    "smarc-2022": {
        "smarc_msgs/msg/ChlorophyllSample": "bc10410b37f4ce085c80022133609360",
        "smarc_msgs/msg/AlgaeFrontGradient": "01b910327ff124654afe905ac31da985",  # no theta
        "smarc_msgs/msg/GotoWaypoint": "3b42883765c19e957cdea418d046c71d",
    },
    "smarc-ros1": {
        "smarc_msgs/msg/ChlorophyllSample": "bc10410b37f4ce085c80022133609360",
        "smarc_msgs/msg/AlgaeFrontGradient": "bb4beda2d167c74c04716d6b7b214aee",  # with theta
        "smarc_bt/msg/GotoWaypoint": "014d2e3a736082e13b8bd0408a7971cf",
    },
    "smarc2": {
        "smarc_msgs/msg/ChlorophyllSample": "RIHS01_afba46be8b101925d6138ce54aa29121d173b12b9d16543cfd88505634f73a5a",
        "smarc_msgs/msg/AlgaeFrontGradient": "RIHS01_78092d8360a6a7a5a16cd206d6f71709be2cd52dd03d44514a083e42387793f3",
        "smarc_mission_msgs/msg/GotoWaypoint": (
            "RIHS01_b06e9d8badae95d241eaac637bbaacbdc60b93fe7386429968ac6a0328aeb867"
        ),
    },
}


def _hashes(profile) -> dict[str, str]:
    store = profile.typestore()
    out = {}
    for kind in ("chlorophyll_sampling", "gradient", "wp"):
        t = profile.msgtype(kind)
        out[t] = store.generate_msgdef(t, ros_version=1)[1] if profile.ros == 1 else store.hash_rihs01(t)
    return out


@pytest.mark.parametrize("name", list(BUILT_IN))
def test_each_profiles_smarc_messages_are_pinned(name):
    assert _hashes(BUILT_IN[name]) == PINNED[name]


@pytest.mark.parametrize("name", ["smarc-2022", "smarc-ros1"])
def test_ros1_md5_sums_agree_with_genpy(name):
    """genpy (ROS 1's own message generator, from rosbag-standalone) on the definitions a bag carries."""
    import genpy.dynamic

    profile = BUILT_IN[name]
    store = profile.typestore()
    for msgtype, md5 in PINNED[name].items():
        text, _ = store.generate_msgdef(msgtype, ros_version=1)
        ros1_name = msgtype.replace("/msg/", "/")
        assert genpy.dynamic.generate_dynamic(ros1_name, text)[ros1_name]._md5sum == md5, msgtype


def ros2_python() -> str:
    """The Python of the ROS 2 Jazzy wheels' venv (.ci/run makes it; BLOOMTRACK_ROS2_PYTHON names it)."""
    path = os.environ.get("BLOOMTRACK_ROS2_PYTHON", "")
    if not path or not Path(path).exists():
        pytest.skip("needs the ROS 2 Jazzy wheels' venv: set BLOOMTRACK_ROS2_PYTHON (.ci/run does)")
    return path


def test_ros2_hashes_agree_with_ros2s_own_type_description_generator():
    profile = BUILT_IN["smarc2"]
    types = {t: profile.definitions[t] for t in profile.definitions}
    done = subprocess.run(
        [ros2_python(), str(HERE / "ros2" / "rihs01.py")],
        input=json.dumps(types),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    got = json.loads(done.stdout)
    for msgtype, rihs01 in PINNED["smarc2"].items():
        assert got[msgtype] == rihs01, msgtype
    store = profile.typestore()  # and the geographic_msgs defined beside them
    for msgtype in ("geographic_msgs/msg/GeoPoint", "geographic_msgs/msg/GeoPointStamped"):
        assert got[msgtype] == store.hash_rihs01(msgtype)


def test_a_users_profile_file_and_its_errors(tmp_path):
    good = tmp_path / "lab_auv.toml"
    good.write_text(
        'base = "smarc2"\nnamespace = "/lab"\n[topics]\n'
        'chlorophyll_sampling = ["sensors/chl", "smarc_msgs/msg/ChlorophyllSample"]\n'
        'wp_ack = ["smarc_bt/live_wp/ack", "smarc_mission_msgs/msg/GotoWaypoint"]\n[wp_fields]\ngoal_tolerance = 3.0\n'
    )
    p = load_profile(good)
    assert (
        p.name == "lab_auv" and p.ros == 2 and p.acknowledges and p.topic("chlorophyll_sampling") == "/lab/sensors/chl"
    )
    assert p.wp_fields["goal_tolerance"] == 3.0 and p.wp_fields["speed_control_mode"] == 2
    assert not BUILT_IN["smarc2"].acknowledges  # no SMaRC version has a feedback topic
    cases = {
        'base = "smarc3"\n': "base = 'smarc3': expected one of smarc-2022",
        'ros = 2\n[topics]\nchlorophyll_sampling = ["a", "b/msg/C"]\n': "no topic for gps",
        'base = "smarc2"\nros = 3\n': "ros = 3: expected 1 or 2",
        'base = "smarc2"\nwaypoint_frame = "map"\n': "waypoint_frame = 'map'",
        'base = "smarc2"\ncolour = "red"\n': "unknown key(s) colour",
        'base = "smarc2"\n[topics]\ngps = "core/gps"\n': "topics.gps = 'core/gps'",
        "base = [": "not a readable TOML vehicle profile",
    }
    for k, (text, message) in enumerate(cases.items()):
        bad = tmp_path / f"bad{k}.toml"
        bad.write_text(text)
        with pytest.raises(ProfileError, match=message.replace("(", r"\(").replace(")", r"\)")) as err:
            load_profile(bad)
        assert str(bad) in str(err.value)
    with pytest.raises(
        ProfileError, match="not a built-in profile .*smarc-2022, smarc-ros1, smarc2.* and no such file"
    ):
        load_profile("sam-2030")


def test_waypoints_are_filled_as_each_vehicles_tree_reads_them():
    """The waypoint bloomtrack sent before vehicle profiles (frame "map", a zero pose, a zero quaternion) is
    what smarc_bt drops; each profile's is taken, and read back to where it was sent."""
    lon, lat = 18.7231, 59.3107  # off Djuro: UTM zone 34 north
    zone = utm_zone(lon, lat)
    assert zone == (34, True)
    old = {"pose": {"header": {"frame_id": "map"}, "pose": {}}, "lat": lat, "lon": lon}
    ok, why = smarc_bt_accepts(old)
    assert not ok and "unit quaternion" in why
    old["pose"]["pose"]["orientation"] = heading_quaternion(0.0)
    ok, why = smarc_bt_accepts(old, zone)
    assert not ok and why.startswith("Empty wp!")
    header = {"stamp": {"sec": 1660221921, "nanosec": 0}}
    for name, profile in BUILT_IN.items():
        wp = fill(profile, lon, lat, math.radians(30.0), 0.8, header, "bloomtrack")
        assert smarc_bt_accepts(wp, zone) == (True, ""), name
        assert wp["pose"]["header"]["frame_id"] == profile.waypoint_frame
        assert wp["travel_speed"] == 0.8 and wp["speed_control_mode"] == 2 and wp["z_control_mode"] == 1
        q = wp["pose"]["pose"]["orientation"]
        assert 2 * math.atan2(q["z"], q["w"]) == pytest.approx(math.radians(30.0))
        back = read(wp, zone)
        assert back == pytest.approx((lon, lat), abs=1e-9)
        assert ("name" in wp) == (name != "smarc-2022")  # the 2022 smarc_msgs/GotoWaypoint had no name
    utm = fill(BUILT_IN["smarc-2022"], lon, lat, 0.0, 0.5, header, "x")["pose"]["pose"]["position"]
    assert (utm["x"], utm["y"]) == pytest.approx(lonlat_to_utm(lon, lat)) and 300_000 < utm["x"] < 700_000
    # an independent UTM: pyproj's own projection string for zone 34 north
    from pyproj import Proj

    x, y = Proj(proj="utm", zone=34, ellps="WGS84")(lon, lat)
    assert (utm["x"], utm["y"]) == pytest.approx((x, y), abs=1e-3)
    # a waypoint a tree reads in the wrong zone is not where it was sent: the pose must be in the vehicle's zone
    assert math.dist(read(fill(BUILT_IN["smarc-2022"], lon, lat, 0.0, 0.5, header, "x"), (33, True)), (lon, lat)) > 1


def test_a_profiles_types_are_built_package_by_package_in_dependency_order(tmp_path):
    """ros2-interfaces' plan, before any cmake: the smarc2 profile's types by package, each package's
    dependencies from its .msg texts (a bare Header is std_msgs'), a package using another built first, and
    two packages using each other refused by name."""
    from bloomtrack.ros.interfaces import InterfaceBuildError, build_order, dependencies, packages_of

    packages = packages_of(BUILT_IN["smarc2"])
    assert {p: sorted(m) for p, m in packages.items()} == {
        "geographic_msgs": ["GeoPoint", "GeoPointStamped"],
        "smarc_msgs": ["AlgaeFrontGradient", "ChlorophyllSample"],
        "smarc_mission_msgs": ["GotoWaypoint"],
    }
    assert dependencies(packages["smarc_mission_msgs"], "smarc_mission_msgs") == ["geometry_msgs"]
    assert dependencies(packages["geographic_msgs"], "geographic_msgs") == ["std_msgs"]
    assert dependencies({"A": "Header header\nfloat64 x\n"}, "my_msgs") == ["std_msgs"]
    mine = {"my_msgs": {"Chl": "smarc_msgs/ChlorophyllSample sample\n"}, "smarc_msgs": packages["smarc_msgs"]}
    assert build_order(mine) == ["smarc_msgs", "my_msgs"]
    circle = {"a_msgs": {"A": "b_msgs/B b\n"}, "b_msgs": {"B": "a_msgs/A a\n"}}
    with pytest.raises(InterfaceBuildError, match="a_msgs -> b_msgs -> a_msgs"):
        build_order(circle)
