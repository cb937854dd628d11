"""Replay of recorded missions: this project's logs, the SMaRC ROS-topic CSV layout (ros.topic_csv) and ROS
bags (ros.bags).  Samples and gradients carry real GPS positions; the map lookup uses the virtual position on
the scaled map (bloomtrack.trial), read as the vehicle read it (replay.toml's sensor_interpolation and
sensor_track).  The replay recomputes, at every sample, the true field and both truths of its gradient, this
project's GP and LSQ gradient estimates, the metrics and figures, and compares the gradient recorded on board
with the recomputed ones.  Bad input is an error naming the file and the column, or a warning with counts;
nothing is dropped silently.
"""

from __future__ import annotations

import tomllib
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..geo import metres_per_degree_at
from ..logschema import COL, N_COLUMNS, NAMES, PHASE
from ..metrics import angle_between
from ..missionlog import MissionLogWriter, dumps, log_meta, read_log
from ..ros.topic_csv import (  # noqa: F401 - the CSV layout is ros.topic_csv's; its names are here for replay's users
    HEADER,
    TOPICS,
    TRACKER_SECTIONS,
    ReplayError,
    export_rostopics,
    read_topic,
    rostopic_tables,
)

GRADIENT_AXES = ("lonlat_deg", "metric")


@dataclass
class TrialGeometry:
    """What a replay of ROS topics needs beside them (replay.toml, or the command line)."""

    map_path: Path
    day: str
    scale: float
    origin: tuple[float, float] | None  # lon, lat; None: the map's south-west corner
    kernel: Path | None = None
    map_at_export: Path | None = None
    gradient_axes: str = "lonlat_deg"  # the gradient topic's x, y: per degree of lon/lat, or metric east/north
    tracker: dict | None = None  # [control], [estimator], [sensor] of the vehicle's tracker (config sections)
    # how the vehicle's virtual sensor read the map (trial.sensor_interpolation: "linear", the paper's, or
    # "smooth") and where: at each sample's own position ("sample": the sampler's look-up, as at sea) or on the
    # dead-reckoning track ("dr": a simulated trial that read at the vehicle's true position)
    sensor_interpolation: str = "linear"
    sensor_track: str = "sample"

    def find_map(self, data_dir: Path | None) -> Path:
        """The map file: as given if it exists, else its name in data_dir, else where it was at export."""
        from ..examples import example_file

        tried = []
        shipped = example_file(self.map_path.name)  # the paper's map, as bloomtrack ships it
        for p in (
            self.map_path,
            (Path(data_dir) / self.map_path.name) if data_dir else None,
            self.map_at_export,
            shipped,
        ):
            if p is None:
                continue
            tried.append(str(p))
            if p.exists():
                return p
        raise ReplayError(
            f"the replay's map {self.map_path.name} was not found (looked at {', '.join(tried)}); "
            "give --map or --data-dir"
        )


def topic_coverage(kind: str, t: np.ndarray, span: tuple[float, float], max_gap_s: float) -> tuple[dict, list[str]]:
    """A topic's count, time span and largest gap (s, relative to the samples' first time), and what
    it fails to cover of the samples' span: a start after it (except the gradient, published from
    the front on), an end before it, gaps over max_gap_s."""
    t0, t1 = span
    if t.size == 0:
        return {"messages": 0, "first_s": None, "last_s": None, "max_gap_s": None, "gaps_over_limit": 0}, []
    gaps = np.diff(t)
    info = {
        "messages": int(t.size),
        "first_s": float(t[0] - t0),
        "last_s": float(t[-1] - t0),
        "max_gap_s": float(gaps.max()) if gaps.size else 0.0,
        "gaps_over_limit": int(np.sum(gaps > max_gap_s)),
    }
    problems = []
    if kind != "gradient" and t[0] > t0 + max_gap_s:
        problems.append(f"starts {t[0] - t0:.1f} s after the first sample")
    if t[-1] < t1 - max_gap_s:
        problems.append(f"ends {t1 - t[-1]:.1f} s before the last sample ({info['messages']} messages)")
    if info["gaps_over_limit"]:
        k = int(np.argmax(gaps))
        problems.append(
            f"{info['gaps_over_limit']} gap(s) over {max_gap_s:g} s, the longest {gaps[k]:.1f} s at {t[k] - t0:.1f} s"
        )
    return info, problems


