"""The live vehicle: `bridge` (the tracker on a vehicle's ROS topics) and `vehicle-sim` (a simulated vehicle)."""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path

import typer

from ..errors import InputError
from .common import (
    BASE_MAP,
    CONFIG,
    DATA_DIR,
    PLAN,
    SET,
    app,
    command,
    mission_config,
    numbers,
    require_extra,
    say,
)

PEER_WAIT_S = 60.0  # how long vehicle-sim on rclpy waits for the bridge to appear on the ROS 2 domain
TRANSPORT = typer.Option(
    ...,
    "--transport",
    help="zenoh (ROS 2, rmw_zenoh layout), rosbridge (ROS 1 or 2) or rclpy (a ROS 2 node over DDS: run in the "
    "vehicle's ROS 2 environment)",
)
ENDPOINT = typer.Option(
    None,
    "--endpoint",
    help="zenoh: tcp/HOST:PORT of the vehicle's Zenoh router; rosbridge: HOST:PORT of rosbridge; rclpy: none "
    "(ROS_DOMAIN_ID picks the domain)",
)
PROFILE = typer.Option(
    None,
    "--profile",
    help="the vehicle's interface: smarc-2022 (the paper's trial, ROS 1), smarc-ros1, smarc2 (ROS 2) or a profile "
    "file (.toml); default: the config's link.profile",
)
NAMESPACE = typer.Option(None, "--namespace", help="the vehicle's ROS namespace (default: the profile's, /sam)")


def _profile(cfg, name: str | None):
    """The vehicle profile: --profile, else the config's link.profile."""
    from ..ros.profiles import load_profile

    return load_profile(name or cfg.link.profile)


def _check_transport(transport: str, endpoint: str | None, command_name: str) -> None:
    """The transport known, its endpoint given where it needs one, and its extra installed."""
    from ..ros.connect import check_endpoint

    check_endpoint(transport, endpoint)
    if transport != "rclpy":
        require_extra("ros", command_name)


@command(
    app,
    "bridge",
    example="bloomtrack bridge configs/paper_mission.toml --profile smarc2 --transport zenoh "
    "--endpoint tcp/VEHICLE:7447",
)
def bridge_cmd(
    config: Path | None = CONFIG,
    transport: str = TRANSPORT,
    endpoint: str = ENDPOINT,
    plan: Path | None = PLAN,
    overrides: list[str] = SET,
    data_dir: Path | None = DATA_DIR,
    out: Path = typer.Option(Path("out/bridge"), "-o", "--out", help="where the mission's log goes"),
    profile: str | None = PROFILE,
    namespace: str | None = NAMESPACE,
    clock_rate: float = typer.Option(
        1.0, "--clock-rate", help="vehicle seconds per wall second (a simulator's speed-up)"
    ),
    max_wall: float = typer.Option(1e9, "--max-wall", help="s of wall time before the bridge gives up"),
    console_port: int | None = typer.Option(
        None, "--console", min=0, max=65535, help="serve the operator console on 127.0.0.1:PORT, showing this mission"
    ),
    token: str | None = typer.Option(None, "--token", help="the console's access token (default: a random one)"),
    base_map: Path | None = BASE_MAP,
    console_linger: float = typer.Option(
        math.inf, "--console-linger", min=0.0, help="s the console stays up after the mission (default: until Ctrl-C)"
    ),
) -> None:
    """Run the tracker core on a live vehicle: its ROS topics in, waypoints out, the log written as it goes."""
    _check_transport(transport, endpoint, "bridge")
    if console_port is not None:
        require_extra("console", "bridge --console")
    from ..outputs import check_output_dir
    from ..ros.bridge import run_bridge

    access = None
    if console_port is not None:
        from ..console.app import access_token

        access = access_token(token)
    check_output_dir(out)
    cfg = mission_config(config, out, overrides, plan)
    vehicle = _profile(cfg, profile)
    con = None
    if console_port is not None:
        from ..console.app import build_console

        say("console: loading the world, its layers and the kernel ...")
        con = build_console(
            cfg, out / "console", data_dir=data_dir, token=access, log_dirs=[out], base_map=base_map
        )  # fmt: skip
    from ..ros.connect import open_transport

    link = open_transport(transport, endpoint, vehicle, namespace=namespace, distro=cfg.link.distro)
    say(
        f"bridge: {transport} at {endpoint or 'the ROS 2 domain'}, vehicle profile {vehicle.name} "
        f"({vehicle.description or 'a file'}), namespace {link.namespace}; waiting for the vehicle's topics"
    )

    def fly(hooks=None):
        return run_bridge(
            cfg,
            link,
            out,
            data_dir=data_dir,
            kernel=con.kernel if con is not None else None,
            clock_rate=clock_rate,
            max_wall_s=max_wall,
            hooks=hooks,
            on_ready=lambda _: say("bridge: the tracker core is listening"),
        )

    try:
        if con is None:
            result, bl = fly()
        else:
            result, bl = _bridge_with_console(con, fly, out / "log", console_port, console_linger)
    finally:
        link.close()
    lat = sorted(bl.stats.latency_s)
    if lat:
        say(
            f"sample in -> waypoint out: p50 {1e3 * lat[len(lat) // 2]:.2f} ms, "
            f"p99 {1e3 * lat[min(len(lat) - 1, int(0.99 * len(lat)))]:.2f} ms over {len(lat)} steps"
        )
    say(f"mission ended after {result.steps} steps: {result.end_reason}; the log is in {out / 'log'}")


