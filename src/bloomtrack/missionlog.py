"""The mission log: written as the mission goes, readable after a crash.

A log is a directory:
- ``log.csv``: one line per step, appended in blocks and flushed to the operating system at least
  every ``flush_every_s`` simulated seconds, so a mission killed with SIGKILL leaves every record up
  to its last flush (a torn last line is dropped on reading, with a warning);
- ``meta.json``: the mission config, the seed, the kernel and the columns with their units,
  written before the first step;
- ``trajectory.nc``: on completion, a CF-1.8 "trajectory" NetCDF of the whole log that xarray opens.
`read_log` reads the NetCDF when it is there and the CSV otherwise.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import numpy as np
import xarray as xr

# name -> (units, long name).  The order is the CSV's column order.
COLUMNS: dict[str, tuple[str, str]] = {
    "time": ("s", "time since mission start"),
    "lon": ("degrees_east", "longitude"),
    "lat": ("degrees_north", "latitude"),
    "x": ("m", "position east of the frame origin"),
    "y": ("m", "position north of the frame origin"),
    "nav_x": ("m", "position the estimator used, east (GPS fix or dead reckoning)"),
    "nav_y": ("m", "position the estimator used, north"),
    "heading": ("rad", "heading, counter-clockwise from east"),
    "speed": ("m s-1", "speed over ground"),
    "chl_measured": ("mg m-3", "measured chlorophyll-a"),
    "chl_filtered": ("mg m-3", "filtered chlorophyll-a (weighted moving average)"),
    "chl_true": ("mg m-3", "true chlorophyll-a at the position"),
    "grad_est_x": ("mg m-4", "estimated gradient, east (the filtered direction at the raw estimate's norm)"),
    "grad_est_y": ("mg m-4", "estimated gradient, north"),
    "grad_true_x": ("mg m-4", "true gradient, east"),
    "grad_true_y": ("mg m-4", "true gradient, north"),
    "front_dist": ("m", "distance to the delta_ref front (true field)"),
    "seek_x": ("1", "seek component, east"),
    "seek_y": ("1", "seek component, north"),
    "follow_x": ("1", "follow component, east"),
    "follow_y": ("1", "follow component, north"),
    "phase": ("1", "mission phase code (see meta.json phases)"),
    "compute_s": ("s", "wall time spent computing the step"),
}


class MissionLogWriter:
    """Append-only mission log.  Use as a context manager; `finish()` writes the NetCDF."""

    def __init__(self, logdir: str | Path, meta: dict, *, flush_every_s: float = 60.0, fsync: bool = False,
                 columns: dict[str, tuple[str, str]] = COLUMNS) -> None:
        self.dir = Path(logdir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.columns = list(columns)
        self.units = columns
        self.flush_every_s = float(flush_every_s)
        self.fsync = fsync
        meta = dict(meta, columns={k: {"units": u, "long_name": n} for k, (u, n) in columns.items()})
        (self.dir / "meta.json").write_text(json.dumps(meta, indent=2, default=str))
        self._csv = open(self.dir / "log.csv", "w", buffering=1 << 16)
        self._csv.write(",".join(self.columns) + "\n")
        self._row_format = ",".join(["%.17g"] * len(self.columns)) + "\n"
        self._block: list[np.ndarray] = []
        self._written: list[np.ndarray] = []     # what the CSV holds (%.17g round-trips), for trajectory.nc
        self._last_flush_t = -np.inf
        self.rows_written = 0
        self.meta = meta

    def append(self, row: np.ndarray) -> None:
        """One record: values in the order of `columns` (a float array)."""
        self._block.append(row)
        t = row[0]
        if t - self._last_flush_t >= self.flush_every_s:
            self.flush()
            self._last_flush_t = t

    def append_rows(self, rows: np.ndarray) -> None:
        """A block of records (n, len(columns)), written at the next flush."""
        self._block.append(np.asarray(rows, dtype=float))

    def flush(self) -> None:
        if self._block:
            block = np.vstack(self._block)
            fmt = self._row_format
            # %.17g: doubles round-trip exactly; formatting Python floats is faster than np.savetxt
            self._csv.write("".join([fmt % tuple(r) for r in block.tolist()]))
            self._written.append(block)
            self.rows_written += len(block)
            self._block = []
        self._csv.flush()
        if self.fsync:
            os.fsync(self._csv.fileno())

    def finish(self, end_reason: str, extra_attrs: dict | None = None, extra_meta: dict | None = None) -> Path:
        """Flush, close the CSV and write trajectory.nc; returns its path."""
        self.flush()
        self._csv.close()
        meta = json.loads((self.dir / "meta.json").read_text())
        meta["end_reason"] = end_reason
        meta.update(extra_meta or {})
        (self.dir / "meta.json").write_text(json.dumps(meta, indent=2, default=str))
        rows = np.vstack(self._written) if self._written else np.empty((0, len(self.columns)))
        ds = _to_dataset(rows, meta)
        ds.attrs["end_reason"] = end_reason
        for k, v in (extra_attrs or {}).items():
            ds.attrs[k] = v
        tmp = self.dir / ".trajectory.nc.part"
        ds.to_netcdf(tmp)
        os.replace(tmp, self.dir / "trajectory.nc")
        return self.dir / "trajectory.nc"

    def close(self) -> None:
        if not self._csv.closed:
            self.flush()
            self._csv.close()

    def __enter__(self) -> "MissionLogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _ends_with_newline(path: Path) -> bool:
    with open(path, "rb") as f:
        if f.seek(0, os.SEEK_END) == 0:
            return False
        f.seek(-1, os.SEEK_END)
        return f.read(1) == b"\n"


def _read_csv(path: Path, columns: list[str]) -> np.ndarray:
    """The log's rows; a line cut short by a crash (no newline, or too few fields) is dropped with a warning."""
    try:        # a complete log (it ends with a newline): numpy's C parser
        if not _ends_with_newline(path):
            raise ValueError("torn last line")
        with warnings.catch_warnings():
            warnings.simplefilter("error")        # an empty body warns: take the careful path
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        with open(path) as f:
            header = f.readline().rstrip("\n").split(",")
        if header == columns and data.shape[1] == len(columns):
            return data
    except (ValueError, UserWarning):
        pass
    text = path.read_text()
    lines = text.split("\n")
    header = lines[0].split(",")
    if header != columns:
        raise ValueError(f"{path}: header {header[:4]}... does not match the log columns {columns[:4]}...")
    torn = 0
    if not text.endswith("\n") and len(lines) > 1 and lines[-1]:
        lines, torn = lines[:-1], 1           # the line being written when the mission stopped
    body = [ln for ln in lines[1:] if ln]
    good = []
    for ln in body:
        parts = ln.split(",")
        if len(parts) != len(columns):
            torn += 1
            continue
        good.append(parts)
    if torn:
        warnings.warn(f"{path}: dropped {torn} torn line(s) (the mission stopped while writing)", stacklevel=3)
    return np.array(good, dtype=float).reshape(-1, len(columns))


