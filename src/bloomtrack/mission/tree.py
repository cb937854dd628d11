"""The mission behaviour tree (py_trees), as in the paper's BT figure: checks first, then the actions by priority.

    mission (Selector: the first child that applies)
    ├── abort (Sequence)
    │   ├── sanity or safety failed?      stuck sensor, area, chart, land, energy, fix age, distance, operator
    │   └── Emergency                     stop, surface, log the reason
    ├── stop (Sequence)
    │   ├── limit reached?                mission time, a latitude/longitude bound
    │   └── Stop                          surface, log the limit
    ├── hold (Sequence)
    │   ├── waiting or paused?            before the operator's start, or paused by the operator
    │   └── Hold                          speed 0, keep the course
    ├── leave loop (Sequence)
    │   ├── closed contour?               circling while tracking (limits.loop_escapes left)
    │   └── LeaveLoop                     one course off the loop for control.leave_loop_m, then the front
    ├── front tracking (Sequence)
    │   ├── engaged?                      filtered chl reached engage_fraction * delta_ref; not lost
    │   └── TrackFront                    the seek + follow law (paper eq. 12)
    ├── waypoints (Sequence)
    │   ├── leg left?                     a waypoint not yet reached, or the open leg on the start bearing
    │   └── FollowPlan                    towards the current waypoint
    └── EndOfPlan                         surface at the last waypoint, or return to the start first

Each node reads and writes only the blackboard keys it registers.  The verdicts (sanity, safety,
limits, engagement, route) are computed every step by the tracker core (core.py), which writes them to
the blackboard and ticks the tree whenever one of them changes.  Each action leaf holds its behaviour
(behaviours.py: Surface, Hold, LeaveLoop, TrackFront, FollowPlan); the leaf the tree selects puts its behaviour
and the branch's name on the blackboard, and the core runs that behaviour every step until the next tick.
"""

from __future__ import annotations

import py_trees
from py_trees.common import Access, Status

from ..logschema import REASON

INPUTS = ("abort", "end", "state", "leaving", "engaged", "route_left")


class _Node(py_trees.behaviour.Behaviour):
    reads: tuple[str, ...] = ()
    writes: tuple[str, ...] = ()

    def __init__(self, name: str, ns: str) -> None:
        super().__init__(name)
        self.bb = self.attach_blackboard_client(name=name, namespace=ns)
        for k in self.reads:
            self.bb.register_key(key=k, access=Access.READ)
        for k in self.writes:
            self.bb.register_key(key=k, access=Access.WRITE)


class Condition(_Node):
    """SUCCESS when the blackboard key holds a truthy value (or, with `values`, one of them)."""

    def __init__(self, ns: str, name: str, key: str, values: tuple | None = None) -> None:
        self.reads = (key,)
        super().__init__(name, ns)
        self.key, self.values = key, values

    def update(self) -> Status:
        v = self.bb.get(self.key)
        ok = (v in self.values) if self.values is not None else bool(v)
        return Status.SUCCESS if ok else Status.FAILURE


class Select(_Node):
    """An action: selects its behaviour, which the core runs every step until the next tick."""

    writes = ("branch", "behaviour")

    def __init__(self, ns: str, name: str, behaviour) -> None:
        super().__init__(name, ns)
        self.behaviour = behaviour

    def update(self) -> Status:
        self.bb.branch, self.bb.behaviour = self.behaviour.branch, self.behaviour
        return Status.SUCCESS if self.behaviour.branch in ("abort", "end") else Status.RUNNING


class Hold(_Node):
    """Before the operator's start (the idle behaviour) or paused (hold): speed 0, here."""

    reads = ("state",)
    writes = ("branch", "behaviour")

    def __init__(self, ns: str, hold, idle) -> None:
        super().__init__("Hold", ns)
        self.hold, self.idle = hold, idle

    def update(self) -> Status:
        chosen = self.idle if self.bb.state == "waiting" else self.hold
        self.bb.branch, self.bb.behaviour = chosen.branch, chosen
        return Status.RUNNING


class EndOfPlan(_Node):
    """Surface at the last waypoint; with return_to_start, first one more leg to the start (FollowPlan's)."""

    writes = ("branch", "behaviour", "end_code", "end_reason")

    def __init__(self, ns: str, end_action: str, route, start_xy, follow, surface) -> None:
        super().__init__(f"EndOfPlan ({end_action})", ns)
        self.end_action, self.route, self.start_xy = end_action, route, start_xy
        self.follow, self.surface = follow, surface
        self.returning = False

    def update(self) -> Status:
        b = self.bb
        if self.end_action == "return_to_start" and not self.returning:
            self.returning = True
            self.route.waypoints.append(self.start_xy)  # one more leg; the waypoint branch takes it
            b.branch, b.behaviour = "plan", self.follow
            return Status.RUNNING
        b.branch, b.behaviour = "end", self.surface
        if self.returning:
            b.end_code, b.end_reason = (
                REASON.plan_complete_returned,
                "plan complete: returned to the start and surfaced",
            )
        else:
            b.end_code, b.end_reason = REASON.plan_complete_surfaced, "plan complete: surfaced at the last waypoint"
        return Status.SUCCESS


