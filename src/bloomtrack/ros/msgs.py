"""The vehicle's ROS interface: topics, message types, and the SMaRC message definitions as text,
registered in rosbags' typestores (ROS 1 Noetic and ROS 2 Humble) so that bags and live links need no
ROS install.

The SMaRC messages are defined here as the tracker uses them (the text below is the definition;
`docs` in the README).  `geographic_msgs` is not in rosbags' stores either, so its two messages are
defined from the ROS package's text.  Topic names are relative to the vehicle's namespace (`/sam`).
"""

from __future__ import annotations

from functools import cache

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

MSG_DEFINITIONS = {
    "geographic_msgs/msg/GeoPoint": """
# a position in WGS 84 (geographic_msgs/GeoPoint)
float64 latitude
float64 longitude
float64 altitude
""",
    "geographic_msgs/msg/GeoPointStamped": """
std_msgs/Header header
geographic_msgs/GeoPoint position
""",
    "smarc_msgs/msg/ChlorophyllSample": """
# one chlorophyll-a reading of the vehicle's fluorometer and where it was taken
std_msgs/Header header
float64 lat      # degrees north (the vehicle's GPS position at the sample)
float64 lon      # degrees east
float64 sample   # mg m-3
""",
    "smarc_msgs/msg/AlgaeFrontGradient": """
# the tracker's gradient estimate at a sample: unit length, along lon and lat (SMaRC's convention,
# per degree), or metric east and north when the tracker says so (replay's gradient_axes)
std_msgs/Header header
float64 lat
float64 lon
float64 x
float64 y
float64 theta    # atan2(y, x), rad
""",
    "smarc_msgs/msg/GotoWaypoint": """
# a waypoint for the vehicle's live-waypoint behaviour (the fields bloomtrack sets; the rest zero)
uint8 Z_CONTROL_NONE=0
uint8 Z_CONTROL_DEPTH=1
uint8 Z_CONTROL_ALTITUDE=2
uint8 SPEED_CONTROL_NONE=0
uint8 SPEED_CONTROL_RPM=1
uint8 SPEED_CONTROL_SPEED=2
geometry_msgs/PoseStamped pose
float64 goal_tolerance       # m
uint8 z_control_mode
float64 travel_altitude      # m
float64 travel_depth         # m
uint8 speed_control_mode
float64 travel_rpm
float64 travel_speed         # m/s
float64 lat                  # degrees north
float64 lon                  # degrees east
string name
""",
}

NAMESPACE = "/sam"
# kind -> (topic under the namespace, message type)
TOPICS = {
    "chlorophyll_sampling": ("algae_tracking/chlorophyll_sampling", "smarc_msgs/msg/ChlorophyllSample"),
    "gps": ("core/gps", "sensor_msgs/msg/NavSatFix"),
    "lat_lon_offset": ("algae_tracking/lat_lon_offset", "geographic_msgs/msg/GeoPointStamped"),
    "dr": ("dr/lat_lon", "geographic_msgs/msg/GeoPoint"),
    "gradient": ("algae_tracking/gradient", "smarc_msgs/msg/AlgaeFrontGradient"),
    "vp": ("algae_tracking/vp", "geographic_msgs/msg/GeoPointStamped"),
    "wp": ("smarc_bt/live_wp/wp", "smarc_msgs/msg/GotoWaypoint"),
    "wp_enable": ("smarc_bt/live_wp/enable", "std_msgs/msg/Bool"),
    # bloomtrack's own: the vehicle echoes each live waypoint it takes (its header is the waypoint's)
    "wp_ack": ("smarc_bt/live_wp/ack", "smarc_msgs/msg/GotoWaypoint"),
}
SIDECAR_TOPIC = ("/bloomtrack/replay_toml", "std_msgs/msg/String")  # the replay geometry, as text


def topic_name(kind: str, namespace: str = NAMESPACE) -> str:
    return f"{namespace.rstrip('/')}/{TOPICS[kind][0]}"