def _to_dataset(rows: np.ndarray, meta: dict) -> xr.Dataset:
    cols = list(meta["columns"])
    data = {}
    for i, name in enumerate(cols):
        if name == "time":
            continue
        attrs = dict(meta["columns"][name])
        data[name] = (("obs",), rows[:, i], attrs)
    ds = xr.Dataset(data, coords={"time": (("obs",), rows[:, 0], dict(meta["columns"]["time"]))})
    ds["lon"].attrs["standard_name"] = "longitude"
    ds["lat"].attrs["standard_name"] = "latitude"
    day = str(meta.get("config", {}).get("data", {}).get("day", "") or "1970-01-01")[:10]
    ds["time"].attrs["standard_name"] = "time"
    ds["time"].attrs["units"] = f"seconds since {day}T00:00:00Z"   # the mission starts at 00:00 UTC of its day
    ds["trajectory"] = ((), 0, {"cf_role": "trajectory_id"})
    ds.attrs.update(Conventions="CF-1.8", featureType="trajectory",
                    title="bloomtrack mission log", meta=json.dumps(meta, default=str))
    return ds


def read_log(logdir: str | Path) -> xr.Dataset:
    """A mission log as an xarray Dataset (dim obs), from trajectory.nc or, after a crash, log.csv."""
    d = Path(logdir)
    nc = d / "trajectory.nc"
    if nc.exists():
        with xr.open_dataset(nc, decode_times=False) as ds:   # time stays seconds since the start
            return ds.load()
    meta_path, csv = d / "meta.json", d / "log.csv"
    if not meta_path.exists() or not csv.exists():
        raise FileNotFoundError(f"{d}: not a mission log (needs trajectory.nc, or meta.json and log.csv)")
    meta = json.loads(meta_path.read_text())
    ds = _to_dataset(_read_csv(csv, list(meta["columns"])), meta)
    ds.attrs["end_reason"] = meta.get("end_reason", "incomplete: no trajectory.nc (the mission did not finish)")
    return ds


def log_meta(ds: xr.Dataset) -> dict:
    return json.loads(ds.attrs.get("meta", "{}"))
