"""Does the seek find the front?  Starts 2-10 km off the 17 April 2021 front, all 8 compass bearings (prints a table).

Six water points around the front (west and north of it on the low side, inside the bloom on the high
side), each started on the 8 compass bearings: the GP mission with the library's defaults (the seek heads
for the nearest front of the previous days' images, with a zig-zag near it while the gradient estimate
is blind across the track, and from that point, or from wherever it is when no measurement has come near
delta_ref 30 minutes after the start, follows the gradient of their smoothed log mean), no
latitude bound, 3 hours.  The front counts as reached when the vehicle
is on it: the true chlorophyll at the vehicle crosses delta_ref, or the vehicle comes within
REACHED_M of the true front (engaging the tracking law is not enough: inside the bloom it engages at
once, kilometres from the front).  `--seek prior_gradient` follows the gradient of the previous days'
smoothed log mean instead (up it below delta_ref, down it above; tracking engages only near delta_ref);
`--seek bearing` runs the straight seek on the start bearing, for comparison.

Run:  python benchmarks/front_finding.py [--data-dir DIR] [--seek bearing]
      [--set plan.seek_prior_gradient_after_s=2700]
"""

from __future__ import annotations

import argparse
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from common import DEFAULT_DATA, ROOT

POINTS = [(20.80, 61.45), (20.86, 61.95), (21.10, 62.05), (20.90, 61.75), (21.30, 61.75), (21.22, 61.55)]
BEARINGS = (0, 45, 90, 135, 180, 225, 270, 315)
REACHED_M = 50.0  # within this of the true front counts as on it
_cache: dict = {}


def run(args) -> tuple:
    lon, lat, bearing, seek, data_dir, kernel_path, overrides = args
    from bloomtrack.gp.training import KernelFit
    from bloomtrack.mission import build_estimator, load_config, load_world, simulate
    from bloomtrack.mission.pipeline import prior_knowledge
    from bloomtrack.missionlog import read_log

    cfg = load_config(
        ROOT / "configs" / "paper_mission.toml",
        [
            "limits.max_lat=none",
            "limits.max_time_s=10800",
            f"start.lon={lon}",
            f"start.lat={lat}",
            f"start.bearing_deg={bearing}",
            f"plan.seek={seek}",
            *overrides,
        ],
    )
    if "world" not in _cache:
        _cache["world"] = load_world(cfg, Path(data_dir))
    if seek not in _cache:  # the prior does not depend on the start
        _cache[seek] = prior_knowledge(cfg, Path(data_dir), _cache["world"])
    world, prior = _cache["world"], _cache[seek]
    kernel = KernelFit.load(kernel_path)
    res = simulate(
        cfg,
        world,
        build_estimator(cfg, kernel, world),
        Path(tempfile.mkdtemp()) / "log",
        kernel=kernel,
        prior=prior,
    )
    ds = read_log(res.logdir)
    t_on = time_on_front(ds["time"].values, ds["chl_true"].values - cfg.control.delta_ref, ds["front_dist"].values)
    return lon, lat, bearing, t_on is not None, t_on, res.end_reason


def time_on_front(t: np.ndarray, err: np.ndarray, front_dist_m: np.ndarray) -> float | None:
    """The first time the vehicle is on the front: err (true chlorophyll - delta_ref) changes sign, or
    the true front is within REACHED_M; None if never."""
    finite = np.isfinite(err)
    first = np.sign(err[finite][0]) if finite.any() else 0.0
    on = (finite & (np.sign(err) != first)) | (np.nan_to_num(front_dist_m, nan=np.inf) <= REACHED_M)
    k = np.flatnonzero(on)
    return float(t[k[0]]) if k.size else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-dir", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--seek", default="prior_front", choices=("prior_front", "prior_gradient", "bearing"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="more config overrides")
    args = ap.parse_args()
    from bloomtrack.mission import load_config, load_world, prepare_kernel

    cfg = load_config(ROOT / "configs" / "paper_mission.toml")
    world = load_world(cfg, args.data_dir)
    kernel_path = Path(tempfile.mkdtemp()) / "kernel.json"
    prepare_kernel(cfg, args.data_dir, world).save(kernel_path)
    print("start (lon, lat) | distance to the front (m) | side |" + " | ".join(f"{b} deg" for b in BEARINGS))
    print("|---" * (3 + len(BEARINGS)) + "|")
    jobs = [
        (lon, lat, b, args.seek, str(args.data_dir), str(kernel_path), tuple(args.set))
        for lon, lat in POINTS
        for b in BEARINGS
    ]
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(run, jobs))
    reached = 0
    for lon, lat in POINTS:
        xy = np.array(world.frame.to_xy(lon, lat))
        d = float(world.distance_to_front(xy, cfg.control.delta_ref))
        side = "bloom" if world.value(xy) > cfg.control.delta_ref else "outside"
        cells = []
        for r in (r for r in results if r[0] == lon and r[1] == lat):
            ok = r[3] and r[4] is not None and r[4] <= 10_800
            reached += ok
            cells.append(f"{r[4] / 60:.0f} min" if ok else f"no ({r[5]})")
        print(f"| {lon:.2f} E {lat:.2f} N | {d:.0f} | {side} | " + " | ".join(cells) + " |")
    settings = " ".join(args.set) or "defaults"
    print(f"front reached within 3 h: {reached} of {len(results)} (seek: {args.seek}; {settings})")


if __name__ == "__main__":
    main()
