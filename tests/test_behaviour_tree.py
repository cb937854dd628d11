"""The behaviour-tree mission with injected faults, on the built-in synthetic scenario."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bloomtrack.logschema import BRANCHES, REASONS
from bloomtrack.mission import build_estimator, load_world, simulate
from bloomtrack.mission.plan import PlanError, apply_plan, validate_route
from bloomtrack.mission.scenario import synthetic_config
from bloomtrack.missionlog import log_events, log_meta, read_log
from conftest import SYNTHETIC_KERNEL

START = [21.04, 61.4051]  # about 1.5 km west of the synthetic front
EAST = [21.2, 61.4051]
AREA = [[20.5, 61.25], [21.3, 61.25], [21.3, 61.65], [20.5, 61.65]]


@pytest.fixture(scope="module")
def scenario(tmp_path_factory):
    cfg = synthetic_config(tmp_path_factory.mktemp("bt-scenario"))
    return cfg, load_world(cfg, None)


def fly(scenario, tmp_path, plan=None, limits=None, faults=None, sanity=None, name="log", kind="gp", environment=None):
    cfg, world = scenario
    cfg = cfg.set({"estimator.kind": kind})
    raw = {
        "plan": {"waypoints": [START, EAST], "area": AREA, **(plan or {})},
        "limits": {"max_time_s": 2400.0, **(limits or {})},
        "faults": faults or {},
    }
    if sanity:
        raw["sanity"] = sanity
    if environment:
        raw["environment"] = environment
    cfg = apply_plan(raw, cfg)
    validate_route(cfg, world.chart())  # a start or waypoint on land: rejected before anything runs
    res = simulate(cfg, world, build_estimator(cfg, SYNTHETIC_KERNEL, world), tmp_path / name, kernel=SYNTHETIC_KERNEL)
    ds = read_log(tmp_path / name)
    meta = log_meta(ds)
    return res.end_reason, ds, meta


def reasons_at(ds, meta):
    """The reason code's name at each step (the CF flag meanings)."""
    return np.array([REASONS[int(c)] for c in ds["reason_code"].values])


def event_texts(ds, code_name):
    return [(e["t"], e["text"]) for e in log_events(ds) if e["code"] == REASONS.index(code_name)]


def branch_names(ds, meta):
    return np.array([BRANCHES[int(b)] for b in ds["branch"].values])


def test_waypoints_lead_to_the_front_and_tracking_engages(scenario, tmp_path):
    reason, ds, meta = fly(scenario, tmp_path)
    br = branch_names(ds, meta)
    assert br[0] == "plan" and (br == "track").sum() > 600
    first_track = np.argmax(br == "track")
    assert abs(ds["chl_filtered"].values[first_track] - 0.95 * 7.45) < 0.5
    track = br == "track"
    assert np.percentile(np.abs(ds["chl_true"].values[track][300:] - 7.45), 95) < 0.2
    assert reason == "time limit reached (limits.max_time_s = 2400)"


def test_nan_samples_for_5_s_are_skipped_and_tracking_goes_on(scenario, tmp_path):
    reason, ds, meta = fly(scenario, tmp_path, faults={"chl_nan": [[1800.0, 1805.0]]})
    r, br, t = reasons_at(ds, meta), branch_names(ds, meta), ds["time"].values
    nan_steps = t[r == "nan_sample_skipped"]
    np.testing.assert_array_equal(nan_steps, np.arange(1800.0, 1805.0))
    assert [text for _, text in event_texts(ds, "nan_sample_skipped")] == ["NaN chlorophyll sample skipped"] * 5
    assert br[t == 1799.0][0] == "track" and np.all(br[(t >= 1800) & (t < 1900)] == "track")
    assert "stuck" not in reason and reason == "time limit reached (limits.max_time_s = 2400)"


def test_stuck_sensor_for_60_s_aborts_with_its_reason(scenario, tmp_path):
    reason, ds, meta = fly(scenario, tmp_path, faults={"chl_stuck": [[1500.0, 1700.0]]})
    assert reason == "abort: stuck chlorophyll sensor"
    t_end = ds["time"].values[-1]
    assert 1555.0 <= t_end <= 1561.0  # 60 s of identical readings
    assert branch_names(ds, meta)[-1] == "abort"


