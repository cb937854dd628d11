"""The mission log: written as the mission goes, readable after a crash (columns in logschema.py).

A log is a directory:
- ``log.f64``: the journal: rows of float64 in the column order of ``meta.json`` (little-endian,
  row after row), appended at each flush (the driver flushes at least every ``run.flush_every_s``
  of mission time).  A mission killed with SIGKILL leaves every row up to its last flush; a row cut
  short is dropped on reading, with a warning.  ``numpy.fromfile(path, "<f8").reshape(-1, ncols)``
  reads it; appending raw rows costs microseconds (an Arrow record batch of 60 rows cost 250 us,
  measured);
- ``events.jsonl``: one line per logged event (time, reason code, its text), flushed with the batches;
- ``link.jsonl`` (a fleet vehicle's): what its link gave its core, a line per delivery, flushed just
  before each batch of rows (mission.fleet);
- ``meta.json``: every setting in force, the kernel, the frame, the code tables, written before
  the first step and completed at the end;
- ``trajectory.nc``: on completion, a CF-1.8 "trajectory" NetCDF of the whole log (coded columns
  with flag_values / flag_meanings; delta_ref and dt as attributes) that xarray opens.
`read_log` reads the NetCDF when it is there and the journal otherwise; `export_log` writes it as CSV,
Parquet or an Arrow IPC file for other tools.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from itertools import chain
from pathlib import Path

import numpy as np
import xarray as xr

from .errors import InputError
from .logschema import N_COLUMNS, NAMES, column_attrs, tables
from .netcdf import NETCDF_LOCK

STREAM = "log.f64"
EVENTS = "events.jsonl"


def _json_default(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, Path):
        return str(v)
    return str(v)


def _clean(v):
    """JSON-safe data: NaN and inf become null (strict JSON parsers reject bare NaN)."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    return v


def dumps(obj, **kw) -> str:
    """json.dumps that writes null for NaN/inf and never emits non-standard JSON."""
    return json.dumps(_clean(json.loads(json.dumps(obj, default=_json_default))), allow_nan=False, **kw)


class StepLog:
    """A driver's log: one row a step (`add`), written to the journal in blocks.

    A block is written once it spans `block_rows` steps (flush_every_s of mission time) and at least
    `min_wall_s` of wall time has passed since the last one (or it holds `max_rows`): a mission in real
    time is written every flush_every_s, a fast simulation in blocks of thousands of rows, whose
    vectorised truth columns cost a few microseconds a row instead of ten (numpy's per-call costs on
    60-row blocks).  fill(rows), if given, completes a block before it is written (the truth columns)."""

    def __init__(
        self, writer: MissionLogWriter, block_rows: int, fill=None, min_wall_s: float = 0.25, max_rows: int = 20_000
    ) -> None:
        import time

        self.writer = writer
        self.block_rows = max(1, int(block_rows))
        self.max_rows = max(self.block_rows, int(max_rows))
        self.fill = fill
        self.min_wall_s = min_wall_s
        self.rows: list[tuple] = []
        self.steps = 0
        self._clock = time.perf_counter
        self._last = self._clock()

    def add(self, row: tuple) -> None:
        """One step's row: logschema.DRIVER_COLUMNS values + the Decision's column fields + (compute_s,)."""
        rows = self.rows
        rows.append(row)
        self.steps += 1
        n = len(rows)
        if n >= self.block_rows and (n >= self.max_rows or self._clock() - self._last >= self.min_wall_s):
            self.flush()

    def flush(self) -> None:
        if self.rows:
            n = len(self.rows)
            block = np.fromiter(chain.from_iterable(self.rows), dtype=float, count=n * N_COLUMNS).reshape(n, -1)
            if self.fill is not None:
                self.fill(block)
            self.writer.write(block)
            self.rows = []
        self._last = self._clock()


