"""ROS bags in and out, with rosbags (pure Python, no ROS install): ROS 1 `.bag`, ROS 2 `.mcap` (one
MCAP file, as Foxglove and `ros2 bag play` open it) and ROS 2 bag folders (sqlite3, `metadata.yaml`).

A bag holds the vehicle's topics under its namespace, with the topic names and types of one vehicle profile
(profiles.py); this module turns them into the same tables as the ROS-topic CSV layout (topic_csv.py:
`Time` the receive time in UNIX s, header and message fields flattened with dots), and tables back into a
bag.  Reading takes any built-in profile's topics (the 2022 trial's `algae_tracking/chlorophyll_sampling`
and the 2023 `algae_tracking/measurement`; an AlgaeFrontGradient with or without `theta`), each message
decoded with the definition the bag embeds.  Writing takes one profile (`smarc-2022` by default); the ROS 2
bags' channels carry their offered QoS profile (reliable, volatile, keep last 10), as `ros2 bag record`
writes it.  The replay geometry (replay.toml's text) travels in the bag as one std_msgs/String on
/bloomtrack/replay_toml.
"""

from __future__ import annotations

import math
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import InputError
from . import waypoints
from .msgs import from_plain
from .profiles import BUILT_IN, DEFAULT_PROFILE, SIDECAR_TOPIC, VehicleProfile, load_profile

BAG_SUFFIXES = (".bag", ".mcap", ".db3")


class BagError(InputError):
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