def test_gps_dropout_of_30_s_dead_reckons_without_abort(scenario, tmp_path):
    reason, ds, meta = fly(scenario, tmp_path, faults={"gps_dropout": [[1200.0, 1230.0]]})
    r = reasons_at(ds, meta)
    assert (r == "no_gps_fix_dead_reckoning").sum() == 30
    assert ds["fix_age"].values.max() == pytest.approx(30.0)
    assert reason.startswith("time limit reached")  # no abort for the dropout
    nav_err = np.hypot(ds["nav_x"].values - ds["x"].values, ds["nav_y"].values - ds["y"].values)
    assert nav_err.max() < 1e-6  # no current, no GPS noise: dead reckoning is exact


def test_a_long_gps_dropout_aborts(scenario, tmp_path):
    reason, *_ = fly(scenario, tmp_path, faults={"gps_dropout": [[600.0, 2000.0]]}, limits={"max_fix_age_s": 120.0})
    assert reason == "abort: no position fix for 121 s"


def test_gps_jump_is_rejected_and_a_spike_skipped(scenario, tmp_path):
    reason, ds, meta = fly(
        scenario, tmp_path, faults={"gps_jump": [[1000.0, 200.0, 0.0]], "chl_spike": [[1900.0, 60.0]]}
    )
    r, t = reasons_at(ds, meta), ds["time"].values
    assert r[t == 1000.0][0] == "gps_fix_rejected_dead_reckoning"
    assert r[t == 1900.0][0] == "spike_sample_skipped"
    assert event_texts(ds, "spike_sample_skipped") == [(1900.0, "chlorophyll spike 60 skipped")]
    assert reason.startswith("time limit reached")


def test_leaving_the_polygon_aborts(scenario, tmp_path):
    small = [[21.0, 61.39], [21.12, 61.39], [21.12, 61.42], [21.0, 61.42]]
    reason, ds, meta = fly(
        scenario,
        tmp_path,
        plan={"area": small, "waypoints": [], "start": START, "bearing_deg": 90.0},
        limits={"max_time_s": 8000.0},
    )
    assert reason == "abort: left the operating area"
    assert "track" in set(branch_names(ds, meta))  # it left while following the front


def test_a_waypoint_on_land_rejects_the_plan_before_it_starts(scenario, tmp_path):
    with pytest.raises(PlanError, match=r"plan\.waypoints\[1\] = \[21\.45, 61\.45\] is on land"):
        fly(scenario, tmp_path, plan={"waypoints": [START, [21.45, 61.45]], "area": []})
    assert not (tmp_path / "log").exists()
    with pytest.raises(PlanError, match=r"plan\.start = .* on land"):
        fly(scenario, tmp_path, plan={"waypoints": [], "start": [21.45, 61.45], "area": []})


def test_a_leg_across_land_is_refused_and_named_though_both_ends_are_at_sea(scenario):
    from bloomtrack.mission.plan import RouteError, check_route, route_summary

    cfg, world = scenario
    chart = world.chart()
    a, b = [21.36, 61.47], [21.36, 61.52]  # at sea, with the headland at 61.49-61.50 between them
    assert chart.land_at_lonlat(*a) == chart.land_at_lonlat(*b) == "water"
    assert chart.land_at_lonlat(21.36, 61.495) == "land"
    plan = apply_plan({"plan": {"waypoints": [START, a, b], "area": []}}, cfg)
    with pytest.raises(RouteError, match=r"the leg plan\.waypoints\[1\] -> plan\.waypoints\[2\] is on land at") as exc:
        validate_route(plan, chart)
    assert (exc.value.kind, exc.value.index) == ("leg", 2)  # the route is start, wp0, wp1, wp2: leg 2 is wp1 -> wp2
    # round the headland by the west instead: accepted, with the legs' length, time and energy
    west = [21.30, 61.47]
    around = apply_plan({"plan": {"waypoints": [START, west, a], "area": []}, "limits": {"energy_wh": 1.0}}, cfg)
    check = check_route(around, chart)
    assert check.problem is None and len(check.legs_m) == 3
    import pyproj

    geod = pyproj.Geod(ellps="WGS84")
    route = [START, START, west, a]
    want = sum(geod.inv(*route[k], *route[k + 1])[2] for k in range(3))
    assert check.length_m == pytest.approx(want, rel=1e-12)
    assert check.time_s == pytest.approx(want / around.vehicle.speed_m_s)
    assert check.energy_wh == pytest.approx(around.limits.power_w(around.vehicle.speed_m_s) * check.time_s / 3600)
    summary = route_summary(around, check)
    assert summary["text"].startswith(f"3 leg(s), {want / 1000:.2f} km") and "of 1 Wh" in summary["text"]
    assert any("more than limits.energy_wh = 1" in w for w in summary["warnings"])


