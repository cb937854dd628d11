"""How the vehicle's topics travel: one small interface, over several middlewares.  Which topics and types
travel is the vehicle's profile's (profiles.VehicleProfile).

- `ZenohTransport`: ROS 2 over Zenoh, as rmw_zenoh lays it out: key expression
  `<domain>/<topic without its leading slash>/<pkg>::msg::dds_::<Type>_/<type hash>` (Jazzy: the RIHS01 hash
  from rosbags' typestore; Humble: `TypeHashNotSupported`, by `distro`; subscriptions take any hash),
  payload CDR (rosbags), attachment rmw_zenoh's (the publisher's own sequence number, source time stamp,
  the publisher's own 16-byte gid), and rmw_zenoh's liveliness tokens for discovery (`ros2 node list`,
  `ros2 topic list`): one for the node, one per publisher and subscription (`liveliness_key`), with the
  QoS as rmw_zenoh writes it for reliable, volatile, keep last 10.
- `RosbridgeTransport`: ROS 1 or ROS 2 through a rosbridge server (roslibpy): JSON messages over a
  WebSocket, what SAM already runs for its web GUI.  The server's `status` errors are raised as LinkError.

Both deliver and take messages as plain nested dicts (rosbridge's JSON form: field names as in the
.msg, arrays as lists); `msgs.from_plain` / `to_plain` turn them into rosbags' message objects.
Callbacks run in the middleware's thread.
"""

from __future__ import annotations

import itertools
import json
import os
import struct
import time
from collections.abc import Callable
from typing import Protocol

from ..errors import InputError
from .msgs import from_plain, to_plain
from .profiles import DEFAULT_PROFILE, VehicleProfile, load_profile

Callback = Callable[[dict], None]
DISTROS = ("jazzy", "humble")


class LinkError(RuntimeError):
    """The link to the vehicle failed (server gone, a type the other side does not know); one clear line."""


class Transport(Protocol):
    profile: VehicleProfile

    def subscribe(self, kind: str, callback: Callback) -> None:
        """callback(message as a plain dict) for each message on the kind's topic (the profile's)."""

    def publish(self, kind: str, message: dict) -> None:
        """Send a message (plain dict) on the kind's topic."""

    def advertise(self, kind: str) -> None:
        """Declare a topic before its first message (so the first one is not late)."""

    def check(self) -> None:
        """Raise LinkError if the link has failed (not for a silence: that is the tracker core's to judge)."""

    def close(self) -> None:
        """Leave the middleware."""


def dds_type_name(msgtype: str) -> str:
    """'sensor_msgs/msg/NavSatFix' -> 'sensor_msgs::msg::dds_::NavSatFix_' (rmw_zenoh's key expressions)."""
    pkg, _, name = msgtype.split("/")
    return f"{pkg}::msg::dds_::{name}_"


LIVELINESS_ADMIN = "@ros2_lv"
ENTITY_KINDS = {"node": "NN", "publisher": "MP", "subscription": "MS"}
# rmw_zenoh's QoS part of a liveliness key for reliable, volatile, keep last 10.  Jazzy writes only what differs
# from its defaults (reliable, volatile, keep last, depth 42: rmw_zenoh_cpp/src/detail/qos.cpp), so the depth is
# written; Humble writes every policy as its number (rmw/types.h: reliable 1, volatile 2, keep last 1)
QOS_KEEP_LAST_10 = {"jazzy": "::,10:,:,:,,", "humble": "1:2:1,10"}
TYPE_HASH_HUMBLE = "TypeHashNotSupported"


def mangle(name: str) -> str:
    """rmw_zenoh's name mangling in liveliness keys: '/' -> '%'."""
    return name.replace("/", "%")


def liveliness_key(
    domain_id: int,
    zid: str,
    node_id: int,
    entity_id: int,
    kind: str,
    namespace: str,
    node: str,
    topic=None,
    distro: str = "jazzy",
) -> str:
    """A liveliness token's key as rmw_zenoh declares it: @ros2_lv/<domain>/<zid>/<node id>/<entity id>/
    <NN|MP|MS>/<enclave>/<namespace>/<node>[/<topic>/<type>/<type hash>/<qos>], names mangled; the
    enclave is "/" (none); topic = (full topic name, DDS type name, type hash)."""
    parts = [LIVELINESS_ADMIN, str(domain_id), zid, str(node_id), str(entity_id), ENTITY_KINDS[kind]]
    parts += [mangle("/"), mangle(namespace or "/"), mangle(node)]
    if topic is not None:
        name, dds_type, type_hash = topic
        parts += [mangle(name), mangle(dds_type), mangle(type_hash), QOS_KEEP_LAST_10[distro]]
    return "/".join(parts)


