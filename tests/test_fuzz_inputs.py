"""Fuzzing the mission's inputs: random config values and plan files, through the command line.

Every input either runs (exit 0, a readable strict-JSON metrics.json, at least one step, finite
numbers where the front was reached) or ends with exit 2 and one line of error, never a traceback."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from bloomtrack.cli import app
from bloomtrack.mission.config import SECTIONS
from conftest import SYNTHETIC_KERNEL

runner = CliRunner()
OUTCOMES: dict[tuple[str, int], int] = {}  # (fuzz test, exit code) -> examples drawn
FIELDS = {(sec, f.name): f for sec, cls in SECTIONS.items() for f in dataclasses.fields(cls)}
KEYS = list(FIELDS)
OPTIONS = ["gp", "lsq", "kalman", "lowpass", "surface", "return_to_start", "kinematic", "auv3dof", "sam", "remus100"]
OPTIONS += ["bicubic", "bilinear", "prior_front", "bearing"]
NUMBERS = st.one_of(
    st.integers(-10, 10**7),
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from([0, 1, -1, 0.5, 1e-9, 1e9, 61.5, 21.0, 359.9, 360.0]),
)
VALUES = st.one_of(
    NUMBERS,
    st.booleans(),
    st.text(alphabet="abc[]{}=.,_ -/\\\"'\n", max_size=12),
    st.sampled_from(OPTIONS),
    st.lists(NUMBERS, max_size=4),
    st.lists(st.lists(NUMBERS, min_size=0, max_size=4), max_size=3),
)


def plausible(key: tuple[str, str]) -> st.SearchStrategy:
    """A value of the key's own type near its default that passes the key's own check (most should run)."""
    f = FIELDS[key]
    default, check = f.default, f.metadata.get("check") or (lambda v: True)
    if isinstance(default, bool):
        return st.booleans()
    if isinstance(default, int):
        return st.integers(max(default // 2, 0), default * 2 + 1).filter(check)
    if isinstance(default, float):
        return (st.floats(default * 0.5, default * 2.0) if default > 0 else st.floats(0.0, 2.0)).filter(check)
    if isinstance(default, str):
        valid = [o for o in OPTIONS if check(o)] if f.metadata.get("check") else []
        return st.sampled_from(valid) if valid else st.nothing()
    if default is None and key[0] not in ("data", "start", "trial"):
        return st.floats(0.5, 5000.0).filter(check)
    return st.nothing()


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    return "[" + ", ".join(toml_value(x) for x in v) + "]"


def toml(sections: dict[str, dict]) -> str:
    return "".join(
        f"[{sec}]\n" + "".join(f"{k} = {toml_value(v)}\n" for k, v in body.items()) + "\n"
        for sec, body in sections.items()
    )


@pytest.fixture(scope="module")
def base(synthetic_scenario, tmp_path_factory):
    """The synthetic scenario's mission, with a kernel file (no training in the loop)."""
    d = tmp_path_factory.mktemp("fuzzbase")
    SYNTHETIC_KERNEL.save(d / "kernel.json")
    s = synthetic_scenario
    return {
        "data": {
            "world": str(s.l3_path),
            "training": str(s.model_path),
            "day": s.mission_day,
            "kernel": str(d / "kernel.json"),
        },
        "start": {"lat": s.start_lat, "lon": s.start_lon, "bearing_deg": (90.0 - s.start_heading_deg) % 360.0},
    }


def _check(r, out, test: str) -> None:
    OUTCOMES[test, r.exit_code] = OUTCOMES.get((test, r.exit_code), 0) + 1
    assert r.exit_code in (0, 2), (r.exit_code, r.output, r.exception)
    assert "Traceback" not in r.output, r.output
    if r.exit_code == 2:
        errors = [ln for ln in r.output.splitlines() if ln.startswith("error:")]
        assert len(errors) == 1, r.output
        return

    def refuse(name):
        raise AssertionError(f"metrics.json holds {name}")

    fleet = (out / "fleet.json").exists()  # a config with fleet.vehicles > 1: every vehicle's metrics
    files = sorted(out.glob("vehicle_*/metrics.json")) if fleet else [out / "metrics.json"]
    if fleet:
        json.loads((out / "fleet.json").read_text(), parse_constant=refuse)
        assert len(files) >= 2, r.output
    for path in files:
        m = json.loads(path.read_text(), parse_constant=refuse)
        assert m["steps"] >= 1, r.output
        assert m["path_length_m"] is not None and math.isfinite(m["path_length_m"])
        if m["reached_front"]:
            assert m["tracking_rms"] is not None and math.isfinite(m["tracking_rms"]), m
        else:
            assert m["tracking_rms"] is None and "front" in r.output.lower(), r.output


