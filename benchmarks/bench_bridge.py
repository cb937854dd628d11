"""Benchmark of the live bridges (prints its figures; not a test).

The paper's mission (17 April 2021, shortened to --mission-s of mission time) flown by the bridge and
the vehicle simulator on loopback, once per transport (Zenoh, rosbridge, rclpy), at x--speedup real time; and,
side by side, the same mission in the pure simulation (no middleware).  Per transport: steps, steps
whose waypoint came too late for the vehicle, the largest distance between the bridge's track and the
simulation's, the latency from a sample's arrival at the bridge to its waypoint leaving (p50, p99), and
that latency over the tracker core's own step time (the log's compute_s), i.e. what the middleware
and the conversions add.

rclpy runs `bloomtrack bridge` and `bloomtrack vehicle-sim` as two processes of the ROS 2 environment over
Fast DDS (on 127.0.0.1); rosbridge-rs puts rosbridge-server-rs (a rosbridge server in Rust) in front of that
vehicle and flies the bridge here, through it.  BLOOMTRACK_ROS2_PYTHON names the ROS 2 environment's Python
(bloomtrack and rosbridge-server-rs installed there) and BLOOMTRACK_ROS2_INTERFACES the prefix
`bloomtrack ros2-interfaces --profile smarc2` built; both fly profile smarc2, the others smarc-2022 in this
process.

Run:  python benchmarks/bench_bridge.py [--mission-s 900] [--speedup 10] [--data-dir DIR]
          [--transports zenoh,rosbridge,rclpy,rosbridge-rs]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from bloomtrack.mission.config import load_config
from bloomtrack.mission.pipeline import run_pipeline
from bloomtrack.missionlog import read_log
from bloomtrack.ros.vehicle_sim import rehearse
from common import DEFAULT_DATA, OLCI_KERNEL, ROOT

# what `bloomtrack train` finds on the three OLCI days before the mission day (README)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission-s", type=float, default=900.0)
    ap.add_argument("--speedup", type=float, default=10.0)
    ap.add_argument("--data-dir", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--transports", default="zenoh,rosbridge")
    args = ap.parse_args()
    cfg = load_config(ROOT / "configs" / "paper_mission.toml", [f"limits.max_time_s={args.mission_s}"])
    with tempfile.TemporaryDirectory(prefix="bloomtrack-bench-bridge-") as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        pure = run_pipeline(cfg, tmp / "pure", data_dir=args.data_dir, kernel=OLCI_KERNEL, report=False)
        sim = read_log(pure.mission.logdir)
        print(f"pure simulation: {sim.sizes['obs']} steps in {time.perf_counter() - t0:.1f} s (no middleware)")
        rows = []
        for kind in args.transports.split(","):
            t0 = time.perf_counter()
            if kind == "rclpy":
                end, steps, track, p50, p99 = fly_rclpy(args, tmp / kind)
            elif kind == "rosbridge-rs":
                end, steps, track, p50, p99 = fly_rosbridge_rs(args, tmp / kind)
            else:
                live, link, vehicle = rehearse(
                    cfg, kind, tmp / kind, data_dir=args.data_dir, kernel=OLCI_KERNEL, speedup=args.speedup
                )
                end, steps, track = live.end_reason, live.steps, vehicle.track
                p50, p99 = np.percentile(1e3 * np.asarray(link.stats.latency_s), [50, 99])
            wall = time.perf_counter() - t0
            n = min(len(track), sim.sizes["obs"])
            diff = np.hypot(track["x"].values[:n] - sim["x"].values[:n], track["y"].values[:n] - sim["y"].values[:n])
            compute = 1e3 * np.nanmedian(read_log(tmp / kind / "log")["compute_s"].values)
            late = int((track["unanswered"] > 0).sum())
            rows.append((kind, steps, late, diff.max(), p50, p99, compute, wall))
            print(f"{kind}: {end} ({wall:.0f} s)", flush=True)
    print()
    print(
        f"{'transport':<12} {'steps':>6} {'late':>5} {'max track diff m':>17} {'p50 ms':>7} {'p99 ms':>7} "
        f"{'core step ms':>13} {'p50 / core':>11}"
    )
    for kind, steps, late, diff, p50, p99, compute, _ in rows:
        print(
            f"{kind:<12} {steps:>6} {late:>5} {diff:>17.3f} {p50:>7.2f} {p99:>7.2f} {compute:>13.3f} "
            f"{p50 / compute:>10.1f}x"
        )


def ros2_environment():
    """(the ROS 2 venv's Python, the built types' prefix, the environment on this machine's DDS only, the argv
    prefix that runs that venv's bloomtrack with the types sourced)."""
    python, prefix = os.environ.get("BLOOMTRACK_ROS2_PYTHON"), os.environ.get("BLOOMTRACK_ROS2_INTERFACES")
    if not python or not prefix:
        raise SystemExit("set BLOOMTRACK_ROS2_PYTHON and BLOOMTRACK_ROS2_INTERFACES (see this file's docstring)")
    env = os.environ | {
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "FASTRTPS_DEFAULT_PROFILES_FILE": str(ROOT / "tests" / "ros2" / "fastdds_loopback.xml"),
    }
    bloomtrack = str(Path(python).absolute().parent / "bloomtrack")
    sourced = ["bash", "-c", f'source "{prefix}/setup.sh" && exec "$0" "$@"', bloomtrack]
    return Path(python), Path(prefix), env, sourced


def vehicle_argv(args, out: Path) -> list[str]:
    """`bloomtrack vehicle-sim --transport rclpy` on the paper mission (profile smarc2), writing to out."""
    argv = ["vehicle-sim", str(ROOT / "configs" / "paper_mission.toml"), "--transport", "rclpy"]
    argv += ["--data-dir", str(args.data_dir), "--speedup", str(args.speedup), "-o", str(out)]
    return argv + ["--set", f"limits.max_time_s={args.mission_s}", "--set", "link.profile=smarc2"]


def fly_rosbridge_rs(args, out: Path):
    """The bridge here, through rosbridge-server-rs, to vehicle-sim as an rclpy node (SAM's layout): (end reason,
    steps, the vehicle's track, p50 ms, p99 ms)."""
    sys.path.insert(0, str(ROOT / "tests"))
    from bloomtrack.ros.transport import RosbridgeTransport
    from ros2.rosbridge_server_rs import bridge_with_a_vehicle, serving

    python, prefix, env, sourced = ros2_environment()
    cfg = load_config(
        ROOT / "configs" / "paper_mission.toml", [f"limits.max_time_s={args.mission_s}", "link.profile=smarc2"]
    )
    out.mkdir(parents=True)
    with serving(python, prefix, env, out) as (port, _):
        live, bridged, code, output = bridge_with_a_vehicle(
            cfg, RosbridgeTransport("127.0.0.1", port, profile="smarc2"), out,
            [*sourced, *vehicle_argv(args, out / "vehicle")], env,
            data_dir=args.data_dir, kernel=OLCI_KERNEL, clock_rate=args.speedup,
            max_wall_s=args.mission_s / args.speedup + 120,
        )  # fmt: skip
    if code != 0:
        raise RuntimeError(f"vehicle-sim exited {code}: {output[-2000:]}")
    track = pd.read_csv(out / "vehicle" / "vehicle_track.csv")
    p50, p99 = np.percentile(1e3 * np.asarray(bridged.stats.latency_s), [50, 99])
    return live.end_reason, live.steps, track, p50, p99


def fly_rclpy(args, out: Path):
    """The bridge and the vehicle simulator as two ROS 2 processes (rclpy, Fast DDS on loopback): (end reason,
    steps, the vehicle's track, p50 ms, p99 ms) as the bridge printed them."""
    _, _, env, sourced = ros2_environment()
    wall_s = args.mission_s / args.speedup + 120
    argv = ["bridge", str(ROOT / "configs" / "paper_mission.toml"), "--transport", "rclpy", "-o", str(out)]
    argv += ["--data-dir", str(args.data_dir), "--clock-rate", str(args.speedup), "--max-wall", str(wall_s)]
    argv += ["--set", f"limits.max_time_s={args.mission_s}", "--set", "link.profile=smarc2"]
    bridge = subprocess.Popen(
        [*sourced, *argv],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        for line in bridge.stdout:  # until the core listens (the bridge ends the loop if it fails)
            if "listening" in line:
                break
        subprocess.run([*sourced, *vehicle_argv(args, out / "vehicle")], env=env, check=True, capture_output=True,
                       timeout=wall_s)  # fmt: skip
        text, _ = bridge.communicate(timeout=120)
    finally:
        if bridge.poll() is None:
            bridge.kill()
    m = re.search(r"p50 ([\d.]+) ms, p99 ([\d.]+) ms over (\d+) steps", text)
    end = re.search(r"mission ended after (\d+) steps: (.*); the log", text)
    if m is None or end is None:
        raise SystemExit(f"rclpy: the bridge printed no figures:\n{text}")
    track = pd.read_csv(out / "vehicle" / "vehicle_track.csv")
    return end.group(2), int(end.group(1)), track, float(m.group(1)), float(m.group(2))


if __name__ == "__main__":
    main()
