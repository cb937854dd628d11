"""The one mission engine: the tracker core behind every driver (simulate, replay, live), its config and log."""

import math
from pathlib import Path

import numpy as np
import pytest

from bloomtrack.chart import LandChart
from bloomtrack.geo import LocalFrame
from bloomtrack.logschema import BRANCHES, REASONS
from bloomtrack.metrics import compute_metrics
from bloomtrack.mission import TrackerCore, build_estimator, load_config, load_world, run_pipeline, simulate
from bloomtrack.mission.config import from_dict
from bloomtrack.mission.live import MessageListLink, run_live
from bloomtrack.mission.messages import Attitude, Command, Fix, Sample, Tick, WaypointAck
from bloomtrack.mission.plan import apply_plan
from bloomtrack.mission.replay import decisions_table, messages_from_log, replay_messages
from bloomtrack.mission.scenario import synthetic_config
from bloomtrack.missionlog import MissionLogWriter, log_meta, read_log
from conftest import LOW_RES_KERNEL, SYNTHETIC_KERNEL

ROOT = Path(__file__).resolve().parents[1]
NEAR = [
    "start.lon=21.04",
    "start.lat=61.4051",
    "start.bearing_deg=90.0",
    "limits.max_time_s=1500",
    "sensor.gps_noise_m=0.5",
]


@pytest.fixture(scope="module")
def scenario(tmp_path_factory):
    cfg = synthetic_config(tmp_path_factory.mktemp("engine-scenario"), overrides=NEAR)
    return cfg, load_world(cfg)


def synthetic_core(cfg, world, **kw) -> TrackerCore:
    """A tracker core on the synthetic scenario's world, with its kernel."""
    est = build_estimator(cfg, SYNTHETIC_KERNEL, world)
    return TrackerCore(cfg, est, world.chart(), world.frame, kernel=SYNTHETIC_KERNEL.kernel, **kw)


def fly(cfg, world, logdir, **kw):
    return simulate(cfg, world, build_estimator(cfg, SYNTHETIC_KERNEL, world), logdir, kernel=SYNTHETIC_KERNEL, **kw)


def test_a_one_leg_plan_and_the_plain_mission_fly_the_same_mission_bit_for_bit(scenario, tmp_path):
    cfg, world = scenario
    plain = fly(cfg, world, tmp_path / "plain")
    plan = apply_plan(
        {"plan": {"start": [cfg.start.lon, cfg.start.lat], "bearing_deg": cfg.start.bearing_deg}},
        cfg.set({"start.lon": 0.0, "start.lat": 0.0, "start.bearing_deg": 0.0}),
    )
    assert plan == cfg  # the plan's start and bearing are the config's
    leg = fly(plan, world, tmp_path / "leg")
    a, b = read_log(plain.logdir), read_log(leg.logdir)
    assert plain.steps == leg.steps == 1501
    assert (a["branch"].values == BRANCHES.index("track")).sum() > 400
    for name in ("x", "y", "course", "grad_est_x", "chl_measured", "branch"):
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)


def test_a_plans_delta_ref_is_the_one_tracked_and_measured(scenario, tmp_path):
    cfg, world = scenario
    planned = apply_plan({"plan": {"start": [cfg.start.lon, cfg.start.lat], "delta_ref": 6.0}}, cfg)
    assert planned.control.delta_ref == 6.0
    res = fly(planned.set({"limits.max_time_s": 2500}), world, tmp_path / "log")
    ds = read_log(res.logdir)
    m = compute_metrics(ds)
    track = ds["phase"].values == 1
    assert ds.attrs["delta_ref"] == 6.0 and np.all(ds["delta_ref"].values == 6.0)
    assert abs(np.median(ds["chl_true"].values[track][300:]) - 6.0) < 0.1
    assert m["tracking_rms_settled"] < 0.2  # measured against 6.0, not the default 7.45


