"""The vehicle's topics through rclpy: bloomtrack as an ordinary ROS 2 node (DDS, the vehicle's own RMW), the
usual way on a ROS 2 vehicle without rmw_zenoh.  Run it in the vehicle's ROS 2 environment (a sourced
/opt/ros/<distro>/setup.bash, or the ROS 2 wheels' venv); SMaRC's own types come from SMaRC's workspace or from
`bloomtrack ros2-interfaces` (ros/interfaces.py).  The ROS domain is ROS 2's (ROS_DOMAIN_ID), and so is the
discovery range (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST keeps it on this machine).

Messages go in and out as the plain dicts of the other transports (ros/transport.py), converted field by field
from the message class's own field types; QoS: reliable, volatile, keep last 10 (rclpy's default).
"""

from __future__ import annotations

import importlib
import threading
import time

from ..errors import InputError
from .profiles import DEFAULT_PROFILE, VehicleProfile, load_profile
from .transport import Callback, LinkError

QOS_DEPTH = 10
_FLOATS = ("float", "double", "long double")
_INTS = ("octet", "char", "byte", "uint8", "int8", "uint16", "int16", "uint32", "int32", "uint64", "int64")


def message_class(msgtype: str):
    """The rclpy message class of 'pkg/msg/Name'; LinkError naming the type when this environment lacks it."""
    pkg, _, name = msgtype.split("/")
    try:
        return getattr(importlib.import_module(f"{pkg}.msg"), name)
    except (ImportError, AttributeError) as exc:
        raise LinkError(
            f"{msgtype}: no ROS 2 type in this environment ({type(exc).__name__}: {exc}); build the profile's "
            "types with `bloomtrack ros2-interfaces --profile NAME --prefix DIR` and source DIR/setup.sh"
        ) from None


def from_message(msg) -> dict:
    """An rclpy message as a plain nested dict (arrays and sequences as lists)."""
    out = {}
    for name, ftype in msg.get_fields_and_field_types().items():
        value = getattr(msg, name)
        if hasattr(value, "get_fields_and_field_types"):
            out[name] = from_message(value)
        elif ftype.startswith("sequence<") or "[" in ftype:
            out[name] = [from_message(v) if hasattr(v, "get_fields_and_field_types") else v for v in value]
        else:
            out[name] = value
    return out


def to_message(cls, data: dict):
    """A plain dict as an rclpy message of class cls (missing fields: the class's defaults); a key the
    message does not have is a ValueError naming it."""
    msg = cls()
    fields = cls.get_fields_and_field_types()
    for name, value in (data or {}).items():
        if name not in fields:
            raise InputError(f"{cls.__module__}.{cls.__name__} has no field {name!r}; fields: {', '.join(fields)}")
        ftype = fields[name]
        current = getattr(msg, name)
        if hasattr(current, "get_fields_and_field_types"):
            value = to_message(type(current), value)
        elif ftype.startswith("sequence<") or "[" in ftype:  # primitive arrays and sequences
            element = ftype.removeprefix("sequence<").split(",")[0].split(">")[0].split("[")[0]
            value = [_primitive(element, v) for v in value]
        else:
            value = _primitive(ftype, value)
        setattr(msg, name, value)
    return msg


def _primitive(ftype: str, value):
    if ftype in _FLOATS:
        return float(value)
    if ftype in _INTS:
        return int(value)
    if ftype == "boolean":
        return bool(value)
    if ftype.startswith("string"):
        return str(value)
    return value


class RclpyTransport:
    """The Transport interface (ros/transport.py) as one rclpy node, spun in its own thread."""

    def __init__(
        self,
        *,
        profile: VehicleProfile | str = DEFAULT_PROFILE,
        namespace: str | None = None,
        node_name: str = "bloomtrack",
        domain_id: int | None = None,
    ) -> None:
        try:
            import rclpy
            from rclpy.executors import SingleThreadedExecutor
        except ImportError as exc:
            raise LinkError(
                f"the rclpy transport needs ROS 2's rclpy ({exc}): run bloomtrack in the vehicle's ROS 2 "
                "environment (source /opt/ros/<distro>/setup.bash, or pip install ros-jazzy-rclpy "
                "ros-jazzy-rmw-fastrtps-cpp ...)"
            ) from None
        self.profile = load_profile(profile) if isinstance(profile, str) else profile
        self.namespace = namespace if namespace is not None else self.profile.namespace
        self.ros1 = False  # ROS 2's header stamps (sec, nanosec)
        self._classes = {}
        for kind in self.profile.topics:  # every type first: a missing one fails before the node is up
            self._classes[kind] = message_class(self.profile.msgtype(kind))
        self.context = rclpy.Context()
        kwargs = {} if domain_id is None else {"domain_id": domain_id}
        rclpy.init(context=self.context, **kwargs)
        self.node = rclpy.create_node(node_name, namespace=self.namespace, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._publishers: dict = {}
        self._subscriptions: dict[str, list] = {}
        self._closed = False
        self._thread = threading.Thread(target=self._spin, name="rclpy-link", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass

    def subscribe(self, kind: str, callback: Callback) -> None:
        self._subscriptions.setdefault(kind, []).append(
            self.node.create_subscription(
                self._classes[kind],
                self.profile.topic(kind, self.namespace),
                lambda msg: callback(from_message(msg)),
                QOS_DEPTH,
            )
        )

    def advertise(self, kind: str) -> None:
        if kind not in self._publishers:
            self._publishers[kind] = self.node.create_publisher(
                self._classes[kind], self.profile.topic(kind, self.namespace), QOS_DEPTH
            )

    def publish(self, kind: str, message: dict) -> None:
        self.advertise(kind)
        self._publishers[kind].publish(to_message(self._classes[kind], message))

    def wait_for_peer(self, send: list[str], receive: list[str], timeout_s: float) -> bool:
        """Wait (at most timeout_s) until DDS discovery has matched a reader to each kind this node sends and a
        writer to each kind it has subscribed to (receive): DDS drops what a writer sends before it is matched.
        True if the peer was found."""
        for kind in send:
            self.advertise(kind)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if all(self._publishers[k].get_subscription_count() for k in send) and all(
                s.get_publisher_count() for k in receive for s in self._subscriptions.get(k, [])
            ):
                return True
            time.sleep(0.05)
        return False

    def check(self) -> None:
        """Raise LinkError if the node's context has shut down (a silent vehicle is the tracker core's to judge)."""
        if self._closed or not self.context.ok():
            raise LinkError("the rclpy node's context has shut down")

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.executor.shutdown(timeout_sec=2.0)
        self._thread.join(5.0)  # the spin has ended before the node goes
        self.node.destroy_node()
        self.context.try_shutdown()
