"""A fleet's simulated acoustic/radio link (mission.fleet): the hub that carries each vehicle's batches of
samples to the others in range, with the delay and the loss the config gives, and each vehicle's end of it
(FleetLink, its StepHooks), which keeps the vehicles' loops in lock step at the link's period boundaries and
writes what it gave the core to the vehicle's link journal (LINK_JOURNAL), for replay."""

from __future__ import annotations

import json
import math
from operator import itemgetter
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..logschema import COL
from .config import MissionConfig
from .messages import Neighbours, Shared

LINK_JOURNAL = "link.jsonl"  # in a vehicle's log directory: the samples and positions its link gave its core
_SAMPLE_OF_ROW = itemgetter(COL.nav_x, COL.nav_y, COL.chl_measured)  # what a vehicle shares of a step's log row
FLEET_STALL_S = 600.0  # no word from any vehicle's process for this long: the fleet mission is stopped


class FleetHub:
    """The link's exchange and the lock step among the vehicles of one process (they take turns: _fly_turns):
    each boundary's batch of a member goes to the other members' queues; a member goes past boundary b once
    every other active member has sent its batch of b."""

    def __init__(self, members: list[int]) -> None:
        self.done_steps = dict.fromkeys(members, 0)
        self.active = dict.fromkeys(members, True)
        self.queues: dict[int, list] = {k: [] for k in members}
        self.changes = 0  # counts every submit and finish: a round of turns that changes nothing is a deadlock

    def submit(self, k: int, step: int, message: tuple | None) -> None:
        if message is not None:
            for j, active in self.active.items():
                if j != k and active:
                    self.queues[j].append(message)
        self.done_steps[k] = max(self.done_steps[k], step)
        self.changes += 1

    def ready(self, k: int, step: int) -> bool:
        return all(not self.active[j] or self.done_steps[j] >= step for j in self.active if j != k)

    def take(self, k: int) -> list:
        out, self.queues[k] = self.queues[k], []
        return out

    def finish(self, k: int) -> None:
        self.active[k] = False
        self.changes += 1


class FleetChannel:
    """Vehicle k's link to the others, for its FleetLink: the members of its own process through the
    hub (waiting for them is a turn given up: scheduler.switch()), the vehicles of other processes through
    a one-way pipe to and from each.  At each boundary it sends every other active vehicle one item (this
    boundary's batch, or None) and, once the members have sent theirs, reads one from each pipe (every
    member's items of this boundary are out by then, so no process waits on one that waits on it); a
    vehicle that ends sends "end" (its last batch first)."""

    def __init__(self, k: int, hub: FleetHub, scheduler, outgoing: dict, incoming: dict) -> None:
        self.k, self.hub, self.scheduler = k, hub, scheduler
        self.outgoing, self.incoming = outgoing, incoming

    def _send(self, item) -> None:
        for j, conn in list(self.outgoing.items()):
            try:
                conn.send(item)
            except (BrokenPipeError, OSError):  # that vehicle's process is gone
                del self.outgoing[j]

    def submit(self, step: int, message: tuple) -> None:
        self.hub.submit(self.k, step, message)
        self._send(message)

    def exchange(self, step: int, message: tuple | None) -> list:
        """At boundary step: this vehicle's batch of it (if any) out, then, once every other active vehicle
        has sent its own, what they sent."""
        self.submit(step, message)
        while not self.hub.ready(self.k, step):
            self.scheduler.switch()  # the other members' turns, up to this boundary
        got = self.hub.take(self.k)
        for j, conn in list(self.incoming.items()):
            if not conn.poll(FLEET_STALL_S):
                raise RuntimeError(f"fleet vehicle {self.k}: no word from vehicle {j} for {FLEET_STALL_S:g} s")
            try:
                item = conn.recv()
            except EOFError:
                item = "end"
            if item == "end":
                del self.incoming[j]
                self.outgoing.pop(j, None)
            elif item is not None:
                got.append(item)
        return got

    def close(self) -> None:
        self.hub.finish(self.k)
        self._send("end")
        for conn in [*self.outgoing.values(), *self.incoming.values()]:
            conn.close()