def test_the_stop_latitude_and_the_return_leg_are_checked(scenario):
    from bloomtrack.mission.plan import RouteError, check_route

    cfg, world = scenario
    chart = world.chart()
    north = apply_plan({"plan": {"waypoints": [START, [21.1, 61.5]], "area": []}, "limits": {"max_lat": 61.45}}, cfg)
    with pytest.raises(RouteError, match=r"plan\.waypoints\[1\] = \[21\.1, 61\.5\] is beyond limits\.max_lat = 61\.45"):
        validate_route(north, chart)
    # return_to_start adds the leg home; a leg nearer land than min_land_distance_m is a warning, not a refusal
    home = apply_plan(
        {
            "plan": {"waypoints": [START, [21.30, 61.47]], "area": [], "end_action": "return_to_start"},
            "limits": {"min_land_distance_m": 5000.0},
        },
        cfg,
    )
    check = check_route(home, chart)
    assert check.problem is None and len(check.legs_m) == 3 and check.points[-1] == check.points[0]
    assert any("passes" in w and "limits.min_land_distance_m = 5000" in w for w in check.warnings)


def test_a_current_at_1_5_times_the_speed_ends_by_the_limits(scenario, tmp_path):
    reason, ds, meta = fly(
        scenario,
        tmp_path,
        environment={"current_m_s": 1.5, "current_bearing_deg": 270.0},
        limits={"max_time_s": 6000.0},
    )
    limits = (
        "abort: left the operating area",
        "abort: left the chart (off the data's grid)",
        "left the data (land or off the grid)",
        "time limit reached (limits.max_time_s = 6000)",
    )
    assert reason in limits and "traceback" not in meta
    assert ds["x"].values[-1] < ds["x"].values[0] - 1000  # swept west by the current it cannot stem


def test_no_front_the_mission_ends_by_its_plan(scenario, tmp_path):
    reason, ds, meta = fly(
        scenario,
        tmp_path,
        plan={"delta_ref": 500.0, "waypoints": [START, [21.1, 61.4051]]},
        limits={"max_time_s": 6000.0},
    )
    assert reason == "plan complete: surfaced at the last waypoint"
    assert "track" not in set(branch_names(ds, meta))


def test_return_to_start(scenario, tmp_path):
    reason, ds, meta = fly(
        scenario,
        tmp_path,
        plan={"delta_ref": 500.0, "end_action": "return_to_start", "waypoints": [START, [21.07, 61.4051]]},
        limits={"max_time_s": 6000.0},
    )
    assert reason == "plan complete: returned to the start and surfaced"
    end = np.array([ds["x"].values[-1], ds["y"].values[-1]])
    start = np.array([ds["x"].values[0], ds["y"].values[0]])
    assert np.hypot(*(end - start)) <= 21.0