def load_geometry(logdir: Path, overrides: dict, sidecar_text: str | None = None) -> TrialGeometry:
    """The geometry from replay.toml in logdir (or the text of a bag's sidecar topic), overridden."""
    side = logdir / "replay.toml"
    try:
        if sidecar_text is not None:
            raw = tomllib.loads(sidecar_text)
        else:
            raw = tomllib.loads(side.read_text()) if side.exists() else {}
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        where = "the bag's sidecar topic" if sidecar_text is not None else str(side)
        raise ReplayError(f"{where}: not valid TOML: {exc}") from None
    raw.update({k: v for k, v in overrides.items() if v is not None})
    for key in ("map", "day", "scale"):
        if key not in raw:
            raise ReplayError(f"{logdir}: the replay needs '{key}' (from the command line or {side})")
    origin = (raw["origin_lon"], raw["origin_lat"]) if "origin_lat" in raw else None
    axes = raw.get("gradient_axes", "lonlat_deg")
    if axes not in GRADIENT_AXES:
        raise ReplayError(f"{side}: gradient_axes = {axes!r}: expected one of {', '.join(GRADIENT_AXES)}")
    for key, allowed in (("sensor_interpolation", ("linear", "smooth")), ("sensor_track", ("sample", "dr"))):
        if raw.get(key, allowed[0]) not in allowed:
            raise ReplayError(f"{side}: {key} = {raw[key]!r}: expected one of {', '.join(allowed)}")
    return TrialGeometry(
        map_path=Path(raw["map"]),
        day=str(raw["day"]),
        scale=float(raw["scale"]),
        origin=origin,
        kernel=Path(raw["kernel"]) if raw.get("kernel") else None,
        map_at_export=Path(raw["map_at_export"]) if raw.get("map_at_export") else None,
        gradient_axes=axes,
        tracker={sec: raw[sec] for sec in TRACKER_SECTIONS if isinstance(raw.get(sec), dict)},
        sensor_interpolation=raw.get("sensor_interpolation", "linear"),
        sensor_track=raw.get("sensor_track", "sample"),
    )


# ---------------------------------------------------------------------------------- replay
def replay(
    logdir: str | Path,
    outdir: str | Path,
    *,
    map_path=None,
    day=None,
    scale=None,
    origin=None,
    kernel_path=None,
    data_dir: Path | None = None,
    gradient_axes: str | None = None,
    strict: bool = False,
    max_gap_s: float = 10.0,
) -> dict:
    """Recompute a recorded mission; writes a mission log, metrics.json, figures and comparison.json.
    gradient_axes: the ROS gradient topic's convention ('lonlat_deg', SMaRC's; 'metric'), over replay.toml's.
    A topic that does not cover the samples' span, or has gaps over max_gap_s, is a warning with counts
    (an error with strict); a gradient is matched to a sample only within max_gap_s."""
    logdir, outdir = Path(logdir), Path(outdir)
    from ..ros.bags import is_bag, read_bag

    bag = None
    if is_bag(logdir):
        tables, sidecar_text = read_bag(logdir)
        bag = (logdir, tables)
    elif not logdir.is_dir():
        raise ReplayError(f"{logdir}: no such log directory or bag (.bag, .mcap, a ROS 2 bag folder)")
    if kernel_path is not None:  # a path given here is the caller's (relative to the working folder)
        kernel_path = Path(kernel_path).absolute()
    if bag is None and (logdir / "meta.json").exists():
        return _replay_own(logdir, outdir, data_dir=data_dir, kernel_path=kernel_path)
    over = {
        "map": str(map_path) if map_path else None,
        "day": day,
        "scale": scale,
        "kernel": str(kernel_path) if kernel_path else None,
        "gradient_axes": gradient_axes,
    }
    if origin is not None:
        over.update(origin_lon=origin[0], origin_lat=origin[1])
    if bag is not None:
        side = logdir.parent / "replay.toml"  # a bag's own sidecar topic, else a replay.toml beside it
        text = sidecar_text if sidecar_text is not None else (side.read_text() if side.exists() else "")
        geo = load_geometry(logdir.parent, over, sidecar_text=text)
    else:
        geo = load_geometry(logdir, over)
    return _replay_ros(logdir, outdir, geo, data_dir, strict=strict, max_gap_s=max_gap_s, bag=bag)