def test_a_field_trial_config_with_a_plan_runs_to_its_end(real_files, tmp_path):
    _, olci = real_files
    plan = tmp_path / "trial_plan.toml"
    plan.write_text(
        "[plan]\nstart = [18.72, 59.31]\nbearing_deg = 45.0\n"
        "area = [[18.70, 59.30], [18.74, 59.30], [18.74, 59.32], [18.70, 59.32]]\n"
        "[limits]\nmax_time_s = 300.0\nmin_land_distance_m = 0.5\n[faults]\nchl_nan = [[100.0, 102.0]]\n"
    )
    cfg = load_config(ROOT / "configs" / "field_trial.toml", plan=plan)
    res = run_pipeline(cfg, tmp_path / "out", data_dir=olci.parent, kernel=LOW_RES_KERNEL, report=False)
    assert res.mission.end_reason == "time limit reached (limits.max_time_s = 300)" and res.mission.steps == 301
    ds = read_log(res.mission.logdir)
    codes = [REASONS[int(c)] for c in ds["reason_code"].values]
    assert codes[100:102] == ["nan_sample_skipped"] * 2
    assert compute_metrics(ds)["reached_front"]


def test_the_core_fed_a_recorded_message_list_reproduces_the_simulation_exactly(scenario, tmp_path):
    cfg, world = scenario
    cfg = apply_plan(
        {
            "plan": {"waypoints": [[21.04, 61.4051], [21.2, 61.4051]]},
            "faults": {"gps_dropout": [[700.0, 730.0]], "chl_spike": [[900.0, 40.0]]},
        },
        cfg,
    )
    sim = fly(cfg, world, tmp_path / "log", record_inputs=True)
    # no world object: the chart (land only) from the data arrays, a fresh frame, a fresh estimator
    chart = LandChart(world.lon.copy(), world.lat.copy(), world.land().copy(), world.grid_spacing_m())
    frame = LocalFrame(world.frame.lat0, world.frame.lon0)
    estimator = build_estimator(cfg, SYNTHETIC_KERNEL, world)
    del world
    core = TrackerCore(cfg, estimator, chart, frame, kernel=SYNTHETIC_KERNEL.kernel)
    replayed = replay_messages(core, sim.inputs)
    expected = decisions_table(sim.decisions)
    assert len(replayed) == sim.steps and expected.shape == (sim.steps, 24)
    np.testing.assert_array_equal(decisions_table(replayed), expected)
    assert [d.detail for d in replayed] == [d.detail for d in sim.decisions]
    # the same messages read back from the log
    core2 = TrackerCore(
        cfg, build_estimator(cfg, SYNTHETIC_KERNEL, scenario[1]), chart, frame, kernel=SYNTHETIC_KERNEL.kernel
    )
    np.testing.assert_array_equal(
        decisions_table(replay_messages(core2, messages_from_log(read_log(sim.logdir)))), expected
    )
    # and through the live driver's interface, in process
    core3 = TrackerCore(
        cfg, build_estimator(cfg, SYNTHETIC_KERNEL, scenario[1]), chart, frame, kernel=SYNTHETIC_KERNEL.kernel
    )
    link = MessageListLink(sim.inputs)
    live = run_live(core3, link, MissionLogWriter(tmp_path / "live", {"config": cfg.to_dict()}))
    assert live.steps == sim.steps and live.end_reason == sim.end_reason
    np.testing.assert_array_equal(decisions_table(link.sent), expected)
    assert read_log(tmp_path / "live").sizes["obs"] == sim.steps


def test_ticking_the_tree_every_step_decides_the_same(scenario, tmp_path):
    cfg, world = scenario
    cfg = apply_plan(
        {
            "plan": {"waypoints": [[21.04, 61.4051], [21.2, 61.4051]], "end_action": "return_to_start"},
            "limits": {"front_band": 0.0, "front_lost_s": 20.0, "max_time_s": 1200.0},
        },
        cfg,
    )
    events = fly(cfg, world, tmp_path / "events", record_inputs=True)
    core = synthetic_core(cfg, world, tick_every_step=True)
    every = fly(cfg, world, tmp_path / "every", record_inputs=True, core=core)
    np.testing.assert_array_equal(decisions_table(every.decisions), decisions_table(events.decisions))
    assert core.ticks == every.steps
    assert log_meta(read_log(events.logdir))["tree_ticks"] < every.steps / 10  # ticked on changes only
    br = read_log(events.logdir)["branch"].values
    assert (np.diff(br) != 0).sum() >= 6  # tracking lost and found again, several times


