"""Bad input never passes for data: damaged files, bad outputs, strict JSON, plain-text messages, and
the README's commands run as written."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from bloomtrack.cli import app
from conftest import SYNTHETIC_KERNEL

ROOT = Path(__file__).resolve().parents[1]
runner = CliRunner()


def _one_line_error(r, *fragments: str) -> None:
    """Exit 2 with a single error line naming what is wrong, and no traceback."""
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output, r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error:")]
    assert len(errors) == 1, r.output
    for f in fragments:
        assert f in errors[0], (f, r.output)


@pytest.fixture
def truncated(real_files, tmp_path):
    """The 300 m file cut at 100 kB, as a broken download leaves it; and a data dir holding it."""
    _, olci = real_files
    d = tmp_path / "data"
    d.mkdir()
    bad = d / olci.name
    bad.write_bytes(olci.read_bytes()[:100_000])
    return bad


def test_a_truncated_netcdf_is_damaged_for_every_command_that_reads_one(truncated, real_files, tmp_path):
    model, _ = real_files
    d = truncated.parent
    cases = [
        ["data", "info", str(truncated)],
        ["data", "plot", str(truncated), "--time", "2021-04-17", "-o", str(tmp_path / "p.png")],
        ["train", "--data", str(truncated), "--day", "2021-04-17", "-o", str(tmp_path / "k.json")],
        ["mission", str(ROOT / "configs/paper_mission.toml"), "--data-dir", str(d), "-o", str(tmp_path / "m")],
        # the world fine, the training file damaged (read when the kernel is trained)
        [
            "mission",
            str(ROOT / "configs/paper_mission.toml"),
            "--data-dir",
            str(model.parent),
            "--set",
            f"data.training={truncated}",
            "--set",
            "data.kernel=none",  # trained again (the config names the shipped kernel)
            "-o",
            str(tmp_path / "m2"),
        ],
    ]
    for args in cases:
        r = runner.invoke(app, args)
        _one_line_error(r, str(truncated), "damaged")
    assert not (tmp_path / "k.json").exists() and not (tmp_path / "m2" / "kernel.json").exists()


def test_bad_output_paths_fail_before_any_work(real_files, tmp_path):
    _, olci = real_files
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    cfg = str(ROOT / "configs/paper_mission.toml")
    for out in (a_file, a_file / "under", Path("/proc/bloomtrack-not-writable")):
        r = runner.invoke(app, ["mission", cfg, "--data-dir", str(olci.parent), "-o", str(out)])
        _one_line_error(r, str(out))
        r = runner.invoke(app, ["train", "--data", str(olci), "--day", "2021-04-17", "-o", str(out / "k.json")])
        _one_line_error(r, str(out))


def test_brackets_in_messages_are_printed_as_written(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[stop]\nduration_s = 10\n")
    r = runner.invoke(app, ["mission", str(cfg), "-o", str(tmp_path / "o")])
    _one_line_error(r, "[stop]", "[limits]")
    r = runner.invoke(app, ["mission", str(cfg), "--set", "control.measurement_weights=[1, x]"])
    assert r.exit_code == 2 and "[" in r.output


@pytest.mark.parametrize("value", ["inf", "-inf", "nan"])
def test_non_finite_values_are_refused(value, tmp_path):
    r = runner.invoke(app, ["mission", "--set", f"limits.max_time_s={value}", "-o", str(tmp_path / "o")])
    _one_line_error(r, "limits.max_time_s")


@pytest.mark.slow
def test_metrics_json_is_strict_json_with_null_for_missing_numbers(tmp_path):
    """A mission that never reaches the front has no tracking numbers: null, which JavaScript parses."""
    SYNTHETIC_KERNEL.save(tmp_path / "kernel.json")  # no training: the scenario's kernel
    kernel = f'data.kernel="{tmp_path / "kernel.json"}"'
    r = runner.invoke(app, ["mission", "--set", "limits.max_time_s=30", "--set", kernel, "-o", str(tmp_path / "m")])
    assert r.exit_code == 0, r.output

    def refuse(name):
        raise ValueError(f"non-standard JSON constant {name}")

    for name in ("metrics.json",):
        m = json.loads((tmp_path / "m" / name).read_text(), parse_constant=refuse)
        assert m["tracking_rms"] is None and m["reached_front"] is False
    meta = json.loads((tmp_path / "m" / "log" / "meta.json").read_text(), parse_constant=refuse)
    assert meta["end_reason"]


def _readme_block(title: str, page: str = "README.md") -> list[str]:
    """The first bash block of a README or docs page's section, its commands without comments."""
    text = (ROOT / page).read_text()
    section = text.split(f"# {title}", 1)[1]
    block = re.search(r"```bash\n(.*?)```", section, re.S).group(1)
    return [ln.split("#", 1)[0].strip() for ln in block.splitlines() if ln.split("#", 1)[0].strip()]


