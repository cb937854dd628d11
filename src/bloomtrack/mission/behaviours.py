"""The ways the tracker core commands the vehicle, one small object each, run by the behaviour tree's leaves.

Each behaviour has `command(obs, events) -> Steering`: from what the core knows this step (`Observation`: the
navigation position, the filtered measurement, the gradient estimate and its filtered direction on request,
the time) to the step's course, speed and waypoint, with its events added to the step's `StepEvents`.  A
behaviour owns its own state (a return point, a seek course).  Fleet rules (separation, spacing along the
front) are one step applied after the behaviour (`FleetRule`), not branches inside it.  The py_trees tree
(tree.py) selects the behaviour; the core runs the selected one every step until the tree's next tick.

    Seek         the open leg before the front is met: to the prior front's point, then along the prior's
                 (or the estimate's) gradient, zig-zagging while the estimate is blind across the track
    FollowPlan   towards the plan's current waypoint (an open leg: its bearing, or Seek with prior knowledge)
    TrackFront   the seek + follow law (paper eq. 12); beyond control.return_band, back to the front
                 return_ahead_m along it from where it was last on it; crabbing against a known drift
    LeaveLoop    a closed contour (circling while tracking): one course for control.leave_loop_m, then the front
    Hold         before the operator's start, or paused: speed 0, here
    Surface      abort or a planned end: stop and surface
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..control import at_norm
from ..logschema import REASON

NAN = math.nan


class StepEvents:
    """The events of one step: the reason (code, text) that the log's row carries, and the others that came
    with it (Decision.also).  `set` overrides the reason, `offer` gives one only if the step has none yet,
    `add` gives one, or keeps it beside the reason if the step has one."""

    __slots__ = ("code", "detail", "also")

    def __init__(self) -> None:
        self.code, self.detail = 0, ""
        self.also: list[tuple[int, str]] = []

    def set(self, code: int, detail: str) -> None:
        self.code, self.detail = code, detail

    def offer(self, code: int, detail: str) -> None:
        if not self.code:
            self.code, self.detail = code, detail

    def add(self, code: int, detail: str) -> None:
        if self.code:
            self.also.append((code, detail))
        else:
            self.code, self.detail = code, detail


@dataclass(slots=True)
class Steering:
    """A behaviour's answer: course (rad, counter-clockwise from east; NaN: none), speed (m/s), waypoint (m;
    NaN: the carrot along the course), the filtered gradient at the raw norm (ex, ey), the law's seek and
    follow components, done (the mission is over: stop and surface)."""

    course: float
    speed: float  # NaN: the cruise speed (vehicle.speed_m_s)
    wp_x: float = NAN
    wp_y: float = NAN
    ex: float = NAN
    ey: float = NAN
    seek: tuple[float, float] = (NAN, NAN)
    follow: tuple[float, float] = (NAN, NAN)
    done: bool = False


@dataclass(slots=True)
class Observation:
    """What the core knows this step, for the behaviour: time, navigation position, the filtered measurement,
    the estimator's gradient this step (have_grad, gx, gy; its along/across std), the course held, and the
    gradient filter (`unit_gradient()`: runs the core's filter once, when a behaviour asks for it)."""

    t: float
    x: float
    y: float
    filtered: float
    have_grad: bool
    gx: float
    gy: float
    across_std: float
    course: float
    filter: object = field(repr=False, default=None)  # (x, y, gx, gy) -> the filtered unit direction
    unit: tuple[float, float] | None = field(repr=False, default=None)

    def unit_gradient(self) -> tuple[float, float]:
        """The filtered direction of this step's gradient (the core's low-pass or Kalman filter, updated once)."""
        if self.unit is None:
            self.unit = self.filter(self.x, self.y, self.gx, self.gy)
        return self.unit


class Hold:
    """Before the operator's start ("idle") or paused ("hold"): speed 0, the waypoint here."""

    def __init__(self, branch: str) -> None:
        self.branch = branch

    def command(self, obs: Observation, events: StepEvents) -> Steering:
        return Steering(obs.course, 0.0, obs.x, obs.y)


class Surface:
    """Abort or a planned end: stop and surface; the step's reason is the abort's, the limit's or the plan's.
    reason() -> (code, text) of why, given by the core (its verdicts) or the tree (the plan's end)."""

    def __init__(self, branch: str, reason) -> None:
        self.branch, self.reason = branch, reason

    def command(self, obs: Observation, events: StepEvents) -> Steering:
        events.set(*self.reason())
        return Steering(NAN, 0.0, done=True)


class Seek:
    """The open leg before the front is found (plan.seek with prior knowledge): towards the prior front's
    nearest point; from there, along the gradient of the previous days' smoothed log mean at the vehicle (up
    it below delta_ref, down it above; on the last such course where it has none).  Without that prior field
    (a field trial): from the prior point along the filtered gradient (the direction to the front as the
    vehicle measures it) once the estimate can see across the track (its across-track std under 0.3 of its
    norm), else on the last such course.  Within zigzag_within_m of the prior point, while the estimate is
    blind across the track, a zig-zag of +-zigzag_deg, so that the first estimate is not blind.  With
    plan.seek = "prior_gradient": along the prior field's gradient from the start; switched to it late
    (`late = True`, plan.seek_prior_gradient_after_s) when nothing came near delta_ref."""

    def __init__(self, route, plan, prior_field, from_start: bool, reference) -> None:
        self.route, self.plan = route, plan
        self.prior_field, self.from_start = prior_field, from_start
        self.reference = reference  # its delta_ref: the one in force (the operator may change it)
        self.late = False
        self.course: float | None = None

    def steer(self, obs: Observation, course: float, have_grad: bool, gx: float, gy: float) -> float:
        """The seek's course, from the route's (course); gx, gy: the filtered gradient at the raw norm."""
        route, plan, filtered = self.route, self.plan, obs.filtered
        if self.prior_field is not None and (self.from_start or route.at_prior or self.late):
            px, py = self.prior_field.gradient((obs.x, obs.y))
            if math.isfinite(filtered) and math.isfinite(px) and math.hypot(px, py) > 0:
                sign = 1.0 if filtered < self.reference.delta_ref else -1.0
                self.course = math.atan2(sign * py, sign * px)
            return self.course if self.course is not None else course
        g = math.hypot(gx, gy) if have_grad else 0.0
        sees = have_grad and obs.across_std < 0.3 * g
        if route.at_prior:
            if sees:
                sign = 1.0 if filtered < self.reference.delta_ref else -1.0
                self.course = math.atan2(sign * gy, sign * gx)
                return self.course
            course = self.course if self.course is not None else course
        target = route.seek_target
        near = route.at_prior or math.hypot(target[0] - obs.x, target[1] - obs.y) <= plan.zigzag_within_m
        if plan.zigzag_deg > 0 and near and not sees:
            side = 1.0 if int(obs.t // (0.5 * plan.zigzag_period_s)) % 2 == 0 else -1.0
            course += side * math.radians(plan.zigzag_deg)
        return course


class FollowPlan:
    """Towards the plan's current waypoint; an open leg on the start bearing, or with prior knowledge (a seek
    target or the prior field, and no waypoints) the Seek."""

    branch = "plan"

    def __init__(self, route, seek: Seek | None) -> None:
        self.route, self.seek = route, seek

    @property
    def seeking(self) -> bool:
        return self.seek is not None and not self.route.waypoints

    def command(self, obs: Observation, events: StepEvents) -> Steering:
        at_prior = self.route.at_prior  # as the step began: route.course may reach the prior point now
        course, wx, wy = self.route.course(obs.x, obs.y)
        ex = ey = NAN
        if self.seeking:
            if obs.have_grad and at_prior:
                ux, uy = obs.unit_gradient()
                ex, ey = at_norm(ux, uy, math.hypot(obs.gx, obs.gy))
            course = self.seek.steer(obs, course, obs.have_grad, ex, ey)
            wx = NAN
        return Steering(course, NAN, wx, wy, ex, ey)


class TrackFront:
    """The seek + follow law on the filtered gradient (paper eq. 12), crabbing against a drift the tracker knows
    of; beyond control.return_band of delta_ref, the bearing to the point return_ahead_m along the front from
    where the measurement was last within the band (kept in the drifting field's own frame)."""

    branch = "track"

    def __init__(self, owner, speed_m_s: float, control, drift) -> None:
        self.owner = owner  # its law and delta_ref: the ones in force (the operator and the fleet change them)
        self.speed, self.band, self.ahead_m = speed_m_s, control.return_band, control.return_ahead_m
        self.drift = drift
        self.return_xy: tuple[float, float] | None = None  # the point to return to
        self.returning = False
        self.follow_xy = (NAN, NAN)  # the law's last follow direction (LeaveLoop's "prior_front" keeps to it)

    def command(self, obs: Observation, events: StepEvents) -> Steering:
        x, y, t, filtered = obs.x, obs.y, obs.t, obs.filtered
        band, delta_ref = self.band, self.owner.delta_ref
        back = band is not None and abs(filtered - delta_ref) > band
        course = obs.course
        ex = ey = sx = sy = fx = fy = NAN
        if obs.have_grad:
            ux, uy = obs.unit_gradient()
            ex, ey = at_norm(ux, uy, math.hypot(obs.gx, obs.gy))
            dx, dy, sx, sy, fx, fy = self.owner.law.command_xy(filtered, ux, uy)
            self.follow_xy = (fx, fy)
            course = math.atan2(dy, dx) if self.drift is None else crab_course(dx, dy, self.speed, self.drift.at(t)[2:])
        ddx = ddy = 0.0  # the point is kept in the field's own frame: a drifting field carries it along
        if band is not None and self.drift is not None:
            ddx, ddy, _, _ = self.drift.at(t)
        if band is not None and not back:  # on the front: the point to come back to, ahead along it
            n_follow = math.hypot(fx, fy)
            if n_follow > 0:  # (NaN when there is no gradient: the point stays)
                self.return_xy = (x + self.ahead_m * fx / n_follow - ddx, y + self.ahead_m * fy / n_follow - ddy)
            elif self.return_xy is None:
                self.return_xy = (x - ddx, y - ddy)
        if back and self.return_xy is not None:  # off the front: back to it, ahead of where it was last on it
            bx, by = self.return_xy[0] + ddx, self.return_xy[1] + ddy
            if math.hypot(bx - x, by - y) > 1e-6:
                course = math.atan2(by - y, bx - x)
            if not self.returning:
                text = f"{filtered - delta_ref:+.2f} mg m-3 off delta_ref: back to the front"
                events.add(REASON.return_to_front, text)
        self.returning = back and self.return_xy is not None
        return Steering(course, NAN, NAN, NAN, ex, ey, (sx, sy), (fx, fy))


class LeaveLoop:
    """A closed contour left (limits.loop_escapes): the vehicle circled while tracking, on an island of the
    level set or a loop of its own (the no-progress check).  It holds one course (leave_course) for
    distance_m of travel; then the tree hands it back to the front (TrackFront, or the plan if the front was
    lost meanwhile), which it re-engages further on."""

    branch = "leave"

    def __init__(self, how: str, distance_m: float) -> None:
        self.how, self.distance_m = how, distance_m  # control.leave_loop, control.leave_loop_m
        self.course = NAN
        self.from_xy = (NAN, NAN)
        self.active = False  # a leave under way

    def start(self, x: float, y: float, centre: tuple, follow: tuple, front: list | None, bearing: float) -> None:
        """Leave the loop from (x, y) on the course `how` gives (leave_course)."""
        self.from_xy, self.active = (x, y), True
        self.course = leave_course(self.how, x, y, centre, follow, front, bearing)

    def ends(self, x: float, y: float) -> bool:
        """Whether the leave under way ends here: distance_m flown from where the loop was left."""
        if self.active and math.hypot(x - self.from_xy[0], y - self.from_xy[1]) >= self.distance_m:
            self.active = False
            return True
        return False

    def command(self, obs: Observation, events: StepEvents) -> Steering:
        return Steering(self.course, NAN)


def leave_course(
    how: str,
    x: float,
    y: float,
    centre: tuple[float, float],
    follow: tuple[float, float],
    front: list | None,
    bearing: float,
) -> float:
    """The course that leaves a closed contour at (x, y) (rad, counter-clockwise from east): "away" from the
    loop's centre; along the "prior_front" (the previous days' front, its tangent at the nearest vertex, in the
    direction of the law's last follow component, else of the bearing); or the "plan"'s bearing.  Where the
    course is undefined (at the centre, no prior front) it is the one away from the centre, else the bearing."""
    if how == "plan":
        return bearing
    if how == "prior_front" and front:
        best = None  # (distance, line, vertex index)
        for line in front:
            v = np.asarray(line, dtype=float)
            if len(v) < 2:
                continue
            k = int(np.argmin(np.hypot(v[:, 0] - x, v[:, 1] - y)))
            d = math.hypot(v[k, 0] - x, v[k, 1] - y)
            if best is None or d < best[0]:
                best = (d, v, k)
        if best is not None:
            _, v, k = best
            a, b = v[max(k - 1, 0)], v[min(k + 1, len(v) - 1)]
            tx, ty = b[0] - a[0], b[1] - a[1]
            known = math.isfinite(follow[0]) and math.hypot(*follow) > 0
            rx, ry = follow if known else (math.cos(bearing), math.sin(bearing))
            if tx * rx + ty * ry < 0:
                tx, ty = -tx, -ty
            if math.hypot(tx, ty) > 0:
                return math.atan2(ty, tx)
    dx, dy = x - centre[0], y - centre[1]
    return math.atan2(dy, dx) if math.hypot(dx, dy) > 1e-6 else bearing


def crab_course(dx: float, dy: float, speed_m_s: float, drift: tuple[float, float]) -> float:
    """The course that moves the vehicle along (dx, dy) relative to a field drifting at `drift` (m/s):
    speed * (cos c, sin c) - drift is parallel to (dx, dy).  A drift faster than the vehicle cannot be
    made good: then the course is (dx, dy) itself."""
    n = math.hypot(dx, dy)
    if n == 0.0:
        return math.atan2(dy, dx)
    ux, uy = dx / n, dy / n
    b = drift[0] * ux + drift[1] * uy
    disc = b * b - (drift[0] ** 2 + drift[1] ** 2) + speed_m_s**2
    if disc < 0:
        return math.atan2(uy, ux)
    lam = -b + math.sqrt(disc)
    return math.atan2(drift[1] + lam * uy, drift[0] + lam * ux)