def test_every_setting_in_force_is_in_the_log(scenario, tmp_path):
    cfg, world = scenario
    res = fly(cfg.set({"control.alpha_seek": 12.5, "limits.energy_wh": 500.0}), world, tmp_path / "log")
    meta = log_meta(read_log(res.logdir))
    back = from_dict(meta["config"], "meta.json")
    assert back == cfg.set({"control.alpha_seek": 12.5, "limits.energy_wh": 500.0})
    assert meta["kernel"]["lengthscales_m"] == [16_633.0, 10_697.0] and meta["estimator"] == "GPGradientEstimator"
    assert meta["frame_origin"] == [world.frame.lat0, world.frame.lon0] and meta["dt_s"] == 1.0
    assert "front tracking" in meta["tree"] and meta["reasons"]["stuck_sensor"] == REASONS.index("stuck_sensor")


def test_a_sample_that_comes_after_its_silence_tick_does_not_run_the_clock_back(scenario):
    """At x20 a 0.1 s hiccup of the link is 2 s of mission: the driver ticks, then the sample stamped before
    the tick comes.  It is stepped at the tick's time: dead reckoning never runs backwards."""
    cfg, world = scenario
    core = synthetic_core(cfg, world)
    x0, y0 = core.start_xy
    messages = []
    for t in (0.0, 1.0, 2.0):
        messages += [Fix(t, x0 + t, y0), Attitude(t, 0.0, 1.0), Sample(t, 1.0)]
    messages += [Attitude(5.0, 0.0, 1.0), Tick(5.0), Sample(3.0, 1.0), Attitude(6.0, 0.0, 1.0), Sample(6.0, 1.0)]
    link = MessageListLink(messages)
    live = run_live(core, link, keep_decisions=True)
    assert [d.t for d in live.decisions] == [0.0, 1.0, 2.0, 5.0, 5.0, 6.0]
    east = [d.nav_x for d in live.decisions]
    assert all(b >= a for a, b in zip(east, east[1:]))  # heading east at 1 m/s: never back west
    assert east[4] == east[3] and east[5] == pytest.approx(east[3] + 1.0)


def test_every_event_of_a_step_is_logged_not_only_its_reason(scenario, tmp_path):
    """A step has one reason code; the operator's commands that came with it, and more than one command at a
    time, are its other events (Decision.also), which the log keeps: all of them, in the order they came."""
    from bloomtrack.missionlog import log_events

    cfg, world = scenario
    core = synthetic_core(cfg, world)
    x, y = core.start_xy
    core.step(0.0, 2.0, (x, y), 0.0, 1.0)
    core.command(Command(0.5, "set_delta_ref", 6.5))
    d = core.step(1.0, None, (x, y), 0.0, 1.0)  # no sample: that is the step's reason
    assert d.reason_code == REASONS.index("no_sample")
    assert [REASONS[c] for c, _ in d.also] == ["operator_set"] and "6.5" in d.also[0][1]
    core.close()

    class Operator:  # three commands before the step at 100 s, one of them refused
        def before_step(self, t, core):
            if t == 100.0:
                core.command(Command(t, "set_delta_ref", 6.5))
                core.command(Command(t, "set_delta_ref", -1.0))
                core.command(Command(t, "set_gains", {"alpha_seek": 20.0}))

        def after_step(self, t, row, decision):
            pass

    c = cfg.set({"limits.max_time_s": 200.0})
    fly(c, world, tmp_path / "ops", hooks=Operator())
    at_100 = [(REASONS[e["code"]], e["text"]) for e in log_events(read_log(tmp_path / "ops")) if e["t"] == 100.0]
    assert [code for code, _ in at_100] == ["operator_set", "operator_refused", "operator_set"], at_100
    assert "6.5" in at_100[0][1] and "alpha_seek" in at_100[2][1]