@cache
def typestore(ros1: bool):
    """rosbags' typestore of ROS 1 Noetic or ROS 2 Humble, with the definitions above registered."""
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    types = {}
    for name, text in MSG_DEFINITIONS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def msg_text(name: str) -> str:
    """A message's definition as .msg text (what a ROS workspace would hold in <pkg>/msg/<Name>.msg)."""
    return MSG_DEFINITIONS[name].strip() + "\n"


# ------------------------------------------------------------------------------------------------ plain dicts
def to_plain(msg):
    """A rosbags message object as a plain nested dict (rosbridge's JSON form; arrays as lists)."""
    import numpy as np

    if hasattr(msg, "__dataclass_fields__"):
        # the message's fields; its constants (upper case, as ROS names them) are not data
        return {k: to_plain(getattr(msg, k)) for k in msg.__dataclass_fields__ if not (k.isupper() or k[0] == "_")}
    if isinstance(msg, np.ndarray):
        return msg.tolist()
    if isinstance(msg, (list, tuple)):
        return [to_plain(v) for v in msg]
    if isinstance(msg, np.generic):
        return msg.item()
    return msg


_NUMPY = {
    "bool": "bool",
    "int8": "int8",
    "uint8": "uint8",
    "byte": "uint8",
    "char": "uint8",
    "int16": "int16",
    "uint16": "uint16",
    "int32": "int32",
    "uint32": "uint32",
    "int64": "int64",
    "uint64": "uint64",
    "float32": "float32",
    "float64": "float64",
}


def from_plain(store, msgtype: str, data: dict | None):
    """A plain dict (missing fields: zero) as the typestore's message object of msgtype.  A time stamp
    may use ROS 1's names (secs, nsecs) or ROS 2's (sec, nanosec)."""
    from rosbags.typesys.store import Nodetype

    data = dict(data or {})
    if msgtype == "builtin_interfaces/msg/Time":
        data.setdefault("sec", data.pop("secs", 0))
        data.setdefault("nanosec", data.pop("nsecs", 0))
    _, fields = store.fielddefs[msgtype]
    return store.types[msgtype](**{name: _field(store, node, data.get(name), Nodetype) for name, node in fields})


def _field(store, node, value, Nodetype):
    import numpy as np

    kind, detail = node
    if kind == Nodetype.BASE:
        t = detail[0]
        if t == "string":
            return "" if value is None else str(value)
        if t == "bool":
            return bool(value)
        if t.startswith("float"):
            return float(value if value is not None else 0.0)
        return int(value or 0)
    if kind == Nodetype.NAME:
        return from_plain(store, detail, value)
    (sub_kind, sub_detail), length = detail
    if sub_kind == Nodetype.BASE and sub_detail[0] in _NUMPY:
        arr = np.asarray(value if value is not None else [], dtype=_NUMPY[sub_detail[0]])
        if kind == Nodetype.ARRAY and arr.size != length:
            arr = np.zeros(length, dtype=_NUMPY[sub_detail[0]]) if arr.size == 0 else arr
        return arr
    return [_field(store, (sub_kind, sub_detail), v, Nodetype) for v in (value or [])]


def stamp(t_unix: float, ros1: bool) -> dict:
    """A header time stamp in ROS 1's (secs, nsecs) or ROS 2's (sec, nanosec) names."""
    import math

    sec = math.floor(t_unix)
    nsec = min(int(round((t_unix - sec) * 1e9)), 999_999_999)
    return {"secs": sec, "nsecs": nsec} if ros1 else {"sec": sec, "nanosec": nsec}


def stamp_s(header: dict) -> float:
    """A header's time stamp in s (either naming)."""
    st = header.get("stamp", {})
    return float(st.get("sec", st.get("secs", 0))) + 1e-9 * float(st.get("nanosec", st.get("nsecs", 0)))
