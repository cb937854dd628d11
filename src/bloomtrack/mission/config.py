"""The mission config: a TOML file, validated with errors that name the key and the offending value.

Defaults are the paper's settings (delta_ref 7.45, alpha_seek 10, alpha_follow 1, 1 m/s, n = 200,
noise 1e-3, filters [0.2, 0.3, 0.5] and 0.97, 1 Hz).  Bearings at this operator-facing edge are
compass degrees (0 = north, 90 = east); inside the library angles are radians from east.
"""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any


class MissionConfigError(ValueError):
    """A mission config that cannot be run; the message names the key and the value."""


_NUM = (int, float)
# section -> key -> (types, default, check or None, what the check wants)
SCHEMA: dict[str, dict[str, tuple]] = {
    "data": {
        "world": (str, "", None, ""),              # chlorophyll NetCDF whose mission day is the world
        "training": (str, "", None, ""),           # NetCDF with the days before (kernel training)
        "day": (str, "", None, ""),                # mission day, ISO
        "days_before": (int, 3, lambda v: v >= 1, ">= 1"),
        "training_points": (int, 1000, lambda v: v >= 10, ">= 10"),
        "training_starts": (int, 4, lambda v: v >= 1, ">= 1"),
        "kernel": (str, "", None, ""),             # a kernel JSON to use instead of training
        "synthetic_seed": (int, 0, None, ""),      # for the built-in scenario
    },
    "start": {
        "lat": (_NUM, float("nan"), lambda v: -90 < v < 90, "a latitude in (-90, 90)"),
        "lon": (_NUM, float("nan"), lambda v: -180 <= v <= 360, "a longitude"),
        "bearing_deg": (_NUM, 90.0, lambda v: 0 <= v < 360, "a compass bearing in [0, 360)"),
    },
    "control": {
        "delta_ref": (_NUM, 7.45, lambda v: v > 0, "> 0"),
        "alpha_seek": (_NUM, 10.0, lambda v: v >= 0, ">= 0"),
        "alpha_follow": (_NUM, 1.0, lambda v: v >= 0, ">= 0"),
        "follow_side": (int, 1, lambda v: v in (1, -1), "+1 or -1"),
        "measurement_weights": (list, [0.2, 0.3, 0.5], lambda v: all(isinstance(w, _NUM) and w >= 0 for w in v),
                                "a list of non-negative numbers ([] turns the filter off)"),
        "gradient_alpha": (_NUM, 0.97, lambda v: 0 <= v < 1, "in [0, 1)"),
        "engage_fraction": (_NUM, 0.95, lambda v: 0 < v <= 1, "in (0, 1]"),
    },
    "estimator": {
        "kind": (str, "gp", lambda v: v in ("gp", "lsq"), "'gp' or 'lsq'"),
        "window": (int, 200, lambda v: v >= 3, ">= 3"),
        "lsq_window": (int, 20, lambda v: v >= 3, ">= 3"),
    },
    "sensor": {
        "noise_std": (_NUM, 1e-3, lambda v: v >= 0, ">= 0"),
        "rate_hz": (_NUM, 1.0, lambda v: 0 < v <= 100, "in (0, 100]"),
        "gps_noise_m": (_NUM, 0.0, lambda v: v >= 0, ">= 0"),
    },
    "vehicle": {
        "kind": (str, "kinematic", lambda v: v in ("kinematic", "auv3dof"), "'kinematic' or 'auv3dof'"),
        "model": (str, "sam", lambda v: v in ("sam", "remus100"), "'sam' or 'remus100' (for auv3dof)"),
        "substep_hz": (_NUM, 10.0, lambda v: 10 <= v <= 200, "in [10, 200] (RK4 substeps of auv3dof)"),
        "carrot_m": (_NUM, 0.0, lambda v: v >= 0, ">= 0 (0: the model's default)"),
        "speed_m_s": (_NUM, 1.0, lambda v: 0 < v <= 10, "in (0, 10]"),
        "max_turn_rate_deg_s": (_NUM, 0.0, lambda v: v >= 0, ">= 0 (0: unlimited)"),
    },
    "stop": {
        "duration_s": (_NUM, 86_400.0, lambda v: v > 0, "> 0"),
        "max_lat": (_NUM, float("nan"), None, ""),
        "min_lat": (_NUM, float("nan"), None, ""),
        "max_lon": (_NUM, float("nan"), None, ""),
        "min_lon": (_NUM, float("nan"), None, ""),
        "on_leaving_data": (bool, True, None, ""),
    },
    "trial": {     # the field-trial world: the map shrunk by `scale` about `origin`, placed at the start
        "enabled": (bool, False, None, ""),
        "scale": (_NUM, 100.0, lambda v: v > 0, "> 0"),
        "origin_lat": (_NUM, float("nan"), None, ""),     # NaN: the map's south-west corner
        "origin_lon": (_NUM, float("nan"), None, ""),
        "anchor_lat": (_NUM, float("nan"), None, ""),     # the scaled-map point the start maps to
        "anchor_lon": (_NUM, float("nan"), None, ""),
    },
    "environment": {
        "current_m_s": (_NUM, 0.0, lambda v: v >= 0, ">= 0"),
        "current_bearing_deg": (_NUM, 0.0, lambda v: 0 <= v < 360, "a compass bearing in [0, 360) it flows towards"),
        "tidal_period_s": (_NUM, 0.0, lambda v: v >= 0, ">= 0 (0: a steady current)"),
    },
    "run": {
        "seed": (int, 0, None, ""),
        "flush_every_s": (_NUM, 60.0, lambda v: 0 < v <= 60, "in (0, 60]"),
        "fsync": (bool, False, None, ""),
    },
}


