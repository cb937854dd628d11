"""The tracker core: the software that would run on the vehicle.  Messages in, one decision per step out.

Inputs (messages.py): a chlorophyll sample (with the position it was taken at, or the core's own
navigation position), a position fix or its absence, the vehicle's heading and speed (for dead
reckoning), and operator commands.  Output: a `Decision` per step: branch and phase, commanded
course, speed and waypoint, the gradient estimate used, the seek and follow components, the reason
code of the step.  The core never sees the true field; it does not know whether its world is
simulated, recorded or real.  Drivers (simulate.py, replay, live.py) feed it and apply its decisions.

One step (`step`), at the sample rate:
  navigation     the fix if it is consistent with dead reckoning, else dead reckoning on heading and speed
  sanity         NaN, out-of-range and spike samples are skipped; a reading stuck for stuck_s aborts
  estimate       weighted moving average of the sample; the gradient estimator (GP or LSQ); with
                 control.measurement = "estimate" the filtered measurement is then the estimator's value
  engagement     engaged once the filtered measurement reaches engage_fraction * delta_ref with a
                 gradient; off the front (|filtered - delta_ref| > front_band) for front_lost_s -> back to the plan
  safety         operating area, chart (off it, on land, too near land), energy, fix age, distance from
                 start; limits that end the mission as planned: time, latitude/longitude bounds
  tree           the behaviour tree (tree.py) selects a behaviour from these verdicts (its leaves hold them)
  decide         the selected behaviour's command (behaviours.py: Seek inside FollowPlan, TrackFront, Hold,
                 Surface), then the fleet's rules on it (separation, spacing along the front): course,
                 speed, waypoint; the step's events gathered in one StepEvents
The tree is ticked when one of the verdicts it reads changes (and at the first step): it is a
function of them, so the branch is the same as ticking every step, at a fraction of the cost
(a py_trees tick of this tree is about 100-150 us, a whole step of the core about 40 us plus the estimator's 20-30;
`tick_every_step=True` ticks anyway, and a test checks both give the same decisions).
"""

from __future__ import annotations

import copy
import itertools
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from ..control import FrontTrackingLaw, GradientKalman, LowPassGradient, WeightedMovingAverage
from ..geo import LocalFrame
from ..logschema import BRANCH, PHASE, REASON
from .behaviours import (  # noqa: F401 - crab_course: the tracker's steering, imported from here by its users
    FollowPlan,
    Hold,
    LeaveLoop,
    Observation,
    Seek,
    Steering,
    StepEvents,
    Surface,
    TrackFront,
    crab_course,
)
from .config import MissionConfig, MissionConfigError
from .messages import Attitude, Command, Fix, Neighbours, Sample, Shared, Tick, WaypointAck

NAN = math.nan
BRANCH_CODE = vars(BRANCH)  # branch name -> its log code
NAV_TEXT = {
    REASON.gps_fix_rejected_dead_reckoning: "GPS fix rejected (jump): dead reckoning",
    REASON.no_gps_fix_dead_reckoning: "no GPS fix: dead reckoning",
}
WP_ACK_WARN_S = 10.0  # unacknowledged waypoints for longer than this: logged (the abort is limits.max_wp_ack_s)
_CORE_IDS = itertools.count()


