"""Recordings: `export-rostopics`, `export-bag`, `replay` (a field trial's topics, a bag, a log)."""

from __future__ import annotations

from pathlib import Path

import typer

from .common import (
    DATA_DIR,
    app,
    command,
    metrics_table,
    numbers,
    say,
    table,
)


@command(
    app,
    "export-rostopics",
    example="bloomtrack export-rostopics out/trial/log out/trial/ros   "
    "(after: bloomtrack mission configs/field_trial.toml -o out/trial)",
)
def export_rostopics_cmd(
    log: Path = typer.Argument(..., help="a field-trial mission log directory"),
    outdir: Path = typer.Argument(..., help="where to write the topic CSV files"),
    prefix: str = typer.Option("bloomtrack", "--prefix", help="file name prefix"),
):
    """Write a simulated field trial in the SMaRC ROS-topic CSV layout, with a replay.toml sidecar."""
    from ..analysis.replay import export_rostopics

    for p in export_rostopics(log, outdir, prefix=prefix).values():
        say(f"wrote {p}")


@command(
    app,
    "export-bag",
    example="bloomtrack export-bag examples/trial/ros out/trial.mcap",
)
def export_bag_cmd(
    source: Path = typer.Argument(..., help="a field-trial mission log, or a folder of ROS-topic CSV files"),
    out: Path = typer.Argument(..., help="OUT.bag (ROS 1), OUT.mcap (ROS 2, MCAP) or a new folder (ROS 2, sqlite3)"),
    profile: str = typer.Option(
        "smarc-2022", "--profile", help="the topic names and types: smarc-2022 (the paper's), smarc-ros1, smarc2"
    ),
):
    """Write a mission (simulated or recorded as CSV) as the vehicle's ROS topics in a bag."""
    from ..ros.bags import export_bag

    say(f"wrote {export_bag(source, out, profile=profile)}")


@command(
    app,
    "replay",
    example="bloomtrack replay examples/trial/ros -o out/replay",
)
def replay_cmd(
    logdir: Path = typer.Argument(..., help="a mission log, a directory of ROS-topic CSV files, or a ROS bag"),
    out: Path = typer.Option(Path("out/replay"), "-o", "--out", help="where the replay's log and report go"),
    map_path: Path | None = typer.Option(None, "--map", help="the chlorophyll map (else replay.toml)"),
    day: str | None = typer.Option(None, "--day", help="the map's day (ROS topics; default: replay.toml's)"),
    scale: float | None = typer.Option(None, "--scale", help="the map's shrink factor (default: replay.toml's)"),
    origin: str | None = typer.Option(None, "--origin", help="lon,lat of the scaling origin"),
    kernel: Path | None = typer.Option(None, "--kernel", help="kernel JSON (map scale) for the GP"),
    data_dir: Path | None = DATA_DIR,
    gradient_axes: str | None = typer.Option(
        None, "--gradient-axes", help="the ROS gradient topic's x, y: lonlat_deg (SMaRC, per degree) or metric"
    ),
    strict: bool = typer.Option(False, "--strict", help="a topic that does not cover the samples is an error"),
    max_gap: float = typer.Option(10.0, "--max-gap", help="s: a longer gap in a topic is reported", min=0.0),
) -> None:
    """Recompute a recorded mission: true field and gradient, GP and LSQ estimates, metrics, figures."""
    import warnings

    from ..analysis.replay import replay

    org = None
    if origin:
        org = numbers("--origin", origin, "lon,lat", count=2)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        metrics = replay(
            logdir,
            out,
            map_path=map_path,
            day=day,
            scale=scale,
            origin=org,
            kernel_path=kernel,
            data_dir=data_dir,
            gradient_axes=gradient_axes,
            strict=strict,
            max_gap_s=max_gap,
        )
    for w in caught:
        if not issubclass(w.category, DeprecationWarning):  # a library's deprecations are not the data's
            say(f"warning: {w.message}")
    from ..mission.report import format_value

    say(f"replayed {metrics['steps']} steps ({metrics['end_reason']})")
    metrics_table("mission metrics (the recorded gradient, against the map)", metrics)
    estimators = {"onboard": "on board (recorded)", "gp": "GP (recomputed)", "lsq": "LSQ (recomputed)"}
    table(
        "gradient angle error by estimator, under each truth",
        ("estimator", "truth", "median rad", "p95 rad", "below 90 deg", "samples"),
        [
            (
                estimators.get(kind, kind),
                truth,
                *(format_value(e.get(k)) for k in ("median_rad", "p95_rad", "below_90deg")),
                e.get("samples", 0),
            )  # fmt: skip  (None: no sample had that estimate)
            for kind, by_truth in metrics.get("gradient_errors", {}).items()
            for truth, e in by_truth.items()
        ],
    )
    topics = metrics.get("topics", {})
    if topics:  # a ROS recording's (a bloomtrack log has none)
        table(
            "topics (times from the first sample)",
            ("topic", "messages", "first s", "last s", "longest gap s"),
            [
                (name, c["messages"], f"{c['first_s']:.1f}", f"{c['last_s']:.1f}", f"{c['max_gap_s']:.1f}")
                if c["messages"]
                else (name, 0, "-", "-", "-")
                for name, c in topics.items()
            ],
        )
    say(f"wrote {out}/metrics.json, comparison.json, figures and the recomputed log in {out}/log")
