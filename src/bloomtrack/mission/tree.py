"""The mission behaviour tree (py_trees), as in the paper's BT figure.

    mission tick (Sequence)
    ├── checks (Sequence)
    │   ├── Sanity: NaN, outside the valid range, spike against the running median -> skip the sample;
    │   │           the same reading for stuck_s seconds -> abort "stuck chlorophyll sensor"
    │   ├── Safety: inside the area, not on or too near land, mission time, energy, distance from
    │   │           start, age of the last position fix -> abort with the reason
    │   ├── Estimate: the sample (if it passed sanity) into the filter and the gradient estimator
    │   └── Engagement: engaged once the filtered measurement reaches 0.95 delta_ref with a full
    │                   window; off the front (|filtered - delta_ref| > front_band) for front_lost_s
    │                   -> disengaged, back to the plan, until the front is found again
    └── act (Selector: the first that applies)
        ├── abort (Sequence): an abort reason? -> Emergency: stop, surface, log the reason
        ├── front tracking (Sequence): engaged? -> TrackFront: the seek + follow law
        ├── waypoints (Sequence): a waypoint left? -> GoToWaypoint (or the start bearing)
        └── EndOfPlan: surface at the last point, or return to start first

Every behaviour reads and writes only the blackboard keys it registers.  The mission loop
(bt_simulation.py) writes the inputs, ticks the tree once per sample and reads the decision.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import py_trees
from py_trees.common import Access, Status

from ..control import at_norm

NS = "/mission"


class _Node(py_trees.behaviour.Behaviour):
    reads: tuple[str, ...] = ()
    writes: tuple[str, ...] = ()

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.bb = self.attach_blackboard_client(name=name, namespace=NS)
        for k in self.reads:
            self.bb.register_key(key=k, access=Access.READ)
        for k in self.writes:
            self.bb.register_key(key=k, access=Access.WRITE)


class Sanity(_Node):
    reads = ("t", "chl")
    writes = ("sample_ok", "sample_issue", "sanity_abort")

    def __init__(self, sanity: dict, dt: float) -> None:
        super().__init__("Sanity")
        self.lo, self.hi = sanity["valid_range"]
        self.stuck_steps = max(2, int(round(sanity["stuck_s"] / dt)))
        self.spike_threshold = sanity["spike_threshold"]
        self.recent = deque(maxlen=int(sanity["spike_window"]))
        self.same_count = 0
        self.last = math.nan

    def update(self) -> Status:
        v = self.bb.chl
        self.bb.sanity_abort = ""
        issue = ""
        if not math.isfinite(v):
            issue = "NaN chlorophyll sample skipped"
        elif not self.lo <= v <= self.hi:
            issue = f"chlorophyll {v:.3g} outside the valid range [{self.lo}, {self.hi}] skipped"
        else:
            self.same_count = self.same_count + 1 if v == self.last else 1
            self.last = v
            if self.same_count >= self.stuck_steps:
                self.bb.sanity_abort = "stuck chlorophyll sensor"
            if len(self.recent) >= 5 and abs(v - float(np.median(self.recent))) > self.spike_threshold:
                issue = f"chlorophyll spike {v:.3g} skipped"
            else:
                self.recent.append(v)
        self.bb.sample_ok = issue == ""
        self.bb.sample_issue = issue
        return Status.SUCCESS


class Safety(_Node):
    reads = ("t", "inside_area", "land_distance_m", "energy_wh", "fix_age_s", "distance_from_start_m")
    writes = ("safety_abort",)

    def __init__(self, limits: dict) -> None:
        super().__init__("Safety")
        self.limits = limits

    def update(self) -> Status:
        b, lim = self.bb, self.limits
        reason = ""
        if not b.inside_area:
            reason = "left the operating area"
        elif not math.isfinite(b.land_distance_m):
            reason = "left the data (off the grid)"
        elif b.land_distance_m <= 0.0:
            reason = "on land"
        elif b.land_distance_m < lim["min_land_distance_m"]:
            reason = f"too near land ({b.land_distance_m:.0f} m < {lim['min_land_distance_m']:.0f} m)"
        elif b.t >= lim["max_time_s"]:
            reason = "mission time limit reached"
        elif b.energy_wh >= lim["energy_wh"]:
            reason = "energy budget spent"
        elif b.fix_age_s > lim["max_fix_age_s"]:
            reason = f"no position fix for {b.fix_age_s:.0f} s"
        elif b.distance_from_start_m > lim["max_distance_from_start_m"]:
            reason = "too far from the start"
        b.safety_abort = reason
        return Status.SUCCESS


class Estimate(_Node):
    reads = ("chl", "sample_ok", "nav_xy")
    writes = ("filtered", "gradient")

    def __init__(self, estimator, wma) -> None:
        super().__init__("Estimate")
        self.estimator, self.wma = estimator, wma
        self.filtered = math.nan

    def update(self) -> Status:
        g = None
        if self.bb.sample_ok:
            v = self.bb.chl
            self.filtered = self.wma.update(v) if self.wma is not None else v
            g = self.estimator.update(self.bb.nav_xy, v)
        self.bb.filtered = self.filtered
        self.bb.gradient = g
        return Status.SUCCESS


class Engagement(_Node):
    reads = ("t", "filtered", "gradient")
    writes = ("engaged",)

    def __init__(self, delta_ref: float, engage_fraction: float, limits: dict) -> None:
        super().__init__("Engagement")
        self.delta_ref, self.level = delta_ref, engage_fraction * delta_ref
        self.band, self.lost_s = limits["front_band"], limits["front_lost_s"]
        self.engaged = False
        self.last_on_front = -math.inf
        self.have_gradient = False

    def update(self) -> Status:
        t, f = self.bb.t, self.bb.filtered
        if self.bb.gradient is not None:
            self.have_gradient = True
        if math.isfinite(f) and abs(f - self.delta_ref) <= self.band:
            self.last_on_front = t
        if not self.engaged and self.have_gradient and math.isfinite(f) and f >= self.level:
            self.engaged = True
            self.last_on_front = t
        elif self.engaged and t - self.last_on_front > self.lost_s:
            self.engaged = False            # front lost: back to the plan until it is found again
        self.bb.engaged = self.engaged
        return Status.SUCCESS


class IsSet(_Node):
    """Condition: SUCCESS when any of the given keys holds a non-empty / true value."""

    def __init__(self, name: str, keys: tuple[str, ...]) -> None:
        self.reads = keys
        super().__init__(name)

    def update(self) -> Status:
        return Status.SUCCESS if any(self.bb.get(k) for k in self.reads) else Status.FAILURE


class Emergency(_Node):
    reads = ("sanity_abort", "safety_abort")
    writes = ("branch", "reason", "done", "course")

    def __init__(self) -> None:
        super().__init__("Emergency: stop, surface, log")

    def update(self) -> Status:
        self.bb.reason = f"abort: {self.bb.sanity_abort or self.bb.safety_abort}"
        self.bb.branch = "abort"
        self.bb.done = True
        self.bb.course = math.nan
        return Status.SUCCESS


class TrackFront(_Node):
    reads = ("filtered", "gradient", "heading")
    writes = ("branch", "reason", "done", "course", "seek", "follow", "grad_filtered")

    def __init__(self, law, lowpass, speed_m_s: float) -> None:
        super().__init__("TrackFront")
        self.law, self.lowpass, self.speed = law, lowpass, speed_m_s

    def update(self) -> Status:
        b = self.bb
        g = b.gradient
        b.branch, b.reason, b.done = "track", "", False
        if g is None:        # a skipped sample: hold the course
            b.course, b.seek, b.follow, b.grad_filtered = b.heading, None, None, None
            return Status.RUNNING
        gf = self.lowpass.update(g)
        out = self.law.command(b.filtered, gf, self.speed)
        b.course = math.atan2(out.direction[1], out.direction[0])
        b.seek, b.follow, b.grad_filtered = out.seek, out.follow, np.array(at_norm(gf[0], gf[1], math.hypot(g[0], g[1])))
        return Status.RUNNING


class GoToWaypoint(_Node):
    reads = ("nav_xy",)
    writes = ("branch", "reason", "done", "course", "waypoint")

    def __init__(self, waypoints_xy: list, bearing_rad: float, radius_m: float) -> None:
        super().__init__("GoToWaypoint")
        self.waypoints = list(waypoints_xy)
        self.index = 0
        self.bearing = bearing_rad
        self.radius = radius_m

    def left(self) -> bool:
        return not self.waypoints or self.index < len(self.waypoints)

    def update(self) -> Status:
        b = self.bb
        b.branch, b.reason, b.done = "plan", "", False
        if not self.waypoints:            # a start-and-bearing plan: one open leg
            b.course, b.waypoint = self.bearing, -1
            return Status.RUNNING
        p = np.asarray(b.nav_xy, dtype=float)
        while self.index < len(self.waypoints) and np.hypot(*(self.waypoints[self.index] - p)) <= self.radius:
            self.index += 1
        if self.index >= len(self.waypoints):
            return Status.FAILURE
        w = self.waypoints[self.index]
        b.course, b.waypoint = math.atan2(w[1] - p[1], w[0] - p[0]), self.index
        return Status.RUNNING


class WaypointsLeft(py_trees.behaviour.Behaviour):
    def __init__(self, goto: GoToWaypoint) -> None:
        super().__init__("waypoint left?")
        self.goto = goto

    def update(self) -> Status:
        return Status.SUCCESS if self.goto.left() else Status.FAILURE


class EndOfPlan(_Node):
    reads = ("nav_xy",)
    writes = ("branch", "reason", "done", "course")

    def __init__(self, end_action: str, goto: GoToWaypoint, start_xy) -> None:
        super().__init__(f"EndOfPlan ({end_action})")
        self.end_action, self.goto, self.start_xy = end_action, goto, np.asarray(start_xy, dtype=float)
        self.returning = False

    def update(self) -> Status:
        b = self.bb
        if self.end_action == "return_to_start" and not self.returning:
            self.returning = True
            self.goto.waypoints.append(self.start_xy)   # one more leg; the waypoint branch takes it
            b.branch, b.reason, b.done = "plan", "", False
            b.course = math.atan2(self.start_xy[1] - b.nav_xy[1], self.start_xy[0] - b.nav_xy[0])
            return Status.RUNNING
        b.branch, b.done, b.course = "end", True, math.nan
        b.reason = ("plan complete: returned to the start and surfaced" if self.returning
                    else "plan complete: surfaced at the last waypoint")
        return Status.SUCCESS


def build_tree(*, plan, law, lowpass, estimator, wma, speed_m_s: float, dt: float, engage_fraction: float,
               waypoints_xy, start_xy, bearing_rad: float) -> py_trees.behaviour.Behaviour:
    goto = GoToWaypoint(waypoints_xy, bearing_rad, plan.waypoint_radius_m)
    checks = py_trees.composites.Sequence("checks", memory=False, children=[
        Sanity(plan.sanity, dt), Safety(plan.limits), Estimate(estimator, wma),
        Engagement(plan.delta_ref, engage_fraction, plan.limits)])
    act = py_trees.composites.Selector("act", memory=False, children=[
        py_trees.composites.Sequence("abort", memory=False, children=[
            IsSet("sanity or safety failed?", ("sanity_abort", "safety_abort")), Emergency()]),
        py_trees.composites.Sequence("front tracking", memory=False, children=[
            IsSet("engaged?", ("engaged",)), TrackFront(law, lowpass, speed_m_s)]),
        py_trees.composites.Sequence("waypoints", memory=False, children=[WaypointsLeft(goto), goto]),
        EndOfPlan(plan.end_action, goto, start_xy),
    ])
    return py_trees.composites.Sequence("mission tick", memory=False, children=[checks, act])


def ascii_tree(root) -> str:
    return py_trees.display.ascii_tree(root)