def one_blas_thread():
    """The context every driver steps the core in: one BLAS thread.  The GP's 200 x 200 factorisations
    gain nothing from threads, and one thread makes the decisions the same bit for bit in every driver
    (threaded BLAS sums in another order)."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


PREDICT_MAX_S = 300.0  # a neighbour's position is carried forward at most this long after its last fix


def carried_forward(last: Sequence[tuple], t: float) -> tuple[tuple, tuple]:
    """Each neighbour's position at t, carried forward from its last fix at its velocity then (dead reckoning
    over the link's delay and losses, for at most PREDICT_MAX_S), and the fix's age (s).  last: (t_fix, x, y,
    vx, vy) of each."""
    ages, positions = [], []
    for t1, x, y, vx, vy in last:
        age = min(max(t - t1, 0.0), PREDICT_MAX_S)
        ages.append(age)
        positions.append((x + vx * age, y + vy * age))
    return tuple(positions), tuple(ages)


def follow_side_away(x: float, y: float, gx: float, gy: float, neighbours: list[tuple[float, float]]) -> int:
    """The law's follow side whose follow direction R(side x 90 deg) g leads away from the nearest of the
    neighbours (fleet.follow_away); 0 when that neighbour lies straight up or down the gradient."""
    nx, ny = min(neighbours, key=lambda p: math.hypot(p[0] - x, p[1] - y))
    towards = -gy * (nx - x) + gx * (ny - y)  # R(+90 deg) g . (neighbour - here)
    return 0 if towards == 0 or not math.isfinite(towards) else (-1 if towards > 0 else 1)


def along_across(gx: float, gy: float, cov: tuple[float, float, float]) -> tuple[float, float]:
    """Standard deviations of a gradient estimate along and across its own direction, from its covariance."""
    n = math.hypot(gx, gy)
    if not n > 0:
        return NAN, NAN
    ux, uy = gx / n, gy / n
    c00, c01, c11 = cov
    along = ux * ux * c00 + 2 * ux * uy * c01 + uy * uy * c11
    across = uy * uy * c00 - 2 * ux * uy * c01 + ux * ux * c11
    return math.sqrt(max(along, 0.0)), math.sqrt(max(across, 0.0))


def bearing_to_math_rad(bearing_deg: float) -> float:
    """Compass bearing (0 = north, clockwise) -> math angle (0 = east, counter-clockwise), radians."""
    return math.radians(90.0 - bearing_deg)


class Decision(NamedTuple):
    """What the core decided in one step.  The fields from nav_x to delta_ref are log columns (logschema)."""

    t: float
    nav_x: float
    nav_y: float
    fix_age: float
    chl_filtered: float
    grad_raw_x: float
    grad_raw_y: float
    grad_est_x: float
    grad_est_y: float
    grad_std_along: float
    grad_std_across: float
    seek_x: float
    seek_y: float
    follow_x: float
    follow_y: float
    course: float  # rad, counter-clockwise from east; NaN: none (stopped)
    speed_cmd: float  # m/s
    wp_x: float  # the commanded waypoint (m); NaN: none
    wp_y: float
    phase: int
    branch: int
    reason_code: int
    energy_wh: float
    delta_ref: float
    done: bool  # the mission is over (abort or end): the vehicle stops and surfaces
    detail: str  # the text of the step's reason ("" for none)
    # the step's other events, (code, text) each, that came with reason_code: operator commands, a return to
    # the front, the waypoint acks' warning; a driver logs each (the log keeps every event, not one a step)
    also: tuple = ()

    @property
    def numeric(self) -> tuple:
        """The log-column fields, in logschema.DECISION_COLUMNS order."""
        return self[1:24]

    @property
    def events(self) -> tuple[tuple[int, str], ...]:
        """Every event of the step, (code, text) each: its reason, then the others that came with it (none
        without a reason code)."""
        return ((self.reason_code, self.detail), *self.also) if self.reason_code else ()


# ------------------------------------------------------------------------------------------ the checks
class Navigator:
    """Position by a Kalman filter per axis on (position, drift): dead reckoning on heading and speed
    predicts, each GPS fix corrects, the drift (an unknown current, a speed bias) is learned from the
    fixes.  What the vehicle's navigation filter does (SAM fuses its DVL/IMU dead reckoning with GPS):
    the track stays smooth where the fixes are noisy, and with exact fixes (gps_noise_m = 0) the
    position is the fix.  A fix further than gps_jump_m from the prediction is rejected.

    Process noise: dead reckoning's velocity error (5 % of the speed + 1 cm/s) and a drift that wanders
    by 2 mm/s per sqrt(s); measurement noise: the GPS's std (sensor.gps_noise_m)."""

    def __init__(self, start_xy: tuple[float, float], gps_jump_m: float, gps_std_m: float = 0.0) -> None:
        self.x, self.y = float(start_xy[0]), float(start_xy[1])
        self.jump_m = float(gps_jump_m)
        self.r2 = float(gps_std_m) ** 2
        self.fix_age = 0.0
        self.last_t: float | None = None
        self.cx = self.cy = 0.0  # the drift estimate (m/s)
        self._P = [self.r2, 0.0, 0.01]  # per axis: var(p), cov(p, c), var(c); the same for both axes

    @property
    def position_std_m(self) -> float:
        return math.sqrt(max(self._P[0], 0.0))

    def update(self, t: float, fix: tuple[float, float] | None, heading: float, speed: float) -> int:
        """Advance to time t; returns the navigation reason code (0: the fix was taken)."""
        first = self.last_t is None
        dt = 0.0 if first else t - self.last_t
        self.last_t = t
        pp, pc, cc = self._P
        if first:
            dr_x, dr_y = self.x, self.y
        else:
            h = heading if math.isfinite(heading) else 0.0
            s = speed if math.isfinite(speed) else 0.0
            dr_x = self.x + dt * (s * math.cos(h) + self.cx)
            dr_y = self.y + dt * (s * math.sin(h) + self.cy)
            qp = (0.05 * s + 0.01) ** 2 * dt
            pp, pc, cc = pp + 2 * dt * pc + dt * dt * cc + qp, pc + dt * cc, cc + 4e-6 * dt
        if fix is not None and (first or math.hypot(fix[0] - dr_x, fix[1] - dr_y) <= self.jump_m):
            if first:
                self.x, self.y = float(fix[0]), float(fix[1])
            else:
                S = pp + self.r2
                k0, k1 = (pp / S, pc / S) if S > 0 else (1.0, 0.0)
                nx, ny = fix[0] - dr_x, fix[1] - dr_y
                self.x, self.y = (float(fix[0]), float(fix[1])) if k0 == 1.0 else (dr_x + k0 * nx, dr_y + k0 * ny)
                self.cx += k1 * nx
                self.cy += k1 * ny
                pp, pc, cc = (1 - k0) * pp, (1 - k0) * pc, cc - k1 * pc
            self._P = [pp, pc, cc]
            self.fix_age = 0.0
            return 0
        self._P = [pp, pc, cc]
        self.x, self.y = dr_x, dr_y
        self.fix_age += dt
        return REASON.gps_fix_rejected_dead_reckoning if fix is not None else REASON.no_gps_fix_dead_reckoning

    def peek(self, t: float, fix: tuple[float, float] | None, heading: float, speed: float) -> tuple[float, float]:
        """The position update(t, fix, heading, speed) would give, leaving this filter as it is."""
        probe = copy.copy(self)  # update rebinds every field (_P to a new list), so a shallow copy is enough
        probe.update(t, fix, heading, speed)
        return probe.x, probe.y


class SampleSanity:
    """Skips NaN, out-of-range and spike samples; a reading that does not change for stuck_s aborts."""

    def __init__(
        self, valid_range: tuple[float, float], stuck_s: float, spike_window: int, spike_threshold: float, dt_s: float
    ) -> None:
        self.lo, self.hi = valid_range
        self.stuck_steps = max(2, int(round(stuck_s / dt_s)))
        self.spike_threshold = spike_threshold
        self.recent: deque[float] = deque(maxlen=int(spike_window))
        self.same_count = 0
        self.last = NAN
        self.stuck = False

    def check(self, v: float) -> tuple[int, str]:
        """(reason code, text): 0 and '' when the sample is good."""
        if not math.isfinite(v):
            return REASON.nan_sample_skipped, "NaN chlorophyll sample skipped"
        if not self.lo <= v <= self.hi:
            return REASON.out_of_range_sample_skipped, (
                f"chlorophyll {v:.3g} outside the valid range [{self.lo}, {self.hi}] skipped"
            )
        self.same_count = self.same_count + 1 if v == self.last else 1
        self.last = v
        if self.same_count >= self.stuck_steps:
            self.stuck = True
        recent = self.recent
        if len(recent) >= 5:
            s = sorted(recent)
            n = len(s)
            median = s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])
            if abs(v - median) > self.spike_threshold:
                return REASON.spike_sample_skipped, f"chlorophyll spike {v:.3g} skipped"
        recent.append(v)
        return 0, ""


class Engagement:
    """Front tracking engages once filtered >= engage_fraction * delta_ref with a gradient (near_only: once
    filtered is within (1 - engage_fraction) delta_ref of delta_ref, from either side: inside the bloom it
    waits for the front); it is lost after front_lost_s off the front band (None: never).  enabled=False (a
    survey, plan.track_front = false) never engages."""

    def __init__(
        self,
        delta_ref: float,
        engage_fraction: float,
        front_band: float,
        front_lost_s: float | None,
        near_only: bool = False,
        enabled: bool = True,
    ) -> None:
        self.engage_fraction = engage_fraction
        self.near_only = near_only
        self.enabled = enabled
        self.band = front_band
        self.lost_s = math.inf if front_lost_s is None else front_lost_s
        self.set_reference(delta_ref)
        self.engaged = False
        self.have_gradient = False
        self.last_on_front = -math.inf

    def set_reference(self, delta_ref: float) -> None:
        self.delta_ref = delta_ref
        self.level = self.engage_fraction * delta_ref

    def update(self, t: float, filtered: float, gradient: bool) -> int:
        if gradient:
            self.have_gradient = True
        on = math.isfinite(filtered)
        if on and abs(filtered - self.delta_ref) <= self.band:
            self.last_on_front = t
        if not self.engaged and self.enabled:
            near = abs(filtered - self.delta_ref) <= self.delta_ref - self.level if self.near_only else True
            if self.have_gradient and on and filtered >= self.level and near:
                self.engaged = True
                self.last_on_front = t
                return REASON.front_engaged
        elif t - self.last_on_front > self.lost_s:
            self.engaged = False
            return REASON.front_lost
        return 0


