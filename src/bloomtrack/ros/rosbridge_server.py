"""The rosbridge v2 protocol's server side on a WebSocket: the vehicle's end of a rosbridge link when the vehicle
is simulated (`vehicle-sim --transport rosbridge`), as SAM runs rosbridge_server.

It answers as a rosbridge server does (tests/test_ros_peers.py sends the same probes to rosbridge-server-rs
and to this one, and compares the answers): a `status` error for a message that is not JSON, an unknown
operation, a topic whose type is neither given nor known, a type the server cannot load or that differs from
the topic's, and a field the message type does not have; `call_service` answered with `result: false` (this
server offers no services); a client's publish relayed to the other clients subscribed and to the vehicle.
The vehicle's own topics and their types are the server's ROS graph (`declare`).
"""

from __future__ import annotations

import json
import threading

from ..errors import InputError


def normalised_type(msgtype: str) -> str:
    """'pkg/Name' (ROS 1's form) or 'pkg/msg/Name' -> 'pkg/msg/Name'."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else msgtype


class RosbridgeServer:
    """The rosbridge v2 protocol's server on ws://host:port; `store`: a rosbags typestore, the types it can load
    (none given: every type, no field checks)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, store=None) -> None:
        from websockets.sync.server import serve

        self.store = store
        self._graph: dict[str, str] = {}  # topic -> its type, as the ROS graph has it
        self._subs: dict[str, set] = {}  # topic -> client connections subscribed
        self._local: dict[str, list] = {}  # topic -> the vehicle's callbacks for what clients publish
        self._lock = threading.Lock()
        self.server = serve(self._handle, host, port)
        self.port = self.server.socket.getsockname()[1]
        self.thread = threading.Thread(target=self.server.serve_forever, name="rosbridge-server", daemon=True)
        self.thread.start()

    # ------------------------------------------------------------------------------------ the vehicle's side
    def declare(self, topic: str, msgtype: str) -> None:
        """A topic of the vehicle's, with its type (its node's publisher or subscription in the ROS graph)."""
        with self._lock:
            self._graph.setdefault(topic, normalised_type(msgtype))

    def on_publish(self, topic: str, callback) -> None:
        self._local.setdefault(topic, []).append(callback)

    def publish(self, topic: str, msg: dict, sender=None) -> None:
        """To every client subscribed to topic (but sender, the client it came from)."""
        text = json.dumps({"op": "publish", "topic": topic, "msg": msg})
        with self._lock:
            clients = [c for c in self._subs.get(topic, ()) if c is not sender]
        for ws in clients:
            try:
                ws.send(text)
            except Exception:  # a client gone: the next loop of its handler cleans up
                pass

    def close(self) -> None:
        self.server.shutdown()
        self.thread.join(10.0)

    # ------------------------------------------------------------------------------------ the protocol
    def _type_error(self, topic: str, requested: str | None) -> str | None:
        """Why topic cannot be used with the requested type (None: it can; the graph learns the type)."""
        with self._lock:
            known = self._graph.get(topic)
            if requested is None:
                return None if known else f"{topic}: type is required when the topic is absent from the ROS graph"
            wanted = normalised_type(str(requested))
            if self.store is not None and wanted not in self.store.types:
                return f"{requested}: no such message type on this server"
            if known is not None and known != wanted:
                return f"{topic} has another type: requested {wanted}, the ROS graph's is {known}"
            self._graph[topic] = wanted
            return None

    def _field_error(self, topic: str, msg) -> str | None:
        with self._lock:
            msgtype = self._graph.get(topic)
        if msgtype is None:
            return f"{topic}: type is required when the topic is absent from the ROS graph"
        if not isinstance(msg, dict):
            return f"{topic}: the message is not a JSON object"
        if self.store is not None and msgtype in self.store.fielddefs:
            fields = {name for name, _ in self.store.fielddefs[msgtype][1]}
            unknown = sorted(set(msg) - fields)
            if unknown:
                return f"{msgtype} has no field {unknown[0]}"
        return None

    def _handle(self, ws) -> None:
        def status(text: str, request_id) -> None:
            answer = {"op": "status", "level": "error", "msg": text}
            ws.send(json.dumps(answer | ({"id": request_id} if request_id else {})))

        try:
            for text in ws:
                try:
                    op = json.loads(text)
                    if not isinstance(op, dict):
                        raise InputError("not a JSON object")
                except ValueError as exc:  # a client that misbehaves gets told, and the server carries on
                    status(f"not a rosbridge message: {exc}", None)
                    continue
                kind, topic, rid = op.get("op"), str(op.get("topic", "")), op.get("id")
                if kind in ("subscribe", "advertise"):
                    error = self._type_error(topic, op.get("type"))
                    if error:
                        status(error, rid)
                    elif kind == "subscribe":
                        with self._lock:
                            self._subs.setdefault(topic, set()).add(ws)
                elif kind == "unsubscribe":
                    with self._lock:
                        self._subs.get(topic, set()).discard(ws)
                elif kind == "unadvertise":
                    pass
                elif kind == "publish":
                    error = self._field_error(topic, op.get("msg", {}))
                    if error:
                        status(error, rid)
                        continue
                    for cb in list(self._local.get(topic, [])):
                        cb(op.get("msg", {}))
                    self.publish(topic, op.get("msg", {}), sender=ws)
                elif kind == "call_service":
                    answer = {"op": "service_response", "service": op.get("service"), "result": False}
                    answer["values"] = f"{op.get('service')}: this server offers no services"
                    ws.send(json.dumps(answer | ({"id": rid} if rid else {})))
                else:
                    status(f"unknown operation: {kind}", rid)
        except Exception:  # a dropped connection
            pass
        finally:
            with self._lock:
                for clients in self._subs.values():
                    clients.discard(ws)