def zenoh_config(endpoint: str, listen: bool):
    """A Zenoh peer that listens on, or connects to, exactly one endpoint (no multicast scouting)."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints" if listen else "connect/endpoints", json.dumps([endpoint]))
    if not listen:
        conf.insert_json5("listen/endpoints", "[]")
    return conf


class _ZenohPublisher:
    """One rmw_zenoh publisher: its key's publisher, its own gid and sequence numbers (rmw_zenoh counts the
    gaps of each gid's sequence as lost messages)."""

    def __init__(self, publisher, token) -> None:
        self.publisher, self.token = publisher, token
        self.gid = os.urandom(16)
        self.seq = itertools.count(1)

    def put(self, payload: bytes) -> None:
        attachment = struct.pack("<qq", next(self.seq), time.time_ns()) + bytes([16]) + self.gid
        self.publisher.put(payload, attachment=attachment)

    def undeclare(self) -> None:
        self.publisher.undeclare()
        self.token.undeclare()


class ZenohTransport:
    """ROS 2 topics over Zenoh (rmw_zenoh's layout), on `endpoint` (e.g. tcp/127.0.0.1:7447)."""

    def __init__(
        self,
        endpoint: str,
        *,
        listen: bool = False,
        profile: VehicleProfile | str = DEFAULT_PROFILE,
        namespace: str | None = None,
        domain_id: int = 0,
        node_name: str = "bloomtrack",
        distro: str = "jazzy",
    ) -> None:
        import zenoh

        if distro not in DISTROS:
            raise InputError(f"distro {distro!r}: expected one of {', '.join(DISTROS)}")
        self.profile = load_profile(profile) if isinstance(profile, str) else profile
        self.namespace = namespace if namespace is not None else self.profile.namespace
        self.domain_id, self.node_name, self.distro = domain_id, node_name, distro
        self.ros1 = False  # ROS 2's header stamps (sec, nanosec), whatever ROS the profile's vehicle runs
        self.store = self.profile.typestore() if self.profile.ros == 2 else _ros2_store(self.profile)
        self.session = zenoh.open(zenoh_config(endpoint, listen))
        self._publishers: dict[str, _ZenohPublisher] = {}
        self._subscribers: list = []
        self._entity_ids = itertools.count(1)
        self._closed = False
        self._tokens = [self._declare_token("node")]  # the node; publishers and subscriptions keep their own

    def type_hash(self, msgtype: str) -> str:
        return TYPE_HASH_HUMBLE if self.distro == "humble" else self.store.hash_rihs01(msgtype)

    def _declare_token(self, kind: str, topic_kind: str | None = None):
        topic = None
        if topic_kind is not None:
            msgtype = self.profile.msgtype(topic_kind)
            topic = (self.profile.topic(topic_kind, self.namespace), dds_type_name(msgtype), self.type_hash(msgtype))
        entity_id = 0 if kind == "node" else next(self._entity_ids)
        key = liveliness_key(
            self.domain_id,
            str(self.session.info.zid()),
            0,
            entity_id,
            kind,
            self.namespace,
            self.node_name,
            topic,
            self.distro,
        )
        return self.session.liveliness().declare_token(key)

    def key(self, kind: str, type_hash: str | None = None) -> str:
        msgtype = self.profile.msgtype(kind)
        h = type_hash or self.type_hash(msgtype)
        return f"{self.domain_id}/{self.profile.topic(kind, self.namespace).lstrip('/')}/{dds_type_name(msgtype)}/{h}"

    def subscribe(self, kind: str, callback: Callback) -> None:
        msgtype = self.profile.msgtype(kind)

        def on_sample(sample) -> None:
            msg = self.store.deserialize_cdr(sample.payload.to_bytes(), msgtype)
            callback(to_plain(msg))

        self._subscribers.append(self.session.declare_subscriber(self.key(kind, "*"), on_sample))
        self._tokens.append(self._declare_token("subscription", kind))

    def advertise(self, kind: str) -> None:
        if kind not in self._publishers:
            pub = self.session.declare_publisher(self.key(kind))
            self._publishers[kind] = _ZenohPublisher(pub, self._declare_token("publisher", kind))

    def publish(self, kind: str, message: dict) -> None:
        msgtype = self.profile.msgtype(kind)
        self.advertise(kind)
        payload = self.store.serialize_cdr(from_plain(self.store, msgtype, message), msgtype)
        self._publishers[kind].put(bytes(payload))

    def check(self) -> None:
        """A Zenoh peer has no connection to lose: a router or peer that goes away is a silence, and the
        session reconnects when it comes back (the tracker core judges the silence)."""
        if self._closed:
            raise LinkError("the Zenoh session is closed")

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for s in self._subscribers:
            s.undeclare()
        for p in self._publishers.values():
            p.undeclare()
        for token in self._tokens:
            token.undeclare()
        self.session.close()