class FleetLink:
    """One vehicle's end of the link, as StepHooks of its simulation loop.  After each step its sample
    (where its navigation put it, and the value) goes into the batch; every `fleet.link_period_s` the
    batch is sent with the vehicle's true position.  A message from boundary b is due at b + the link's
    delay; whether it arrives is decided then (_routed): in range (both vehicles' true positions at b)
    and not lost (a draw of its own per seed, sender, receiver and boundary), so a fleet mission does
    not hang on the order in which its vehicles run.  Due messages are taken in (time, sender) order."""

    def __init__(
        self,
        cfg: MissionConfig,
        k: int,
        starts_xy: list[tuple[float, float]],
        channel,
        journal: Path | None = None,
    ) -> None:
        self.cfg, self.fl, self.k, self.channel = cfg, cfg.fleet, k, channel
        self.journal_path, self._journal = journal, None  # what the link gave the core (LINK_JOURNAL), for replay
        start_xy = starts_xy[k]
        self.dt = cfg.dt_s
        self.period = max(1, int(round(self.fl.link_period_s / self.dt)))  # steps per batch
        self.outbox: list = []  # the samples of the batch being filled
        self.unsent: tuple | None = None  # the batch of the boundary ahead
        self.inbox: list = []  # (deliver at, sender, boundary step, sender's true xy, batch)
        self.next_due = math.inf  # the earliest "deliver at" in the inbox
        # sender -> (t, x, y, vx, vy) of its last batch; before any, its start at t = 0 (the deployment plan)
        self.known: dict = {j: (0.0, *xy, 0.0, 0.0) for j, xy in enumerate(starts_xy) if j != k}
        self._told = False  # whether the core has been given what the link knows now (a Neighbours message)
        self.boundary_xy: dict[int, tuple[float, float]] = {0: start_xy}  # this vehicle's true position
        self.counts = {"sent": 0, "delivered": 0, "lost": 0, "out_of_range": 0}

    def before_step(self, t: float, core) -> None:
        step = int(round(t / self.dt))
        if step % self.period == 0:  # lock step: this boundary's batch out, every other one's in
            message, self.unsent = self.unsent, None
            self.receive(self.channel.exchange(step, message))
        if self.journal_path is not None and self._journal is None:  # the log's directory exists by now
            # a line per delivery, to disk whenever the log writes its rows (before_log_write): after a crash
            # the journal holds every step's messages up to the log's last row (replay needs them); a new
            # mission in the same directory starts it anew
            self._journal = open(self.journal_path, "w")
            self._write(0.0, known=self.known)
        if self.next_due <= t + 1e-9:
            self._deliver(t, core)
        if not self._told and self.known:  # the core carries the others forward itself between deliveries
            core.feed(Neighbours(t, known_in_order(self.known)))
            self._told = True

    def receive(self, messages: list) -> None:
        """Messages from the others (inbox items), each to be delivered when due."""
        if messages:
            self.inbox += messages
            self.next_due = min(self.next_due, *(m[0] for m in messages))

    def after_step(self, t: float, row: tuple, decision) -> None:
        self.outbox.append((t, *_SAMPLE_OF_ROW(row)))
        step = int(round(t / self.dt)) + 1
        if step % self.period == 0:
            self._send(t, (row[COL.x], row[COL.y]), step)

    def before_log_write(self) -> None:
        """The log is about to write its rows: the journal's lines of the same steps go to disk first."""
        if self._journal is not None:
            self._journal.flush()

    def _send(self, t: float, xy: tuple[float, float], step: int) -> None:
        batch, self.outbox = self.outbox, []
        deliver_at = t + self.dt + self.fl.link_delay_s  # the next step after the boundary, plus the delay
        self.boundary_xy[step] = xy
        keep = step - self.period * (2 + int(self.fl.link_delay_s / (self.period * self.dt)))
        for old in [s_ for s_ in self.boundary_xy if 0 < s_ < keep]:  # no message can still be due from these
            del self.boundary_xy[old]
        self.unsent = (deliver_at, self.k, step, xy, batch)  # goes out at the boundary (before_step)

    def flush(self) -> None:
        """At the mission's end: the batch of the boundary it ended on, if not yet out; the journal closed."""
        if self.unsent is not None:
            self.channel.submit(self.unsent[2], self.unsent)
            self.unsent = None
        if self._journal is not None:
            self._journal.close()
            self._journal = None

    def _write(self, t: float, **record) -> None:
        if self._journal is not None:
            self._journal.write(json.dumps({"t": t, **record}) + "\n")

    def _deliver(self, t: float, core) -> None:
        due = sorted((m for m in self.inbox if m[0] <= t + 1e-9), key=lambda m: (m[0], m[1]))
        self.inbox = [m for m in self.inbox if m[0] > t + 1e-9]
        self.next_due = min((m[0] for m in self.inbox), default=math.inf)
        hx, hy = core.nav.x, core.nav.y
        r = self.fl.share_radius_m
        shared: list = []  # what this step's deliveries gave the core: one journal line
        known: dict = {}
        for _, sender, step, sender_xy, batch in due:
            if not self._routed(sender, step, sender_xy):
                continue
            self.counts["delivered"] += 1
            for ts, x, y, value in batch if self.fl.share_samples else ():
                if math.isfinite(value) and math.hypot(x - hx, y - hy) <= r:
                    core.feed(Shared(t, ts, x, y, value))
                    shared.append((ts, x, y, value))
            if batch:
                self.known[sender] = known[sender] = last_fix_and_velocity(batch)
        if known:
            self._told = False
        record = {name: v for name, v in (("shared", shared), ("known", known)) if v}
        if record:
            self._write(t, **record)

    def _routed(self, sender: int, step: int, a: tuple[float, float]) -> bool:
        b = self.boundary_xy.get(step, self.boundary_xy[0])
        self.counts["sent"] += 1
        if math.hypot(a[0] - b[0], a[1] - b[1]) > self.fl.link_range_m:
            self.counts["out_of_range"] += 1
            return False
        if self.fl.link_loss > 0:
            draw = np.random.default_rng([self.cfg.run.seed, 7919, sender, self.k, step]).random()
            if draw < self.fl.link_loss:
                self.counts["lost"] += 1
                return False
        return True