class Safety:
    """The limits: aborts (area, chart, land, energy, fix age, distance) and planned ends (time, bounds)."""

    def __init__(self, cfg: MissionConfig, chart, start_xy: tuple[float, float]) -> None:
        lim = cfg.limits
        self.lim = lim
        self.chart = chart
        self.start = start_xy
        self.area = None
        if len(cfg.plan.area):
            import numpy as np
            from matplotlib.path import Path as Polygon

            self.area = Polygon(np.asarray(cfg.plan.area, dtype=float))
        self.bounds = [
            (name, getattr(lim, name), name.endswith("lat"), name.startswith("max"))
            for name in ("max_lat", "min_lat", "max_lon", "min_lon")
            if getattr(lim, name) is not None
        ]
        self.need_lonlat = bool(self.bounds) or self.area is not None or chart is not None
        self.land_m = NAN

    def abort(
        self, t: float, x: float, y: float, lon: float, lat: float, fix_age: float, energy: float, sample_age: float
    ) -> tuple[int, str]:
        lim = self.lim
        if self.area is not None and not self.area.contains_point((lon, lat)):
            return REASON.left_operating_area, "left the operating area"
        if self.chart is not None:
            d = self.land_m = self.chart.distance_to_land(lon, lat)
            if not math.isfinite(d):
                return REASON.off_the_chart, "left the chart (off the data's grid)"
            if d <= 0.0:
                return REASON.on_land, "on land"
            if d < lim.min_land_distance_m:
                return REASON.too_near_land, f"too near land ({d:.0f} m < {lim.min_land_distance_m:.0f} m)"
        if lim.energy_wh is not None and energy >= lim.energy_wh:
            return REASON.energy_spent, "energy budget spent"
        if fix_age > lim.max_fix_age_s:
            return REASON.no_position_fix, f"no position fix for {fix_age:.0f} s"
        if sample_age > lim.max_sample_gap_s:
            return REASON.no_sample_timeout, f"no chlorophyll sample for {sample_age:.0f} s"
        if (
            lim.max_distance_from_start_m is not None
            and math.hypot(x - self.start[0], y - self.start[1]) > lim.max_distance_from_start_m
        ):
            return REASON.too_far_from_start, "too far from the start"
        return 0, ""

    def end(self, t: float, lon: float, lat: float) -> tuple[int, str]:
        if t >= self.lim.max_time_s:
            return REASON.time_limit, f"time limit reached (limits.max_time_s = {self.lim.max_time_s:g})"
        for name, value, is_lat, is_max in self.bounds:
            v = lat if is_lat else lon
            if (v >= value) if is_max else (v <= value):
                return REASON.stop_bound, f"reached limits.{name} = {value:g}"
        return 0, ""


class Progress:
    """No-progress check: the vehicle circling (a closed contour smaller than its turns, a loop of the
    plan).  Every 10 s the position is kept for the last `window_s`; the vehicle circles when it is back,
    for the `returns`-th time in the window, at a spot: within max(25 m, 10 s of travel) of positions it
    held in as many separate passes before (passes apart by more than 60 s; the last 120 s not counted).
    An out-and-back leg passes each spot twice, a U-turn of the front once or twice
    (tests/test_engine.py)."""

    def __init__(self, window_s: float | None, returns: int, speed_m_s: float) -> None:
        self.window_s = window_s
        self.returns = int(returns)
        self.radius = max(25.0, 10.0 * speed_m_s)
        # the kept positions, oldest first, in [lo, hi) of three arrays (numpy: a check is a few array
        # operations over the window, not a Python loop over it); checks are 10 s apart, so this is room enough
        cap = int(window_s / 10.0) + 4 if window_s is not None else 1
        self._t, self._x, self._y = np.empty(cap), np.empty(cap), np.empty(cap)
        self._lo = self._hi = 0
        self._next = -math.inf
        self.loop_since_s = -math.inf

    def update(self, t: float, x: float, y: float) -> str:
        """'' or the reason text when the vehicle circles."""
        if self.window_s is None or t < self._next:
            return ""
        self._next = t + 10.0
        lo, hi = self._lo, self._hi
        lo += int(np.searchsorted(self._t[lo:hi], t - self.window_s, side="left"))  # older than the window: gone
        cut = lo + int(np.searchsorted(self._t[lo:hi], t - 120.0, side="right"))  # the last 120 s not counted
        dx, dy = self._x[lo:cut] - x, self._y[lo:cut] - y
        near = self._t[lo:cut][dx * dx + dy * dy <= self.radius * self.radius]
        passes = int(np.count_nonzero(np.diff(near, prepend=-math.inf) > 60.0))  # visits apart by more than 60 s
        if hi == len(self._t):  # at the arrays' end: the kept ones (at most window_s / 10 + 1) to the front
            n = hi - lo
            for a in (self._t, self._x, self._y):
                a[:n] = a[lo:hi]
            lo, hi = 0, n
        self._t[hi], self._x[hi], self._y[hi] = t, x, y
        self._lo, self._hi = lo, hi + 1
        if passes + 1 >= self.returns:
            self.loop_since_s = float(near[-1])  # the last pass before this one: the loop began there
            n = passes + 1
            nth = f"{n}{'th' if 10 <= n % 100 <= 20 else {1: 'st', 2: 'nd', 3: 'rd'}.get(n % 10, 'th')}"
            return f"no progress: back at the same spot for the {nth} time in {self.window_s:.0f} s (circling)"
        return ""

    def loop_centre(self) -> tuple[float, float]:
        """The mean of the positions kept since the last pass before the one that closed the loop: its centre."""
        lo, hi = self._lo, self._hi
        lo += int(np.searchsorted(self._t[lo:hi], self.loop_since_s, side="left"))
        return float(np.mean(self._x[lo:hi])), float(np.mean(self._y[lo:hi]))

    def reset(self) -> None:
        """Forget the positions kept (a loop left: what follows is a new track)."""
        self._lo = self._hi = 0
        self._next = -math.inf