def _ros2_store(profile: VehicleProfile):
    """A ROS 1 profile's types in ROS 2's store (its vehicle bridged to ROS 2: the same .msg texts)."""
    from dataclasses import replace

    return replace(profile, ros=2).typestore()


def rosbridge_type(msgtype: str, ros1: bool) -> str:
    """rosbridge's type names: 'pkg/Type' for ROS 1, 'pkg/msg/Type' for ROS 2."""
    pkg, _, name = msgtype.split("/")
    return f"{pkg}/{name}" if ros1 else msgtype


class RosbridgeTransport:
    """The vehicle's topics through a rosbridge server at ws://host:port (roslibpy).  The server's `status`
    messages of level error (an unknown type, a publish it refused) are kept; `check()` raises the first as
    a LinkError, and so does a closed connection."""

    def __init__(
        self,
        host: str,
        port: int,
        *,
        profile: VehicleProfile | str = DEFAULT_PROFILE,
        namespace: str | None = None,
        ros1: bool | None = None,
        timeout_s: float = 10.0,
        reconnect_s: float = 10.0,
    ) -> None:
        import roslibpy

        self.reconnect_s = reconnect_s
        self._lost_at: float | None = None

        self.profile = load_profile(profile) if isinstance(profile, str) else profile
        self.namespace = namespace if namespace is not None else self.profile.namespace
        self.ros1 = self.profile.ros == 1 if ros1 is None else ros1
        self.ros = roslibpy.Ros(host=host, port=port)
        self.errors: list[str] = []
        self.address = f"ws://{host}:{port}"
        # roslibpy 2 has no handler for the protocol's `status` op (it raises inside its thread and the message is
        # lost): give each connection's protocol one, on connecting and on every reconnection
        self.ros.factory.on("ready", self._handle_status_on)
        try:
            self.ros.run(timeout=timeout_s)
        except Exception as exc:
            raise LinkError(f"rosbridge at ws://{host}:{port}: no connection ({type(exc).__name__}: {exc})") from None
        # a second connection in this process (the reactor already running) can be ready before the line above
        # registered for it: the protocol at hand gets the handler too (roslibpy's on_ready: now, or when ready)
        self.ros.factory.on_ready(self._handle_status_on)
        self._topics: dict = {}

    def _handle_status_on(self, proto) -> None:
        proto._message_handlers["status"] = self._on_status

    def _on_status(self, message) -> None:
        msg = dict(message)
        if msg.get("level") == "error":
            self.errors.append(f"rosbridge at {self.address}: {msg.get('msg', msg)}")

    def check(self) -> None:
        """Raise LinkError if the server reported an error, or the connection has been gone for reconnect_s
        of wall time (roslibpy reconnects by itself: a shorter break is a silence, the tracker core's to judge)."""
        if self.errors:
            raise LinkError(self.errors[0])
        if self.ros.is_connected:
            self._lost_at = None
            return
        now = time.monotonic()
        self._lost_at = self._lost_at or now
        if now - self._lost_at > self.reconnect_s:
            raise LinkError(f"rosbridge at {self.address}: the connection closed ({self.reconnect_s:g} s without it)")

    def _topic(self, kind: str):
        import roslibpy

        t = self._topics.get(kind)
        if t is None:
            name, msgtype = self.profile.topic(kind, self.namespace), self.profile.msgtype(kind)
            t = self._topics[kind] = roslibpy.Topic(self.ros, name, rosbridge_type(msgtype, self.ros1))
        return t

    def subscribe(self, kind: str, callback: Callback) -> None:
        self._topic(kind).subscribe(lambda m: callback(dict(m)))

    def advertise(self, kind: str) -> None:
        self._topic(kind).advertise()

    def publish(self, kind: str, message: dict) -> None:
        import roslibpy

        self._topic(kind).publish(roslibpy.Message(message))

    @property
    def connected(self) -> bool:
        return bool(self.ros.is_connected)

    def close(self) -> None:
        for t in self._topics.values():
            try:
                t.unsubscribe()
                t.unadvertise()
            except Exception:  # the link may already be down; closing must not fail
                pass
        self.ros.close()
