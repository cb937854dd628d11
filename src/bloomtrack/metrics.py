"""Mission metrics, from a log alone (bloomtrack.missionlog.read_log).

While tracking (phase == track):
- tracking error d - delta_ref with d the true chlorophyll at the vehicle: RMS, mean, p95 and max of |.|;
  also the RMS once settled, from the first crossing of delta_ref on (tracking starts at 0.95
  delta_ref, so the approach to the front is part of the plain RMS)
- gradient angle error between the estimated and the true gradient: median, p95, max (rad) and the share
  below 90 deg, under two named truths: the world's (`gradient_*`: the exact derivative of the surface the
  sensor reads, columns grad_true_*) and the paper's (`gradient_paper_*`: the direction its figures take, the
  grid nodes' central differences bilinearly blended, field.PaperTruth, columns grad_paper_*)
- distance to the delta_ref front: mean and p95 (m)
Over the whole mission: time to reach the front (first step tracking), path length, steps, wall
time and steps per second of wall time.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from .logschema import PHASE

TRACK = PHASE.track


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Unsigned angle (rad) between 2-D vectors row by row; NaN where either is zero or NaN."""
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    dot = np.einsum("ij,ij->i", a, b)
    out = np.abs(np.arctan2(cross, dot))
    bad = ~np.all(np.isfinite(a), axis=1) | ~np.all(np.isfinite(b), axis=1)
    bad |= (np.hypot(*a.T) == 0) | (np.hypot(*b.T) == 0)
    return np.where(bad, np.nan, out)


def settled(err: np.ndarray) -> np.ndarray:
    """The tracking errors from the first crossing of the reference on (sign change or zero); empty if none."""
    finite = np.flatnonzero(np.isfinite(err))
    if finite.size == 0:
        return err[:0]
    first = np.sign(err[finite[0]])
    crossed = np.flatnonzero(np.isfinite(err) & (np.sign(err) != first))
    return err[crossed[0] :] if crossed.size else err[:0]


def _stat(fn, values: np.ndarray) -> float:
    v = values[np.isfinite(values)]
    return float(fn(v)) if v.size else float("nan")


def compute_metrics(ds: xr.Dataset) -> dict:
    """The metrics dict that `bloomtrack report` and `bloomtrack mission` write to metrics.json."""
    phase = ds["phase"].values
    tracking = phase == TRACK
    # the reference in force at each step (the operator may change it), else the log's attribute
    ref = ds["delta_ref"].values if "delta_ref" in ds else np.full(ds.sizes["obs"], float(ds.attrs["delta_ref"]))
    err = ds["chl_true"].values[tracking] - ref[tracking]
    g_est = np.column_stack([ds["grad_est_x"].values, ds["grad_est_y"].values])[tracking]
    g_true = np.column_stack([ds["grad_true_x"].values, ds["grad_true_y"].values])[tracking]
    angle = angle_between(g_est, g_true)
    if "grad_paper_x" in ds:  # logs from before the paper's truth was logged have only the world's
        g_paper = np.column_stack([ds["grad_paper_x"].values, ds["grad_paper_y"].values])[tracking]
        angle_paper = angle_between(g_est, g_paper)
    else:
        angle_paper = np.full(len(g_est), np.nan)
    dist = ds["front_dist"].values[tracking]
    t = ds["time"].values
    xy = np.column_stack([ds["x"].values, ds["y"].values])
    path = float(np.sum(np.hypot(*np.diff(xy, axis=0).T))) if len(xy) > 1 else 0.0
    first_track = np.flatnonzero(tracking)
    wall = float(ds.attrs.get("wall_time_s", np.nan))
    steps = int(ds.sizes["obs"])
    abs_err = np.abs(err)
    return {
        "steps": steps,
        "duration_s": float(t[-1] - t[0]) if steps else 0.0,
        "end_reason": str(ds.attrs.get("end_reason", "")),
        "reached_front": bool(first_track.size > 0),
        "time_to_front_s": float(t[first_track[0]]) if first_track.size else None,
        "tracking_steps": int(tracking.sum()),
        "tracking_rms": _stat(lambda v: np.sqrt(np.mean(v**2)), err),
        "tracking_mean": _stat(np.mean, err),
        "tracking_p95": _stat(lambda v: np.percentile(v, 95), abs_err),
        "tracking_max": _stat(np.max, abs_err),
        "tracking_rms_settled": _stat(lambda v: np.sqrt(np.mean(v**2)), settled(err)),
        "gradient_median_rad": _stat(np.median, angle),
        "gradient_p95_rad": _stat(lambda v: np.percentile(v, 95), angle),
        "gradient_max_rad": _stat(np.max, angle),
        "gradient_below_90deg": _stat(lambda v: np.mean(v < np.pi / 2), angle),
        "gradient_paper_median_rad": _stat(np.median, angle_paper),
        "gradient_paper_p95_rad": _stat(lambda v: np.percentile(v, 95), angle_paper),
        "gradient_paper_max_rad": _stat(np.max, angle_paper),
        "gradient_paper_below_90deg": _stat(lambda v: np.mean(v < np.pi / 2), angle_paper),
        "front_distance_mean_m": _stat(np.mean, dist),
        "front_distance_p95_m": _stat(lambda v: np.percentile(v, 95), dist),
        "front_distance_max_m": _stat(np.max, dist),  # the overshoot of the field trials
        "path_length_m": path,
        "wall_time_s": wall,
        "steps_per_second": steps / wall if wall and np.isfinite(wall) and wall > 0 else float("nan"),
    }