def test_plan_validation_names_field_and_value():
    from bloomtrack.mission import MissionConfig

    cfg = MissionConfig()
    with pytest.raises(PlanError, match=r"plan\.end_action = 'dive' is out of range"):
        apply_plan({"plan": {"start": START, "end_action": "dive"}}, cfg)
    with pytest.raises(PlanError, match=r"limits\.energy_wh = -5 is out of range"):
        apply_plan({"plan": {"start": START}, "limits": {"energy_wh": -5}}, cfg)
    with pytest.raises(PlanError, match=r"unknown key faults\.laser"):
        apply_plan({"plan": {"start": START}, "faults": {"laser": [[1, 2]]}}, cfg)
    with pytest.raises(
        PlanError, match=r"plan\.waypoints = \[\[1, 2, 3\]\] is out of range; expected a list of \[lon, lat\]"
    ):
        apply_plan({"plan": {"waypoints": [[1, 2, 3]]}}, cfg)
    with pytest.raises(PlanError, match=r"faults\.current = .* is set in \[environment\]"):
        apply_plan({"plan": {"start": START}, "faults": {"current": [0.1, 90.0, 0.0]}}, cfg)
    with pytest.raises(PlanError, match=r"plan\.delta_ref = -1 is out of range"):
        apply_plan({"plan": {"start": START, "delta_ref": -1}}, cfg)


intervals = st.lists(st.tuples(st.floats(0, 900), st.floats(1, 120)).map(lambda p: [p[0], p[0] + p[1]]), max_size=2)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    nan=intervals,
    stuck=intervals,
    dropout=intervals,
    spike=st.lists(st.tuples(st.floats(0, 900), st.floats(-50, 400)).map(list), max_size=2),
    jump=st.lists(st.tuples(st.floats(0, 900), st.floats(-500, 500), st.floats(-500, 500)).map(list), max_size=2),
    current=st.tuples(st.floats(0, 2), st.floats(0, 359), st.sampled_from([None, 600.0])),
    wp=st.lists(st.tuples(st.floats(20.95, 21.15), st.floats(61.3, 61.5)).map(list), min_size=0, max_size=3),
    kind=st.sampled_from(["gp", "lsq"]),
)
def test_every_mission_ends_with_a_logged_reason(
    scenario, tmp_path_factory, nan, stuck, dropout, spike, jump, current, wp, kind
):
    tmp = tmp_path_factory.mktemp("prop")
    faults = {"chl_nan": nan, "chl_stuck": stuck, "gps_dropout": dropout, "chl_spike": spike, "gps_jump": jump}
    env = {"current_m_s": current[0], "current_bearing_deg": current[1]}
    if current[2] is not None:
        env["tidal_period_s"] = current[2]
    try:
        reason, ds, meta = fly(
            scenario,
            tmp,
            plan={"waypoints": [START] + wp},
            faults=faults,
            limits={"max_time_s": 900.0},
            kind=kind,
            environment=env,
        )
    except PlanError as exc:  # a drawn waypoint on land: rejected up front, with its name
        assert "plan.waypoints[" in str(exc)
        return
    assert reason and not reason.startswith("error"), (reason, meta.get("traceback"))
    assert ds.sizes["obs"] >= 1 and ds.attrs["end_reason"] == reason


def test_cli_show_tree_and_plan_mission(tmp_path):
    from typer.testing import CliRunner

    from bloomtrack.cli import app

    runner = CliRunner()
    r = runner.invoke(app, ["mission", "--show-tree"])
    assert r.exit_code == 0 and "front tracking" in r.output and "Emergency" in r.output
    plan = tmp_path / "plan.toml"
    plan.write_text(
        f"[plan]\nwaypoints = [{START}, {EAST}]\n[limits]\nmax_time_s = 900.0\n[faults]\nchl_nan = [[100.0, 103.0]]\n"
    )
    out = tmp_path / "run"
    fast = ["--set", "estimator.kind=lsq", "--set", "data.training_points=200", "--set", "data.training_starts=1"]
    r = runner.invoke(app, ["mission", "--plan", str(plan), "-o", str(out), *fast])
    assert r.exit_code == 0, r.output
    assert "time limit reached (limits.max_time_s = 900)" in " ".join(r.output.split())
    assert (out / "branches.png").exists() and (out / "metrics.json").exists()
    bad = tmp_path / "bad.toml"
    bad.write_text("[plan]\nwaypoints = [[21.04, 61.4051], [21.45, 61.45]]\n")
    r = runner.invoke(app, ["mission", "--plan", str(bad), "-o", str(tmp_path / "bad"), *fast])
    assert r.exit_code == 2 and "plan.waypoints[1]" in r.output