def _bridge_with_console(con, fly, logdir: Path, port: int, linger_s: float):
    """The bridged mission as the console's live session, served on 127.0.0.1:port while it flies and
    linger_s after; returns what the bridge returned."""
    from ..console.app import ServerThread, create_app

    with ServerThread(create_app(con), port=port) as srv:
        say(f"console on {srv.url}/?token={con.token} (the token gives control; without it a page may only watch)")
        session = con.attach_live("bridge", fly, logdir)
        try:
            while session.alive:
                session.join(0.5)
            if session.result is None:
                raise RuntimeError(f"the bridged mission failed: {session.end_reason}")
            if linger_s > 0:
                say(
                    "mission over; the console stays up for review" + ("; Ctrl-C stops" if math.isinf(linger_s) else "")
                )
                time.sleep(min(linger_s, 1e9))
        finally:
            con.stop_all()
    return session.result


@command(
    app,
    "vehicle-sim",
    example="bloomtrack vehicle-sim configs/paper_mission.toml --profile smarc2 --transport zenoh "
    "--endpoint tcp/127.0.0.1:7447 --speedup 10",
)
def vehicle_sim_cmd(
    config: Path | None = CONFIG,
    transport: str = TRANSPORT,
    endpoint: str = ENDPOINT,
    plan: Path | None = PLAN,
    overrides: list[str] = SET,
    data_dir: Path | None = DATA_DIR,
    out: Path = typer.Option(Path("out/vehicle"), "-o", "--out", help="where the vehicle's track goes"),
    speedup: float = typer.Option(10.0, "--speedup", min=0.01, help="mission seconds per wall second"),
    profile: str | None = PROFILE,
    namespace: str | None = NAMESPACE,
    silence: list[str] = typer.Option(
        [], "--silence", metavar="T0,T1", help="the link is down from T0 to T1 (s of mission time), repeatable"
    ),
    deaf: list[str] = typer.Option(
        [], "--deaf", metavar="T0,T1", help="the vehicle takes (and acknowledges) no waypoint from T0 to T1, repeatable"
    ),
) -> None:
    """A simulated vehicle on the middleware (the bridge's partner): its topics from the world, it follows waypoints."""
    _check_transport(transport, endpoint, "vehicle-sim")
    from ..mission.pipeline import load_world
    from ..outputs import check_output_dir
    from ..ros.vehicle_sim import VehicleSim, write_track

    silences, deafness = _intervals("--silence", silence), _intervals("--deaf", deaf)
    check_output_dir(out)
    cfg = mission_config(config, out, overrides, plan)
    vehicle = _profile(cfg, profile)
    if namespace is not None:
        vehicle = replace(vehicle, namespace=namespace)
    world = load_world(cfg, data_dir)
    from ..ros.connect import open_transport

    link = open_transport(transport, endpoint, vehicle, distro=cfg.link.distro, vehicle_side=True)
    say(f"vehicle-sim: {transport} on {endpoint or 'the ROS 2 domain'}, x{speedup:g} real time")
    try:
        sim = VehicleSim(cfg, world, link, speedup=speedup, silences=silences, deaf=deafness)
        if transport == "rclpy":  # DDS discovery: the bridge found before the first sample, not after it
            from ..ros.profiles import KINDS_IN

            say(f"vehicle-sim: waiting up to {PEER_WAIT_S:g} s for the bridge on the ROS 2 domain")
            sent = [k for k in KINDS_IN if k in vehicle.topics]
            if not link.wait_for_peer(sent, ["wp", "wp_enable"], PEER_WAIT_S):
                raise InputError(f"no bridge on the ROS 2 domain within {PEER_WAIT_S:g} s (ROS_DOMAIN_ID?)")
        run = sim.run()
    finally:
        link.close()
    path = write_track(run, out / "vehicle_track.csv")
    say(f"vehicle-sim: {len(run.track)} steps, {run.end_reason}; {run.waited_steps} unanswered; wrote {path}")


def _intervals(option: str, texts: list[str]) -> list[tuple[float, float]]:
    """Repeated T0,T1 options as (t0, t1) pairs of mission time."""
    out = []
    for text in texts:
        t0, t1 = numbers(option, text, "T0,T1 in s of mission time", count=2)
        if not t0 < t1:
            raise InputError(f"{option} {text!r}: expected T0 < T1")
        out.append((t0, t1))
    return out


@command(
    app,
    "ros2-interfaces",
    example="bloomtrack ros2-interfaces --profile smarc2 --prefix ~/smarc_types",
)
def ros2_interfaces_cmd(
    profile: str = typer.Option("smarc2", "--profile", help="the vehicle profile whose message types to build"),
    prefix: Path = typer.Option(Path("install/bloomtrack_interfaces"), "--prefix", help="where they are installed"),
    rebuild: bool = typer.Option(False, "--rebuild", help="build every package, even those already installed"),
) -> None:
    """Build a profile's SMaRC message types for ROS 2 (cmake, in the ROS 2 environment), for --transport rclpy."""
    from ..ros.interfaces import InterfaceBuildError, build_interfaces
    from ..ros.profiles import load_profile

    try:
        built = build_interfaces(load_profile(profile), prefix, rebuild=rebuild, say=say)
    except InterfaceBuildError as exc:
        raise InputError(str(exc)) from None
    what = ", ".join(built.packages) or "nothing (every package is in this environment already)"
    say(f"ros2-interfaces: built {what} in {built.prefix}; before a ROS 2 process uses them: source {prefix}/setup.sh")