def _run(tmp_path_factory, sections, extra_args=()):
    d = tmp_path_factory.mktemp("fuzz")
    cfg = d / "mission.toml"
    cfg.write_text(toml(sections))
    out = d / "out"
    # a short mission whatever the file says: the command line has the last word; no figures (most of a short
    # mission's time: the figures of real missions are tested in test_figures.py and test_bad_input.py)
    args = ["mission", str(cfg), "-o", str(out), "--no-figures", *extra_args, "--set", "limits.max_time_s=120"]
    return runner.invoke(app, args), out


FUZZ = settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow]
)


PLAUSIBLE = [k for k in KEYS if not plausible(k).is_empty]
ANY_KEY = st.sampled_from(KEYS + [("limits", "no_such_key"), ("nosection", "x")])
IN_RANGE = st.sampled_from(PLAUSIBLE).flatmap(lambda k: st.tuples(st.just(k), plausible(k)))
CHANGE = st.one_of(IN_RANGE, IN_RANGE, st.tuples(ANY_KEY, VALUES))  # 2 in type and range : 1 anything


def _shares(test: str) -> dict:
    """The fuzz test's draws by exit code; not vacuous: a good share fly a mission and a good share are refused
    (the draws are the same on every run: derandomised in conftest)."""
    outcomes = {code: n for (name, code), n in OUTCOMES.items() if name == test}
    total = sum(outcomes.values())
    assert total > 0 and outcomes.get(0, 0) >= 0.15 * total and outcomes.get(2, 0) >= 0.15 * total, outcomes
    return outcomes


@pytest.mark.slow
def test_random_config_values_run_or_fail_in_one_line(base, tmp_path_factory):
    for key in [k for k in OUTCOMES if k[0] == "config"]:
        del OUTCOMES[key]
    _fuzz_config(base, tmp_path_factory)  # hypothesis draws its examples here
    _shares("config")


@settings(FUZZ, max_examples=30)  # the slowest test of the suite (fleets of up to 16 vehicles): 30 draws
@given(changes=st.lists(CHANGE, max_size=3))
def _fuzz_config(base, tmp_path_factory, changes):
    sections = json.loads(json.dumps(base))
    for (sec, key), value in changes:
        if (sec, key) == ("limits", "max_time_s"):
            continue  # overridden on the command line
        sections.setdefault(sec, {})[key] = value
    r, out = _run(tmp_path_factory, sections)
    _check(r, out, "config")


# around the synthetic scenario's grid (20.39-21.51 E, 61.18-61.72 N): some points off it, some on land
LONLAT = st.tuples(st.floats(20.3, 21.6, allow_nan=False), st.floats(61.1, 61.8, allow_nan=False))
ON_GRID = st.tuples(st.floats(20.45, 21.2), st.floats(61.22, 61.68))  # west of the coast (clouds may hide some)


# A plan of the right shape on the chart (most run; some points fall on land), or anything at all.
PLAUSIBLE_PLAN = st.fixed_dictionaries(
    {
        "waypoints": st.lists(ON_GRID.map(list), min_size=1, max_size=4),
        "end_action": st.sampled_from(["surface", "return_to_start"]),
    },
    optional={"delta_ref": st.floats(1.0, 15.0), "start": ON_GRID.map(list)},
)
ANY_PLAN = st.fixed_dictionaries(
    {"waypoints": VALUES, "end_action": VALUES},
    optional={"area": st.one_of(st.lists(LONLAT.map(list), max_size=5), VALUES), "delta_ref": NUMBERS, "start": VALUES},
)


@pytest.mark.slow
def test_random_plan_files_run_or_fail_in_one_line(base, tmp_path_factory):
    for key in [k for k in OUTCOMES if k[0] == "plan"]:
        del OUTCOMES[key]
    _fuzz_plan(base, tmp_path_factory)
    _shares("plan")


@FUZZ
@given(plan=st.one_of(PLAUSIBLE_PLAN, ANY_PLAN))
def _fuzz_plan(base, tmp_path_factory, plan):
    d = tmp_path_factory.mktemp("plan")
    (d / "plan.toml").write_text(toml({"plan": plan}))
    r, out = _run(tmp_path_factory, base, ["--plan", str(d / "plan.toml")])
    _check(r, out, "plan")