def test_front_lost_falls_back_to_the_plan_and_engages_again(scenario, tmp_path):
    # a zero-width band: the filtered reading is never exactly delta_ref, so 20 s after engaging the
    # front counts as lost; the plan takes over and the tree engages again at once
    reason, ds, meta = fly(scenario, tmp_path, limits={"front_band": 0.0, "front_lost_s": 20.0})
    br = branch_names(ds, meta)
    switches = np.flatnonzero((br[1:] == "plan") & (br[:-1] == "track"))
    assert len(switches) >= 3
    assert br[switches[0] + 2] == "track"  # found again right after


@pytest.mark.parametrize(
    "limits, expected",
    [
        ({"energy_wh": 2.0, "hotel_w": 15.0, "drag_w_per_m3s3": 10.0}, "abort: energy budget spent"),
        ({"max_distance_from_start_m": 500.0}, "abort: too far from the start"),
    ],
)
def test_energy_and_distance_limits(scenario, tmp_path, limits, expected):
    reason, ds, meta = fly(scenario, tmp_path, limits=limits)
    assert reason == expected
    if "energy_wh" in limits:  # 25 W for 2 Wh: 288 s
        assert ds["time"].values[-1] == pytest.approx(2.0 / 25.0 * 3600.0, abs=2.0)


def test_the_trees_leaves_hold_the_behaviours_the_core_runs(scenario):
    """The tree decides: each action leaf holds one of the core's behaviour objects, and the core steps with
    the one the tree selected (behaviours.py); a pause selects Hold, a resume the behaviour before it."""
    import py_trees

    from bloomtrack.mission.core import TrackerCore
    from bloomtrack.mission.messages import Command

    cfg, world = scenario
    cfg = apply_plan({"plan": {"waypoints": [START, EAST]}, "limits": {"max_time_s": 600.0}}, cfg)
    cfg = cfg.set({"estimator.kind": "lsq", "control.gradient_filter": "lowpass"})
    core = TrackerCore(cfg, build_estimator(cfg, None, world), world.chart(), world.frame)
    try:
        leaves = {n.name: n.behaviour for n in core.tree.iterate() if hasattr(n, "behaviour")}
        assert leaves["TrackFront: seek + follow"] is core.track and leaves["FollowPlan"] is core.behaviours["plan"]
        assert {id(b) for b in leaves.values()} <= {id(b) for b in core.behaviours.values()}
        x, y = core.start_xy
        d = core.step(0.0, 3.0, (x, y), 0.0, 1.0)
        assert BRANCHES[d.branch] == "plan" and core.active is core.behaviours["plan"]
        core.command(Command(1.0, "pause"))
        core.step(1.0, 3.0, (x, y), 0.0, 0.0)
        assert core.active is core.behaviours["hold"] and core.active.branch == "hold"
        tip = core.tree.tip()
        assert isinstance(tip, py_trees.behaviour.Behaviour) and tip.name == "Hold"
        core.command(Command(2.0, "resume"))
        d = core.step(2.0, 3.0, (x, y), 0.0, 0.0)
        assert core.active is core.behaviours["plan"] and d.speed_cmd == cfg.vehicle.speed_m_s
    finally:
        core.close()


def test_a_steps_events_keep_the_first_reason_and_the_rest_beside_it():
    from bloomtrack.mission.behaviours import StepEvents

    e = StepEvents()
    e.offer(7, "engaged")  # none yet: it becomes the reason
    e.offer(8, "late seek")  # a reason already: dropped
    e.add(9, "back to the front")  # a reason already: kept beside it
    assert (e.code, e.detail, e.also) == (7, "engaged", [(9, "back to the front")])
    e.set(5, "no GPS fix")  # navigation's verdict overrides
    assert (e.code, e.detail) == (5, "no GPS fix")
    f = StepEvents()
    f.add(9, "back")
    assert (f.code, f.also) == (9, [])


