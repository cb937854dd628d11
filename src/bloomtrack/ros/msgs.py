"""Messages as plain data: rosbags' message objects to and from nested dicts (rosbridge's JSON form), and
header time stamps in ROS 1's or ROS 2's names.  Which topics and types a vehicle has is its profile's
(profiles.py); topic names are relative to the vehicle's namespace (`/sam`).
"""

from __future__ import annotations

NAMESPACE = "/sam"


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
