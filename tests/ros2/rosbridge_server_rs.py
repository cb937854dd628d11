"""rosbridge-server-rs (a rosbridge server in Rust, from the package index) on 127.0.0.1, in the ROS 2 Jazzy
wheels' venv, for tests/test_ros_peers.py and benchmarks/bench_bridge.py.

The wheel installs the server's binary without its exec bit, so a copy of it runs; the ROS 2 wheels have no
librmw_implementation, so a link to their Fast DDS RMW stands in for it; the server's embedded Python needs
libpython preloaded; its own rosapi services are off (their types do not come as
wheels); it serves the types built by `bloomtrack ros2-interfaces` under `prefix`.
"""

from __future__ import annotations

import contextlib
import shutil
import subprocess
import time
from pathlib import Path

from conftest import free_port


@contextlib.contextmanager
def serving(ros2_python: Path, prefix: Path, env: dict, workdir: Path, start_timeout_s: float = 30.0):
    """The server running on a free port of 127.0.0.1 (env: the DDS domain's variables); yields (port, log)."""
    venv = Path(ros2_python).absolute().parents[1]
    shipped = list(venv.glob("lib/python3*/site-packages/rosbridge_server_rs/rosbridge_server_rs_jazzy"))
    if not shipped:
        raise FileNotFoundError(f"rosbridge-server-rs is not installed in {venv} (.ci/run installs it)")
    shim = workdir / "rmw"
    shim.mkdir(parents=True, exist_ok=True)
    server_bin = shim / "rosbridge_server_rs_jazzy"  # a copy: the wheel installs the binary without its exec bit
    shutil.copyfile(shipped[0], server_bin)
    server_bin.chmod(0o755)
    link = shim / "librmw_implementation.so"
    if not link.exists():
        link.symlink_to(venv / "lib" / "librmw_fastrtps_cpp.so")
    ros_libs = [str(d) for d in sorted(venv.glob("lib/python3*/site-packages/ros_*.libs"))]
    where = "import sysconfig as s; print(s.get_config_var('LIBDIR') + '/' + s.get_config_var('LDLIBRARY'))"
    libpython = subprocess.run([str(ros2_python), "-c", where], capture_output=True, text=True, check=True)
    port = free_port()
    env = env | {"ROS_DISTRO": "jazzy", "LD_PRELOAD": libpython.stdout.strip()}
    env["LD_LIBRARY_PATH"] = ":".join([str(prefix / "lib"), str(shim), str(venv / "lib"), *ros_libs])
    env["AMENT_PREFIX_PATH"] = f"{prefix}:{venv}"
    log = workdir / "rosbridge_server_rs.log"
    argv = [server_bin, "--bind", f"127.0.0.1:{port}", "--no-rosapi", "--log-ansi", "false"]
    with open(log, "w") as sink:
        server = subprocess.Popen([str(a) for a in argv], env=env, stdout=sink, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + start_timeout_s
        while "listening" not in log.read_text() and server.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        if "listening" not in log.read_text():
            raise RuntimeError(f"rosbridge-server-rs did not start:\n{log.read_text()}")
        yield port, log
    finally:
        server.terminate()
        try:
            server.wait(10)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()


def bridge_with_a_vehicle(
    cfg, link, out: Path, vehicle_argv: list, env: dict, vehicle_timeout_s: float = 120, **bridge_kw
):
    """`run_bridge(cfg, link, out, **bridge_kw)`, the vehicle's process (vehicle_argv, env) started once the bridge
    listens, waited for and killed if it outlives the bridge: (live, bridged, the vehicle's exit code, its output)."""
    from bloomtrack.ros.bridge import run_bridge

    started: list[subprocess.Popen] = []

    def start_vehicle(_) -> None:
        started.append(subprocess.Popen(vehicle_argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT))

    try:
        live, bridged = run_bridge(cfg, link, out, on_ready=start_vehicle, **bridge_kw)
        output, _ = started[0].communicate(timeout=vehicle_timeout_s)
    finally:
        link.close()
        for proc in started:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    return live, bridged, started[0].returncode, output.decode(errors="replace")
