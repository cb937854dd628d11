"""Opening a vehicle link by name: the middleware (zenoh, rosbridge, rclpy), its endpoint, the vehicle profile.
The bridge's side, or the simulated vehicle's (Zenoh: it listens; rosbridge: it is the server).  Used by the
CLI's `bridge` and `vehicle-sim`; a bad endpoint or a link that cannot be opened is one InputError line."""

from __future__ import annotations

from ..errors import InputError
from .profiles import VehicleProfile

TRANSPORTS = ("zenoh", "rosbridge", "rclpy")


def check_endpoint(transport: str, endpoint: str | None) -> None:
    """The transport known and its endpoint given where it needs one (rclpy: none, the ROS 2 domain), in the form
    it takes (rosbridge: HOST:PORT)."""
    if transport not in TRANSPORTS:
        raise InputError(f"--transport {transport!r}: expected one of {', '.join(TRANSPORTS)}")
    if transport == "rclpy":
        if endpoint is not None:
            raise InputError("--endpoint: rclpy takes none (the ROS 2 domain is ROS_DOMAIN_ID's)")
    elif endpoint is None:
        raise InputError(f"--endpoint: {transport} needs one (zenoh: tcp/HOST:PORT, rosbridge: HOST:PORT)")
    elif transport == "rosbridge":
        host_port(endpoint)


def host_port(endpoint: str) -> tuple[str, int]:
    """HOST:PORT (or ws://HOST:PORT/) of a rosbridge endpoint."""
    text = endpoint.removeprefix("ws://").rstrip("/")
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit():
        raise InputError(f"--endpoint {endpoint!r}: expected HOST:PORT (e.g. 127.0.0.1:9090)")
    return host, int(port)


def open_transport(
    transport: str,
    endpoint: str | None,
    vehicle: VehicleProfile,
    *,
    namespace: str | None = None,
    distro: str,
    vehicle_side: bool = False,
):
    """The link on the chosen middleware, checked first (check_endpoint)."""
    from .transport import LinkError, RosbridgeTransport, ZenohTransport

    check_endpoint(transport, endpoint)
    node = "bloomtrack_vehicle_sim" if vehicle_side else "bloomtrack"
    try:
        if transport == "zenoh":
            return ZenohTransport(
                endpoint, listen=vehicle_side, namespace=namespace, profile=vehicle, node_name=node, distro=distro
            )
        if transport == "rclpy":
            from .rclpy_link import RclpyTransport

            return RclpyTransport(namespace=namespace, profile=vehicle, node_name=node)
        host, port = host_port(endpoint)
        if vehicle_side:
            from .rosbridge_server import RosbridgeServer
            from .vehicle_sim import RosbridgeServerTransport

            return RosbridgeServerTransport(RosbridgeServer(host, port), vehicle)
        return RosbridgeTransport(host, port, namespace=namespace, profile=vehicle)
    except LinkError as exc:
        raise InputError(str(exc)) from None
