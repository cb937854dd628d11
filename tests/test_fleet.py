"""Several vehicles in one mission (mission.fleet): one simulation loop per vehicle, in lock step,
sharing samples and positions over a simulated link; on the real 17 April 2021 map."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bloomtrack.logschema import REASON
from bloomtrack.mission.config import MissionConfigError, load_config
from bloomtrack.mission.fleet import fleet_parallelism, fleet_starts, run_fleet
from bloomtrack.mission.pipeline import load_world, run_pipeline
from bloomtrack.missionlog import log_meta, read_log
from conftest import OLCI_KERNEL, REAL_DATA_DIR

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper_mission.toml"


@pytest.fixture(scope="module")
def world(real_files):
    return load_world(load_config(PAPER), REAL_DATA_DIR)


def fly(world, tmp_path, overrides, name="fleet"):
    cfg = load_config(PAPER, ["limits.max_time_s=900.0", *overrides])
    return cfg, run_fleet(cfg, tmp_path / name, data_dir=REAL_DATA_DIR, kernel=OLCI_KERNEL, world=world)


def test_a_fleet_vehicle_alone_is_the_single_mission(world, tmp_path):
    """Nothing shared, no spacing, no separation check: vehicle 0 flies the single mission step for step."""
    _, fr = fly(
        world,
        tmp_path,
        ["fleet.vehicles=2", "fleet.share_samples=false", "fleet.spacing_gain=0.0", "fleet.min_separation_m=0.0"],
    )
    single = run_pipeline(
        load_config(PAPER, ["limits.max_time_s=900.0"]),
        tmp_path / "single",
        data_dir=REAL_DATA_DIR,
        kernel=OLCI_KERNEL,
        world=world,
        report=False,
    )
    a, b = read_log(fr.logdirs[0]), read_log(single.mission.logdir)
    assert a.sizes["obs"] == b.sizes["obs"] == 901
    for col in ("x", "y", "chl_measured", "grad_est_x", "course"):
        np.testing.assert_array_equal(a[col].values, b[col].values, err_msg=col)
    assert [log_meta(read_log(d))["fleet_vehicle"] for d in fr.logdirs] == list(range(len(fr.logdirs)))
    assert log_meta(read_log(fr.logdirs[1]))["fleet_size"] == len(fr.logdirs)


def test_fleet_outputs_link_and_separation(world, tmp_path):
    cfg, fr = fly(world, tmp_path, ["fleet.vehicles=3", "fleet.start_spacing_m=200.0", "fleet.min_separation_m=150.0"])
    assert fr.end_reasons == ["time limit reached (limits.max_time_s = 900)"] * 3
    m = json.loads((tmp_path / "fleet" / "fleet.json").read_text())
    assert m["vehicles"] == 3 and m["vehicle_hours"] == pytest.approx(0.75)
    assert len(m["per_vehicle"]) == 3 and (tmp_path / "fleet" / "fleet.png").stat().st_size > 10_000
    report = (tmp_path / "fleet" / "report.md").read_text()  # a table of every vehicle, the fleet's figure
    assert "| vehicle 0 | vehicle 1 | vehicle 2 |" in report and "![fleet](fleet.png)" in report
    path = next(line for line in report.splitlines() if line.startswith("| path length"))
    assert [c.strip() for c in path.split("|")[3:6]] == [f"{v['path_length_m']:.4g}" for v in m["per_vehicle"]]
    assert m["link"]["sent"] == 3 * 2 * 90 and m["link"]["lost"] == 0  # a batch every 10 s to each other vehicle
    # starting 200 m apart, under the 150 m check's reach after the first turns: steering away is logged
    events = [json.loads(x) for x in (fr.logdirs[1] / "events.jsonl").read_text().splitlines()]
    codes = {e["code"] for e in events}
    assert REASON.vehicle_too_close in codes or m["min_separation_m"] >= 150.0
    assert m["min_separation_m"] > 100.0
    starts = fleet_starts(cfg, world.frame)
    d = np.hypot(*np.subtract(world.frame.to_xy_scalar(*starts[1]), world.frame.to_xy_scalar(*starts[0])))
    assert d == pytest.approx(200.0, rel=1e-6)


@pytest.mark.slow
def test_a_lossy_link_and_the_range(world, tmp_path, monkeypatch):
    """Half the batches lost; config + seed give the same fleet mission again, the vehicles taking turns in this
    process, in two processes (vehicles 0 and 2 in turns in one) or in one each (the losses and the order of
    delivery do not hang on how the vehicles run); out of range nothing arrives."""
    from bloomtrack.mission import fleet

    lossy = ["fleet.vehicles=3", "fleet.start_spacing_m=200.0", "fleet.link_loss=0.5", "fleet.link_delay_s=30.0",
             "limits.max_time_s=2400.0"]  # fmt: skip
    _, fr = fly(world, tmp_path, lossy, "lossy")
    link = fr.metrics["link"]
    assert fr.metrics["parallel"] == "turns" and 0.35 < link["lost"] / link["sent"] < 0.65
    for cores in (2, 3):
        monkeypatch.setattr(fleet, "usable_cores", lambda n=cores: n)
        _, again = fly(world, tmp_path, [*lossy, "fleet.parallel=processes"], f"lossy_{cores}")
        assert again.metrics["parallel"] == "processes" and again.metrics["link"] == link
        for a, b in zip(fr.logdirs, again.logdirs):
            la, lb = read_log(a), read_log(b)
            for name in ("x", "y", "grad_est_x", "course"):
                np.testing.assert_array_equal(la[name].values, lb[name].values)
    _, far = fly(
        world, tmp_path, ["fleet.vehicles=2", "fleet.link_range_m=100.0", "fleet.start_spacing_m=1000.0"], "far"
    )
    assert far.metrics["link"]["delivered"] == 0 and far.metrics["link"]["out_of_range"] > 0


@pytest.mark.parametrize("failure", ["raises", "dies", "raises in turns"])
def test_a_vehicle_that_fails_does_not_stop_the_others(world, tmp_path, monkeypatch, failure):
    """Vehicle 1 raises (or its process dies without a word) before its first step: the others fly their
    missions to the end (they stop waiting for it), then the fleet mission raises what happened.  In two
    processes (vehicle 1 alone in one, vehicles 0 and 2 in turns in the other), or all in turns here."""
    import importlib
    import os

    from bloomtrack.mission import fleet

    sim = importlib.import_module("bloomtrack.mission.assembly")  # the assembly runs each vehicle's simulation
    real = sim.simulate

    def flaky(cfg, w, estimator, logdir, **kw):
        if "vehicle_1" in str(logdir):
            if failure == "dies":
                os._exit(3)
            raise ValueError("vehicle 1's sensor is unplugged")
        return real(cfg, w, estimator, logdir, **kw)

    monkeypatch.setattr(sim, "simulate", flaky)
    monkeypatch.setattr(fleet, "usable_cores", lambda: 2)
    expected = "vehicle 1: its process ended without a result" if failure == "dies" else "unplugged"
    how = "fleet.parallel=turns" if failure == "raises in turns" else "fleet.parallel=processes"
    with pytest.raises((ValueError, RuntimeError), match=expected):
        fly(world, tmp_path, ["fleet.vehicles=3", "fleet.start_spacing_m=200.0", how])
    for k in (0, 2):
        assert read_log(tmp_path / "fleet" / f"vehicle_{k}" / "log").sizes["obs"] == 901


def test_how_the_fleet_runs():
    """In turns by default (and for the names of earlier versions); processes where asked and forking is safe."""
    for how in ([], ["fleet.parallel=turns"], ["fleet.parallel=auto"], ["fleet.parallel=threads"]):
        assert fleet_parallelism(load_config(PAPER, ["fleet.vehicles=3", *how])) == "turns"
    forced = load_config(PAPER, ["fleet.vehicles=3", "fleet.parallel=processes"])
    assert fleet_parallelism(forced) == "processes"
    with pytest.raises(MissionConfigError, match="fleet.parallel = 'processes' is not possible here: the caller"):
        fleet_parallelism(forced, vehicle_hooks=lambda k: None)
    with pytest.raises(MissionConfigError, match="fleet.parallel"):
        load_config(PAPER, ["fleet.parallel=greenlets"])


def test_fleet_config_errors(world, tmp_path):
    with pytest.raises(MissionConfigError, match=r"fleet.starts has 1 points; fleet.vehicles = 2"):
        fly(world, tmp_path, ["fleet.vehicles=2", "fleet.starts=[[20.925, 61.492]]"], "bad")
    with pytest.raises(MissionConfigError, match="fleet.vehicles"):
        load_config(PAPER, ["fleet.vehicles=40"])
    with pytest.raises(MissionConfigError, match=r"fleet vehicle 1.*on land"):
        fly(world, tmp_path, ["fleet.vehicles=2", "fleet.starts=[[20.925, 61.492], [21.70, 61.492]]"], "land")


def test_front_coverage_is_taken_in_the_water_frame_of_a_drifting_world(world):
    """A vehicle that stays on a front drifting at 0.5 m/s east covers it as one on the frozen front does;
    compared with the front of t = 0 (what the metric did before), the same track, 1.8-3.6 km off it, covers
    a quarter of that."""
    from bloomtrack.mission.fleet_metrics import front_coverage
    from bloomtrack.moving import MovingWorld

    moving = MovingWorld(world, (0.5, 0.0))
    line = max(world.front(7.45), key=lambda ln: len(ln.xy)).xy
    seg = line[: min(len(line), 400)]
    t = np.linspace(3600.0, 7200.0, len(seg))  # on the front, an hour after the start: 1.8-3.6 km east
    on_moving_front = seg + np.column_stack([0.5 * t, np.zeros_like(t)])
    frozen_m, frozen_region = front_coverage(seg, t, world, 7.45)
    moving_m, moving_region = front_coverage(on_moving_front, t, moving, 7.45)
    assert frozen_m > 5000.0
    assert moving_m == pytest.approx(frozen_m, rel=1e-9) and moving_region == pytest.approx(frozen_region, rel=1e-9)
    stale_m, _ = front_coverage(on_moving_front, t, world, 7.45)
    assert stale_m < 0.5 * frozen_m  # 0.24: only where the shifted track passes other parts of the front


def test_a_neighbour_is_carried_forward_over_the_link_delay():
    """Spacing and separation act on where a neighbour is now: its last fix carried forward at the velocity
    of its last batch (30 s of delay at 1 m/s is 30 m), for at most PREDICT_MAX_S; one sample: no velocity."""
    from bloomtrack.mission.core import PREDICT_MAX_S, carried_forward
    from bloomtrack.mission.fleet_link import known_in_order, last_fix_and_velocity

    batch = [(float(t), 10.0 + 0.6 * t, 20.0 - 0.8 * t, 7.0) for t in range(100, 110)]
    known = last_fix_and_velocity(batch)
    assert known == pytest.approx((109.0, 75.4, -67.2, 0.6, -0.8))
    positions, ages = carried_forward([known], 139.0)
    assert positions[0] == pytest.approx((75.4 + 18.0, -67.2 - 24.0)) and ages == pytest.approx((30.0,))
    positions, ages = carried_forward([known], 109.0 + 10 * PREDICT_MAX_S)
    assert positions[0] == pytest.approx((75.4 + 0.6 * PREDICT_MAX_S, -67.2 - 0.8 * PREDICT_MAX_S))
    assert ages == (PREDICT_MAX_S,)
    assert carried_forward([last_fix_and_velocity(batch[:1])], 500.0)[0][0] == pytest.approx((70.0, -60.0))
    # in vehicle order, whatever order the link learnt of them in
    assert known_in_order({5: (0.0, 1.0, 1.0, 0.0, 0.0), 1: known}) == (known, (0.0, 1.0, 1.0, 0.0, 0.0))


def test_before_any_message_a_vehicle_knows_where_the_others_start():
    """The deployment plan: until a batch arrives, a vehicle's core has the others at their starts (for
    spacing and separation), their age counting from t = 0; a batch replaces that with the sender's track."""
    from bloomtrack.mission.core import carried_forward
    from bloomtrack.mission.fleet_link import FleetLink
    from bloomtrack.mission.messages import Neighbours

    class Core:
        nav = type("Nav", (), {"x": 0.0, "y": 0.0})()
        told: list = []

        def feed(self, msg):  # what the link gives a TrackerCore: Shared samples, then the Neighbours
            if isinstance(msg, Neighbours):
                self.told.append(msg)

    cfg = load_config(PAPER, ["fleet.vehicles=3", "fleet.link_delay_s=0.0"])
    starts = [(0.0, 0.0), (60.0, 0.0), (120.0, 0.0)]
    link = FleetLink(cfg, 1, starts, channel=None)
    core = Core()
    link.before_step(5.0, core)  # not a link boundary: nothing exchanged
    assert core.told == [(5.0, ((0.0, 0.0, 0.0, 0.0, 0.0), (0.0, 120.0, 0.0, 0.0, 0.0)))]
    assert carried_forward(core.told[0].last, 5.0) == (((0.0, 0.0), (120.0, 0.0)), (5.0, 5.0))
    link.before_step(6.0, core)  # nothing new: the core carries them forward itself
    assert len(core.told) == 1
    batch = [(float(t), 1.0 * t, 2.0, 7.0) for t in range(6)]  # east at 1 m/s, last fix (5, 2) at 5 s
    link.receive([(6.0, 0, 10, (5.0, 2.0), batch)])  # vehicle 0's first batch, due at 6 s, in range
    link.before_step(7.0, core)
    assert len(core.told) == 2 and core.told[1].last[0] == pytest.approx((5.0, 5.0, 2.0, 1.0, 0.0))
    positions, ages = carried_forward(core.told[1].last, 7.0)
    assert positions == (pytest.approx((7.0, 2.0)), (120.0, 0.0)) and ages == (2.0, 7.0)