def defaults() -> dict[str, dict[str, Any]]:
    return {sec: {k: copy.deepcopy(spec[1]) for k, spec in keys.items()} for sec, keys in SCHEMA.items()}


def _type_ok(value, types) -> bool:
    if types is _NUM:
        return isinstance(value, _NUM) and not isinstance(value, bool)
    if types is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, types)


def validate(raw: dict, source: str = "config") -> dict[str, dict[str, Any]]:
    """Merge raw over the defaults, checking every section, key, type and range."""
    cfg = defaults()
    for sec, keys in raw.items():
        if sec not in SCHEMA:
            raise MissionConfigError(f"{source}: unknown section [{sec}]; known: {', '.join(SCHEMA)}")
        if not isinstance(keys, dict):
            raise MissionConfigError(f"{source}: [{sec}] must be a table; got {keys!r}")
        for key, value in keys.items():
            if key not in SCHEMA[sec]:
                raise MissionConfigError(f"{source}: unknown key {sec}.{key} = {value!r}; known in [{sec}]: "
                                         f"{', '.join(SCHEMA[sec])}")
            types, _, check, wants = SCHEMA[sec][key]
            if not _type_ok(value, types):
                want = "a number" if types is _NUM else types.__name__
                raise MissionConfigError(f"{source}: {sec}.{key} = {value!r} has the wrong type; expected {want}")
            if check is not None and not check(value):
                raise MissionConfigError(f"{source}: {sec}.{key} = {value!r} is out of range; expected {wants}")
            cfg[sec][key] = float(value) if types is _NUM else value
    return cfg


def parse_override(text: str) -> tuple[str, str, Any]:
    """'section.key=value' (value in TOML syntax, bare words as strings) -> (section, key, value)."""
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise MissionConfigError(f"--set {text!r}: expected SECTION.KEY=VALUE, e.g. estimator.kind=lsq")
    lhs, rhs = text.split("=", 1)
    sec, key = lhs.strip().split(".", 1)
    try:
        value = tomllib.loads(f"v = {rhs.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = rhs.strip()
    return sec, key, value


def load_config(path: str | Path | None = None, overrides: list[str] | None = None) -> dict[str, dict[str, Any]]:
    """Read and validate a mission TOML (None: defaults only), then apply --set overrides."""
    raw: dict = {}
    source = "defaults"
    if path is not None:
        path = Path(path)
        source = str(path)
        if not path.exists():
            raise MissionConfigError(f"{path}: no such mission config")
        try:
            raw = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise MissionConfigError(f"{path}: not valid TOML: {exc}") from None
    for text in overrides or []:
        sec, key, value = parse_override(text)
        raw.setdefault(sec, {})[key] = value
    return validate(raw, source)
