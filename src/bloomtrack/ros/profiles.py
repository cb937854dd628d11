"""Vehicle profiles: which SMaRC version the vehicle runs, as data.

A profile fixes together what a bridge, a bag and a replay must agree on with the vehicle: the topic of each
kind of message (under the vehicle's namespace), its message type and the type's .msg text as that SMaRC
version defines it, how a live waypoint is filled (lat/lon with frame "latlon", or a UTM pose with frame
"utm"), and whether the vehicle acknowledges waypoints (a feedback topic; no SMaRC version has one).  The
.msg texts are SMaRC's own, read from their repositories (the commit next to each); their MD5 sums (ROS 1)
and RIHS01 hashes (ROS 2) are pinned in tests/test_ros_profiles.py.

Built in (`[link] profile`):
- "smarc-2022": the paper's trial (SAM, ROS 1 Noetic, summer 2022): `algae_tracking/chlorophyll_sampling`,
  AlgaeFrontGradient without `theta`, smarc_msgs/GotoWaypoint filled in UTM (what the 2022 tracker,
  smarc_algal_bloom_tracking/publishers.py, sent).  Its bags and CSV exports replay as they were.  The vehicle's
  depth and battery as SAM's ROS 1 stack publishes them (`ctrl/odom_listener/depth_feedback`, std_msgs/Float64;
  `core/battery`, sensor_msgs/BatteryState), as in smarc-ros1, for the console's health table.
- "smarc-ros1": SMaRC's ROS 1 stack from 2023 on: `algae_tracking/measurement`, AlgaeFrontGradient with
  `theta`, smarc_bt/GotoWaypoint (adds `arrival_heading`, `use_heading`, `name`) filled in lat/lon, which
  smarc_bt's A_ReadWaypoint converts to UTM itself.
- "smarc2": SMaRC's ROS 2 stack (smarc2): smarc_mission_msgs/msg/GotoWaypoint in lat/lon; the algae topics
  as in smarc-ros1 (smarc2 defines none of its own); the vehicle's depth and battery (smarc_msgs/msg/Topics:
  `smarc/depth`, `smarc/battery_percent`, std_msgs/Float32) for the console's health table.
A user's own profile is a TOML file with the same fields (`load_profile(path)`); see docs.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from functools import cache
from pathlib import Path

from ..errors import InputError

HEADER_ROS1 = "std_msgs/Header header"

# the .msg texts, each from the repository and commit named beside it (comments kept as there)
GEOGRAPHIC_MSGS = {
    # geographic_msgs (ROS package, the same in Noetic and ROS 2): not in rosbags' type stores
    "geographic_msgs/msg/GeoPoint": "float64 latitude\nfloat64 longitude\nfloat64 altitude\n",
    "geographic_msgs/msg/GeoPointStamped": "std_msgs/Header header\ngeographic_msgs/GeoPoint position\n",
}
CHLOROPHYLL_SAMPLE = "std_msgs/Header header\nfloat64 lat\nfloat64 lon\nfloat64 sample\n"
# 2022: the trial's gradient topic had x, y and no theta (its CSV export: lat, lon, x, y)
ALGAE_FRONT_GRADIENT_2022 = "std_msgs/Header header\nfloat64 lat\nfloat64 lon\nfloat64 x\nfloat64 y\n"
# 2023: matthew-william-lock/smarc_algalbloom_tracking@9b2e28d algalbloom_tracking_msgs/msg/AlgaeFrontGradient.msg
ALGAE_FRONT_GRADIENT_2023 = ALGAE_FRONT_GRADIENT_2022 + "float64 theta\n"
# smarc-project/smarc_msgs@61ebbef msg/GotoWaypoint.msg (removed from smarc_msgs in 2023)
GOTO_WAYPOINT_SMARC_MSGS = """# target pose in local UTM zone ENU coordinates
# UTM zone used defined by global
# /utm_zone and /utm_band ROS params
geometry_msgs/PoseStamped pose
# required proximity in meters to waypoint in
# order to consider the waypoint as reached
# (should be at least 1m)
float64 goal_tolerance

# Defines the type of z control used going there
uint8 Z_CONTROL_NONE = 0
uint8 Z_CONTROL_DEPTH = 1
uint8 Z_CONTROL_ALTITUDE = 2

uint8 z_control_mode
float64 travel_altitude
float64 travel_depth

# Defines the type of speed control used going there
uint8 SPEED_CONTROL_NONE = 0
uint8 SPEED_CONTROL_RPM = 1
uint8 SPEED_CONTROL_SPEED = 2