class Route:
    """The plan's legs in metres: waypoints in order, or one open leg: on the start bearing, or (with a
    seek target, the nearest point of the prior front) towards it and then along the estimated gradient."""

    def __init__(
        self,
        waypoints_xy: list[tuple[float, float]],
        bearing_rad: float,
        radius_m: float,
        seek_target: tuple[float, float] | None = None,
        seek_radius_m: float = 300.0,
    ) -> None:
        self.waypoints = list(waypoints_xy)
        self.index = 0
        self.bearing = bearing_rad
        self.radius = radius_m
        self.seek_target = seek_target
        self.seek_radius = seek_radius_m
        self.at_prior = seek_target is None  # reached the prior front's point (or there is none)

    @property
    def left(self) -> bool:
        return not self.waypoints or self.index < len(self.waypoints)

    def advance(self, x: float, y: float) -> None:
        w = self.waypoints
        while self.index < len(w) and math.hypot(w[self.index][0] - x, w[self.index][1] - y) <= self.radius:
            self.index += 1

    def course(self, x: float, y: float) -> tuple[float, float, float]:
        """(course, waypoint x, waypoint y) towards the current waypoint; on an open leg the bearing, or the
        prior front's point until it is reached."""
        if not self.waypoints:
            t = self.seek_target
            if t is not None and not self.at_prior:
                if math.hypot(t[0] - x, t[1] - y) <= self.seek_radius:
                    self.at_prior = True
                else:
                    return math.atan2(t[1] - y, t[0] - x), t[0], t[1]
            return self.bearing, NAN, NAN
        wx, wy = self.waypoints[min(self.index, len(self.waypoints) - 1)]
        return math.atan2(wy - y, wx - x), wx, wy