def test_a_closed_contour_is_left_twice_then_the_third_loop_aborts(scenario):
    """Circling while tracking (core.Progress on a 600 m loop, the no-progress check): with
    limits.loop_escapes = 2 the tree selects LeaveLoop, which holds the course away from the loop's centre for
    control.leave_loop_m and hands back to TrackFront; the third loop is the no-progress abort, saying so."""
    import math

    from bloomtrack.mission.core import TrackerCore

    cfg, world = scenario
    cfg = apply_plan({"plan": {"waypoints": [START, EAST]}, "limits": {"max_time_s": 20000.0, "loop_escapes": 2}}, cfg)
    cfg = cfg.set({"estimator.kind": "lsq", "control.gradient_filter": "lowpass", "sensor.gps_noise_m": 0.0})
    core = TrackerCore(cfg, build_estimator(cfg, None, world), world.chart(), world.frame)
    x0, y0 = core.start_xy
    r = 600.0 / (2 * math.pi)  # 1 m/s round a loop of 600 m, centred on (cx, cy)
    chl = lambda x, y: cfg.control.delta_ref + 0.002 * (x - x0)  # noqa: E731 - a front through the loop
    t, cx, cy, branches, texts = 0.0, x0, y0, [], []
    try:
        for loop in range(3):
            for k in range(3000):  # round the loop until the check catches it
                a = k / r
                x, y = cx + r * math.cos(a), cy + r * math.sin(a)
                d = core.step(t, chl(x, y), (x, y), a + math.pi / 2, 1.0)
                t += 1.0
                branches.append(BRANCHES[d.branch])
                texts += [d.detail] + [text for _, text in d.also]
                if BRANCHES[d.branch] in ("leave", "abort"):
                    break
            if loop < 2:
                assert BRANCHES[d.branch] == "leave" and branches[-2] == "track"
                assert abs(math.remainder(d.course - math.atan2(y - cy, x - cx), math.tau)) < 0.05  # away from it
                lx, ly, course = x, y, d.course
                for s in range(1, 2000):  # along the leave course until the tree hands back to the front
                    x, y = lx + s * math.cos(course), ly + s * math.sin(course)
                    d = core.step(t, chl(x, y), (x, y), course, 1.0)
                    t += 1.0
                    if BRANCHES[d.branch] != "leave":
                        break
                    assert d.course == course
                assert BRANCHES[d.branch] == "track" and s == pytest.approx(cfg.control.leave_loop_m, abs=1.0)
                cx, cy = x - r, y  # the next loop starts here
    finally:
        core.close()
    assert BRANCHES[d.branch] == "abort"
    leaves = [s for s in texts if s.startswith("closed contour")]
    said = "closed contour (circling while tracking): leaving it away from its centre"
    said += f" for {cfg.control.leave_loop_m:g} m"
    assert leaves == [f"{said} (1 of 2)", f"{said} (2 of 2)"]
    assert d.detail.startswith("abort: no progress") and d.detail.endswith("(after leaving 2 closed contours)")


def test_the_course_off_a_closed_contour():
    """behaviours.leave_course: away from the loop's centre; along the prior front's tangent in the direction the
    law followed (the bearing's when it has none); the plan's bearing; away where the prior front is missing."""
    import math

    from bloomtrack.mission.behaviours import leave_course

    front = [np.array([[0.0, -1000.0], [0.0, 0.0], [0.0, 1000.0]])]  # a prior front due north-south
    assert leave_course("away", 10.0, 0.0, (0.0, 0.0), (math.nan, math.nan), front, 1.0) == pytest.approx(0.0)
    assert leave_course("prior_front", 50.0, 0.0, (0.0, 0.0), (0.1, -1.0), front, 0.0) == pytest.approx(-math.pi / 2)
    assert leave_course("prior_front", 50.0, 0.0, (0.0, 0.0), (math.nan,) * 2, front, 1.5) == pytest.approx(math.pi / 2)
    assert leave_course("plan", 10.0, 0.0, (0.0, 0.0), (1.0, 0.0), front, 0.7) == 0.7
    assert leave_course("prior_front", 0.0, 10.0, (0.0, 0.0), (1.0, 0.0), None, 0.7) == pytest.approx(math.pi / 2)