class MissionLogWriter:
    """Append-only mission log: `write(rows)` appends a batch and flushes it; `finish()` writes the NetCDF."""

    def __init__(self, logdir: str | Path, meta: dict, *, fsync: bool = False) -> None:
        self.dir = Path(logdir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.fsync = fsync
        self.meta = dict(meta, columns={n: column_attrs(n) for n in NAMES}, **tables())
        (self.dir / "meta.json").write_text(dumps(self.meta, indent=2))
        self._sink = open(self.dir / STREAM, "wb")
        self._events = open(self.dir / EVENTS, "w")
        self._written: list[np.ndarray] = []
        self.rows_written = 0

    def write(self, rows: np.ndarray) -> None:
        """Append rows (n, len(COLUMNS)) to the journal and flush them to the operating system."""
        rows = np.asarray(rows, dtype="<f8")
        if len(rows):
            rows = np.ascontiguousarray(rows)
            self._sink.write(rows.data)
            self._written.append(rows.copy())
            self.rows_written += len(rows)
        self._events.flush()
        self._sink.flush()
        if self.fsync:
            os.fsync(self._sink.fileno())

    def event(self, t: float, code: int, text: str) -> None:
        self._events.write(dumps({"t": t, "code": int(code), "text": text}) + "\n")

    def all_rows(self) -> np.ndarray:
        return np.vstack(self._written) if self._written else np.empty((0, N_COLUMNS))

    def finish(self, end_reason: str, extra_attrs: dict | None = None, extra_meta: dict | None = None) -> Path:
        """Close the stream, complete meta.json and write trajectory.nc; returns its path."""
        self.close()
        self.meta["end_reason"] = end_reason
        self.meta.update(extra_meta or {})
        self.meta.update({k: v for k, v in (extra_attrs or {}).items()})
        (self.dir / "meta.json").write_text(dumps(self.meta, indent=2))
        ds = to_dataset(self.all_rows(), self.meta, events=read_events(self.dir))
        tmp = self.dir / ".trajectory.nc.part"
        with NETCDF_LOCK:  # HDF5 is not thread-safe: a fleet's vehicles finish in their own threads
            ds.to_netcdf(tmp, engine="netcdf4")
        os.replace(tmp, self.dir / "trajectory.nc")
        return self.dir / "trajectory.nc"

    def close(self) -> None:
        if not self._sink.closed:
            self._sink.close()
            self._events.close()

    def __enter__(self) -> MissionLogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ------------------------------------------------------------------------------------------ reading
def _read_stream(path: Path, columns: list[str]) -> np.ndarray:
    """The journal's rows; a row cut short by a crash is dropped with a warning."""
    if columns != list(NAMES):
        raise InputError(
            f"{path}: columns {columns[:4]}... do not match this version's log columns {list(NAMES)[:4]}..."
        )
    data = np.fromfile(path, dtype="<f8")
    whole = len(data) // len(NAMES) * len(NAMES)
    if whole != len(data):
        warnings.warn(f"{path}: dropped a row cut short (the mission stopped while writing)", stacklevel=3)
    return data[:whole].reshape(-1, len(NAMES)).astype(float)


def read_events(logdir: str | Path) -> list[dict]:
    """The events file's records (a line cut short by a crash is dropped)."""
    path = Path(logdir) / EVENTS
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def to_dataset(rows: np.ndarray, meta: dict, events: list[dict] | None = None) -> xr.Dataset:
    """The log as a CF-1.8 trajectory Dataset (dim obs)."""
    data = {}
    for i, name in enumerate(NAMES):
        if name == "time":
            continue
        data[name] = (("obs",), rows[:, i], column_attrs(name))
    ds = xr.Dataset(data, coords={"time": (("obs",), rows[:, 0], column_attrs("time"))})
    ds["lon"].attrs["standard_name"] = "longitude"
    ds["lat"].attrs["standard_name"] = "latitude"
    cfg = meta.get("config", {})
    day = str(cfg.get("data", {}).get("day", "") or "1970-01-01")[:10]
    ds["time"].attrs["standard_name"] = "time"
    ds["time"].attrs["units"] = f"seconds since {day}T00:00:00Z"  # the mission starts at 00:00 UTC of its day
    ds["trajectory"] = ((), 0, {"cf_role": "trajectory_id"})
    delta_ref = cfg.get("control", {}).get("delta_ref")
    ds.attrs.update(
        Conventions="CF-1.8",
        featureType="trajectory",
        title="bloomtrack mission log",
        meta=dumps(meta),
        events=dumps(events or []),
        delta_ref=float(delta_ref) if delta_ref is not None else np.nan,
        dt_s=float(meta.get("dt_s", np.nan)),
        end_reason=str(meta.get("end_reason", "")),
    )
    for key in ("wall_time_s", "steps"):
        if key in meta and meta[key] is not None:
            ds.attrs[key] = meta[key]
    return ds


def read_log(logdir: str | Path) -> xr.Dataset:
    """A mission log as an xarray Dataset (dim obs), from trajectory.nc or, after a crash, the stream."""
    d = Path(logdir)
    nc = d / "trajectory.nc"
    if nc.exists():
        with NETCDF_LOCK, xr.open_dataset(nc, decode_times=False) as ds:  # time stays seconds since the start
            return ds.load()
    meta_path, stream = d / "meta.json", d / STREAM
    if not meta_path.exists() or not stream.exists():
        raise FileNotFoundError(f"{d}: not a mission log (needs trajectory.nc, or meta.json and {STREAM})")
    try:
        meta = json.loads(meta_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{meta_path}: not valid JSON (a mission log's meta.json): {exc}") from None
    meta.setdefault("end_reason", "incomplete: no trajectory.nc (the mission did not finish)")
    return to_dataset(_read_stream(stream, list(meta["columns"])), meta, events=read_events(d))


def log_meta(ds: xr.Dataset) -> dict:
    return json.loads(ds.attrs.get("meta", "{}"))


def log_events(ds: xr.Dataset) -> list[dict]:
    return json.loads(ds.attrs.get("events", "[]"))


def export_log(logdir: str | Path, out: str | Path) -> Path:
    """The log in another format, by out's suffix: .csv (%.17g, doubles round-trip), .parquet or .arrow
    (Arrow IPC file), with the units in the column metadata."""
    ds = read_log(logdir)
    out = Path(out)
    n = ds.sizes["obs"]  # a column a log from before it does not hold is NaN
    cols = [ds[c].values if c in ds else np.full(n, np.nan) for c in NAMES[1:]]
    rows = np.column_stack([ds["time"].values] + cols).reshape(-1, len(NAMES))
    tmp = out.with_name("." + out.name + ".part")
    if out.suffix == ".csv":
        with open(tmp, "w") as f:
            f.write(",".join(NAMES) + "\n")
            fmt = ",".join(["%.17g"] * len(NAMES)) + "\n"
            f.write("".join(fmt % tuple(r) for r in rows.tolist()))
    elif out.suffix in (".parquet", ".arrow"):
        import pyarrow as pa

        fields = [
            pa.field(n, pa.float64(), metadata={k: json.dumps(v) for k, v in column_attrs(n).items()}) for n in NAMES
        ]
        table = pa.table(
            [pa.array(rows[:, i]) for i in range(len(NAMES))],
            schema=pa.schema(fields, metadata={"meta": ds.attrs.get("meta", "{}")}),
        )
        if out.suffix == ".parquet":
            import pyarrow.parquet as pq

            pq.write_table(table, tmp)
        else:
            with pa.ipc.new_file(tmp, table.schema) as w:
                w.write_table(table)
    else:
        raise InputError(f"{out}: unknown export format {out.suffix!r}; expected .csv, .parquet or .arrow")
    os.replace(tmp, out)
    return out