@pytest.mark.slow
def test_a_fleet_vehicles_log_replays_with_what_its_link_gave_it(world, tmp_path):
    """Each vehicle's log holds its link journal (link.jsonl: the samples delivered to its core and the
    others' positions as the link knew them), so `bloomtrack replay` of one vehicle of a sharing,
    re-fitting, lossy formation reproduces every decision; without the journal it does not."""
    from bloomtrack.analysis.replay import replay
    from bloomtrack.mission.fleet_link import LINK_JOURNAL, read_link_journal

    tight = ["fleet.vehicles=3", "fleet.start_spacing_m=60.0", "fleet.delta_ref_offsets=[0.0, -0.15, 0.15]",
             "fleet.spacing_gain=0.0", "estimator.refit_kernel_s=60.0", "estimator.window=400",
             "fleet.link_loss=0.5", "fleet.link_delay_s=30.0"]  # fmt: skip
    _, fr = fly(world, tmp_path, tight, "tight")
    for k, logdir in enumerate(fr.logdirs):
        shared, known = read_link_journal(logdir / LINK_JOURNAL)
        assert sum(len(v) for v in shared.values()) > 100 and len(known) > 5
        assert set(known[0.0]) == {0, 1, 2} - {k}  # the others' starts, before any message
        own = replay(logdir, tmp_path / f"replay_{k}", data_dir=REAL_DATA_DIR)
        assert own["decisions_reproduced"], k
    codes = {json.loads(x)["code"] for x in (fr.logdirs[0] / "events.jsonl").read_text().splitlines()}
    (fr.logdirs[0] / LINK_JOURNAL).rename(tmp_path / "journal_aside.jsonl")
    alone = replay(fr.logdirs[0], tmp_path / "replay_alone", data_dir=REAL_DATA_DIR)
    assert not alone["decisions_reproduced"]
    assert REASON.vehicle_too_close in codes or fr.metrics["min_separation_m"] > 60.0


