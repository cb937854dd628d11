"""How the vehicle's topics travel: one small interface, two middlewares.

- `ZenohTransport`: ROS 2 over Zenoh, as rmw_zenoh lays it out: key expression
  `<domain>/<topic without its leading slash>/<pkg>::msg::dds_::<Type>_/<type hash>` (RIHS01 hashes from
  rosbags' typestore; subscriptions take any hash, so Humble's `TypeHashNotSupported` is read too),
  payload CDR (rosbags), attachment rmw_zenoh's (sequence number, source time stamp, 16-byte gid),
  and rmw_zenoh's liveliness tokens for discovery (`ros2 node list`, `ros2 topic list`): one for the
  node, one per publisher and subscription (`liveliness_key`).
- `RosbridgeTransport`: ROS 1 or ROS 2 through rosbridge (roslibpy): JSON messages over a WebSocket,
  what SAM already runs for its web GUI.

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

from .msgs import TOPICS, from_plain, to_plain, topic_name, typestore

Callback = Callable[[dict], None]


class Transport(Protocol):
    def subscribe(self, kind: str, callback: Callback) -> None:
        """callback(message as a plain dict) for each message on the kind's topic (msgs.TOPICS)."""

    def publish(self, kind: str, message: dict) -> None:
        """Send a message (plain dict) on the kind's topic."""

    def advertise(self, kind: str) -> None:
        """Declare a topic before its first message (so the first one is not late)."""

    def close(self) -> None:
        """Leave the middleware."""


def dds_type_name(msgtype: str) -> str:
    """'sensor_msgs/msg/NavSatFix' -> 'sensor_msgs::msg::dds_::NavSatFix_' (rmw_zenoh's key expressions)."""
    pkg, _, name = msgtype.split("/")
    return f"{pkg}::msg::dds_::{name}_"


LIVELINESS_ADMIN = "@ros2_lv"
ENTITY_KINDS = {"node": "NN", "publisher": "MP", "subscription": "MS"}
DEFAULT_QOS = "::,:,:,:,,"  # rmw_zenoh's QoS part when every policy is the default (reliable, volatile, keep last 10)


def mangle(name: str) -> str:
    """rmw_zenoh's name mangling in liveliness keys: '/' -> '%'."""
    return name.replace("/", "%")


def liveliness_key(
    domain_id: int, zid: str, node_id: int, entity_id: int, kind: str, namespace: str, node: str, topic=None
) -> str:
    """A liveliness token's key as rmw_zenoh declares it: @ros2_lv/<domain>/<zid>/<node id>/<entity id>/
    <NN|MP|MS>/<enclave>/<namespace>/<node>[/<topic>/<type>/<type hash>/<qos>], names mangled; the
    enclave is "/" (none); topic = (full topic name, DDS type name, type hash)."""
    parts = [LIVELINESS_ADMIN, str(domain_id), zid, str(node_id), str(entity_id), ENTITY_KINDS[kind]]
    parts += [mangle("/"), mangle(namespace or "/"), mangle(node)]
    if topic is not None:
        name, dds_type, type_hash = topic
        parts += [mangle(name), mangle(dds_type), mangle(type_hash), DEFAULT_QOS]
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


class ZenohTransport:
    """ROS 2 topics over Zenoh (rmw_zenoh's layout), on `endpoint` (e.g. tcp/127.0.0.1:7447)."""

    def __init__(
        self,
        endpoint: str,
        *,
        listen: bool = False,
        namespace: str = "/sam",
        domain_id: int = 0,
        node_name: str = "bloomtrack",
    ) -> None:
        import zenoh

        self.namespace, self.domain_id, self.node_name = namespace, domain_id, node_name
        self.ros1 = False  # ROS 2's header stamps (sec, nanosec)
        self.store = typestore(ros1=False)
        self.session = zenoh.open(zenoh_config(endpoint, listen))
        self._publishers: dict = {}
        self._subscribers: list = []
        self._seq = itertools.count(1)
        self._gid = os.urandom(16)
        self._entity_ids = itertools.count(1)
        self._closed = False
        self._tokens = [self._declare_token("node")]  # the node, then one per publisher / subscription

    def _declare_token(self, kind: str, topic_kind: str | None = None):
        topic = None
        if topic_kind is not None:
            msgtype = TOPICS[topic_kind][1]
            topic = (topic_name(topic_kind, self.namespace), dds_type_name(msgtype), self.store.hash_rihs01(msgtype))
        entity_id = 0 if kind == "node" else next(self._entity_ids)
        key = liveliness_key(
            self.domain_id, str(self.session.info.zid()), 0, entity_id, kind, self.namespace, self.node_name, topic
        )
        return self.session.liveliness().declare_token(key)

    def key(self, kind: str, type_hash: str | None = None) -> str:
        msgtype = TOPICS[kind][1]
        h = type_hash or self.store.hash_rihs01(msgtype)
        return f"{self.domain_id}/{topic_name(kind, self.namespace).lstrip('/')}/{dds_type_name(msgtype)}/{h}"

    def subscribe(self, kind: str, callback: Callback) -> None:
        msgtype = TOPICS[kind][1]

        def on_sample(sample) -> None:
            msg = self.store.deserialize_cdr(sample.payload.to_bytes(), msgtype)
            callback(to_plain(msg))

        self._subscribers.append(self.session.declare_subscriber(self.key(kind, "*"), on_sample))
        self._tokens.append(self._declare_token("subscription", kind))

    def advertise(self, kind: str) -> None:
        if kind not in self._publishers:
            self._publishers[kind] = self.session.declare_publisher(self.key(kind))
            self._tokens.append(self._declare_token("publisher", kind))

    def publish(self, kind: str, message: dict) -> None:
        msgtype = TOPICS[kind][1]
        self.advertise(kind)
        pub = self._publishers[kind]
        payload = self.store.serialize_cdr(from_plain(self.store, msgtype, message), msgtype)
        attachment = struct.pack("<qq", next(self._seq), time.time_ns()) + bytes([16]) + self._gid
        pub.put(bytes(payload), attachment=attachment)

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


def rosbridge_type(msgtype: str, ros1: bool) -> str:
    """rosbridge's type names: 'pkg/Type' for ROS 1, 'pkg/msg/Type' for ROS 2."""
    pkg, _, name = msgtype.split("/")
    return f"{pkg}/{name}" if ros1 else msgtype


class RosbridgeTransport:
    """The vehicle's topics through a rosbridge server at ws://host:port (roslibpy)."""

    def __init__(self, host: str, port: int, *, namespace: str = "/sam", ros1: bool = True, timeout_s: float = 10.0):
        import roslibpy

        self.namespace, self.ros1 = namespace, ros1
        self.ros = roslibpy.Ros(host=host, port=port)
        self.ros.run(timeout=timeout_s)
        self._topics: dict = {}

    def _topic(self, kind: str):
        import roslibpy

        t = self._topics.get(kind)
        if t is None:
            name, msgtype = topic_name(kind, self.namespace), TOPICS[kind][1]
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