@pytest.mark.slow
def test_the_readmes_field_trial_and_replay_commands_run_as_written(real_files, tmp_path):
    """Run verbatim from a folder laid out as the docs assume: the project's configs (the data is shipped)."""
    project = tmp_path / "project"
    project.mkdir()
    (project / "configs").symlink_to(ROOT / "configs")
    exe = Path(sys.executable).with_name("bloomtrack")
    lines = _readme_block("Field trials and replay", "docs/field-trial.md")
    assert [ln.split()[1] for ln in lines] == ["mission", "export-rostopics", "replay"]
    for line in lines:
        args = shlex.split(line)
        assert args[0] == "bloomtrack"
        p = subprocess.run([str(exe), *args[1:]], cwd=project, capture_output=True, text=True, timeout=600)
        assert p.returncode == 0, (line, p.stdout[-2000:], p.stderr[-2000:])
    assert (project / "out" / "replay" / "comparison.json").exists()


@pytest.mark.parametrize(
    "option, value, expected",
    [("--silence", "5", "expected T0,T1"), ("--deaf", "50,10", "expected T0 < T1"), ("--deaf", "a,b", "T0,T1")],
)
def test_vehicle_sim_fault_intervals_are_checked_before_any_work(option, value, expected, tmp_path):
    out = tmp_path / "v"
    r = runner.invoke(app, ["vehicle-sim", "--transport", "zenoh", "--endpoint", "tcp/127.0.0.1:1", option, value,
                            "-o", str(out)])  # fmt: skip
    _one_line_error(r, f"{option} '{value}'", expected)
    assert not out.exists()  # nothing written, no scenario generated


def test_every_input_error_of_bloomtrack_is_one_line_and_the_cli_starts_without_the_engine():
    """The CLI ends bloomtrack's own input errors as one line (errors.InputError, INPUT_ERRORS), so it needs
    none of the heavy packages to start: importing it (what `bloomtrack --help` does) loads neither xarray nor
    the tracker core."""
    from bloomtrack.analysis.sweep import SweepError
    from bloomtrack.cli import INPUT_ERRORS
    from bloomtrack.data.loader import (
        CoverageError,
        DataError,
        DataFileNotFoundError,
        NoChlorophyllVariableError,
        UnitsError,
    )
    from bloomtrack.errors import InputError
    from bloomtrack.mission.config import MissionConfigError
    from bloomtrack.mission.plan import PlanError
    from bloomtrack.outputs import OutputError
    from bloomtrack.ros.bags import BagError
    from bloomtrack.ros.profiles import ProfileError
    from bloomtrack.ros.topic_csv import ReplayError

    ours = (DataError, DataFileNotFoundError, NoChlorophyllVariableError, CoverageError, UnitsError, MissionConfigError,
            PlanError, SweepError, OutputError, BagError, ProfileError, ReplayError)  # fmt: skip
    for error in ours:
        assert issubclass(error, InputError) and issubclass(error, INPUT_ERRORS), error
    assert not issubclass(ValueError, INPUT_ERRORS)  # anyone else's ValueError is a bug: its traceback shows
    heavy = ("xarray", "bloomtrack.mission.core")
    code = f"import sys, bloomtrack.cli; print(sorted(m for m in {heavy!r} if m in sys.modules))"
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert loaded.stdout.strip() == "[]", loaded.stdout + loaded.stderr


def test_a_run_refused_for_bad_input_leaves_no_folder_behind(tmp_path):
    """A bad key, a bad date, a missing world file: one line of error, exit 2, and no output folder (the
    synthetic scenario is not written for a config that is refused; a folder the run made is removed)."""
    cases = [
        (["mission", "--set", "control.alpha_sek=3"], "did you mean control.alpha_seek?"),
        (["mission", "--set", "data.day=2021-13-45"], "data.day = '2021-13-45' is out of range"),
        (["mission", str(ROOT / "configs" / "paper_mission.toml"), "--set", 'data.world="nowhere.nc"'], "nowhere.nc"),
    ]
    for k, (args, message) in enumerate(cases):
        out = tmp_path / f"new_{k}" / "run"
        r = runner.invoke(app, [*args, "-o", str(out)])
        _one_line_error(r, message.split(" ")[0], message)
        assert not out.exists() and not out.parent.exists(), (args, list(tmp_path.iterdir()))
    kept = tmp_path / "kept"
    kept.mkdir()  # a folder that was there before the run stays
    r = runner.invoke(app, ["mission", "--set", "control.alpha_sek=3", "-o", str(kept)])
    assert r.exit_code == 2 and kept.is_dir()