def test_a_link_journal_cut_short_by_a_crash_reads_up_to_its_last_whole_line(tmp_path):
    from bloomtrack.mission.fleet_link import read_link_journal
    from bloomtrack.mission.messages import Shared

    lines = ['{"t": 0.0, "known": {"1": [0.0, 60.0, 0.0, 0.0, 0.0]}}', '{"t": 41.0, "shared": [[30.0, 1.5, 2.5, 7.2]]}']
    path = tmp_path / "link.jsonl"
    path.write_text("\n".join(lines) + '\n{"t": 51.0, "sha')
    shared, known = read_link_journal(path)
    assert shared == {41.0: [Shared(41.0, 30.0, 1.5, 2.5, 7.2)]} and known == {0.0: {1: (0.0, 60.0, 0.0, 0.0, 0.0)}}
    path.write_text(lines[0] + "\nnot json\n" + lines[1] + "\n")
    with pytest.raises(ValueError, match=r"link.jsonl: line 2 is not JSON"):
        read_link_journal(path)


def test_a_vehicles_link_journal_is_on_disk_whenever_its_log_writes_rows(world, tmp_path, monkeypatch):
    """A crash leaves the journal and the log at the same step: the journal is buffered, and its lines go to
    disk (before_log_write) just before the log writes each block of rows."""
    import importlib
    from functools import partial

    from bloomtrack.mission import fleet_link
    from bloomtrack.missionlog import MissionLogWriter, StepLog

    sim = importlib.import_module("bloomtrack.mission.simulate")  # the module; the package has a function of that name

    written: dict = {}  # journal path -> lines its link has written so far
    write_line, write_rows = fleet_link.FleetLink._write, MissionLogWriter.write

    def counting(self, t, **record):
        write_line(self, t, **record)
        written[self.journal_path] = written.get(self.journal_path, 0) + 1

    checks = []  # (journal lines on disk, lines written) at each block of log rows

    def checking(self, rows):
        path = self.dir / fleet_link.LINK_JOURNAL
        checks.append((len(path.read_text().splitlines()) if path.exists() else 0, written.get(path, 0)))
        write_rows(self, rows)

    monkeypatch.setattr(fleet_link.FleetLink, "_write", counting)
    monkeypatch.setattr(MissionLogWriter, "write", checking)
    monkeypatch.setattr(sim, "StepLog", partial(StepLog, min_wall_s=0.0))  # a block every flush_every_s
    fly(world, tmp_path, ["fleet.vehicles=2", "fleet.start_spacing_m=200.0", "run.flush_every_s=30"])
    assert len(checks) >= 2 * 900 / 30 and max(n for _, n in checks) > 20
    assert checks == [(n, n) for _, n in checks]