def _finite_positive(value, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise MissionConfigError(f"{name} = {value!r}: expected a number") from None
    if not math.isfinite(v) or v <= 0:
        raise MissionConfigError(f"{name} = {value!r}: expected a finite number > 0")
    return v


# ------------------------------------------------------------------------------------------ the core
class WaypointAcks:
    """A live vehicle's waypoint acknowledgements: the newest waypoint it took, the newest sent, a warning given.
    A vehicle that never acknowledges (a simulation, SAM's recorded topics) is never overdue."""

    def __init__(self) -> None:
        self.acked_t: float | None = None
        self.sent_t: float | None = None
        self.warned = False

    def took(self, wp_t: float) -> None:
        self.acked_t = wp_t if self.acked_t is None else max(self.acked_t, wp_t)

    def unacknowledged_s(self, t: float) -> float:
        """How long the vehicle has left waypoints unacknowledged: since the newest one it took, while a
        newer one is out (0 when it never acknowledged any)."""
        if self.acked_t is None or self.sent_t is None or self.sent_t <= self.acked_t:
            return 0.0
        return t - self.acked_t

    def change(self, t: float) -> tuple[int, str] | None:
        """A warning once unacknowledged waypoints pass WP_ACK_WARN_S, and a note when acks come back."""
        age = self.unacknowledged_s(t)
        if age > WP_ACK_WARN_S and not self.warned:
            self.warned = True
            return REASON.waypoints_unacknowledged, f"waypoints not acknowledged for {age:.0f} s: still sending"
        if age <= WP_ACK_WARN_S and self.warned:
            self.warned = False
            return REASON.waypoints_acknowledged_again, "the vehicle acknowledges waypoints again"
        return None


class GradientFilter:
    """The gradient filter on each step's estimate: the Kalman filter (control.gradient_filter = "kalman", with
    the kernel's increments and the estimator's gradient covariance), or the paper's low-pass (eq. 14)."""

    def __init__(self, ctl, covariance=None, kernel=None) -> None:
        self.kalman = None
        self.lowpass = LowPassGradient(ctl.gradient_alpha)
        if ctl.gradient_filter == "kalman":
            if kernel is None:
                raise MissionConfigError("control.gradient_filter = 'kalman' needs the field's kernel (its increments)")
            self.kalman = GradientKalman(kernel.variance, kernel.lengthscales, ctl.kalman_inflation)
        self._covariance = covariance  # () -> the estimate's (var gx, cov, var gy)
        self._last_xy: tuple[float, float] | None = None

    def update(self, x: float, y: float, gx: float, gy: float) -> tuple[float, float]:
        if self.kalman is not None:
            last = self._last_xy
            ds = 0.0 if last is None else math.hypot(x - last[0], y - last[1])
            self._last_xy = (x, y)
            return self.kalman.update_xy(gx, gy, self._covariance(), ds)
        return self.lowpass.update_xy(gx, gy)


class SeekSetup(NamedTuple):
    """How the mission starts (seek_setup): its route, the previous days' knowledge the seek uses, the first
    course."""

    route: Route
    prior_field: object  # the previous days' smoothed log mean whose gradient the seek follows, or None
    prior_from_start: bool  # plan.seek = "prior_gradient": that gradient from the start
    late_s: float | None  # plan.seek_prior_gradient_after_s while a prior_front seek's switch is pending
    heading0: float  # the first course, math convention rad
    guided: bool  # a seek with prior knowledge (a prior front's point or the prior field)


def seek_setup(cfg: MissionConfig, frame: LocalFrame, prior, start_xy: tuple[float, float]) -> SeekSetup:
    """The route from the plan (waypoints, or the start bearing), toward the prior front's nearest point when the
    plan has no waypoints and plan.seek = "prior_front"; the prior field for the "prior_gradient"/"prior_front"
    seeks (from the start, or from the prior front's point on when the front was not met before it)."""
    sx, sy = start_xy
    wps = [tuple(float(v) for v in frame.to_xy(lon, lat)) for lon, lat in cfg.plan.waypoints]
    target = None
    front = getattr(prior, "front", None)
    if not wps and cfg.plan.seek == "prior_front" and front:
        verts = np.vstack([np.asarray(line, dtype=float) for line in front])
        k = int(np.argmin(np.hypot(verts[:, 0] - sx, verts[:, 1] - sy)))
        target = (float(verts[k, 0]), float(verts[k, 1]))
    route = Route(
        wps, bearing_to_math_rad(cfg.start.bearing_deg), cfg.plan.waypoint_radius_m, target, cfg.plan.seek_radius_m
    )
    seeks_prior = cfg.plan.seek in ("prior_gradient", "prior_front")
    prior_field = getattr(prior, "field", None) if not wps and seeks_prior else None
    from_start = cfg.plan.seek == "prior_gradient"
    late_s = cfg.plan.seek_prior_gradient_after_s if prior_field is not None and not from_start else None
    heading0 = (
        route.course(sx, sy)[0]
        if (wps and math.hypot(wps[0][0] - sx, wps[0][1] - sy) > 1.0) or target is not None
        else route.bearing
    )
    return SeekSetup(route, prior_field, from_start, late_s, heading0, target is not None or prior_field is not None)


class TrackerCore:
    """Everything the vehicle runs: navigation, checks, estimator, filters, law and the behaviour tree.

    cfg: the mission config (its control, limits, sanity, plan, start, vehicle speed, sensor rate);
    estimator: a gradient estimator (estimators.py); chart: a LandChart or None; frame: the local frame.
    autostart: start at once (simulation and replay); else the core waits for an operator 'start'.
    """

    def __init__(
        self,
        cfg: MissionConfig,
        estimator,
        chart,
        frame: LocalFrame,
        *,
        autostart: bool = True,
        tick_every_step: bool = False,
        kernel=None,
        prior=None,
    ) -> None:
        """prior: what the seek knows of the previous days (pipeline.Prior: their front, or their smoothed log
        mean); None or empty: the start bearing."""
        from . import tree

        if cfg.start.lon is None or cfg.start.lat is None:
            raise MissionConfigError("the mission needs a start: start.lat and start.lon (or plan.start)")
        self.cfg = cfg
        self.frame = frame
        self.estimator = estimator
        self.neighbours: tuple[tuple, ...] = ()  # the others' last fixes as (t_fix, x, y, vx, vy) (set_neighbours)
        self._neighbour_reach: tuple[tuple[float, float, float], ...] = ()  # (x, y, r): nothing to do beyond r of it
        from ..moving import drift_of

        # the field's drift as the tracker knows it (None: a frozen field), with its current forecast
        current = getattr(prior, "current", None)  # (estimator.field_current_file, read by the pipeline)
        self._drift = drift_of(cfg.estimator, (current,) if current is not None else ())
        self.chart = chart
        ctl = cfg.control
        self.delta_ref = ctl.delta_ref
        self.law = FrontTrackingLaw(ctl.alpha_seek, ctl.alpha_follow, ctl.delta_ref, ctl.follow_side)
        self._follow_away = cfg.fleet.follow_away  # until the first engagement (fleet.follow_away)
        self.wma = WeightedMovingAverage(ctl.measurement_weights) if ctl.measurement_weights else None
        self._measure_estimate = ctl.measurement == "estimate"
        if self._measure_estimate and not callable(getattr(estimator, "value", None)):
            raise MissionConfigError(
                f"control.measurement = 'estimate' needs an estimator with a value at the vehicle (GP, LSQ); "
                f"{type(estimator).__name__} has none"
            )
        self._covariance = getattr(estimator, "covariance", None)
        self.gradient_filter = GradientFilter(ctl, self._covariance, kernel)
        self._set_position_noise = getattr(estimator, "set_position_noise", None)
        sx, sy = frame.to_xy(cfg.start.lon, cfg.start.lat)
        self.start_xy = (float(sx), float(sy))
        setup = seek_setup(cfg, frame, prior, self.start_xy)
        self.route = setup.route
        self._prior_field = setup.prior_field
        self._late_s = setup.late_s
        self.heading0 = setup.heading0
        self.nav = Navigator(self.start_xy, cfg.sanity.gps_jump_m, cfg.sensor.gps_noise_m)
        self.sanity = SampleSanity(
            cfg.sanity.valid_range, cfg.sanity.stuck_s, cfg.sanity.spike_window, cfg.sanity.spike_threshold, cfg.dt_s
        )
        self.engagement = Engagement(
            ctl.delta_ref,
            ctl.engage_fraction,
            cfg.limits.front_band,
            cfg.limits.front_lost_s,
            near_only=self._prior_field is not None,
            enabled=cfg.plan.track_front,
        )
        self.safety = Safety(cfg, chart, self.start_xy)
        self.progress_check = Progress(cfg.limits.no_progress_s, cfg.limits.no_progress_returns, cfg.vehicle.speed_m_s)
        self.loops_left = cfg.limits.loop_escapes  # closed contours the tracker may still leave (LeaveLoop)
        self._prior_front = getattr(prior, "front", None)  # the previous days' front (LeaveLoop's course)
        self.speed = cfg.vehicle.speed_m_s
        self.lookahead_m = cfg.vehicle.carrot_m or 10.0 * self.speed
        self.energy_wh = 0.0
        self.filtered = NAN
        self.course = self.heading0
        self.state = "running" if autostart else "waiting"  # waiting | running | paused
        self.operator_abort = ""
        self.abort_text = ""
        self.end_text = ""
        self.end_code = 0
        self.abort_code = 0
        self.done = False
        self.tick_every_step = tick_every_step
        # the behaviours (behaviours.py) the tree's leaves select, one object each with its own state
        guided = setup.guided
        self.seek = Seek(self.route, cfg.plan, self._prior_field, setup.prior_from_start, self) if guided else None
        self.track = TrackFront(self, self.speed, ctl, self._drift)
        self.leave = LeaveLoop(ctl.leave_loop, ctl.leave_loop_m)
        self.behaviours = {
            "leave": self.leave,
            "track": self.track,
            "plan": FollowPlan(self.route, self.seek),
            "hold": Hold("hold"),
            "idle": Hold("idle"),
            "abort": Surface("abort", lambda: self._surface_reason("abort")),
            "end": Surface("end", lambda: self._surface_reason("end")),
        }
        self.ns = f"/tracker{next(_CORE_IDS)}"
        self.tree = tree.build(self.ns, cfg.plan.end_action, self.route, self.start_xy, self.behaviours)
        self.bb = tree.TreeInputs(self.ns)
        self._inputs: tuple | None = None
        self.branch = "idle"
        self.active = self.behaviours["idle"]  # the behaviour the tree selected (its first tick is at the first step)
        self._tree_code, self._tree_reason = 0, ""
        self.ticks = 0
        self._pending_fix: tuple[float, float] | None = None
        self._heading = NAN
        self._speed = NAN
        self._events: list[tuple[float, int, str]] = []
        self._last_t: float | None = None
        self._speed_cmd = 0.0
        self._last_sample_t: float | None = None
        self.acks = WaypointAcks()

    # ----------------------------------------------------------------------------- messages
    def feed(self, msg) -> Decision | None:
        """One message: a Sample or Tick makes a step (returns its Decision); Fix, Attitude, Command, WaypointAck
        and a fleet link's Shared and Neighbours return None."""
        if isinstance(msg, Sample):
            pos = None if math.isnan(msg.x) else (msg.x, msg.y)
            fix, self._pending_fix = self._pending_fix, None
            return self.step(msg.t, msg.value, fix, self._heading, self._speed, pos)
        if isinstance(msg, Tick):
            fix, self._pending_fix = self._pending_fix, None
            return self.step(msg.t, None, fix, self._heading, self._speed)
        if isinstance(msg, Fix):
            self._pending_fix = (msg.x, msg.y)
        elif isinstance(msg, Attitude):
            self._heading, self._speed = msg.heading_rad, msg.speed_m_s
        elif isinstance(msg, Command):
            self.command(msg)
        elif isinstance(msg, WaypointAck):
            self.acks.took(msg.wp_t)
        elif isinstance(msg, Shared):
            self.receive_sample(msg.sample_t, msg.x, msg.y, msg.value)
        elif isinstance(msg, Neighbours):
            self.set_neighbours(msg.last)
        else:
            raise TypeError(f"TrackerCore.feed: not a message: {msg!r}")
        return None

    def receive_sample(self, t: float, x: float, y: float, value: float) -> None:
        """Another vehicle's sample (taken at t, at x, y): into the estimator's window, no step."""
        if not (math.isfinite(value) and self.cfg.sanity.valid_range[0] <= value <= self.cfg.sanity.valid_range[1]):
            return
        if self._drift is not None:
            dx, dy, _, _ = self._drift.at(t)
            x, y = x - dx, y - dy
        self.estimator.receive(x, y, value)

    def set_neighbours(self, last: Sequence[tuple[float, float, float, float, float]]) -> None:
        """The other vehicles' last fixes as the link delivered them: (t_fix, x, y, vx, vy) each (mission time, m in
        this frame, their velocity over their last batch, m/s).  At each step the core carries them forward
        (carried_forward) for spacing and separation, and keeps clear of the fixes themselves too (an estimate
        carried over a delayed link can be wrong where a vehicle turned), fleet.separation_growth_m_s farther
        out for every second since the fix."""
        self.neighbours = tuple(tuple(kn) for kn in last)
        fl = self.cfg.fleet
        keep_m = fl.min_separation_m + fl.separation_margin_m + fl.separation_growth_m_s * PREDICT_MAX_S
        base_m = max(fl.spacing_m, keep_m if fl.min_separation_m > 0 else 0.0)
        # beyond base + its speed x PREDICT_MAX_S of its fix, neither a neighbour's fix nor its position carried
        # forward is inside spacing_m or the largest keep-out (with a margin for rounding): _fleet_adjust's
        # answer there is to change nothing
        self._neighbour_reach = tuple(
            (x, y, (base_m + math.hypot(vx, vy) * PREDICT_MAX_S) * (1.0 + 1e-9) + 1e-6) for _, x, y, vx, vy in last
        )

    def _fleet_adjust(
        self, t: float, x: float, y: float, course: float, speed: float, fx: float, fy: float, tracking: bool
    ):
        """Minimum separation (steer straight away from a vehicle, its estimated position now or its last fix,
        nearer than fleet.min_separation_m + separation_margin_m + separation_growth_m_s x the fix's age) and,
        while tracking, spacing along the front (fx, fy: the follow direction): a neighbour ahead nearer than
        fleet.spacing_m slows this vehicle, one behind speeds it up.  Returns (course, speed, too_close)."""
        for nx, ny, reach in self._neighbour_reach:
            if math.hypot(nx - x, ny - y) <= reach:
                break
        else:
            return course, speed, False  # every neighbour too far to matter (set_neighbours)
        fl = self.cfg.fleet
        positions, ages = carried_forward(self.neighbours, t)
        near, near_d = None, math.inf  # the nearest point inside its keep-out: (dx, dy), distance
        if fl.min_separation_m > 0:
            keep_m, growth = fl.min_separation_m + fl.separation_margin_m, fl.separation_growth_m_s
            fixes = [kn[1:3] for kn in self.neighbours]
            for points in (positions, fixes):  # vehicle j's keep-out for both of its points
                for (nx, ny), age in zip(points, ages):
                    dx, dy = nx - x, ny - y
                    d = math.hypot(dx, dy)
                    if d < keep_m + growth * age and d < near_d:
                        near, near_d = (dx, dy), d
        if near is not None:
            return math.atan2(-near[1], -near[0]), speed, True
        fn = math.hypot(fx, fy) if tracking and math.isfinite(fx) else 0.0
        factor = 0.0
        for nx, ny in positions if fn > 0 else ():
            dx, dy = nx - x, ny - y
            d = math.hypot(dx, dy)
            if d < fl.spacing_m:
                ahead = (dx * fx + dy * fy) / fn
                factor += (-1.0 if ahead > 0 else 1.0) * (1.0 - d / fl.spacing_m)
        if factor:
            speed *= min(max(1.0 + fl.spacing_gain * factor, 0.5), 1.5)
        return course, speed, False

    def navigation_position(
        self, t: float, fix: tuple[float, float] | None, heading: float, speed: float
    ) -> tuple[float, float]:
        """Where step(t, ..., fix, heading, speed) will place the vehicle (its navigation), before that step.
        A field trial's virtual sensor reads its map there, as on SAM: its sampler knows no other position."""
        return self.nav.peek(t, fix, heading, speed)

    def progress(self, t: float) -> float:
        """How far the mission is towards its nearest planned end (0..1): time, or a latitude/longitude bound."""
        frac = t / self.cfg.limits.max_time_s
        if self.safety.bounds:
            lon0, lat0 = self.cfg.start.lon, self.cfg.start.lat
            lon, lat = self.frame.to_lonlat_scalar(self.nav.x, self.nav.y)
            for _, value, is_lat, _ in self.safety.bounds:
                v, v0 = (lat, lat0) if is_lat else (lon, lon0)
                if value != v0:
                    frac = max(frac, (v - v0) / (value - v0))
        return min(max(frac, 0.0), 1.0)

    def close(self) -> None:
        """Release the tree's blackboard keys."""
        self.bb.release()

    def command(self, cmd: Command) -> tuple[bool, str]:
        """Apply an operator command at once (the next step acts on it); returns (accepted, text)."""
        ok, text = self._apply(cmd)
        code = (
            REASON.operator_refused
            if not ok
            else {
                "start": REASON.operator_start,
                "pause": REASON.operator_pause,
                "resume": REASON.operator_resume,
                "abort": REASON.operator_abort,
                "set_plan": REASON.operator_plan,
            }.get(cmd.kind, REASON.operator_set)
        )
        self._events.append((cmd.t, code, text))
        return ok, text

    def _apply(self, cmd: Command) -> tuple[bool, str]:
        kind, v = cmd.kind, cmd.value
        if self.done:
            return False, f"{kind} refused: the mission is over"
        if kind == "start":
            if self.state != "waiting":
                return False, "start refused: the mission is already started"
            self.state = "running"
            return True, "operator: start"
        if kind == "pause":
            if self.state != "running":
                return False, f"pause refused: the mission is {self.state}"
            self.state = "paused"
            return True, "operator: pause (hold position)"
        if kind == "resume":
            if self.state != "paused":
                return False, f"resume refused: the mission is {self.state}"
            self.state = "running"
            return True, "operator: resume"
        if kind == "abort":
            self.operator_abort = "operator abort"
            return True, "operator: abort"
        try:
            if kind == "set_delta_ref":
                d = _finite_positive(v, "delta_ref")
                self.delta_ref = d
                self.law = replace(self.law, delta_ref=d)
                self.engagement.set_reference(d)
                self.track.return_xy = None  # that was the old level's front
                return True, f"operator: delta_ref = {d:g}"
            if kind == "set_gains":
                if not isinstance(v, dict) or not v or set(v) - {"alpha_seek", "alpha_follow"}:
                    return False, f"set_gains refused: expected {{alpha_seek, alpha_follow}}; got {v!r}"
                gains = {k: _finite_positive(x, k) for k, x in v.items()}
                self.law = replace(self.law, **gains)
                return True, "operator: " + ", ".join(f"{k} = {x:g}" for k, x in gains.items())
            if kind == "set_plan":
                return self._set_plan(v)
        except MissionConfigError as exc:
            return False, f"{kind} refused: {exc}"
        return False, f"unknown command {kind!r}"

    def _set_plan(self, waypoints) -> tuple[bool, str]:
        from .plan import PlanError, validate_route, with_route

        try:
            pts = [(float(w[0]), float(w[1])) for w in waypoints]
            if not pts or not all(math.isfinite(c) for p in pts for c in p):
                raise ValueError
        except (TypeError, ValueError, IndexError):
            return False, f"set_plan refused: expected a list of [lon, lat]; got {waypoints!r}"
        new = with_route(self.cfg, waypoints=pts)
        if self.chart is not None:
            try:
                here = self.frame.to_lonlat_scalar(self.nav.x, self.nav.y)  # the first leg starts where it is
                validate_route(new, self.chart, "set_plan", here)
            except PlanError as exc:
                return False, f"set_plan refused: {exc}"
        self.cfg = new
        self.route.waypoints[:] = [tuple(float(c) for c in self.frame.to_xy(lon, lat)) for lon, lat in pts]
        self.route.index = 0
        self._inputs = None  # re-tick: the route changed
        return True, f"operator: new plan of {len(pts)} waypoint(s)"

    # ----------------------------------------------------------------------------- the step
    def step(
        self,
        t: float,
        chl: float | None,
        fix: tuple[float, float] | None = None,
        heading: float = NAN,
        speed: float = NAN,
        sample_xy: tuple[float, float] | None = None,
    ) -> Decision:
        """One step at time t (s): chl the sample (None: no sample), fix the position fix (None: none),
        heading and speed for dead reckoning, sample_xy where the sample was taken (None: here).
        sense -> check -> decide (the tree's behaviour, then the fleet's rules) -> the Decision."""
        if self.done:
            raise RuntimeError("TrackerCore.step after the mission ended")
        events = StepEvents()
        if self._last_t is not None:  # energy of the interval just flown, at the speed commanded for it
            self.energy_wh += self.cfg.limits.power_w(self._speed_cmd) * (t - self._last_t) / 3600.0
        self._last_t = t
        # sense: navigation, the sample's sanity, the estimator
        nav_code = self.nav.update(t, fix, heading, speed)
        x, y = self.nav.x, self.nav.y
        have_grad, gx, gy = self._sense(t, chl, x, y, sample_xy, events)
        if nav_code:
            events.set(nav_code, NAV_TEXT[nav_code])
        # check: the front (engagement, the fleet's follow side, a late seek), the limits; the tree when they change
        eng = self.engagement.update(t, self.filtered, have_grad)
        if eng or self._late_s is not None:
            self._check_front(t, x, y, eng, have_grad, gx, gy, events)
        if self.leave.ends(x, y):  # the loop left: back to the front (the tree's next tick)
            self.track.return_xy = None  # that was the loop's
        self._check_limits(t, x, y, events)
        branch = self._tick(x, y)
        # decide: the active behaviour's command, then the fleet's rules on it
        sa = sc = NAN
        if have_grad and self._covariance is not None:
            sa, sc = along_across(gx, gy, self._covariance())
        obs = Observation(t, x, y, self.filtered, have_grad, gx, gy, sc, self.course, self.gradient_filter.update)
        cmd = self.active.command(obs, events)  # the behaviour the tree's leaf selected
        if cmd.done:
            self.done = True
        elif branch in ("track", "plan", "leave") and self.neighbours:
            self._fleet_rule(cmd, obs, branch == "track", events)
        if branch != "track":  # a return goes on only while tracking: after a pause or a lost front, it is a new one
            self.track.returning = False
        if not cmd.done and not math.isfinite(cmd.wp_x):  # the carrot along the course
            cmd.wp_x, cmd.wp_y = (
                x + self.lookahead_m * math.cos(cmd.course),
                y + self.lookahead_m * math.sin(cmd.course),
            )
        self.course = cmd.course
        self._speed_cmd = self.speed if math.isnan(cmd.speed) else cmd.speed
        if not cmd.done and math.isfinite(cmd.wp_x):
            self.acks.sent_t = t
        if ack := self.acks.change(t):
            events.also.append(ack)
        events.also += [(c, text) for _, c, text in self._events]  # the operator's commands, in the order they came
        self._events.clear()
        if events.also and not events.code:
            (events.code, events.detail), events.also = events.also[0], events.also[1:]
        (sx, sy), (fx, fy) = cmd.seek, cmd.follow
        return Decision(
            t, x, y, self.nav.fix_age, self.filtered, gx, gy, cmd.ex, cmd.ey, sa, sc, sx, sy, fx, fy,
            self.course, self._speed_cmd, cmd.wp_x, cmd.wp_y, PHASE.track if branch == "track" else PHASE.seek,
            BRANCH_CODE[branch], events.code, self.energy_wh, self.delta_ref, cmd.done, events.detail,
            tuple(events.also),
        )  # fmt: skip

    def _sense(self, t: float, chl, x: float, y: float, sample_xy, events: StepEvents) -> tuple[bool, float, float]:
        """The sample's sanity, the filtered measurement and the estimator's step: (have_grad, gx, gy)."""
        if self._last_sample_t is None:
            self._last_sample_t = t
        if chl is None:
            events.set(REASON.no_sample, "no chlorophyll sample")
            return False, NAN, NAN
        self._last_sample_t = t
        events.set(*self.sanity.check(chl))
        if events.code:
            return False, NAN, NAN
        self.filtered = self.wma.update(chl) if self.wma is not None else chl
        px, py = sample_xy if sample_xy is not None else (x, y)
        if self._set_position_noise is not None:  # the navigation filter's position std (NIGP)
            self._set_position_noise(self.nav.position_std_m)
        if self._drift is not None:  # the estimator works in the drifting field's frame
            ddx, ddy, _, _ = self._drift.at(t)
            px, py = px - ddx, py - ddy
        est = self.estimator.step(px, py, chl)
        if est is None:
            return False, NAN, NAN
        if self._measure_estimate:
            self.filtered = self.estimator.value()
        return True, est[0], est[1]

    def _check_front(
        self, t: float, x: float, y: float, eng: int, have_grad: bool, gx: float, gy: float, events
    ) -> None:
        """What engagement found (eng: front engaged / lost), the fleet's follow side at the first engagement, and
        a prior_front seek that has met nothing near delta_ref by plan.seek_prior_gradient_after_s."""
        filtered = self.filtered
        if eng:
            events.offer(eng, "front engaged" if eng == REASON.front_engaged else "front lost: back to the plan")
        if eng == REASON.front_engaged and self._follow_away and self.neighbours and have_grad:
            self._follow_away = False
            side = follow_side_away(x, y, gx, gy, carried_forward(self.neighbours, t)[0])
            if side:
                self.law = replace(self.law, follow_side=side)
                if events.code == REASON.front_engaged:
                    events.detail = (
                        f"front engaged: following it with follow side {side:+d}, away from the nearest vehicle"
                    )
        if self._late_s is not None:
            near = abs(filtered - self.delta_ref) <= self.cfg.limits.front_band  # the seek is where the front is
            if near or eng == REASON.front_engaged or self.route.at_prior:
                self._late_s = None
            elif t >= self._late_s:
                late_s, self._late_s = self._late_s, None
                if self.seek is not None:
                    self.seek.late = True
                events.offer(
                    REASON.seek_prior_gradient,
                    f"nothing near delta_ref by {late_s:g} s: the previous days' smoothed gradient",
                )

    def _check_limits(self, t: float, x: float, y: float, events: StepEvents) -> None:
        """The abort verdict (sanity, operator, no progress, acknowledgements, safety) and the planned end;
        circling while tracking with limits.loop_escapes left is no abort: the loop is left (_leave_loop)."""
        safety = self.safety
        lon = lat = NAN
        if safety.need_lonlat:
            lon, lat = self.frame.to_lonlat_scalar(x, y)
        circling = self.progress_check.update(t, x, y)
        if circling and self.branch == "track" and self.loops_left > 0:
            self._leave_loop(x, y, events)
            circling = ""
        if self.sanity.stuck:
            self.abort_code, self.abort_text = REASON.stuck_sensor, "stuck chlorophyll sensor"
        elif self.operator_abort:
            self.abort_code, self.abort_text = REASON.operator_abort, self.operator_abort
        elif circling:
            n = self.cfg.limits.loop_escapes
            left = f" (after leaving {n} closed contour{'s' * (n > 1)})" if n and self.branch == "track" else ""
            self.abort_code, self.abort_text = REASON.no_progress, circling + left
        elif (unacked := self.acks.unacknowledged_s(t)) > (self.cfg.limits.max_wp_ack_s or math.inf):
            self.abort_code, self.abort_text = (
                REASON.waypoint_ack_timeout,
                f"waypoints not acknowledged for {unacked:.0f} s",
            )
        else:
            self.abort_code, self.abort_text = safety.abort(
                t, x, y, lon, lat, self.nav.fix_age, self.energy_wh, t - self._last_sample_t
            )
        self.end_code, self.end_text = safety.end(t, lon, lat)

    def _leave_loop(self, x: float, y: float, events: StepEvents) -> None:
        """Circling while tracking: LeaveLoop on the course control.leave_loop gives, the circling check anew."""
        ctl, n = self.cfg.control, self.cfg.limits.loop_escapes
        centre = self.progress_check.loop_centre()
        self.leave.start(x, y, centre, self.track.follow_xy, self._prior_front, self.route.bearing)
        self.loops_left -= 1
        self.progress_check.reset()
        how = {"away": "away from its centre", "prior_front": "along the prior front", "plan": "on the plan's bearing"}
        events.add(
            REASON.leave_loop,
            f"closed contour (circling while tracking): leaving it {how[ctl.leave_loop]} for {ctl.leave_loop_m:g} m "
            f"({n - self.loops_left} of {n})",
        )

    def _tree_inputs(self) -> tuple:
        """The verdicts the tree reads (tree.TreeInputs.write)."""
        return self.abort_text, self.end_text, self.state, self.leave.active, self.engagement.engaged, self.route.left

    def _tick(self, x: float, y: float) -> str:
        """The tree, ticked when its inputs change (and at the first step): the active branch's name."""
        self.route.advance(x, y)
        inputs = self._tree_inputs()
        if inputs != self._inputs or self.tick_every_step:
            self._inputs = inputs
            self.bb.write(*inputs)
            self.tree.tick_once()
            self.ticks += 1
            self.branch, self.active, self._tree_code, self._tree_reason = self.bb.read()
            if self._tree_inputs() != self._inputs:  # the tree changed the route: tick next step
                self._inputs = None
        return self.branch

    def _surface_reason(self, branch: str) -> tuple[int, str]:
        """Why the mission ends: the abort's verdict, the limit reached, or the plan's end (the tree's)."""
        if branch == "abort":
            return self.abort_code, f"abort: {self.abort_text}"
        if self.end_code:
            return self.end_code, self.end_text
        return self._tree_code, self._tree_reason

    def _fleet_rule(self, cmd: Steering, obs: Observation, tracking: bool, events: StepEvents) -> None:
        """Minimum separation and spacing along the front (_fleet_adjust) on a behaviour's command: steering
        away replaces its course (and, on the plan, its waypoint by the carrot)."""
        fx, fy = cmd.follow if tracking else (NAN, NAN)
        c, speed, close = self._fleet_adjust(obs.t, obs.x, obs.y, cmd.course, self.speed, fx, fy, tracking)
        cmd.speed = speed
        if close:
            cmd.course = c
            cmd.wp_x = cmd.wp_y = NAN
            events.offer(REASON.vehicle_too_close, "another vehicle too close: steering away")
