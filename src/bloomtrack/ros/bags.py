"""ROS bags in and out, with rosbags (pure Python, no ROS install): ROS 1 `.bag`, ROS 2 `.mcap` (one
MCAP file, as Foxglove and `ros2 bag play` open it) and ROS 2 bag folders (sqlite3, `metadata.yaml`).

A bag holds the vehicle's topics (msgs.TOPICS) under its namespace; this module turns them into the
same tables as the ROS-topic CSV layout (analysis.replay: `Time` the receive time in UNIX s, header and
message fields flattened with dots), and tables back into a bag.  The replay geometry (replay.toml's
text) travels in the bag as one std_msgs/String on /bloomtrack/replay_toml.
"""

from __future__ import annotations

import math
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from .msgs import SIDECAR_TOPIC, TOPICS, topic_name, typestore

BAG_SUFFIXES = (".bag", ".mcap", ".db3")


class BagError(ValueError):
    """A bag that cannot be read or written as the vehicle's topics; the message names the file."""


def is_bag(path: Path) -> bool:
    path = Path(path)
    return (path.is_file() and path.suffix in BAG_SUFFIXES) or (path / "metadata.yaml").is_file()


# ------------------------------------------------------------------------------------------------ messages
def _header(store, row: dict, ros1: bool):
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    secs = int(row.get("header.stamp.secs", math.floor(row["Time"])))
    nsecs = int(row.get("header.stamp.nsecs", round((row["Time"] - math.floor(row["Time"])) * 1e9)))
    stamp = Time(sec=secs, nanosec=nsecs)
    frame_id = str(row.get("header.frame_id", "") or "")
    if frame_id == "nan":
        frame_id = ""
    if ros1:
        return Header(seq=int(row.get("header.seq", 0)), stamp=stamp, frame_id=frame_id)
    return Header(stamp=stamp, frame_id=frame_id)


def _message(store, kind: str, row: dict, ros1: bool):
    """One table row as the kind's ROS message."""
    T = store.types
    if kind == "chlorophyll_sampling":
        return T[TOPICS[kind][1]](
            header=_header(store, row, ros1), lat=row["lat"], lon=row["lon"], sample=row["sample"]
        )
    if kind == "gradient":
        theta = math.atan2(row["y"], row["x"])
        return T[TOPICS[kind][1]](
            header=_header(store, row, ros1), lat=row["lat"], lon=row["lon"], x=row["x"], y=row["y"], theta=theta
        )
    if kind in ("lat_lon_offset", "vp"):
        point = T["geographic_msgs/msg/GeoPoint"](
            latitude=row["position.latitude"],
            longitude=row["position.longitude"],
            altitude=row.get("position.altitude", 0.0),
        )
        return T["geographic_msgs/msg/GeoPointStamped"](header=_header(store, row, ros1), position=point)
    if kind == "dr":
        return T["geographic_msgs/msg/GeoPoint"](
            latitude=row["latitude"], longitude=row["longitude"], altitude=row.get("altitude", 0.0)
        )
    if kind == "gps":
        Status = T["sensor_msgs/msg/NavSatStatus"]
        return T["sensor_msgs/msg/NavSatFix"](
            header=_header(store, row, ros1),
            status=Status(status=0, service=1),
            latitude=row["latitude"],
            longitude=row["longitude"],
            altitude=0.0,
            position_covariance=np.zeros(9),
            position_covariance_type=0,
        )
    if kind == "wp":
        return waypoint_message(store, row["lat"], row["lon"], _header(store, row, ros1), row.get("speed", 0.0))
    if kind == "wp_enable":
        return T["std_msgs/msg/Bool"](data=True)
    raise BagError(f"no message for the {kind} topic")


def waypoint_message(store, lat: float, lon: float, header, speed_m_s: float = 0.0, tolerance_m: float = 1.0):
    """A smarc_msgs/GotoWaypoint at (lat, lon), at the surface, at speed_m_s (0: the vehicle's own)."""
    T = store.types
    geo = T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
    )
    W = T["smarc_msgs/msg/GotoWaypoint"]
    return W(
        pose=T["geometry_msgs/msg/PoseStamped"](header=header, pose=geo),
        goal_tolerance=tolerance_m,
        z_control_mode=W.Z_CONTROL_DEPTH,
        travel_altitude=0.0,
        travel_depth=0.0,
        speed_control_mode=W.SPEED_CONTROL_SPEED if speed_m_s > 0 else W.SPEED_CONTROL_NONE,
        travel_rpm=0.0,
        travel_speed=float(speed_m_s),
        lat=float(lat),
        lon=float(lon),
        name="bloomtrack",
    )


def flatten(msg, prefix: str = "") -> dict:
    """A message's fields, nested names joined with dots (the CSV layout's columns)."""
    out = {}
    for name in getattr(msg, "__dataclass_fields__", {}):
        v = getattr(msg, name)
        key = f"{prefix}{name}"
        if hasattr(v, "__dataclass_fields__"):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _row(kind: str, msg, t_unix: float) -> dict:
    flat = flatten(msg)
    row = {"Time": t_unix}
    for k, v in flat.items():
        if k == "header.stamp.sec":
            row["header.stamp.secs"] = v
        elif k == "header.stamp.nanosec":
            row["header.stamp.nsecs"] = v
        elif not isinstance(v, np.ndarray):
            row[k] = v
    return row


