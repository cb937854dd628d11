"""Report of a mission log: metrics.json, the paper's figures and a short Markdown summary."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..data.loader import DataError, day_slice, open_chlorophyll
from ..field import Field
from ..metrics import compute_metrics
from ..missionlog import dumps, log_events, log_meta, read_log
from ..plots import (
    mission_bbox,
    plot_branch_timeline,
    plot_mission_overview,
    plot_mission_timeseries,
    plot_mission_zooms,
)
from .config import MissionConfig, from_log_dict, map_interpolation

METRIC_LABELS = [
    ("reached_front", "front reached", ""),
    ("time_to_front_s", "time to the front", "s"),
    ("tracking_rms", "tracking error RMS (chl - delta_ref)", "mg m-3"),
    ("tracking_rms_settled", "the same from the first crossing of delta_ref", "mg m-3"),
    ("tracking_p95", "tracking error p95 of its absolute value", "mg m-3"),
    ("tracking_max", "tracking error max of its absolute value", "mg m-3"),
    ("gradient_median_rad", "gradient angle error, median (world's truth: the surface's derivative)", "rad"),
    ("gradient_p95_rad", "gradient angle error, p95 (world's truth)", "rad"),
    ("gradient_below_90deg", "share of steps with the gradient error below 90 deg (world's truth)", ""),
    ("gradient_paper_median_rad", "gradient angle error, median (paper's truth: nodes' central differences)", "rad"),
    ("gradient_paper_p95_rad", "gradient angle error, p95 (paper's truth)", "rad"),
    ("gradient_paper_below_90deg", "share of steps with the gradient error below 90 deg (paper's truth)", ""),
    ("front_distance_mean_m", "distance to the front, mean", "m"),
    ("front_distance_p95_m", "distance to the front, p95", "m"),
    ("path_length_m", "path length", "m"),
    ("steps", "steps", ""),
    ("steps_per_second", "steps per second of wall time", "1/s"),
]


def format_value(v) -> str:
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


# what report.md says of a mission run with --no-figures
NO_FIGURES = "Figures not drawn (`--no-figures`): `bloomtrack report LOG` draws them from the log."


def _mission_figures(
    ds, meta: dict, cfg: MissionConfig, metrics: dict, level: float, outdir: Path, data_dir: Path | None
) -> dict:
    """A mission log's figures, on the world's map where its file is found: {figure name: path}."""
    image, land, front_lines = None, None, None
    world = meta.get("world") or ""
    from ..examples import example_file

    candidates = [Path(world)]
    if data_dir is not None:
        candidates.insert(0, Path(data_dir) / Path(world).name)
    if world and not any(p.exists() for p in candidates) and example_file(Path(world).name) is not None:
        candidates.append(example_file(Path(world).name))  # the paper's map, as bloomtrack ships it
    for path in candidates:
        if world and path.exists():
            try:
                da = open_chlorophyll(path)
                image = day_slice(da, cfg.data.day)
                land = np.all(np.isnan(da.values), axis=0)
                # the front the vehicle followed: the world's own level set (its interpolation's)
                field = Field.from_dataarray(da, day=cfg.data.day, interpolation=map_interpolation(cfg))
                front_lines = [line.lonlat for line in field.front(level)]
            except (DataError, KeyError):
                image = None
            break
    end_front = front_at_end(cfg, data_dir, ds, level) if front_lines is not None else None
    figures = {}
    tr = cfg.trial
    if tr.enabled and ds.sizes["obs"] > 0 and image is not None:
        ds = ds.copy()  # draw a field trial where it ran on the map: through the coordinate chain
        origin = np.array([tr.origin_lon, tr.origin_lat], dtype=float)
        if not np.all(np.isfinite(origin)):
            origin = np.array([float(image.lon[0]), float(image.lat[0])])
        offset = np.array([cfg.start.lon - tr.anchor_lon, cfg.start.lat - tr.anchor_lat])
        ds["lon"] = ("obs", origin[0] + (ds["lon"].values - offset[0] - origin[0]) * tr.scale)
        ds["lat"] = ("obs", origin[1] + (ds["lat"].values - offset[1] - origin[1]) * tr.scale)
    if ds.sizes["obs"] > 0:
        lon, lat = ds["lon"].values, ds["lat"].values
        also = None
        if not metrics.get("reached_front") and front_lines:  # show where the front was
            also = _nearest_front_point(front_lines, lon[-1], lat[-1])
        bbox = mission_bbox(lon, lat, also)
        figures = {
            "overview": plot_mission_overview(
                ds,
                image,
                outdir / "overview.png",
                level,
                land,
                bbox=bbox,
                front_lines=front_lines,
                end_front_lines=end_front,
            ),  # fmt: skip
            "zooms": plot_mission_zooms(ds, image, outdir / "zooms.png", level, land, front_lines=front_lines),
            "timeseries": plot_mission_timeseries(ds, outdir / "timeseries.png", level),
        }
        figures["branch timeline"] = plot_branch_timeline(
            ds, meta.get("branches", {}), log_events(ds), outdir / "branches.png"
        )
    return figures


def write_report(
    logdir: str | Path, outdir: str | Path | None = None, data_dir: Path | None = None, figures: bool = True
) -> tuple[dict, dict]:
    """Recompute metrics and figures from a log; returns (metrics, {figure name: path}) of what was written.
    figures=False: metrics.json and report.md only (the figures are most of a short mission's report time)."""
    logdir = Path(logdir)
    outdir = Path(outdir) if outdir is not None else logdir
    outdir.mkdir(parents=True, exist_ok=True)
    ds = read_log(logdir)
    meta = log_meta(ds)
    cfg = from_log_dict(meta.get("config", {}), f"{logdir}: the log's config")
    level = float(ds.attrs.get("delta_ref", cfg.control.delta_ref))
    metrics = compute_metrics(ds)
    (outdir / "metrics.json").write_text(dumps(metrics, indent=2))

    drawn = _mission_figures(ds, meta, cfg, metrics, level, outdir, data_dir) if figures else {}
    bloom_line = None
    if figures and ds.sizes["obs"] > 0:
        bloom_line = _bloom_map(logdir, outdir, data_dir, drawn)
    lines = [
        "# Mission report",
        "",
        f"- log: `{logdir}`",
        f"- end: {ds.attrs.get('end_reason', '')}",
        f"- estimator: {cfg.estimator.kind}, vehicle: {cfg.vehicle.kind}, "
        f"noise {cfg.sensor.noise_std} mg m-3, seed {cfg.run.seed}",
        "",
        "| metric | value | units |",
        "|---|---|---|",
    ]
    lines += [f"| {label} | {format_value(metrics.get(key))} | {units} |" for key, label, units in METRIC_LABELS]
    lines += [
        "",
        "Tracking metrics are over the tracking phase. Two truths of the gradient: the world's (the exact derivative "
        "of the surface the sensor reads) and the paper's (its figures' direction: the map nodes' central "
        "differences, bilinearly blended; `bloomtrack.field.PaperTruth`).",
        "",
    ]
    if bloom_line:
        lines += [bloom_line, ""]
    no_figures = "No step was logged: no figures." if figures else NO_FIGURES
    lines += [f"![{name}]({p.name})" for name, p in drawn.items()] or [no_figures]
    (outdir / "report.md").write_text("\n".join(lines) + "\n")
    return metrics, drawn


def _bloom_map(logdir: Path, outdir: Path, data_dir: Path | None, drawn: dict) -> str:
    """Write the mission's bloom map (bloom_map.nc and its figure) in outdir; the report's line on it."""
    from .bloom import write_bloom_map

    try:
        w = write_bloom_map(logdir, outdir / "bloom_map.nc", data_dir)
    except (ValueError, OSError) as e:  # a field trial, no kernel, no earlier day, the world not here
        return f"No bloom map: {e}"
    drawn["bloom map"] = w.figure
    err = w.error
    return (
        f"Bloom map (`bloom_map.nc`: the previous days' mean conditioned on {w.bloom_map.n_samples} samples): RMS "
        f"against the mission day's image within {err.within_m:.0f} m of the track "
        f"{format_value(err.rms_posterior)} mg m-3, the prior alone {format_value(err.rms_prior)} mg m-3."
    )


def front_at_end(cfg: MissionConfig, data_dir: Path | None, ds, level: float) -> list[np.ndarray] | None:
    """The front at the mission's last time when the world changed in time (a drift, a tide, a current
    file, interpolated images), as lon/lat polylines; None for a frozen map."""
    from .config import changing_field
    from .worlds import load_world

    if not changing_field(cfg.environment) or ds.sizes["obs"] == 0:
        return None
    world = load_world(cfg, data_dir)
    world.set_time(float(ds["time"].values[-1]))
    return [line.lonlat for line in world.front(level)]


def _nearest_front_point(lines: list[np.ndarray], lon: float, lat: float) -> np.ndarray:
    """The point of the front's polylines (lon/lat) nearest to (lon, lat), as [[lon, lat]] (none: empty)."""
    lines = [ln for ln in lines if len(ln)]
    if not lines:
        return np.empty((0, 2))
    pts = np.vstack(lines)
    coslat = np.cos(np.radians(lat))
    k = int(np.argmin(((pts[:, 0] - lon) * coslat) ** 2 + (pts[:, 1] - lat) ** 2))
    return pts[k : k + 1]


def fleet_summary(metrics: dict, end_reasons: list[str]) -> list[str]:
    """A fleet mission in a few lines: each vehicle's end and errors, then the fleet's coverage and spacing."""
    lines = []
    for k, (why, m) in enumerate(zip(end_reasons, metrics["per_vehicle"])):
        if not m.get("reached_front"):
            lines.append(f"vehicle {k}: {why}; it did not reach the front")
            continue
        lines.append(f"vehicle {k}: {why}; tracking RMS {format_value(m.get('tracking_rms'))} mg m-3, "
                     f"gradient median {format_value(m.get('gradient_median_rad'))} rad")  # fmt: skip
    v = {k: format_value(metrics[k]) for k in ("front_covered_m", "front_covered_m_per_h", "front_share_covered")}
    lines.append(
        f"fleet: front covered {v['front_covered_m']} m ({v['front_covered_m_per_h']} m/h, "
        f"share {v['front_share_covered']}), minimum separation {format_value(metrics['min_separation_m'])} m"
    )
    return lines


def write_fleet_report(out: str | Path, metrics: dict, end_reasons: list[str], figure: Path | None) -> Path:
    """out/report.md of a fleet mission: the summary, a table of every vehicle's metrics, the fleet figure (None:
    not drawn)."""
    out = Path(out)
    keys = [row for row in METRIC_LABELS if row[0] not in ("steps_per_second",)]
    lines = ["# Fleet mission report", ""] + [f"- {line}" for line in fleet_summary(metrics, end_reasons)]
    lines += ["", "| metric | units | " + " | ".join(f"vehicle {k}" for k in range(len(end_reasons))) + " |"]
    lines += ["|---|---|" + "---|" * len(end_reasons)]
    lines += [
        f"| {label} | {units} | " + " | ".join(format_value(m.get(key)) for m in metrics["per_vehicle"]) + " |"
        for key, label, units in keys
    ]
    link = metrics.get("link", {})
    lines += ["", f"Link: {link.get('sent', 0)} batches sent, {link.get('delivered', 0)} delivered, "
              f"{link.get('lost', 0)} lost, {link.get('out_of_range', 0)} out of range.", ""]  # fmt: skip
    lines += [f"![fleet]({figure.name})" if figure is not None else NO_FIGURES]
    lines += ["", "Each vehicle's log, metrics.json: `vehicle_<k>/`."]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