@pytest.mark.parametrize(
    ("argv", "blocked", "extra"),
    [
        (["serve", "--port", "1"], "starlette", "console"),
        (["bridge", "--transport", "zenoh", "--endpoint", "tcp/127.0.0.1:1"], "zenoh", "ros"),
        (["vehicle-sim", "--transport", "rosbridge", "--endpoint", "127.0.0.1:1"], "websockets", "ros"),
        (["sweep", "--noise", "0.01", "--seeds", "1"], "distributed", "distributed"),
        (["bridge", "--transport", "zenoh", "--endpoint", "tcp/127.0.0.1:1", "--console", "1"], "uvicorn", "console"),
    ],
)
def test_a_command_without_its_extra_says_which_to_install(argv, blocked, extra, tmp_path, monkeypatch):
    """The package of an extra is not installed (None in sys.modules: its import fails as a missing module's
    does): the command ends with one line naming the package and the extra, and leaves no folder."""
    for name in [m for m in sys.modules if m == blocked or m.startswith(blocked + ".")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, blocked, None)
    for mine in ("bloomtrack.console.app", "bloomtrack.ros.transport", "bloomtrack.ros.vehicle_sim",
                 "bloomtrack.analysis.sweep"):  # fmt: skip
        monkeypatch.delitem(sys.modules, mine, raising=False)  # imported again, without the package
    out = tmp_path / "out"
    r = runner.invoke(app, [*argv, "-o", str(out)])
    _one_line_error(r, f"needs {blocked}, of the [{extra}] extra", f"pip install 'bloomtrack[{extra}]'")
    assert not out.exists()


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["bridge", "--transport", "dds"], "--transport 'dds': expected one of zenoh, rosbridge, rclpy"),
        (["bridge", "--transport", "zenoh"], "--endpoint: zenoh needs one"),
        (["bridge", "--transport", "rosbridge", "--endpoint", "ws://here"], "'ws://here': expected HOST:PORT"),
        (["vehicle-sim", "--transport", "rclpy", "--endpoint", "127.0.0.1:1"], "--endpoint: rclpy takes none"),
        (["bridge", "--transport", "rclpy"], "the rclpy transport needs ROS 2's rclpy"),
        (["ros2-interfaces", "--profile", "nonesuch"], "vehicle profile 'nonesuch': not a built-in profile"),
    ],
)
def test_a_link_that_cannot_be_opened_is_one_line(argv, expected, tmp_path, monkeypatch):
    """Transports and their endpoints are checked before any work; rclpy missing (bloomtrack run outside a ROS 2
    environment) is named with where to get it; no folder is left."""
    monkeypatch.setitem(sys.modules, "rclpy", None)  # as outside a ROS 2 environment, whatever this machine has
    out = tmp_path / "out"
    r = runner.invoke(app, [*argv, *(["-o", str(out)] if argv[0] != "ros2-interfaces" else [])])
    _one_line_error(r, expected)
    assert not out.exists()


def test_a_valueerror_that_is_not_bloomtracks_is_a_bug_with_its_traceback(tmp_path, monkeypatch):
    """The CLI prints bloomtrack's own input errors as one line; a ValueError from anywhere else (here, the
    pipeline's) is not passed off as bad input: it propagates, with its traceback, and no exit code 2."""
    import bloomtrack.mission.pipeline as pipeline

    def broken(*args, **kwargs):
        raise ValueError("operands could not be broadcast together")

    monkeypatch.setattr(pipeline, "run_pipeline", broken)
    r = runner.invoke(app, ["mission", "-o", str(tmp_path / "out")])
    assert r.exit_code != 2 and isinstance(r.exception, ValueError), r.output
    assert "error: operands" not in r.output


@pytest.mark.parametrize(
    "argv, named",
    [
        (["sweep", "--noise", "abc"], "--noise 'abc'"),
        (["train", "--data", "finland_forecast_14_04_17_04.nc", "--day", "2021-13-40"], "the mission day '2021-13-40'"),
        (["data", "plot", "finland_ocean_color_14_04_17_04.nc", "--time", "yesterday"], "time 'yesterday'"),
        (["replay", str(ROOT / "examples" / "trial" / "ros"), "--origin", "21,x"], "--origin '21,x'"),
    ],
)
def test_bad_numbers_and_days_on_the_command_line_are_one_line(argv, named, tmp_path):
    """Values the command line parses (numbers, days) are bloomtrack's input errors, named, not the traceback of
    the parser underneath (numpy's datetime64, float())."""
    _one_line_error(runner.invoke(app, [*argv, "-o", str(tmp_path / "out")]), named)