def _message(store, profile: VehicleProfile, kind: str, row: dict, ros1: bool):
    """One table row as the kind's ROS message of the profile."""
    T = store.types
    msgtype = profile.msgtype(kind)
    if kind == "chlorophyll_sampling":
        return T[msgtype](header=_header(store, row, ros1), lat=row["lat"], lon=row["lon"], sample=row["sample"])
    if kind == "gradient":
        extra = {"theta": math.atan2(row["y"], row["x"])} if "theta" in _fields(store, msgtype) else {}
        return T[msgtype](
            header=_header(store, row, ros1), lat=row["lat"], lon=row["lon"], x=row["x"], y=row["y"], **extra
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
    if kind == "wp":  # filled as the profile's vehicle reads it (waypoints.fill); the recorded course is not kept
        h = _header(store, row, ros1)
        header = {"stamp": {"sec": h.stamp.sec, "nanosec": h.stamp.nanosec}, "frame_id": h.frame_id}
        if ros1:
            header["seq"] = int(row.get("header.seq", 0))
        plain = waypoints.fill(profile, row["lon"], row["lat"], math.nan, row.get("speed", 0.0), header, "bloomtrack")
        return from_plain(store, msgtype, plain)
    if kind == "wp_enable":
        return T["std_msgs/msg/Bool"](data=True)
    raise BagError(f"no message for the {kind} topic")


def _fields(store, msgtype: str) -> set[str]:
    return {name for name, _ in store.fielddefs[msgtype][1]}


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
    # every built-in profile's topic of each kind, and the types it may have there
    suffix_of = {f"/{p.topics[k][0]}": k for p in BUILT_IN.values() for k in p.topics}
    types_of: dict[str, set] = {}
    for p in BUILT_IN.values():
        for k, (_, t) in p.topics.items():
            types_of.setdefault(k, set()).add(t)
    rows: dict[str, list] = {}
    sidecar = None
    try:
        with AnyReader([path], default_typestore=BUILT_IN["smarc2"].typestore()) as reader:
            declared = {k for c in reader.connections for k in [_kind_of(c.topic, suffix_of)] if k is not None}
            for conn, stamp_ns, raw in reader.messages():
                if conn.topic == SIDECAR_TOPIC[0]:
                    sidecar = reader.deserialize(raw, conn.msgtype).data
                    continue
                kind = _kind_of(conn.topic, suffix_of)
                if kind is None:
                    continue
                expected = types_of[kind]
                if conn.msgtype not in expected:
                    raise BagError(
                        f"{path}: topic {conn.topic} has type {conn.msgtype}; expected {' or '.join(sorted(expected))}"
                    )
                msg = reader.deserialize(raw, conn.msgtype)
                rows.setdefault(kind, []).append(_row(kind, msg, stamp_ns / 1e9))
    except BagError:
        raise
    except Exception as exc:  # rosbags' own errors: a damaged or unknown file
        raise BagError(f"{path}: cannot be read as a ROS bag: {type(exc).__name__}: {exc}") from None
    from .topic_csv import TOPICS as CSV_TOPICS

    tables = {kind: pd.DataFrame(r) for kind, r in rows.items()}
    for kind in sorted(declared - set(tables)):  # a topic the bag declares but holds no message on
        tables[kind] = pd.DataFrame(columns=CSV_TOPICS.get(kind, (None, ["Time"]))[1])
    return tables, sidecar


def _kind_of(topic: str, suffix_of: dict[str, str]) -> str | None:
    return next((k for suffix, k in suffix_of.items() if topic.endswith(suffix)), None)


# ------------------------------------------------------------------------------------------------ writing
def offered_qos():
    """The QoS a ROS 2 bag's channel records as offered (ros2 bag's metadata, rosbags' Qos): what bloomtrack's
    publishers offer, reliable, volatile, keep last 10, the rest the defaults (infinite durations)."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    infinite = QosTime(sec=2147483647, nsec=4294967295)
    return Qos(
        QosHistory.KEEP_LAST, 10, QosReliability.RELIABLE, QosDurability.VOLATILE, infinite, infinite,
        QosLiveliness.AUTOMATIC, infinite, False,
    )  # fmt: skip


def write_bag(
    tables: dict[str, pd.DataFrame],
    out: str | Path,
    sidecar: str | None = None,
    namespace: str | None = None,
    profile: VehicleProfile | str = DEFAULT_PROFILE,
) -> Path:
    """Tables (kind -> DataFrame in the CSV layout, `Time` in UNIX s) as a bag of a vehicle profile's topics:
    out.bag (ROS 1), out.mcap (ROS 2, one MCAP file) or a folder (ROS 2 sqlite3 bag).  Written whole or not
    at all."""
    out = Path(out)
    if out.exists():
        raise BagError(f"{out}: exists; give a new name (a bag is never overwritten)")
    profile = load_profile(profile) if isinstance(profile, str) else profile
    ns = profile.namespace if namespace is None else namespace
    ros1 = out.suffix == ".bag"
    from dataclasses import replace

    store = replace(profile, ros=1 if ros1 else 2).typestore()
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
            qos = {} if ros1 else {"offered_qos_profiles": [offered_qos()]}
            for kind in dict.fromkeys([*kinds, *(k for _, k, _ in events)]):
                conns[kind] = writer.add_connection(
                    profile.topic(kind, ns), profile.msgtype(kind), typestore=store, **qos
                )
            if sidecar is not None:
                sc = writer.add_connection(SIDECAR_TOPIC[0], SIDECAR_TOPIC[1], typestore=store)
                t0 = events[0][0] if events else 0
                msg = store.types["std_msgs/msg/String"](data=sidecar)
                writer.write(sc, t0, serialize(msg, SIDECAR_TOPIC[1]))
            for t_ns, kind, rec in events:
                msg = _message(store, profile, kind, rec, ros1)
                writer.write(conns[kind], t_ns, serialize(msg, profile.msgtype(kind)))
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


def export_bag(source: str | Path, out: str | Path, profile: VehicleProfile | str = DEFAULT_PROFILE) -> Path:
    """A simulated field trial's log, or a folder of SMaRC ROS-topic CSV files, as a bag of the vehicle's topics
    (a vehicle profile's names and types: the 2022 trial's by default)."""
    from .topic_csv import TOPICS as CSV_TOPICS
    from .topic_csv import read_topic, rostopic_tables

    source = Path(source)
    if (source / "meta.json").exists():
        tables, sidecar = rostopic_tables(source, extra=True)
    elif source.is_dir():
        tables = {kind: read_topic(source, kind, allow_empty=True) for kind in CSV_TOPICS}
        side = source / "replay.toml"
        sidecar = side.read_text() if side.exists() else None
    else:
        raise BagError(f"{source}: expected a mission log folder or a folder of ROS-topic CSV files")
    return write_bag(tables, out, sidecar, profile=profile)
