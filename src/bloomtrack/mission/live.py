"""The live driver: a tracker core fed from a vehicle link, its decisions sent back, the log written as it goes.

A `VehicleLink` is what a live driver talks to: a vehicle (or its simulator) through some
middleware (the bridges build on this), or an in-process message list (`MessageListLink`).
It delivers time-stamped messages (messages.py) and takes the decisions.  `run_live` steps the core
on each Sample, and on a Tick when no sample came for `sample_timeout_s` (so the safety checks run
while the link is silent); it ends when the core ends the mission, the link closes, or `max_wall_s`
passes.  Positions in the log are the vehicle's reported ones; there is no truth.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from ..logschema import COL
from ..missionlog import MissionLogWriter, StepLog
from .core import Decision, TrackerCore, one_blas_thread
from .messages import Attitude, Command, Fix, Sample, Tick

if TYPE_CHECKING:
    from .simulate import StepHooks

NAN = math.nan


class VehicleLink(Protocol):
    def now(self) -> float:
        """Mission time (s) on the link's clock."""

    def receive(self, timeout_s: float) -> list:
        """The messages that arrived (in time order), waiting at most timeout_s for the first."""

    def send(self, decision: Decision) -> None:
        """Command the vehicle: the decision's waypoint, course and speed."""

    @property
    def closed(self) -> bool:
        """True once the link will deliver nothing more."""

    def close(self) -> None:
        """Stop the link."""


class MessageListLink:
    """An in-process link from a message list: in time order, as fast as possible (speedup None) or at
    speedup x real time.  It keeps every decision sent."""

    def __init__(
        self,
        messages: Iterable,
        speedup: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.messages = list(messages)
        self.k = 0
        self.speedup = speedup
        self.clock, self.sleep = clock, sleep
        self.t0 = clock()
        self.sent: list[Decision] = []
        self._closed = False

    def now(self) -> float:
        if self.speedup is None:
            return self.messages[min(self.k, len(self.messages) - 1)].t if self.messages else 0.0
        return (self.clock() - self.t0) * self.speedup

    def receive(self, timeout_s: float) -> list:
        if self.k >= len(self.messages):
            self._closed = True
            return []
        if self.speedup is None:  # one step's messages at a time
            out = [self.messages[self.k]]
            self.k += 1
            while self.k < len(self.messages) and not isinstance(out[-1], (Sample, Tick)):
                out.append(self.messages[self.k])
                self.k += 1
            return out
        due = self.messages[self.k].t / self.speedup
        wait = due - (self.clock() - self.t0)
        if wait > timeout_s:
            self.sleep(timeout_s)
            return []
        if wait > 0:
            self.sleep(wait)
        out = []
        now = self.now()
        while self.k < len(self.messages) and self.messages[self.k].t <= now + 1e-9:
            out.append(self.messages[self.k])
            self.k += 1
        return out

    def send(self, decision: Decision) -> None:
        self.sent.append(decision)

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        self._closed = True


@dataclass
class LiveResult:
    logdir: Path | None
    steps: int
    end_reason: str
    decisions: list = field(default_factory=list)


def run_live(
    core: TrackerCore,
    link: VehicleLink,
    writer: MissionLogWriter | None = None,
    *,
    flush_every_s: float = 1.0,
    sample_timeout_s: float | None = None,
    max_wall_s: float = 1e9,
    hooks: StepHooks | None = None,
    keep_decisions: bool = False,
) -> LiveResult:
    """Drive the core from the link until the mission ends, the link closes or max_wall_s passes.

    sample_timeout_s: a Tick after this long without a sample (default: twice the sample period).
    hooks: the simulation loop's StepHooks: before_step(t, core) before each step (operator commands),
    after_step(t, row, decision) after it with the log row (the console streams from it)."""
    timeout = sample_timeout_s if sample_timeout_s is not None else 2.0 * core.cfg.dt_s

    def lonlat(rows) -> None:
        rows[:, COL.lon], rows[:, COL.lat] = core.frame.to_lonlat(rows[:, COL.x], rows[:, COL.y])

    log = (
        StepLog(writer, max(1, int(flush_every_s / core.cfg.dt_s)), fill=lonlat, min_wall_s=0.0)
        if writer is not None
        else None
    )
    heading = speed = math.nan
    fix = None
    last_step_t = -math.inf
    steps, end_reason = 0, ""
    decisions: list[Decision] = []
    wall0 = time.monotonic()
    limiter = one_blas_thread()
    try:
        while not core.done:
            if time.monotonic() - wall0 > max_wall_s:
                end_reason = f"stopped: the live driver's time limit ({max_wall_s:g} s of wall time)"
                break
            msgs = link.receive(min(timeout, 0.5))
            if not msgs and link.closed:
                end_reason = "the link closed"
                break
            if not any(isinstance(m, (Sample, Tick)) for m in msgs):
                # no step in what came (nothing, or only fixes): tick once the samples are overdue
                now = link.now()
                if last_step_t == -math.inf and math.isfinite(now):
                    last_step_t = now  # the silence is counted from the link's first time, not before it
                if now - last_step_t >= timeout:
                    msgs = [*msgs, Tick(now)]
            for m in msgs:
                if isinstance(m, Fix):
                    fix = m
                elif isinstance(m, Attitude):
                    heading, speed = m.heading_rad, m.speed_m_s
                if isinstance(m, (Sample, Tick)) and m.t < last_step_t:
                    # stamped before the step already made (a sample that came after its silence tick): the
                    # core's clock does not run back, where its navigation would dead-reckon backwards
                    m = m._replace(t=last_step_t)
                if hooks is not None and isinstance(m, (Sample, Tick)):
                    hooks.before_step(m.t, core)  # the console's operator commands go in here
                tic = time.perf_counter()
                d = core.feed(m)
                if isinstance(m, Command) and writer is not None:
                    writer.event(m.t, 0, f"command {m.kind} {m.value!r}")
                if d is None:
                    continue
                compute = time.perf_counter() - tic
                last_step_t = d.t
                steps += 1
                if keep_decisions:
                    decisions.append(d)
                chl_measured = m.value if isinstance(m, Sample) else math.nan
                fx, fy = (fix.x, fix.y) if fix is not None else (NAN, NAN)
                # logschema.DRIVER_COLUMNS; the position is the one the vehicle reported, no truth
                row = (
                    d.t,
                    d.nav_x,
                    d.nav_y,
                    NAN,
                    NAN,
                    heading,
                    speed,
                    NAN,
                    NAN,
                    NAN,
                    NAN,
                    NAN,
                    NAN,
                    chl_measured,
                    fx,
                    fy,
                )
                row = row + d[1:24] + (compute,)
                if log is not None:
                    log.add(row)
                    for code, text in d.events:
                        writer.event(d.t, code, text)
                fix = None
                link.send(d)
                if hooks is not None:
                    hooks.after_step(d.t, row, d)
                if d.done:
                    end_reason = d.detail
                    break
    finally:
        limiter.unregister()
        if log is not None:
            log.flush()
    return LiveResult(
        logdir=writer.dir if writer is not None else None, steps=steps, end_reason=end_reason, decisions=decisions
    )