def _recompute(cfg, messages, kernel, frame, prior=None) -> dict:
    """This project's tracker (GP with the mission-scale kernel, and LSQ) fed the recorded messages, with
    no chart (it recomputes; it does not fly): its decisions per step, as decisions_table arrays."""
    from ..mission.assembly import recomputing
    from ..mission.replay import decisions_table, replay_messages

    out = {}
    for kind in ("gp", "lsq"):
        if kind == "gp" and kernel is None:
            continue
        c = cfg.set({"estimator.kind": kind}, "replay")
        if kernel is None and c.needs_kernel():  # the Kalman filter's increments come from the kernel
            c = c.set({"control.gradient_filter": "lowpass"}, "replay (no kernel: the low-pass filter)")
        core = recomputing(c, frame, kernel, prior).core()
        try:
            out[kind] = decisions_table(replay_messages(core, messages))
        finally:
            core.close()
    return out


def _compare(onboard: np.ndarray, recomputed: np.ndarray) -> dict:
    a = angle_between(onboard, recomputed)
    a = a[np.isfinite(a)]
    return {
        "samples": int(a.size),
        "median_rad": float(np.median(a)) if a.size else None,
        "p95_rad": float(np.percentile(a, 95)) if a.size else None,
    }


_GRAD = 1 + NAMES[COL.nav_x :].index("grad_est_x")  # the gradient's place in a decisions_table row


def _against_truths(g: np.ndarray, rows: np.ndarray, tracking: np.ndarray) -> dict:
    """A gradient's error while tracking against each named truth: "world" (the derivative of the surface the
    sensor read) and "paper" (the paper's figures' truth, field.PaperTruth): median, p95, share below 90 deg."""
    out = {}
    for truth, (cx, cy) in (
        ("world", (COL.grad_true_x, COL.grad_true_y)),
        ("paper", (COL.grad_paper_x, COL.grad_paper_y)),
    ):
        a = angle_between(g[tracking], rows[tracking][:, [cx, cy]])
        a = a[np.isfinite(a)]
        out[truth] = {
            "samples": int(a.size),
            "median_rad": float(np.median(a)) if a.size else None,
            "p95_rad": float(np.percentile(a, 95)) if a.size else None,
            "below_90deg": float(np.mean(a < np.pi / 2)) if a.size else None,
        }
    return out


def _comparisons(rows: np.ndarray, recomputed: dict, steps: np.ndarray) -> dict:
    """Angles between the recorded gradient and each recomputed one (at the steps both have one); and the
    recorded and each recomputed gradient against both truths while the vehicle tracked (`gradient_errors`:
    onboard, gp, lsq -> world, paper).  steps[k]: the row of the k-th recomputed step."""
    onboard = rows[:, [COL.grad_est_x, COL.grad_est_y]]
    true_g = rows[:, [COL.grad_true_x, COL.grad_true_y]]
    tracking = rows[:, COL.phase] == PHASE.track
    extra = {}
    errors = {"onboard": _against_truths(onboard, rows, tracking)}
    for kind, table in recomputed.items():
        g = np.full((len(rows), 2), np.nan)
        n = min(len(table), len(steps))
        g[steps[:n]] = table[:n, _GRAD : _GRAD + 2]
        extra[f"onboard_vs_{kind}"] = _compare(onboard, g)
        extra[f"{kind}_gradient_error_median_rad"] = _compare(g, true_g)["median_rad"]
        errors[kind] = _against_truths(g, rows, tracking)
    extra["gradient_errors"] = errors
    return extra


