"""Shared test fixtures: the paper's real CMEMS data (shipped: bloomtrack.examples) and the synthetic scenario."""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

from bloomtrack.examples import EXAMPLE_DATA, KERNELS
from bloomtrack.gp.training import KernelFit

ROOT = Path(__file__).resolve().parents[1]
# The property tests draw the same examples on every machine and every run (no example database):
# CI sees what a developer saw, and the fuzz tests' share of runs and refusals is a fixed figure.
settings.register_profile("bloomtrack", derandomize=True, database=None)
settings.load_profile("bloomtrack")
# What `bloomtrack train` finds on the days before 17 April 2021 (bloomtrack.examples, shared with the
# benchmarks): the three low-res model days, and the three 300 m OLCI days (the mission's scale).
LOW_RES_KERNEL = KernelFit.load(KERNELS / "pori_2021-04-17_model.json")
OLCI_KERNEL_FILE = KERNELS / "pori_2021-04-17_olci300m.json"
OLCI_KERNEL = KernelFit.load(OLCI_KERNEL_FILE)
# A kernel of the synthetic scenario's model days (variance and length scales of its 1.5-1.9 km grid).
SYNTHETIC_KERNEL = KernelFit(
    variance=186.7,
    lengthscales_m=(16_633.0, 10_697.0),
    lengthscales_deg=None,
    nll=0.0,
    noise_std=1e-3,
    n_points_per_day=[],
)