def _seq(name: str, *children) -> py_trees.composites.Sequence:
    return py_trees.composites.Sequence(name, memory=False, children=list(children))


def build(ns: str, end_action: str, route, start_xy, behaviours: dict) -> py_trees.behaviour.Behaviour:
    """The tree of the figure above, its blackboard keys under namespace ns (one per tracker core).

    route: the core's Route, which EndOfPlan extends to return to the start; behaviours: the core's behaviour
    objects by branch name (abort, end, hold, idle, leave, track, plan), which the leaves select."""
    b = behaviours
    root = py_trees.composites.Selector(
        "mission",
        memory=False,
        children=[
            _seq(
                "abort",
                Condition(ns, "sanity or safety failed?", "abort"),
                Select(ns, "Emergency: stop, surface, log", b["abort"]),
            ),
            _seq("stop", Condition(ns, "limit reached?", "end"), Select(ns, "Stop: surface, log the limit", b["end"])),
            _seq(
                "hold",
                Condition(ns, "waiting or paused?", "state", ("waiting", "paused")),
                Hold(ns, b["hold"], b["idle"]),
            ),
            _seq(
                "leave loop",
                Condition(ns, "closed contour?", "leaving"),
                Select(ns, "LeaveLoop: off the closed contour", b["leave"]),
            ),
            _seq(
                "front tracking",
                Condition(ns, "engaged?", "engaged"),
                Select(ns, "TrackFront: seek + follow", b["track"]),
            ),
            _seq("waypoints", Condition(ns, "leg left?", "route_left"), Select(ns, "FollowPlan", b["plan"])),
            EndOfPlan(ns, end_action, route, start_xy, b["plan"], b["end"]),
        ],
    )
    root.setup_with_descendants()
    return root


class TreeInputs:
    """The core's side of the blackboard: it writes the verdicts and reads the branch."""

    def __init__(self, ns: str) -> None:
        self.ns = ns
        self.client = py_trees.blackboard.Client(name="tracker core", namespace=ns)
        for k in INPUTS:
            self.client.register_key(key=k, access=Access.WRITE)
        for k in ("branch", "behaviour", "end_code", "end_reason"):
            self.client.register_key(key=k, access=Access.READ)

    def write(self, abort: str, end: str, state: str, leaving: bool, engaged: bool, route_left: bool) -> None:
        c = self.client
        c.abort, c.end, c.state, c.leaving = abort, end, state, leaving
        c.engaged, c.route_left = engaged, route_left

    def read(self) -> tuple[str, object, int, str]:
        """(branch name, its behaviour, the plan's end code, its text)."""
        c = self.client
        code = c.end_code if c.exists("end_code") else 0
        return c.branch, c.behaviour, code, (c.end_reason if c.exists("end_reason") else "")

    def release(self) -> None:
        """Forget this core's blackboard keys (the blackboard is process-wide)."""
        for key in list(py_trees.blackboard.Blackboard.storage):
            if key.startswith(self.ns + "/"):
                py_trees.blackboard.Blackboard.unset(key)


def ascii_tree(root) -> str:
    return py_trees.display.ascii_tree(root)


def for_display(end_action: str) -> py_trees.behaviour.Behaviour:
    """The tree as a tracker core builds it (`bloomtrack mission --show-tree`), its leaves holding the same
    behaviour classes, not wired to a core: for printing."""
    from types import SimpleNamespace

    from . import behaviours as bh
    from .config import ControlConfig

    ctl = ControlConfig()  # the defaults

    route = SimpleNamespace(waypoints=[])  # a route of no waypoints (only EndOfPlan's return leg touches it)
    none = lambda: (0, "")  # noqa: E731
    b = {
        "abort": bh.Surface("abort", none),
        "end": bh.Surface("end", none),
        "hold": bh.Hold("hold"),
        "idle": bh.Hold("idle"),
        "leave": bh.LeaveLoop(ctl.leave_loop, ctl.leave_loop_m),
        "track": bh.TrackFront(None, 1.0, _NoReturnBand(), None),
        "plan": bh.FollowPlan(route, None),
    }
    return build("/show-tree", end_action, route, (0.0, 0.0), b)


class _NoReturnBand:
    return_band = None
    return_ahead_m = 0.0