uint8 speed_control_mode
float64 travel_rpm
float64 travel_speed

float64 lat
float64 lon
"""
# smarc-project/smarc_missions@0827cf7 smarc_bt/msg/GotoWaypoint.msg; smarc-project/smarc2@13d6c8d
# messages/smarc_mission_msgs/msg/GotoWaypoint.msg is the same text (without the final newline)
GOTO_WAYPOINT_BT = """# target pose in local UTM zone ENU coordinates
# UTM zone used defined by global
# /utm_zone and /utm_band ROS params
geometry_msgs/PoseStamped pose
# required proximity in meters to waypoint in
# order to consider the waypoint as reached
float64 goal_tolerance

# Defines the type of z control used going there
uint8 Z_CONTROL_NONE = 0
uint8 Z_CONTROL_DEPTH = 1
uint8 Z_CONTROL_ALTITUDE = 2

uint8 z_control_mode
float64 travel_altitude
float64 travel_depth

# Defines the type of speed control used going there
uint8 SPEED_CONTROL_NONE = 0
uint8 SPEED_CONTROL_RPM = 1
uint8 SPEED_CONTROL_SPEED = 2

uint8 speed_control_mode
float64 travel_rpm
float64 travel_speed

float64 lat
float64 lon
float64 arrival_heading
bool use_heading

string name
"""

SIDECAR_TOPIC = ("/bloomtrack/replay_toml", "std_msgs/msg/String")  # the replay geometry, as text
KINDS_IN = ("chlorophyll_sampling", "gps", "lat_lon_offset")  # what a bridge reads from the vehicle
KINDS_OUT = ("wp_enable", "wp", "vp", "gradient")  # what it sends
# the vehicle's health, where its profile has the topics (HEALTH_ROS1, HEALTH_SMARC2): read by a bridge for the
# console, not by the tracker
KINDS_HEALTH = ("depth", "battery")
KINDS = (
    "chlorophyll_sampling", "gps", "lat_lon_offset", "dr", "gradient", "vp", "wp", "wp_enable", "wp_ack", *KINDS_HEALTH,
)  # fmt: skip
WAYPOINT_FRAMES = ("latlon", "utm")


@dataclass(frozen=True)
class VehicleProfile:
    """One SMaRC version's interface (see the module docstring).

    topics: kind -> (topic under the namespace, message type "pkg/msg/Name"); definitions: message type ->
    .msg text, for the types not in rosbags' stores; waypoint_frame: "latlon" (lat/lon filled, the vehicle's
    BT converts) or "utm" (pose.position x, y in the UTM zone of the position, from pyproj); wp_fields: the
    waypoint's fixed fields (goal_tolerance, z_control_mode, travel_depth, speed_control_mode ...); ros: 1 or 2."""

    name: str
    ros: int
    topics: dict
    definitions: dict
    waypoint_frame: str
    wp_fields: dict = field(default_factory=dict)
    namespace: str = "/sam"
    description: str = ""

    def __post_init__(self) -> None:
        if self.ros not in (1, 2):
            raise ProfileError(f"profile {self.name!r}: ros = {self.ros!r}: expected 1 or 2")
        if self.waypoint_frame not in WAYPOINT_FRAMES:
            raise ProfileError(
                f"profile {self.name!r}: waypoint_frame = {self.waypoint_frame!r}: expected one of "
                f"{', '.join(WAYPOINT_FRAMES)}"
            )
        missing = [k for k in (*KINDS_IN, *KINDS_OUT) if k not in self.topics]
        if missing:
            raise ProfileError(f"profile {self.name!r}: no topic for {', '.join(missing)}")
        unknown = [k for k in self.topics if k not in KINDS]
        if unknown:
            raise ProfileError(f"profile {self.name!r}: unknown topic kind(s) {', '.join(unknown)}; known: {KINDS}")

    def topic(self, kind: str, namespace: str | None = None) -> str:
        """The kind's full topic name under the namespace (the profile's by default)."""
        ns = self.namespace if namespace is None else namespace
        return f"{ns.rstrip('/')}/{self.topics[kind][0]}"

    def msgtype(self, kind: str) -> str:
        return self.topics[kind][1]

    @property
    def acknowledges(self) -> bool:
        """Whether the vehicle echoes the live waypoints it takes (a wp_ack topic); no SMaRC version does."""
        return "wp_ack" in self.topics

    def msg_text(self, msgtype: str) -> str:
        """A message's .msg text as this profile defines it (what <pkg>/msg/<Name>.msg holds)."""
        return self.definitions[msgtype]

    def typestore(self):
        """rosbags' typestore (ROS 1 Noetic or ROS 2 Humble) with this profile's definitions registered."""
        return _typestore(self.ros == 1, tuple(sorted(self.definitions.items())))