def known_in_order(known: dict) -> tuple:
    """What a link knows of the others (vehicle -> (t, x, y, vx, vy) of its last batch), in vehicle order: a
    Neighbours message's `last`."""
    return tuple(known[j] for j in sorted(known))


def read_link_journal(path: Path) -> tuple[dict[float, list], dict[float, dict]]:
    """A fleet vehicle's link journal (LINK_JOURNAL): the Shared messages delivered at each step's time, and
    the link's knowledge of the others where it changed ({t: {vehicle: (t, x, y, vx, vy)}}: what the core was
    told then, in a Neighbours message).  A last line cut short by a crash is dropped; any other line that is
    not JSON is an error."""
    shared: dict[float, list] = {}
    known: dict[float, dict] = {}
    lines = Path(path).read_text().splitlines()
    for n, line in enumerate(lines, start=1):
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            if n == len(lines):
                break
            raise InputError(f"{path}: line {n} is not JSON") from None
        t = float(rec["t"])
        if "shared" in rec:
            shared.setdefault(t, []).extend(Shared(t, *sample) for sample in rec["shared"])
        if "known" in rec:
            known.setdefault(t, {}).update({int(j): tuple(v) for j, v in rec["known"].items()})
    return shared, known


def last_fix_and_velocity(batch: list) -> tuple[float, float, float, float, float]:
    """(t, x, y, vx, vy): a batch's last position and the velocity over the batch (0 from one sample)."""
    t0, x0, y0, _ = batch[0]
    t1, x1, y1, _ = batch[-1]
    dt = t1 - t0
    return (t1, x1, y1, (x1 - x0) / dt, (y1 - y0) / dt) if dt > 0 else (t1, x1, y1, 0.0, 0.0)