def _write_outputs(outdir: Path, rows: np.ndarray, meta: dict, extra: dict, data_dir) -> dict:
    from ..mission.report import write_report

    writer = MissionLogWriter(outdir / "log", meta)
    writer.write(rows)
    writer.finish(meta.get("end_reason", "replayed"), {"wall_time_s": float("nan"), "steps": len(rows)})
    metrics, _ = write_report(outdir / "log", outdir, data_dir=data_dir)
    (outdir / "comparison.json").write_text(dumps(extra, indent=2))
    metrics.update(extra)
    return metrics


def _rows_of(ds) -> np.ndarray:
    """A log's columns as an array (n, len(NAMES)); columns it lacks are NaN."""
    n = ds.sizes["obs"]
    return np.column_stack(
        [ds["time"].values] + [ds[c].values if c in ds else np.full(n, np.nan) for c in NAMES[1:]]
    ).reshape(n, N_COLUMNS)


def _replay_own(logdir: Path, outdir: Path, *, data_dir, kernel_path) -> dict:
    """One of this project's logs: truth recomputed from the world, the tracker re-run on the logged inputs."""
    from ..gp.training import KernelFit
    from ..mission.config import from_log_dict
    from ..mission.fleet import LINK_JOURNAL
    from ..mission.pipeline import Prior, load_world, mission_kernel, prior_knowledge
    from ..mission.replay import messages_from_log
    from ..mission.simulate import senses_at_navigation, truth_block

    ds = read_log(logdir)
    meta = log_meta(ds)
    cfg = from_log_dict(meta["config"], f"{logdir}/meta.json")
    world = load_world(cfg, data_dir)
    logged = _rows_of(ds)
    rows = logged.copy()
    at_nav = senses_at_navigation(cfg)  # where the sensor read: the vehicle, or a trial's navigation position
    sensed = rows[:, [COL.nav_x, COL.nav_y]] if at_nav else rows[:, [COL.x, COL.y]]
    rows[:, COL.chl_true] = world.value_at_times(sensed, rows[:, COL.time])  # each row at its time
    truth_block(world, rows, at_nav)
    kernel = None  # at the mission's scale: the log's own, or --kernel (map scale) shrunk for a trial
    if kernel_path:
        kernel = mission_kernel(cfg, KernelFit.load(kernel_path), world)
    elif meta.get("kernel"):
        kernel = KernelFit(
            variance=meta["kernel"]["variance"],
            lengthscales_m=tuple(meta["kernel"]["lengthscales_m"]),
            lengthscales_deg=None,
            nll=0.0,
            noise_std=cfg.sensor.noise_std,
            n_points_per_day=[],
        )
    prior = prior_knowledge(cfg, data_dir, world)  # the mission's own
    target = meta.get("seek_target_xy")
    if target:  # the seek target it had, from the log (also where the world file lacks the earlier days, and
        # for a fleet vehicle, whose target the fleet took on the fleet's delta_ref contour, not on its own)
        prior = Prior(front=[np.array([target])], field=prior.field, current=prior.current)
    journal = Path(logdir) / LINK_JOURNAL  # a fleet vehicle's: what its link gave its core
    messages = messages_from_log(ds, journal if journal.exists() else None)
    recomputed = _recompute(cfg, messages, kernel, world.frame, prior=prior)
    extra = _comparisons(rows, recomputed, np.arange(len(rows)))
    same = recomputed.get(cfg.estimator.kind)
    if same is not None:
        cols = [COL.time] + list(range(COL.nav_x, COL.delta_ref + 1))
        extra["decisions_reproduced"] = bool(
            same.shape == (len(logged), len(cols)) and np.array_equal(same, logged[:, cols], equal_nan=True)
        )
    return _write_outputs(outdir, rows, meta, extra, data_dir)