def test_a_return_to_the_front_that_goes_on_after_a_pause_is_logged_again(scenario, tmp_path):
    """control.return_band: the return starts while tracking; the operator pauses, then resumes with the
    vehicle still off the band: the return that follows is logged again (the operator sees why it turns).  The law
    reads the three-sample average, whose noise takes it off so narrow a band (the GP's posterior mean does not)."""
    from bloomtrack.missionlog import log_events

    cfg, world = scenario
    c = cfg.set({"control.return_band": 0.005, "control.measurement": "average"})
    first = log_events(read_log(fly(c, world, tmp_path / "free").logdir))
    t_back = min(e["t"] for e in first if REASONS[e["code"]] == "return_to_front")

    class Operator:  # pause a second into the return, resume 30 s later
        def before_step(self, t, core):
            if t in (t_back + 1.0, t_back + 31.0):
                core.command(Command(t, "pause" if t == t_back + 1.0 else "resume"))

        def after_step(self, t, row, decision):
            pass

    ds = read_log(fly(c.set({"limits.max_time_s": t_back + 40.0}), world, tmp_path / "paused", hooks=Operator()).logdir)
    resumed = int(t_back + 31.0)
    assert abs(ds["chl_filtered"].values[resumed] - ds["delta_ref"].values[resumed]) > 0.005  # still off the band
    events = [(e["t"], REASONS[e["code"]]) for e in log_events(ds) if e["t"] >= t_back]
    assert events[:4] == [
        (t_back, "return_to_front"),
        (t_back + 1.0, "operator_pause"),
        (t_back + 31.0, "return_to_front"),
        (t_back + 31.0, "operator_resume"),
    ], events