def free_port() -> int:
    """A TCP port of 127.0.0.1 free at this moment (for a server a test starts)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def assert_flies_the_simulations_track(track, pure: tuple) -> str:
    """The vehicle flew the pure simulation's track (at least 300 steps): within 0.15 m up to the first step whose
    waypoint came later than the step's wall time (the track's `unanswered`), and within 1.5 steps' run after it.
    A late waypoint is a loaded machine's timing, not the link's content: the vehicle, as a real one does, flies on
    with the waypoint it has, one step's run (speed x dt) at most on the old course.  Most steps come in time (how
    many is a wall-clock figure of a shared machine: benchmarks/bench_bridge.py measures it).  `pure` is (config,
    the pure simulation's log); returns the figures, for a failure's message."""
    cfg, log = pure
    n = min(len(track), log.sizes["obs"])
    d = np.hypot(track["x"].values[:n] - log["x"].values[:n], track["y"].values[:n] - log["y"].values[:n])
    late = np.flatnonzero(track["unanswered"].values[:n])
    in_time = n if late.size == 0 else late[0] + 1  # the position after a late step is the first that can differ
    said = f"{n} steps, {late.size} late (first {late[:1]}), up to {d.max():.3f} m apart"
    assert n >= 300 and late.size <= 0.5 * n, said
    assert d[:in_time].max() < 0.15, said
    assert d.max() < 0.15 + 1.5 * cfg.vehicle.speed_m_s * cfg.dt_s, said
    return said


def assert_the_vehicles_health_came(stats, steps: int) -> None:
    """The vehicle's depth and battery (its profile's health topics, a message each a step: smarc2's
    std_msgs/Float32, SAM's ROS 1 Float64 and sensor_msgs/BatteryState) reached the bridge (all but the last one
    or two, which can come after it stopped listening): the surface vehicle's 0 m, and its battery after 300 s at
    25 W of 500 Wh (99.6 %)."""
    assert min(stats.received["depth"], stats.received["battery"]) >= steps - 2, stats.received
    assert stats.depth_m == 0.0 and 99.5 < stats.battery_percent < 99.7, (stats.depth_m, stats.battery_percent)


def central_difference_gradient(value, pts: np.ndarray, h_m: float) -> np.ndarray:
    """(n, 2) east/north central differences of value(points) at pts, step h_m: the check on exact gradients."""
    dx, dy = np.array([h_m, 0.0]), np.array([0.0, h_m])
    return np.stack(
        [(value(pts + dx) - value(pts - dx)) / (2 * h_m), (value(pts + dy) - value(pts - dy)) / (2 * h_m)], axis=-1
    )


REAL_DATA_DIR = EXAMPLE_DATA  # the paper's two CMEMS files, as bloomtrack ships them
MODEL_FILE = REAL_DATA_DIR / "finland_forecast_14_04_17_04.nc"
OLCI_FILE = REAL_DATA_DIR / "finland_ocean_color_14_04_17_04.nc"


def return_courses_checked(ds, delta_ref: float, band: float, ahead_m: float, drift_m_s=(0.0, 0.0)) -> int:
    """From a log alone: every tracking step off control.return_band steers to the point ahead_m along the
    law's follow direction from the last step within the band, carried by the field's drift (u, v) since; a
    closed contour left (the `leave` branch) forgets the point (the loop's).  Returns the number of such steps
    checked."""
    from bloomtrack.logschema import BRANCH, PHASE

    off = np.abs(ds["chl_filtered"].values - delta_ref) > band
    tracking = ds["phase"].values == PHASE.track
    leaving = ds["branch"].values == BRANCH.leave
    t, x, y, course = (ds[c].values for c in ("time", "nav_x", "nav_y", "course"))
    fx, fy = ds["follow_x"].values, ds["follow_y"].values
    u, v = drift_m_s
    point, checked = None, 0  # in the field's own frame: the position minus the drift since the start
    for k in range(len(x)):
        n = np.hypot(fx[k], fy[k])
        if leaving[k]:
            point = None
        elif tracking[k] and not off[k] and n > 0:
            point = (x[k] + ahead_m * fx[k] / n - u * t[k], y[k] + ahead_m * fy[k] / n - v * t[k])
        elif tracking[k] and off[k] and point is not None and np.isfinite(course[k]):
            want = np.arctan2(point[1] + v * t[k] - y[k], point[0] + u * t[k] - x[k])
            assert abs(np.angle(np.exp(1j * (course[k] - want)))) < 1e-9, k
            checked += 1
    return checked


@pytest.fixture(scope="session")
def real_files():
    """The paper's two CMEMS files, shipped with bloomtrack (bloomtrack.examples): always there."""
    assert MODEL_FILE.exists() and OLCI_FILE.exists(), f"the shipped example data is missing from {REAL_DATA_DIR}"
    return MODEL_FILE, OLCI_FILE


@pytest.fixture(scope="session")
def synthetic_scenario(tmp_path_factory):
    from bloomtrack.data.synthetic import generate

    return generate(tmp_path_factory.mktemp("synthetic"), seed=7)


# ------------------------------------------------------------------ the console in a real browser
CHROMIUM = os.environ.get("BLOOMTRACK_CHROMIUM", "/usr/bin/chromium")


def wait_for(predicate, timeout_s: float = 30.0, what: str = "condition"):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")


@pytest.fixture(scope="module")
def browser():
    if not Path(CHROMIUM).exists():
        pytest.fail(f"no Chromium at {CHROMIUM}: `apt-get install -y chromium` (.ci/run does)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(
            executable_path=CHROMIUM,
            args=["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--no-first-run"],
        )
        yield b
        b.close()


def open_page(browser, url: str):
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    errors: list[str] = []  # script errors, and HTTP errors as "status path" (Chromium logs them without the URL)
    page.on(
        "console",
        lambda m: (
            errors.append(m.text) if m.type == "error" and not m.text.startswith("Failed to load resource") else None
        ),
    )
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("response", lambda r: errors.append(f"{r.status} {r.url.split('/', 3)[3]}") if r.status >= 400 else None)
    page.goto(url, timeout=20_000)
    page.wait_for_function("window.bloomtrack && window.bloomtrack.ready === true", timeout=20_000)
    return page, errors


def records(page) -> int:
    return page.evaluate("bloomtrack.records.length")