def _replay_ros(
    logdir: Path, outdir: Path, geo: TrialGeometry, data_dir, *, strict: bool, max_gap_s: float, bag=None
) -> dict:
    from ..data.loader import open_chlorophyll
    from ..field import Field
    from ..gp.training import KernelFit
    from ..mission.config import MissionConfig
    from ..mission.messages import Fix, Sample
    from ..mission.pipeline import resolve, scaled_kernel
    from ..mission.simulate import truth_block
    from ..trial import ScaledMapWorld

    samples = read_topic(logdir, "chlorophyll_sampling", bag=bag)
    offsets = read_topic(logdir, "lat_lon_offset", bag=bag)
    grads = read_topic(logdir, "gradient", allow_empty=True, bag=bag)  # a vehicle that never tracked: none
    dr = read_topic(logdir, "dr", bag=bag)
    st = samples["Time"].to_numpy(dtype=float)
    coverage = {}
    for kind, df in (("chlorophyll_sampling", samples), ("gradient", grads), ("lat_lon_offset", offsets), ("dr", dr)):
        coverage[kind], problems = topic_coverage(kind, df["Time"].to_numpy(dtype=float), (st[0], st[-1]), max_gap_s)
        if problems:
            text = f"{logdir}: the {kind} topic " + "; ".join(problems)
            if strict:
                raise ReplayError(text + " (--strict)")
            warnings.warn(text, stacklevel=2)
    v_all = samples["sample"].to_numpy(dtype=float)
    nan = ~np.isfinite(v_all)
    if nan.any():
        warnings.warn(
            f"{logdir}: {int(nan.sum())} of {len(v_all)} chlorophyll samples are NaN; "
            "they are kept in the log but not given to the estimators",
            stacklevel=2,
        )
    map_file = geo.find_map(data_dir)
    interpolation = "bilinear" if geo.sensor_interpolation == "linear" else "bicubic"
    map_field = Field.from_dataarray(open_chlorophyll(map_file), day=geo.day, interpolation=interpolation)
    origin = geo.origin or (float(map_field.lon[0]), float(map_field.lat[0]))
    t = samples["Time"].to_numpy(dtype=float)
    # the offset in force at each sample (the latest message at or before it, else the first)
    ot = offsets["Time"].to_numpy(dtype=float)
    idx = np.clip(np.searchsorted(ot, t, side="right") - 1, 0, len(ot) - 1)
    off_lon = offsets["position.longitude"].to_numpy(dtype=float)[idx]
    off_lat = offsets["position.latitude"].to_numpy(dtype=float)[idx]
    glon, glat = samples["lon"].to_numpy(dtype=float), samples["lat"].to_numpy(dtype=float)
    start = (float(glon[0]), float(glat[0]))
    anchor = (start[0] - off_lon[0], start[1] - off_lat[0])
    world = ScaledMapWorld(map_field, geo.scale, origin, anchor, start)
    if np.ptp(off_lon) > 0 or np.ptp(off_lat) > 0:
        warnings.warn(f"{logdir}: the lat_lon_offset changes during the log; positions use the first one", stacklevel=2)
    gx, gy = world.frame.to_xy(glon, glat)  # where GPS put each sample
    # the navigation track at the sample times: the vehicle's best position, where the truth is taken
    dt_ = dr["Time"].to_numpy(dtype=float)
    x, y = world.frame.to_xy(
        np.interp(t, dt_, dr["longitude"].to_numpy(dtype=float)),
        np.interp(t, dt_, dr["latitude"].to_numpy(dtype=float)),
    )
    n = len(t)
    rows = np.full((n, N_COLUMNS), np.nan)
    rows[:, COL.time] = t - t[0]
    rows[:, COL.x], rows[:, COL.y] = x, y
    rows[:, COL.nav_x], rows[:, COL.nav_y] = gx, gy
    rows[:, COL.chl_measured] = v_all
    rows[:, COL.chl_filtered] = v_all
    at_sample = geo.sensor_track == "sample"  # the truth where the sampler read: each sample's position, or the dr
    rows[:, COL.chl_true] = world.value_lonlat(glon, glat) if at_sample else world.value(np.column_stack([x, y]))
    # the on-board gradient, matched to the sample with the same time stamp (else the latest before, if
    # no older than max_gap_s: a gradient topic that stops is not carried on over the samples after it)
    gt = grads["Time"].to_numpy(dtype=float)
    gi = np.searchsorted(gt, t, side="right") - 1
    has = gi >= 0
    has[has] = t[has] - gt[gi[has]] <= max_gap_s
    gxy = np.full((n, 2), np.nan)
    gxy[has] = grads[["x", "y"]].to_numpy(dtype=float)[gi[has]]
    if geo.gradient_axes == "lonlat_deg":  # per degree of lon/lat -> per metre east/north, at each sample
        mx, my = metres_per_degree_at(glon, glat)
        gxy = gxy / np.column_stack([mx, my])
    rows[:, COL.grad_est_x], rows[:, COL.grad_est_y] = gxy[:, 0], gxy[:, 1]
    rows[:, COL.phase] = np.where(has, PHASE.track, PHASE.seek)  # tracking once the vehicle publishes gradients
    kernel = None
    if geo.kernel is not None:
        kernel = scaled_kernel(KernelFit.load(resolve(str(geo.kernel), data_dir)), world.metres_ratio())
    from ..mission.config import merge

    cfg = merge(MissionConfig(), geo.tracker or {}, f"{logdir / 'replay.toml'}")  # the vehicle's tracker settings
    cfg = cfg.set(
        {
            "start.lon": start[0],
            "start.lat": start[1],
            "limits.max_time_s": float(t[-1] - t[0] + 10.0),
            "limits.max_fix_age_s": 1e9,
            "limits.max_sample_gap_s": 1e9,
        },
        "replay",
    )
    rows[:, COL.delta_ref] = cfg.control.delta_ref
    truth_block(world, rows, at_navigation=at_sample)  # nav_x, nav_y hold the samples' positions
    messages = []
    for k in range(n):
        messages += [Fix(rows[k, COL.time], x[k], y[k]), Sample(rows[k, COL.time], v_all[k], gx[k], gy[k])]
    recomputed = _recompute(cfg, messages, kernel, world.frame)
    extra = _comparisons(rows, recomputed, np.arange(n))
    extra["nan_samples"] = int(nan.sum())
    extra["samples_with_onboard_gradient"] = int(has.sum())
    extra["topics"] = coverage
    meta = {
        "config": cfg.set(
            {
                "trial.enabled": True,
                "trial.scale": geo.scale,
                "trial.origin_lon": origin[0],
                "trial.origin_lat": origin[1],
                "trial.anchor_lon": anchor[0],
                "trial.anchor_lat": anchor[1],
                "trial.sensor_interpolation": geo.sensor_interpolation,
                "trial.sensor_position": "navigation" if at_sample else "actual",
                "data.day": geo.day,
                "data.world": str(map_file),
            },
            "replay",
        ).to_dict(),
        "world": str(map_file),
        "frame_origin": [world.frame.lat0, world.frame.lon0],
        "source": str(logdir),
        "end_reason": "replayed from a ROS bag" if bag is not None else "replayed from ROS-topic CSV",
        "dt_s": float(np.median(np.diff(t))) if n > 1 else 1.0,
    }
    return _write_outputs(outdir, rows, meta, extra, data_dir)
