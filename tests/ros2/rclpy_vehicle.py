"""A vehicle as an rclpy node, for tests/test_ros_peers.py: run in the ROS 2 Jazzy wheels' venv (bloomtrack
installed there), with the profile's SMaRC types built by `bloomtrack ros2-interfaces` on PYTHONPATH.

Its topics are plain rclpy publishers and subscriptions of the generated message classes, over Fast DDS; its
motion and sensor are bloomtrack's simulated vehicle (VehicleSim).  Besides, it reads every waypoint off the
wire as the message object rclpy gives (no conversion of bloomtrack's), and writes what it saw as JSON.

    python rclpy_vehicle.py CONFIG DATA_DIR OUT_DIR SPEEDUP [key=value ...]
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor

from bloomtrack.mission.config import load_config
from bloomtrack.mission.pipeline import load_world
from bloomtrack.ros.profiles import KINDS_IN, load_profile
from bloomtrack.ros.rclpy_link import from_message, message_class, to_message
from bloomtrack.ros.vehicle_sim import VehicleSim, write_track


class RclpyVehicle:
    """The Transport interface VehicleSim drives, on one rclpy node."""

    def __init__(self, profile) -> None:
        self.profile, self.ros1 = profile, False
        rclpy.init()
        self.node = rclpy.create_node("sam_vehicle", namespace=profile.namespace)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.pubs: dict = {}
        self.subs: list = []
        self.waypoints: list[dict] = []  # as read off the wire
        wp_class = message_class(profile.msgtype("wp"))
        self.subs.append(self.node.create_subscription(wp_class, profile.topic("wp"), self._raw_wp, 10))
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _raw_wp(self, msg) -> None:
        q = msg.pose.pose.orientation
        self.waypoints.append(
            {
                "frame_id": msg.pose.header.frame_id,
                "lat": msg.lat,
                "lon": msg.lon,
                "quaternion_norm": math.sqrt(q.x**2 + q.y**2 + q.z**2 + q.w**2),
                "travel_speed": msg.travel_speed,
                "stamp_s": msg.pose.header.stamp.sec + 1e-9 * msg.pose.header.stamp.nanosec,
            }
        )

    def subscribe(self, kind: str, callback) -> None:
        cls = message_class(self.profile.msgtype(kind))
        self.subs.append(
            self.node.create_subscription(cls, self.profile.topic(kind), lambda m: callback(from_message(m)), 10)
        )

    def advertise(self, kind: str) -> None:
        if kind not in self.pubs:
            cls = message_class(self.profile.msgtype(kind))
            self.pubs[kind] = (cls, self.node.create_publisher(cls, self.profile.topic(kind), 10))

    def publish(self, kind: str, message: dict) -> None:
        self.advertise(kind)
        cls, pub = self.pubs[kind]
        pub.publish(to_message(cls, message))

    def matched(self, kind: str) -> int:
        self.advertise(kind)
        return self.pubs[kind][1].get_subscription_count()

    def check(self) -> None:
        pass

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=2.0)
        self.thread.join(5.0)
        self.node.destroy_node()
        rclpy.try_shutdown()


def main() -> None:
    config, data_dir, out, speedup, *overrides = sys.argv[1:]
    cfg = load_config(Path(config), overrides)
    out = Path(out)
    vehicle = RclpyVehicle(load_profile(cfg.link.profile))
    try:
        sim = VehicleSim(cfg, load_world(cfg, Path(data_dir)), vehicle, speedup=float(speedup))  # its topics
        deadline = time.monotonic() + 30.0  # the bridge matched by DDS discovery, both ways, bounded
        ours = [k for k in KINDS_IN if k in vehicle.profile.topics]
        while time.monotonic() < deadline and not (
            all(vehicle.matched(k) for k in ours) and all(s.get_publisher_count() for s in vehicle.subs)
        ):
            time.sleep(0.05)
        found_s = 30.0 - (deadline - time.monotonic())
        time.sleep(1.0)  # the other side's readers match this side's writers too (what this side cannot see)
        run = sim.run()
    finally:
        vehicle.close()
    write_track(run, out / "vehicle_track.csv")
    summary = {
        "end_reason": run.end_reason,
        "rejected": run.rejected,
        "steps": len(run.track),
        "waited": run.waited_steps,
    }
    summary |= {"discovery_s": found_s, "waypoints": vehicle.waypoints}
    (out / "vehicle.json").write_text(json.dumps(summary))


if __name__ == "__main__":
    main()