class ProfileError(InputError):
    """A vehicle profile that cannot be used; the message names the profile (or its file) and the field."""


@cache
def _typestore(ros1: bool, definitions: tuple):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    types = {}
    for name, text in definitions:
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def _common(sample_topic: str, gradient_text: str, wp_type: str, wp_text: str) -> tuple[dict, dict]:
    topics = {
        "chlorophyll_sampling": (sample_topic, "smarc_msgs/msg/ChlorophyllSample"),
        "gps": ("core/gps", "sensor_msgs/msg/NavSatFix"),
        "lat_lon_offset": ("algae_tracking/lat_lon_offset", "geographic_msgs/msg/GeoPointStamped"),
        "dr": ("dr/lat_lon", "geographic_msgs/msg/GeoPoint"),
        "gradient": ("algae_tracking/gradient", "smarc_msgs/msg/AlgaeFrontGradient"),
        "vp": ("algae_tracking/vp", "geographic_msgs/msg/GeoPointStamped"),
        "wp": ("smarc_bt/live_wp/wp", wp_type),
        "wp_enable": ("smarc_bt/live_wp/enable", "std_msgs/msg/Bool"),
    }
    definitions = {
        **GEOGRAPHIC_MSGS,
        "smarc_msgs/msg/ChlorophyllSample": CHLOROPHYLL_SAMPLE,
        "smarc_msgs/msg/AlgaeFrontGradient": gradient_text,
        wp_type: wp_text,
    }
    return topics, definitions


# the vehicle's depth and battery as each SMaRC stack publishes them (KINDS_HEALTH)
HEALTH_ROS1 = {
    # SAM's ROS 1 web GUI (smarc-project/sam_webgui src/roswasm_sam.cpp, its status dashboard) reads the depth
    # from the depth controller's feedback (m, down: the VBS depth setpoint beside it runs 0-5 m) and the battery
    # from core/battery, which smarc_bt reads too (smarc_missions smarc_bt/launch/config.yaml: BATT_TOPIC;
    # src/vehicle.py); its `percentage` is sensor_msgs' 0-1 fraction (the GUI shows 100 x it)
    "depth": ("ctrl/odom_listener/depth_feedback", "std_msgs/msg/Float64"),
    "battery": ("core/battery", "sensor_msgs/msg/BatteryState"),
}
HEALTH_SMARC2 = {
    # smarc-project/smarc2 messages/smarc_msgs/msg/Topics.msg: DEPTH_TOPIC, BATTERY_PERCENT_TOPIC, both float32
    "depth": ("smarc/depth", "std_msgs/msg/Float32"),
    "battery": ("smarc/battery_percent", "std_msgs/msg/Float32"),
}


def _with_health(common: tuple[dict, dict], health: dict) -> tuple[dict, dict]:
    topics, definitions = common
    return topics | health, definitions


def health_value(msgtype: str, msg: dict) -> float:
    """A health message's value as the console shows it: depth in m, battery in %.  sensor_msgs/BatteryState's
    `percentage` is a 0-1 fraction (NaN: unknown); std_msgs' Float32/Float64 carry the value in `data`."""
    if msgtype == "sensor_msgs/msg/BatteryState":
        return 100.0 * float(msg.get("percentage", math.nan))
    return float(msg.get("data", math.nan))


def health_message(msgtype: str, value: float, header: dict) -> dict:
    """The message a vehicle publishes for a health value (health_value's inverse); `header` for the types that
    have one."""
    if msgtype == "sensor_msgs/msg/BatteryState":
        return {"header": header, "percentage": value / 100.0, "present": True}
    return {"data": value}


# z: at the surface (depth control to 0 m); speed: the commanded speed (SPEED_CONTROL_SPEED = 2)
SURFACE_AT_SPEED = {"goal_tolerance": 1.0, "z_control_mode": 1, "travel_depth": 0.0, "speed_control_mode": 2}

