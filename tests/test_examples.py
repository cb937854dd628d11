"""The shipped examples run as their README writes them: the three plans (each ending as its first lines
say), the bloom map of the survey, and the replay of the recorded trial in both its forms."""

from __future__ import annotations

import json
import re
import shlex
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from bloomtrack.cli import app
from bloomtrack.logschema import BRANCHES, REASONS
from bloomtrack.missionlog import log_events, read_log

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
PLANS = sorted((EXAMPLES / "plans").glob("*.toml"))


def readme_commands() -> list[str]:
    """The `bloomtrack ...` lines of examples/README.md's bash blocks, in order."""
    blocks = re.findall(r"```bash\n(.*?)```", (EXAMPLES / "README.md").read_text(), flags=re.S)
    return [line for block in blocks for line in block.splitlines() if line.startswith("bloomtrack ")]


def header(plan: Path) -> tuple[str, str]:
    """A plan's command (its `#   bloomtrack ...` line and continuations) and its `# ends:` line."""
    text = plan.read_text()
    command = re.search(r"^#\s+(bloomtrack .*?)$(?:\n#\s+(-.*?)$)?", text, flags=re.M)
    ends = re.search(r"^# ends: (.*)$", text, flags=re.M)
    assert command and ends, f"{plan.name}: its first lines name the command and how it ends"
    return " ".join(p.rstrip(" \\") for p in command.groups() if p), ends.group(1)


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    """Every README command, run as written in a folder holding the clone's configs/ and examples/."""
    work = tmp_path_factory.mktemp("examples")
    for name in ("configs", "examples"):
        (work / name).symlink_to(ROOT / name)
    import os

    here = os.getcwd()
    os.chdir(work)
    outputs = {}
    try:
        for line in readme_commands():
            r = CliRunner().invoke(app, shlex.split(line)[1:])
            assert r.exit_code == 0, f"{line}\n{r.output}"
            outputs[line] = r.output
    finally:
        os.chdir(here)
    return work, outputs


def test_every_plan_is_in_the_readme_with_its_own_command():
    assert [p.stem for p in PLANS] == ["fault_drill", "seek_then_track", "survey"]
    for plan in PLANS:
        command, _ = header(plan)
        assert command in readme_commands(), f"{plan.name}: {command!r} is not in examples/README.md"


@pytest.mark.parametrize("plan", PLANS, ids=lambda p: p.stem)
def test_each_plan_ends_as_it_says_and_flies_what_it_says(ran, plan):
    work, _ = ran
    command, ends = header(plan)
    out = work / shlex.split(command)[shlex.split(command).index("-o") + 1]
    log = read_log(out / "log")
    assert log.attrs["end_reason"] == ends
    branches = {BRANCHES[int(b)] for b in log["branch"].values}
    events = {REASONS[e["code"]] for e in log_events(log)}
    if plan.stem == "seek_then_track":
        assert "track" in branches and "front_engaged" in events
        assert json.loads((out / "metrics.json").read_text())["tracking_rms_settled"] < 0.05
    elif plan.stem == "survey":
        assert "track" not in branches and "front_engaged" not in events  # a survey: never tracks
        lon, lat = float(log["lon"].values[-1]), float(log["lat"].values[-1])
        start = tomllib.loads(plan.read_text())["plan"]["start"]
        assert abs(lon - start[0]) < 1e-3 and abs(lat - start[1]) < 1e-3  # back at the start
        assert (out / "bloom_map.nc").exists()  # bloomtrack bloom-map out/survey/log
    else:
        assert {"spike_sample_skipped", "gps_fix_rejected_dead_reckoning", "stuck_sensor"} <= events, events


def test_the_recorded_trial_replays_the_same_from_its_csv_and_its_bag(ran):
    work, outputs = ran
    csv = json.loads((work / "out" / "replay" / "metrics.json").read_text())
    bag = json.loads((work / "out" / "replay_bag" / "metrics.json").read_text())
    for key in ("steps", "tracking_rms", "gradient_median_rad", "gradient_paper_median_rad", "path_length_m"):
        assert csv[key] == pytest.approx(bag[key], rel=1e-9), key
    compared = json.loads((work / "out" / "replay" / "comparison.json").read_text())
    assert set(compared["gradient_errors"]) == {"onboard", "gp", "lsq"}  # the sidecar's kernel: GP re-estimates
    assert compared["onboard_vs_gp"]["median_rad"] < 0.02  # the shipped kernel, near the trial's own (0.004)
    # the replay reads the map as the vehicle's sensor did: each recorded sample back, to its noise (0.001)
    recorded = pd.read_csv(EXAMPLES / "trial" / "ros" / "bloomtrack-algae_tracking-chlorophyll_sampling.csv")
    replayed = read_log(work / "out" / "replay" / "log")["chl_true"].values
    off = np.abs(replayed - recorded["sample"].to_numpy())
    assert len(off) == 601 and np.median(off) < 0.002 and off.max() < 0.006
    line = next(k for k in outputs if k.startswith("bloomtrack replay examples/trial/ros"))
    assert "GP (recomputed)" in outputs[line] and "tracking error RMS (chl - delta_ref)" in outputs[line]