def test_the_follow_side_away_from_the_nearest_neighbour():
    from bloomtrack.mission.core import follow_side_away

    # the gradient points east: follow side +1 goes north (R(+90 deg) g), -1 south
    assert follow_side_away(0.0, 0.0, 1.0, 0.0, [(0.0, 200.0), (0.0, -900.0)]) == -1  # nearest to the north
    assert follow_side_away(0.0, 0.0, 1.0, 0.0, [(50.0, -300.0), (0.0, 900.0)]) == 1
    assert follow_side_away(0.0, 0.0, 1.0, 0.0, [(300.0, 0.0)]) == 0  # straight up the gradient: no side
    assert follow_side_away(0.0, 0.0, 0.0, 2.0, [(300.0, 10.0)]) == 1  # gradient north: +1 goes west, away


def test_vehicles_deployed_together_follow_the_front_away_from_each_other(world, tmp_path):
    """fleet.follow_away: at its first engagement each vehicle takes the follow side that leads away from its
    nearest neighbour (logged); without it both follow control.follow_side and stay together."""
    common = ["fleet.vehicles=2", "fleet.start_spacing_m=200.0", "limits.max_time_s=3000.0"]
    _, apart = fly(world, tmp_path, [*common, "fleet.follow_away=true"], "apart")
    _, together = fly(world, tmp_path, common, "together")
    sides = []
    for logdir in apart.logdirs:
        events = [json.loads(x) for x in (logdir / "events.jsonl").read_text().splitlines()]
        engaged = [e["text"] for e in events if e["code"] == REASON.front_engaged]
        assert engaged and "away from the nearest vehicle" in engaged[0]
        sides.append(int(engaged[0].split("follow side ")[1].split(",")[0]))
    assert sorted(sides) == [-1, 1]
    end = [read_log(d).isel(obs=-1) for d in apart.logdirs]
    end_together = [read_log(d).isel(obs=-1) for d in together.logdirs]

    def gap(rows):
        return float(np.hypot(rows[0]["x"] - rows[1]["x"], rows[0]["y"] - rows[1]["y"]))

    assert gap(end) > 1500.0 and gap(end_together) < 1000.0  # 2050 m and 660 m
    assert apart.metrics["front_covered_m"] > 1.2 * together.metrics["front_covered_m"]  # 4250 m against 3150 m


def test_a_formations_offset_vehicles_seek_without_the_switch_to_the_prior_gradient(world):
    """plan.seek_prior_gradient_after_s is for a vehicle seeking its own front: a formation's vehicles on an
    offset level seek the fleet's front with the others, and keep the seek without the switch."""
    from bloomtrack.mission.fleet import vehicle_config

    cfg = load_config(PAPER, ["fleet.vehicles=3", "fleet.delta_ref_offsets=[0.0, -0.5, 0.5]"])
    starts = fleet_starts(cfg, world.frame)
    switches = [vehicle_config(cfg, k, s).plan.seek_prior_gradient_after_s for k, s in enumerate(starts)]
    assert switches == [1800.0, None, None]
    plain = load_config(PAPER, ["fleet.vehicles=2"])
    assert [vehicle_config(plain, k, s).plan.seek_prior_gradient_after_s for k, s in enumerate(starts[:2])] == [
        1800.0,
        1800.0,
    ]