def test_the_law_reads_the_estimators_value_once_it_gives_a_gradient_with_measurement_estimate(scenario, tmp_path):
    """control.measurement = "estimate": from the step the estimator first gives a gradient, the filtered
    measurement (what the law, engagement and return band read, logged as chl_filtered) is the estimator's own
    value at the vehicle; before it, and with "average", the weighted average of the samples."""
    cfg, world = scenario
    seen = {}

    class Watch:
        def before_step(self, t, core):
            self.core = core

        def after_step(self, t, row, decision):
            est = self.core.estimator
            seen[t] = est.value() if est.gp.is_full else None

    c = cfg.set({"control.measurement": "estimate", "limits.max_time_s": 400.0})
    ds = read_log(fly(c, world, tmp_path / "estimate", hooks=Watch()).logdir)
    avg = read_log(fly(c.set({"control.measurement": "average"}), world, tmp_path / "average").logdir)
    t, filtered = ds["time"].values, ds["chl_filtered"].values
    full = np.array([seen[float(v)] is not None for v in t])
    assert 100 < full.sum() < len(t)
    np.testing.assert_array_equal(filtered[full], [seen[float(v)] for v in t[full]])
    w = np.array(cfg.control.measurement_weights) / np.sum(cfg.control.measurement_weights)
    first = int(np.argmax(full))
    wma = np.convolve(ds["chl_measured"].values, w[::-1], mode="valid")  # the average of the last three
    np.testing.assert_allclose(filtered[2:first], wma[: first - 2], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(avg["chl_filtered"].values[:first], filtered[:first])
    assert np.max(np.abs(avg["chl_filtered"].values[full] - filtered[full])) > 1e-4


def test_estimator_kernel_nu_builds_a_matern_52_gp_with_the_trained_hyperparameters(scenario, tmp_path):
    cfg, world = scenario
    est = build_estimator(cfg, SYNTHETIC_KERNEL, world)  # the default, 2.5
    plain = build_estimator(cfg.set({"estimator.kernel_nu": 1.5}), SYNTHETIC_KERNEL, world)
    assert est.gp.kernel.nu == 2.5 and plain.gp.kernel.nu == 1.5 == SYNTHETIC_KERNEL.kernel.nu
    assert (est.gp.kernel.variance, est.gp.kernel.lengthscales) == (
        plain.gp.kernel.variance,
        plain.gp.kernel.lengthscales,
    )
    c = cfg.set({"estimator.kernel_nu": 2.5, "limits.max_time_s": 400.0})
    a = read_log(fly(c, world, tmp_path / "nu25").logdir)
    b = read_log(fly(c.set({"estimator.kernel_nu": 1.5}), world, tmp_path / "nu15").logdir)
    full = np.isfinite(a["grad_raw_x"].values)
    assert full.sum() > 100 and not np.array_equal(a["grad_raw_x"].values[full], b["grad_raw_x"].values[full])


def test_measurement_estimate_with_an_estimator_that_has_no_value_is_refused(scenario):
    from bloomtrack.mission.config import MissionConfigError

    cfg, world = scenario

    class GradientOnly:
        window = 10

        def step(self, x, y, value):
            return (1.0, 0.0)

    with pytest.raises(MissionConfigError, match="control.measurement = 'estimate'.*GradientOnly has none"):
        TrackerCore(cfg.set({"control.measurement": "estimate"}), GradientOnly(), world.chart(), world.frame,
                    kernel=SYNTHETIC_KERNEL.kernel)  # fmt: skip


def test_operator_commands_pause_resume_retune_and_abort(scenario):
    cfg, world = scenario
    core = synthetic_core(cfg, world, autostart=False)
    x, y = core.start_xy
    d = core.step(0.0, 2.0, (x, y), 0.0, 1.0)
    assert BRANCHES[d.branch] == "idle" and d.speed_cmd == 0.0
    assert core.command(Command(0.5, "start")) == (True, "operator: start")
    d = core.step(1.0, 2.0, (x, y), 0.0, 1.0)
    assert BRANCHES[d.branch] == "plan" and d.reason_code == REASONS.index("operator_start")
    assert core.command(Command(1.5, "pause"))[0]
    d = core.step(2.0, 2.0, (x, y), 0.0, 1.0)
    assert BRANCHES[d.branch] == "hold" and d.speed_cmd == 0.0
    ok, text = core.command(Command(2.5, "set_delta_ref", float("inf")))
    assert not ok and "expected a finite number > 0" in text
    assert core.command(Command(2.6, "set_delta_ref", 6.5))[0] and core.command(Command(2.7, "resume"))[0]
    ok, text = core.command(Command(2.8, "set_plan", [[21.45, 61.45]]))  # on land
    assert not ok and "is on land" in text
    assert core.command(Command(2.9, "set_gains", {"alpha_seek": 20.0}))[0]
    d = core.step(3.0, 2.0, (x, y), 0.0, 1.0)
    assert BRANCHES[d.branch] == "plan" and d.delta_ref == 6.5 and core.law.alpha_seek == 20.0
    core.command(Command(3.5, "abort"))
    d = core.step(4.0, 2.0, (x, y), 0.0, 1.0)
    assert d.done and BRANCHES[d.branch] == "abort" and d.detail == "abort: operator abort"
    assert not core.command(Command(4.5, "resume"))[0]
    with pytest.raises(RuntimeError, match="after the mission ended"):
        core.step(5.0, 2.0, (x, y), 0.0, 1.0)
    core.close()


def test_a_neighbour_inside_the_separation_margin_is_steered_away_from(scenario):
    """fleet.min_separation_m 50 m + separation_margin_m 10 m: a neighbour 55 m north turns the vehicle due
    south (logged as vehicle_too_close); with no margin the same neighbour leaves its course alone."""
    cfg, world = scenario
    courses = {}
    for margin in (10.0, 0.0):
        core = synthetic_core(cfg.set({"fleet.min_separation_m": 50.0, "fleet.separation_margin_m": margin}), world)
        x, y = core.start_xy
        core.set_neighbours([(0.0, x, y + 55.0, 0.0, 0.0)])  # (t_fix, x, y, vx, vy), fresh
        d = core.step(0.0, 2.0, (x, y), 0.0, 1.0)
        courses[margin] = (d.course, d.reason_code == REASONS.index("vehicle_too_close"))
        core.close()
    assert courses[10.0] == (pytest.approx(-math.pi / 2), True)
    assert courses[0.0][1] is False and courses[0.0][0] != pytest.approx(-math.pi / 2)


def test_separation_keeps_farther_clear_of_an_older_fix(scenario):
    """The keep-out grows by fleet.separation_growth_m_s per second since the neighbour's fix: 70 m north is
    outside 50 + 10 m when the fix is fresh, inside 60 + 0.3 x 60 = 78 m when it is a minute old (steer due
    south); with no growth the old fix is as good as a fresh one."""
    cfg, world = scenario
    steered = {}
    for growth, age_s in ((0.3, 0.0), (0.3, 60.0), (0.0, 60.0)):
        c = cfg.set({"fleet.min_separation_m": 50.0, "fleet.separation_margin_m": 10.0})
        core = synthetic_core(c.set({"fleet.separation_growth_m_s": growth}), world)
        x, y = core.start_xy
        core.set_neighbours([(-age_s, x, y + 70.0, 0.0, 0.0)])  # a fix age_s old at t = 0
        d = core.step(0.0, 2.0, (x, y), 0.0, 1.0)
        steered[growth, age_s] = d.reason_code == REASONS.index("vehicle_too_close")
        if steered[growth, age_s]:
            assert d.course == pytest.approx(-math.pi / 2)
        core.close()
    assert steered == {(0.3, 0.0): False, (0.3, 60.0): True, (0.0, 60.0): False}


def test_neighbours_too_far_to_matter_are_skipped_with_the_same_answer(scenario):
    """A core skips spacing and separation when every neighbour's fix is beyond the reach where neither it nor
    its position carried forward (up to PREDICT_MAX_S at its velocity) can act; the answer must be the one the
    full checks give.  Random neighbours around the reach, some steered away from, some slowing or speeding
    the vehicle, some skipped: every answer equals the full checks'."""
    cfg, world = scenario
    c = cfg.set({"fleet.min_separation_m": 50.0, "fleet.spacing_m": 500.0, "fleet.spacing_gain": 0.5})
    core = synthetic_core(c, world)
    x, y = core.start_xy
    rng = np.random.default_rng(3)
    kinds = {"skipped": 0, "steered away": 0, "speed changed": 0}
    for _ in range(3000):
        t = 1000.0
        last = [
            (t - rng.uniform(0.0, 400.0), x + rng.uniform(-1300, 1300), y + rng.uniform(-1300, 1300),
             *rng.uniform(-1.5, 1.5, 2))
            for _ in range(rng.integers(1, 4))
        ]  # fmt: skip
        course, fx, fy, tracking = rng.uniform(-math.pi, math.pi), *rng.normal(size=2), bool(rng.integers(2))
        core.set_neighbours(last)
        skipped = all(math.hypot(nx - x, ny - y) > r for nx, ny, r in core._neighbour_reach)
        fast = core._fleet_adjust(t, x, y, course, 1.0, fx, fy, tracking)
        core._neighbour_reach = tuple((nx, ny, math.inf) for nx, ny, _ in core._neighbour_reach)  # never skip
        assert fast == core._fleet_adjust(t, x, y, course, 1.0, fx, fy, tracking)
        kinds["skipped"] += skipped
        kinds["steered away"] += fast[2]
        kinds["speed changed"] += fast[1] != 1.0
    core.close()
    assert min(kinds.values()) > 50, kinds  # 1422, 77 and 279 of 3000


def test_a_core_refits_its_kernel_on_the_samples_other_vehicles_send(scenario):
    """estimator.refit_kernel_s = 60: the GP's kernel is re-fitted each minute once the pooled samples (own
    and received, 30 m and 60 m to the side) spread across (at 60 s they spread 17 m along the track, under
    the 20 m needed: no fit; then at 120, 180, 240 and 300 s); without the others' samples it never is."""
    cfg, world = scenario
    cfg = cfg.set({"estimator.refit_kernel_s": 60.0, "estimator.window": 120})
    refits = {}
    for share in (True, False):
        core = synthetic_core(cfg, world)
        assert core.estimator.refit_every == 60
        x0, y0 = core.start_xy
        for k in range(300):
            x, y = x0 + k, y0
            if share:
                for side in (30.0, 60.0):
                    core.receive_sample(float(k), x, y + side, float(world.value((x, y + side))))
            core.step(float(k), float(world.value((x, y))), (x, y), 0.0, 1.0)
        k, trained = core.estimator.gp.kernel, SYNTHETIC_KERNEL.kernel
        refitted = (k.variance, k.lengthscales) != (trained.variance, trained.lengthscales)
        refits[share] = (core.estimator.refits, refitted)
        core.close()
    assert refits == {True: (4, True), False: (0, False)}


def test_no_sample_for_too_long_aborts(scenario):
    cfg, world = scenario
    cfg = cfg.set({"limits.max_sample_gap_s": 30.0})
    core = synthetic_core(cfg, world)
    x, y = core.start_xy
    core.feed(Sample(0.0, 2.0))
    decisions = [core.step(float(t), None, (x, y), 0.0, 0.0) for t in range(1, 32)]
    assert REASONS[decisions[0].reason_code] == "no_sample"
    assert decisions[-1].done and decisions[-1].detail == "abort: no chlorophyll sample for 31 s"
    core.close()


def test_waypoints_a_vehicle_stops_acknowledging_are_logged_then_abort(scenario):
    cfg, world = scenario
    cfg = cfg.set({"limits.max_wp_ack_s": 40.0})
    core = synthetic_core(cfg, world)
    x, y = core.start_xy
    reasons, last = {}, None
    for t in range(0, 200):
        if last is not None and not (20 <= t < 35 or t >= 60):  # the vehicle echoes the last waypoint, on time
            core.feed(WaypointAck(float(t), last))
        core.feed(Fix(float(t), x, y))
        d = core.feed(Sample(float(t), 2.0 + 0.05 * math.sin(t)))  # a live sensor (a constant one is stuck)
        last = d.t
        reasons.setdefault(REASONS[d.reason_code], []).append(t)
        if d.done:
            break
    # the ack at t 19 took the waypoint of 18: more than 10 s unacknowledged at 29; acks again at 35;
    # the last ack (t 59, of 58) and more than 40 s: the abort at 99
    assert reasons["waypoints_unacknowledged"] == [29, 69]
    assert reasons["waypoints_acknowledged_again"] == [35]
    assert d.done and d.t == 99 and d.detail == "abort: waypoints not acknowledged for 41 s"
    core.close()


def test_a_vehicle_that_never_acknowledges_is_not_held_to_it(scenario):
    cfg, world = scenario
    core = synthetic_core(cfg, world)
    x, y = core.start_xy
    decisions = [core.step(float(t), 2.0 + 0.05 * math.sin(t), (x, y), 0.0, 0.0) for t in range(0, 200)]
    assert not {REASONS[d.reason_code] for d in decisions} & {"waypoints_unacknowledged", "waypoint_ack_timeout"}
    assert not decisions[-1].done
    core.close()


def _progress_by_the_loop(window_s: float, returns: int, radius_m: float, track) -> list[str]:
    """The no-progress check as first written, a Python loop over the kept positions (the check's definition)."""
    kept, out, next_t = [], [], -math.inf
    for t, x, y in track:
        if t < next_t:
            out.append("")
            continue
        next_t = t + 10.0
        kept = [k for k in kept if k[0] >= t - window_s]
        passes, last = 0, -math.inf
        for t0, x0, y0 in kept:
            if t0 > t - 120.0:
                break
            if (x - x0) ** 2 + (y - y0) ** 2 <= radius_m**2:
                if t0 - last > 60.0:
                    passes += 1
                last = t0
        kept.append((t, x, y))
        out.append("circling" if passes + 1 >= returns else "")
    return out


@pytest.mark.parametrize("path", ["circle", "out_and_back", "straight", "wander"])
def test_the_no_progress_check_circling_and_not(path):
    """core.Progress (limits.no_progress_s): a vehicle circling a 600 m loop at 1 m/s is caught once it is back
    at a spot for the 3rd time in the window (a loop within the check's 25 m is one long pass, not circling);
    an out-and-back leg (each spot passed twice) and a straight leg are not; on every track, step for step,
    it says what the check's loop definition says (numpy arrays instead of the loop, with room made as the
    window slides)."""
    from bloomtrack.mission.core import Progress

    t = np.arange(0.0, 5400.0, 1.0)
    if path == "circle":
        r = 600.0 / (2 * math.pi)  # 1 m/s round a loop of 600 m: back at each spot every 10 minutes
        xy = np.column_stack([r * np.cos(t / r), r * np.sin(t / r)])
    elif path == "out_and_back":
        xy = np.column_stack([np.where(t < 2700, t, 5400 - t), np.zeros_like(t)])
    elif path == "straight":
        xy = np.column_stack([t, 0.3 * t])
    else:
        xy = np.cumsum(np.random.default_rng(3).normal(0.0, 1.5, (t.size, 2)), axis=0)
    check = Progress(1800.0, 3, 1.0)
    said = ["circling" if check.update(ti, x, y) else "" for ti, (x, y) in zip(t, xy)]
    assert said == _progress_by_the_loop(1800.0, 3, 25.0, zip(t, xy[:, 0], xy[:, 1]))
    caught = [ti for ti, s in zip(t, said) if s]
    if path == "circle":
        assert caught and 1170.0 <= caught[0] <= 1200.0  # within 25 m of its start for the 3rd time: two loops
    elif path in ("out_and_back", "straight"):
        assert caught == []
    else:
        assert caught  # a random walk stays near where it was: caught (the check's radius is 25 m)


def test_the_start_heads_for_the_prior_fronts_nearest_point_and_a_plan_needs_no_prior():
    """seek_setup: without waypoints, plan.seek = "prior_front" targets the previous days' front's vertex nearest
    the start, with the prior field for later and its switch pending; "prior_gradient" follows that field from the
    start; waypoints take neither, and the first course is to the first waypoint."""
    from bloomtrack.mission.core import seek_setup
    from bloomtrack.mission.worlds import Prior

    paper = Path(__file__).resolve().parents[1] / "configs" / "paper_mission.toml"
    field = object()  # the smoothed log mean: seek_setup only hands it on
    prior = Prior(front=[[(1000.0, 0.0), (1000.0, 900.0)], [(-300.0, -400.0), (0.0, -800.0)]], field=field)
    cfg = load_config(paper, ["plan.seek=prior_front"])
    frame = LocalFrame(cfg.start.lat, cfg.start.lon)  # the start at (0, 0)
    setup = seek_setup(cfg, frame, prior, (0.0, 0.0))
    assert setup.route.seek_target == (-300.0, -400.0) and setup.guided
    assert setup.heading0 == pytest.approx(math.atan2(-400.0, -300.0))
    assert setup.prior_field is field and not setup.prior_from_start
    assert setup.late_s == cfg.plan.seek_prior_gradient_after_s
    gradient = seek_setup(load_config(paper, ["plan.seek=prior_gradient"]), frame, prior, (0.0, 0.0))
    assert gradient.prior_field is field and gradient.prior_from_start and gradient.late_s is None
    lon, lat = frame.to_lonlat(0.0, 2000.0)  # 2 km north
    planned = load_config(paper, ["plan.seek=prior_front", f"plan.waypoints=[[{float(lon)}, {float(lat)}]]"])
    setup = seek_setup(planned, frame, prior, (0.0, 0.0))
    assert setup.prior_field is None and setup.late_s is None and not setup.guided
    assert setup.heading0 == pytest.approx(math.pi / 2, abs=1e-6)
