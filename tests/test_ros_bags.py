"""ROS bags (rosbags, no ROS install): a simulated field trial on the real 17 April 2021 map written as the
vehicle's topics in ROS 1 .bag, ROS 2 .mcap and a ROS 2 sqlite3 folder, read back field for field and
replayed to the simulation's metrics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bloomtrack.analysis.replay import TOPICS as CSV_TOPICS
from bloomtrack.analysis.replay import export_rostopics, replay
from bloomtrack.metrics import compute_metrics
from bloomtrack.mission.config import load_config
from bloomtrack.mission.pipeline import run_pipeline
from bloomtrack.missionlog import read_log
from bloomtrack.ros.bags import BagError, export_bag, read_bag
from bloomtrack.ros.profiles import BUILT_IN, KINDS_HEALTH
from bloomtrack.ros.topic_csv import read_topic
from bloomtrack.ros.waypoints import smarc_bt_accepts, utm_zone
from conftest import LOW_RES_KERNEL

ROOT = Path(__file__).resolve().parents[1]
METRICS = ("tracking_rms", "gradient_median_rad", "front_distance_mean_m", "front_distance_max_m")


@pytest.fixture(scope="module")
def trial(real_files, tmp_path_factory):
    _, olci = real_files
    cfg = load_config(ROOT / "configs" / "field_trial.toml", ["limits.max_time_s=400.0"])
    out = tmp_path_factory.mktemp("trial")
    res = run_pipeline(cfg, out, data_dir=olci.parent, kernel=LOW_RES_KERNEL, report=False).mission
    kernel = out / "kernel.json"
    LOW_RES_KERNEL.save(kernel)
    return res.logdir, olci.parent, kernel


@pytest.mark.slow
@pytest.mark.parametrize("name", ["trial.bag", "trial.mcap", "trial_sqlite"])
def test_simulate_export_bag_replay_gives_the_simulations_metrics(trial, tmp_path, name):
    logdir, data_dir, kernel = trial
    original = compute_metrics(read_log(logdir))
    bag = export_bag(logdir, tmp_path / name)
    assert bag.is_file() == (name != "trial_sqlite")
    tables, sidecar = read_bag(bag)
    assert set(tables) == {"chlorophyll_sampling", "gradient", "lat_lon_offset", "dr", "gps", "vp", "wp", "wp_enable"}
    assert "scale = 100" in sidecar
    assert len(tables["wp_enable"]) == len(tables["wp"])  # enable before each waypoint, as SMaRC's live_wp wants
    # gradients matched by time stamp only (max_gap_s under the 1 s between samples): with the default 10 s the
    # last sample, which the simulation's final step logs without a gradient, takes the one before it
    m = replay(bag, tmp_path / "out", kernel_path=kernel, data_dir=data_dir, max_gap_s=0.5)
    assert m["end_reason"] == "replayed from a ROS bag"
    for key in METRICS:
        assert m[key] == pytest.approx(original[key], rel=1e-5), key
    ds = read_log(logdir)  # the dr topic is the vehicle's navigation track (test_trial_replay.py)
    assert m["path_length_m"] == pytest.approx(np.hypot(np.diff(ds["nav_x"]), np.diff(ds["nav_y"])).sum(), rel=0.01)
    # and exactly what the CSV route gives
    ros = tmp_path / "ros"
    export_rostopics(logdir, ros)
    via_csv = replay(ros, tmp_path / "csv", kernel_path=kernel, data_dir=data_dir, max_gap_s=0.5)
    for key in METRICS + ("path_length_m", "gp_gradient_error_median_rad", "samples_with_onboard_gradient"):
        assert m[key] == via_csv[key], key


def test_a_bag_of_the_smarc_csv_layout_reads_back_field_for_field(trial, tmp_path):
    logdir, _, _ = trial
    ros = tmp_path / "ros"
    export_rostopics(logdir, ros, prefix="sam_2022-07-18")
    for suffix in (".bag", ".mcap"):
        tables, sidecar = read_bag(export_bag(ros, tmp_path / f"csv{suffix}"))
        assert sidecar == (ros / "replay.toml").read_text()
        for kind in CSV_TOPICS:
            csv = read_topic(ros, kind)
            got = tables[kind]
            assert len(got) == len(csv), kind
            np.testing.assert_allclose(got["Time"], csv["Time"], rtol=0, atol=1e-6)  # bag times are integer ns
            for col in csv.columns:
                if col == "Time" or (suffix == ".mcap" and col == "header.seq"):  # ROS 2 headers have no seq
                    continue
                if col == "header.frame_id":
                    assert list(got[col]) == [("" if isinstance(v, float) else v) for v in csv[col]], (kind, col)
                else:
                    np.testing.assert_array_equal(got[col].to_numpy(), csv[col].to_numpy(), err_msg=f"{kind} {col}")


@pytest.mark.parametrize("profile", list(BUILT_IN))
def test_bag_topics_and_types_are_the_vehicles(trial, tmp_path, profile):
    """Each vehicle profile's topic names and types, its definitions in the bag, and waypoints the vehicle's
    behaviour tree takes (smarc_bt's rule); read back, the topics are the same tables whatever the profile."""
    from rosbags.highlevel import AnyReader

    from bloomtrack.ros.msgs import to_plain

    vehicle = BUILT_IN[profile]
    logdir, _, _ = trial
    bag = export_bag(logdir, tmp_path / ("t.bag" if vehicle.ros == 1 else "t.mcap"), profile=profile)
    with AnyReader([bag]) as reader:  # the definitions travel in the bag
        types = {c.topic: c.msgtype for c in reader.connections}
        wps = [
            to_plain(reader.deserialize(raw, c.msgtype)) for c, _, raw in reader.messages() if c.topic.endswith("wp")
        ]
    for kind, (_, msgtype) in vehicle.topics.items():
        if kind == "wp_ack" or kind in KINDS_HEALTH:  # the vehicle's own depth and battery: a log does not keep them
            continue
        assert types[vehicle.topic(kind)] == msgtype, kind
    assert wps and all(59 < wp["lat"] < 60 for wp in wps)  # the trial is at Djuro
    zone = utm_zone(wps[0]["lon"], wps[0]["lat"])
    verdicts = [smarc_bt_accepts(wp, zone) for wp in wps]
    assert all(ok for ok, _ in verdicts), verdicts[0]
    assert {wp["pose"]["header"]["frame_id"] for wp in wps} == {vehicle.waypoint_frame}
    back, _ = read_bag(bag)
    reference, _ = read_bag(export_bag(logdir, tmp_path / "reference.bag"))
    for kind in ("chlorophyll_sampling", "gradient", "lat_lon_offset", "dr"):
        for col in ("Time", "lat", "lon", "x", "y", "sample", "latitude", "longitude"):
            if col in reference[kind]:
                np.testing.assert_array_equal(back[kind][col].to_numpy(), reference[kind][col].to_numpy())
    assert ("theta" in back["gradient"]) == (profile != "smarc-2022")


def test_bad_bags_are_named(trial, tmp_path):
    logdir, data_dir, _ = trial
    bag = export_bag(logdir, tmp_path / "t.bag")
    with pytest.raises(BagError, match="exists"):
        export_bag(logdir, bag)
    cut = tmp_path / "cut.bag"
    cut.write_bytes(bag.read_bytes()[:5000])
    with pytest.raises(BagError, match=r"cut\.bag: cannot be read as a ROS bag"):
        read_bag(cut)
    with pytest.raises(BagError, match="no such bag"):
        read_bag(tmp_path / "none.mcap")
    from bloomtrack.ros.bags import write_bag

    tables, sidecar = read_bag(bag)
    del tables["dr"]
    partial = write_bag(tables, tmp_path / "no_dr.mcap", sidecar)
    from bloomtrack.analysis.replay import ReplayError

    with pytest.raises(ReplayError, match=r"no_dr\.mcap: no dr/lat_lon topic"):
        replay(partial, tmp_path / "out", data_dir=data_dir)


@pytest.mark.parametrize("suffix", [".bag", ".mcap"])
def test_a_topic_with_no_messages_stays_in_the_bag(trial, tmp_path, suffix):
    """A mission too short for a gradient estimate: its empty gradient topic is declared in the bag (as the
    CSV export keeps an empty file with its header) and replays with a warning, as the CSV folder does."""
    from bloomtrack.ros.bags import write_bag

    logdir, data_dir, kernel = trial
    tables, sidecar = read_bag(export_bag(logdir, tmp_path / "t.mcap"))
    tables["gradient"] = tables["gradient"].iloc[:0]
    bag = write_bag(tables, tmp_path / f"no_gradient{suffix}", sidecar)
    back, _ = read_bag(bag)
    assert back["gradient"].empty
    assert set(CSV_TOPICS["gradient"][1]) <= set(back["gradient"].columns)
    with pytest.warns(UserWarning, match="gradient topic is empty"):
        m = replay(bag, tmp_path / "out", kernel_path=kernel, data_dir=data_dir)
    assert m["samples_with_onboard_gradient"] == 0
    assert m["steps"] == len(tables["chlorophyll_sampling"])
