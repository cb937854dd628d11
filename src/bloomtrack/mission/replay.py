"""The replay driver: recorded messages into a tracker core, and what the core decides on them.

`messages_from_log` turns a mission log back into the messages its core received (the sample, the
fix or its absence, heading and speed, step by step; a fleet vehicle's also what its link gave it, from
the log's link journal); `replay_messages` feeds any message list to a
fresh core.  On its own log a core reproduces its decisions exactly (tests/test_engine.py); on a
vehicle's recording it recomputes what this project's tracker would have decided.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import xarray as xr

from ..logschema import REASON
from .core import Decision, TrackerCore, one_blas_thread
from .fleet_link import known_in_order, read_link_journal
from .messages import Attitude, Fix, Neighbours, Sample, Tick


def messages_from_log(ds: xr.Dataset, link_journal: Path | None = None) -> list:
    """The core's inputs of a logged mission, in order: [Fix], Attitude, Sample (or Tick) per step; for a
    fleet vehicle, with its link journal (fleet.LINK_JOURNAL in its log), first the samples the link
    delivered at that step (Shared) and, when it changed, what it knew of the others (Neighbours)."""
    t = ds["time"].values
    fx, fy = ds["fix_x"].values, ds["fix_y"].values
    h, v = ds["heading"].values, ds["speed"].values
    chl = ds["chl_measured"].values
    no_sample = ds["reason_code"].values == REASON.no_sample
    shared, updates = read_link_journal(link_journal) if link_journal is not None else ({}, {})
    known: dict = {}
    out = []
    for k in range(len(t)):
        tk = float(t[k])
        if link_journal is not None:
            out += shared.get(tk, [])
            if tk in updates:  # the link told the core anew (the core carries them forward in between)
                known.update(updates[tk])
                out.append(Neighbours(tk, known_in_order(known)))
        if math.isfinite(fx[k]):
            out.append(Fix(tk, float(fx[k]), float(fy[k])))
        out.append(Attitude(tk, float(h[k]), float(v[k])))
        out.append(Tick(tk) if no_sample[k] else Sample(tk, float(chl[k])))
    return out


def replay_messages(core: TrackerCore, messages: Iterable) -> list[Decision]:
    """Feed the messages to the core in order; its decisions, one per Sample or Tick, until it ends."""
    decisions = []
    with one_blas_thread():
        for msg in messages:
            d = core.feed(msg)
            if d is not None:
                decisions.append(d)
                if d.done:
                    break
    return decisions


def decisions_table(decisions: list[Decision]) -> np.ndarray:
    """The decisions' numeric fields as an array (n, 24): time, then logschema.DECISION_COLUMNS."""
    return np.array([d[:24] for d in decisions], dtype=float).reshape(-1, 24)
