"""The SMaRC ROS-topic CSV layout (what `rostopic echo -p` and the 2022 trial's exports hold), in and out.

One file per topic, first column `Time` (UNIX s), message fields flattened with dots:
  `*-algae_tracking-chlorophyll_sampling.csv`  Time, header.*, lat, lon, sample
  `*-algae_tracking-gradient.csv`              Time, header.*, lat, lon, x, y   (the gradient on board, unit
                                               length; SMaRC's GP ran in degrees, so x, y are along lon and
                                               lat, per degree: `gradient_axes = "lonlat_deg"`, the default)
  `*-algae_tracking-lat_lon_offset.csv`        Time, header.*, position.latitude, position.longitude, position.altitude
                                               (degrees from GPS to the virtual position: virtual = GPS - offset)
  `*-dr-lat_lon.csv`                           Time, latitude, longitude, altitude (the navigation track)
with a `replay.toml` sidecar (the map, day, scale, origin, how the sensor read the map, the tracker's settings).
`rostopic_tables` turns a simulated field trial's log into these tables, `read_topic` reads one back (from its
CSV file or a bag's tables: ros.bags gives the same layout).  Bad input is an error naming the file and column.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import InputError
from ..geo import metres_per_degree_at
from ..logschema import PHASE
from ..missionlog import log_meta, read_log

HEADER = ["header.seq", "header.stamp.secs", "header.stamp.nsecs", "header.frame_id"]
TOPICS = {
    "chlorophyll_sampling": ("algae_tracking-chlorophyll_sampling", ["Time", *HEADER, "lat", "lon", "sample"]),
    "gradient": ("algae_tracking-gradient", ["Time", *HEADER, "lat", "lon", "x", "y"]),
    "lat_lon_offset": (
        "algae_tracking-lat_lon_offset",
        ["Time", *HEADER, "position.latitude", "position.longitude", "position.altitude"],
    ),
    "dr": ("dr-lat_lon", ["Time", "latitude", "longitude", "altitude"]),
}


class ReplayError(InputError):
    """Recorded data that cannot be replayed; the message names the file and what is wrong."""


TRACKER_SECTIONS = ("control", "estimator", "sensor")  # the vehicle's tracker settings a sidecar may hold


def _unix_start(day: str) -> float:
    """00:00 UTC of the mission's day (data.day; none: 1970-01-01), as Unix seconds: the log's time origin."""
    return float(np.datetime64((day or "1970-01-01")[:10] + "T00:00:00", "s").astype("int64"))


def _stamp_columns(t_unix: np.ndarray, frame_id: str) -> dict:
    secs = np.floor(t_unix).astype(np.int64)
    return {
        "header.seq": np.arange(len(t_unix)),
        "header.stamp.secs": secs,
        "header.stamp.nsecs": np.round((t_unix - secs) * 1e9).astype(np.int64),
        "header.frame_id": frame_id,
    }


def rostopic_tables(logdir: str | Path, extra: bool = False) -> tuple[dict[str, pd.DataFrame], str]:
    """A simulated field trial's topics as tables in the ROS-topic CSV layout (see the module docstring),
    and the replay.toml text.  extra: also the vehicle's other topics, for bags: `gps` (Time, latitude,
    longitude), `vp` (the virtual position, as lat_lon_offset's columns) and `wp` (Time, lat, lon: the
    waypoint sent each step)."""
    ds = read_log(logdir)
    meta = log_meta(ds)
    from ..geo import LocalFrame
    from ..mission.config import from_log_dict
    from ..mission.simulate import senses_at_navigation

    cfg = from_log_dict(meta.get("config", {}), f"{logdir}/meta.json")
    tr = cfg.trial
    if not tr.enabled:
        raise ReplayError(
            f"{logdir}: not a field-trial log (trial.enabled is false): there is no virtual position to export"
        )

    frame = LocalFrame(*meta["frame_origin"])
    t_unix = _unix_start(cfg.data.day) + ds["time"].values
    glon, glat = frame.to_lonlat(ds["nav_x"].values, ds["nav_y"].values)  # what GPS gave the estimator
    offset = (cfg.start.lon - tr.anchor_lon, cfg.start.lat - tr.anchor_lat)
    tables: dict[str, pd.DataFrame] = {}

    def table(kind: str, frame_id: str, cols: dict, keep=None, columns=None) -> None:
        t = t_unix if keep is None else t_unix[keep]
        data = {"Time": t}
        if kind != "dr":
            data.update(_stamp_columns(t, frame_id))
        data.update({k: (v if keep is None or np.isscalar(v) else v[keep]) for k, v in cols.items()})
        tables[kind] = pd.DataFrame(data)[columns or TOPICS[kind][1]]

    table("chlorophyll_sampling", "map", {"lat": glat, "lon": glon, "sample": ds["chl_measured"].values})
    # the vehicle's convention: d/dlon, d/dlat (per degree: per metre times metres per degree), unit length
    mx, my = metres_per_degree_at(glon, glat)
    gx, gy = ds["grad_est_x"].values * mx, ds["grad_est_y"].values * my
    norm = np.hypot(gx, gy)
    # published while tracking, as on the vehicle (the seek's gradient stays on board): replay reads
    # the phase back from it
    has = np.isfinite(norm) & (norm > 0) & (ds["phase"].values == PHASE.track)
    table(
        "gradient",
        "map",
        {"lat": glat, "lon": glon, "x": gx / np.where(has, norm, 1), "y": gy / np.where(has, norm, 1)},
        keep=has,
    )
    offsets = {
        "position.latitude": np.full(len(t_unix), offset[1]),
        "position.longitude": np.full(len(t_unix), offset[0]),
        "position.altitude": np.zeros(len(t_unix)),
    }
    table("lat_lon_offset", "map", offsets)
    # the track where the virtual sensor read the map, the truth's track in replay: the vehicle's navigation
    # (as at sea, trial.sensor_position = "navigation") or its simulated true position ("actual")
    at_nav = senses_at_navigation(cfg)
    tlon, tlat = (glon, glat) if at_nav else frame.to_lonlat(ds["x"].values, ds["y"].values)
    table("dr", "", {"latitude": tlat, "longitude": tlon, "altitude": np.zeros(len(t_unix))})
    if extra:
        fx, fy = ds["fix_x"].values, ds["fix_y"].values
        fixed = np.isfinite(fx) & np.isfinite(fy)
        flon, flat = frame.to_lonlat(fx, fy)
        table("gps", "gps", {"latitude": flat, "longitude": flon}, keep=fixed, columns=GPS_COLUMNS)
        vp = {"position.latitude": glat - offset[1], "position.longitude": glon - offset[0], "position.altitude": 0.0}
        table("vp", "map", vp, columns=TOPICS["lat_lon_offset"][1])
        wx, wy = ds["wp_x"].values, ds["wp_y"].values
        sent = np.isfinite(wx) & np.isfinite(wy)
        wlon, wlat = frame.to_lonlat(wx, wy)
        table("wp", "map", {"lat": wlat, "lon": wlon}, keep=sent, columns=WP_COLUMNS)
    from ..examples import example_file

    world = Path(meta.get("world", ""))
    shipped = example_file(world.name) == world.resolve()  # the map bloomtrack ships: found by its name
    sidecar = {
        "map": world.name,
        **({} if shipped else {"map_at_export": str(world.resolve())}),
        "day": cfg.data.day,
        "scale": tr.scale,
        "gradient_axes": "lonlat_deg",
        "sensor_interpolation": tr.sensor_interpolation,
        "sensor_track": "sample" if at_nav else "dr",
    }
    if tr.origin_lat is not None:
        sidecar.update(origin_lat=tr.origin_lat, origin_lon=tr.origin_lon)
    lines = [f"{k} = {json.dumps(v)}" for k, v in sidecar.items()]
    sections = cfg.to_dict()
    for sec in TRACKER_SECTIONS:  # the tracker's settings on board, as config sections
        lines += ["", f"[{sec}]"] + [f"{k} = {json.dumps(v)}" for k, v in sections[sec].items() if v is not None]
    return tables, "\n".join(lines) + "\n"


GPS_COLUMNS = ["Time", *HEADER, "latitude", "longitude"]
WP_COLUMNS = ["Time", *HEADER, "lat", "lon"]


def export_rostopics(logdir: str | Path, outdir: str | Path, prefix: str = "bloomtrack") -> dict[str, Path]:
    """Write a simulated mission log in the ROS-topic CSV layout (see the module docstring)."""
    tables, sidecar = rostopic_tables(logdir)
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    for kind, df in tables.items():
        paths[kind] = out / f"{prefix}-{TOPICS[kind][0]}.csv"
        df.to_csv(paths[kind], index=False, float_format="%.17g")
    (out / "replay.toml").write_text(sidecar)
    paths["sidecar"] = out / "replay.toml"
    return paths


# ------------------------------------------------------------------------------------------------ reading
def read_topic(logdir: Path, kind: str, allow_empty: bool = False, bag=None) -> pd.DataFrame:
    """One topic's table: from its CSV file in logdir, or from a bag's tables (bag: (path, tables))."""
    name, columns = TOPICS[kind]
    if bag is not None:
        from ..ros.profiles import BUILT_IN

        names = " or ".join(sorted({p.topics[kind][0] for p in BUILT_IN.values() if kind in p.topics}))
        path = f"{bag[0]} topic {names}"
        if kind not in bag[1]:
            raise ReplayError(f"{bag[0]}: no {names} topic (the {kind} topic, under any namespace) in the bag")
        df = bag[1][kind]
    else:
        files = sorted(logdir.glob(f"*-{name}.csv"))
        if not files:
            raise ReplayError(f"{logdir}: no *-{name}.csv (the {kind} topic) found")
        path = files[0]
        try:
            df = pd.read_csv(path)
        except (pd.errors.EmptyDataError, pd.errors.ParserError) as exc:
            raise ReplayError(f"{path}: cannot be read as CSV: {exc}") from None
    needed = [c for c in columns if not c.startswith("header.")]
    missing = [c for c in needed if c not in df.columns]
    if missing:
        raise ReplayError(f"{path}: missing column(s) {', '.join(missing)}; found {', '.join(df.columns)}")
    if df.empty:
        if allow_empty:
            warnings.warn(f"{path}: the {kind} topic is empty", stacklevel=3)
            return df
        raise ReplayError(f"{path}: the {kind} topic is empty")
    t = df["Time"].to_numpy(dtype=float)
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size:
        raise ReplayError(f"{path}: time goes backwards at line {back[0] + 3} ({t[back[0]]} -> {t[back[0] + 1]})")
    return df