# ------------------------------------------------------------------------------------------------ reading
def read_bag(path: str | Path) -> tuple[dict[str, pd.DataFrame], str | None]:
    """The vehicle's topics of a bag as tables (kind -> DataFrame, in receive order), and the replay
    geometry text if the bag carries it.  Topics are matched by name under any namespace."""
    from rosbags.highlevel import AnyReader

    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    suffix_of = {f"/{name}": kind for kind, (name, _) in TOPICS.items()}
    rows: dict[str, list] = {}
    sidecar = None
    try:
        with AnyReader([path], default_typestore=typestore(ros1=False)) as reader:
            declared = {k for c in reader.connections for k in [_kind_of(c.topic, suffix_of)] if k is not None}
            for conn, stamp_ns, raw in reader.messages():
                if conn.topic == SIDECAR_TOPIC[0]:
                    sidecar = reader.deserialize(raw, conn.msgtype).data
                    continue
                kind = _kind_of(conn.topic, suffix_of)
                if kind is None:
                    continue
                expected = TOPICS[kind][1]
                if conn.msgtype != expected:
                    raise BagError(f"{path}: topic {conn.topic} has type {conn.msgtype}; expected {expected}")
                msg = reader.deserialize(raw, conn.msgtype)
                rows.setdefault(kind, []).append(_row(kind, msg, stamp_ns / 1e9))
    except BagError:
        raise
    except Exception as exc:  # rosbags' own errors: a damaged or unknown file
        raise BagError(f"{path}: cannot be read as a ROS bag: {type(exc).__name__}: {exc}") from None
    from ..analysis.replay import TOPICS as CSV_TOPICS

    tables = {kind: pd.DataFrame(r) for kind, r in rows.items()}
    for kind in sorted(declared - set(tables)):  # a topic the bag declares but holds no message on
        tables[kind] = pd.DataFrame(columns=CSV_TOPICS.get(kind, (None, ["Time"]))[1])
    return tables, sidecar


def _kind_of(topic: str, suffix_of: dict[str, str]) -> str | None:
    return next((k for suffix, k in suffix_of.items() if topic.endswith(suffix)), None)


# ------------------------------------------------------------------------------------------------ writing
def write_bag(
    tables: dict[str, pd.DataFrame], out: str | Path, sidecar: str | None = None, namespace: str = "/sam"
) -> Path:
    """Tables (kind -> DataFrame in the CSV layout, `Time` in UNIX s) as a bag: out.bag (ROS 1),
    out.mcap (ROS 2, one MCAP file) or a folder (ROS 2 sqlite3 bag).  Written whole or not at all."""
    out = Path(out)
    if out.exists():
        raise BagError(f"{out}: exists; give a new name (a bag is never overwritten)")
    ros1 = out.suffix == ".bag"
    store = typestore(ros1)
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    events = []  # (time ns, kind, row)
    for kind, df in tables.items():
        for rec in df.to_dict("records"):
            events.append((int(round(rec["Time"] * 1e9)), kind, rec))
            if kind == "wp":  # the vehicle's live-waypoint behaviour wants enable before each waypoint
                events.append((int(round(rec["Time"] * 1e9)), "wp_enable", rec))
    events.sort(key=lambda e: e[0])
    tmp = Path(tempfile.mkdtemp(prefix=".bag-", dir=out.parent if out.parent.exists() else None))
    try:
        if ros1:
            from rosbags.rosbag1 import Writer

            target = tmp / out.name
            writer = Writer(target)
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer

            target = tmp / "bag"
            plugin = StoragePlugin.MCAP if out.suffix == ".mcap" else StoragePlugin.SQLITE3
            writer = Writer(target, version=8, storage_plugin=plugin)
        with writer:
            conns = {}
            # every table given is a topic of the bag, an empty one too (as an empty CSV keeps its header)
            kinds = [k for kind in tables for k in ((kind, "wp_enable") if kind == "wp" else (kind,))]
            for kind in dict.fromkeys([*kinds, *(k for _, k, _ in events)]):
                conns[kind] = writer.add_connection(topic_name(kind, namespace), TOPICS[kind][1], typestore=store)
            if sidecar is not None:
                sc = writer.add_connection(SIDECAR_TOPIC[0], SIDECAR_TOPIC[1], typestore=store)
                t0 = events[0][0] if events else 0
                msg = store.types["std_msgs/msg/String"](data=sidecar)
                writer.write(sc, t0, serialize(msg, SIDECAR_TOPIC[1]))
            for t_ns, kind, rec in events:
                writer.write(conns[kind], t_ns, serialize(_message(store, kind, rec, ros1), TOPICS[kind][1]))
        out.parent.mkdir(parents=True, exist_ok=True)
        if ros1:
            target.replace(out)
        elif out.suffix == ".mcap":
            next(target.glob("*.mcap")).replace(out)
        else:
            shutil.move(str(target), str(out))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def export_bag(source: str | Path, out: str | Path) -> Path:
    """A simulated field trial's log, or a folder of SMaRC ROS-topic CSV files, as a bag of the vehicle's topics."""
    from ..analysis.replay import TOPICS as CSV_TOPICS
    from ..analysis.replay import _read_topic, rostopic_tables

    source = Path(source)
    if (source / "meta.json").exists():
        tables, sidecar = rostopic_tables(source, extra=True)
    elif source.is_dir():
        tables = {kind: _read_topic(source, kind, allow_empty=True) for kind in CSV_TOPICS}
        side = source / "replay.toml"
        sidecar = side.read_text() if side.exists() else None
    else:
        raise BagError(f"{source}: expected a mission log folder or a folder of ROS-topic CSV files")
    return write_bag(tables, out, sidecar)