BUILT_IN = {
    "smarc-2022": VehicleProfile(
        "smarc-2022",
        1,
        *_with_health(
            _common(
                "algae_tracking/chlorophyll_sampling",
                ALGAE_FRONT_GRADIENT_2022,
                "smarc_msgs/msg/GotoWaypoint",
                GOTO_WAYPOINT_SMARC_MSGS,
            ),
            HEALTH_ROS1,
        ),
        waypoint_frame="utm",
        wp_fields=SURFACE_AT_SPEED,
        description="SAM in the paper's 2022 trial: ROS 1, smarc_msgs/GotoWaypoint in UTM",
    ),
    "smarc-ros1": VehicleProfile(
        "smarc-ros1",
        1,
        *_with_health(
            _common(
                "algae_tracking/measurement", ALGAE_FRONT_GRADIENT_2023, "smarc_bt/msg/GotoWaypoint", GOTO_WAYPOINT_BT
            ),
            HEALTH_ROS1,
        ),
        waypoint_frame="latlon",
        wp_fields=SURFACE_AT_SPEED,
        description="SMaRC's ROS 1 behaviour tree from 2023: smarc_bt/GotoWaypoint in lat/lon",
    ),
    "smarc2": VehicleProfile(
        "smarc2",
        2,
        *_with_health(
            _common(
                "algae_tracking/measurement",
                ALGAE_FRONT_GRADIENT_2023,
                "smarc_mission_msgs/msg/GotoWaypoint",
                GOTO_WAYPOINT_BT.rstrip("\n"),
            ),
            HEALTH_SMARC2,
        ),
        waypoint_frame="latlon",
        wp_fields=SURFACE_AT_SPEED,
        description="SMaRC's ROS 2 stack (smarc2): smarc_mission_msgs/msg/GotoWaypoint in lat/lon",
    ),
}
DEFAULT_PROFILE = "smarc-2022"


def load_profile(name_or_path: str | Path) -> VehicleProfile:
    """A built-in profile by name, or a user's profile from a TOML file:

    name = "my-auv"            # optional: the file's stem
    base = "smarc2"            # optional: start from a built-in profile, then change what follows
    ros = 2
    waypoint_frame = "latlon"
    namespace = "/my_auv"
    [topics]                   # kind = ["topic under the namespace", "pkg/msg/Type"]
    chlorophyll_sampling = ["sensors/chl", "my_msgs/msg/Chl"]
    wp_ack = ["smarc_bt/live_wp/ack", "smarc_bt/msg/GotoWaypoint"]   # a vehicle that acknowledges
    [definitions]              # "pkg/msg/Type" = the .msg text
    "my_msgs/msg/Chl" = "std_msgs/Header header\\nfloat64 lat\\nfloat64 lon\\nfloat64 sample\\n"
    [wp_fields]
    goal_tolerance = 2.0
    """
    text = str(name_or_path)
    if text in BUILT_IN:
        return BUILT_IN[text]
    path = Path(text)
    if not path.exists():
        raise ProfileError(f"vehicle profile {text!r}: not a built-in profile ({', '.join(BUILT_IN)}) and no such file")
    try:
        raw = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, OSError, UnicodeDecodeError) as exc:
        raise ProfileError(f"{path}: not a readable TOML vehicle profile: {exc}") from None
    base_name = raw.pop("base", None)
    if base_name is not None and base_name not in BUILT_IN:
        raise ProfileError(f"{path}: base = {base_name!r}: expected one of {', '.join(BUILT_IN)}")
    base = BUILT_IN[base_name] if base_name else None
    known = {"name", "ros", "topics", "definitions", "waypoint_frame", "wp_fields", "namespace", "description"}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise ProfileError(f"{path}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    topics = dict(base.topics) if base else {}
    for kind, value in raw.pop("topics", {}).items():
        if not (isinstance(value, list) and len(value) == 2 and all(isinstance(v, str) for v in value)):
            raise ProfileError(f'{path}: topics.{kind} = {value!r}: expected ["topic", "pkg/msg/Type"]')
        topics[kind] = tuple(value)
    definitions = {**(base.definitions if base else GEOGRAPHIC_MSGS), **raw.pop("definitions", {})}
    wp_fields = {**(base.wp_fields if base else SURFACE_AT_SPEED), **raw.pop("wp_fields", {})}
    fields = {"name": raw.pop("name", path.stem), "topics": topics, "definitions": definitions, "wp_fields": wp_fields}
    try:
        if base is not None:
            return replace(base, **fields, **raw)
        return VehicleProfile(**fields, **{"ros": 2, "waypoint_frame": "latlon", **raw})
    except TypeError as exc:
        raise ProfileError(f"{path}: {exc}") from None
    except ProfileError as exc:
        raise ProfileError(f"{path}: {exc}") from None
