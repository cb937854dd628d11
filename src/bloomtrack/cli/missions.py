"""Mission commands: `mission`, `report`, `bloom-map`, `export`, `sweep`, `sweep-report`."""

from __future__ import annotations

import time
from pathlib import Path

import typer

from ..errors import InputError
from .common import (
    CONFIG,
    DATA_DIR,
    PLAN,
    SET,
    app,
    command,
    fail,
    metrics_table,
    mission_config,
    mission_progress,
    numbers,
    require_extra,
    say,
    table,
)


@command(
    app,
    "mission",
    example="bloomtrack mission configs/paper_mission.toml -o out/paper",
)
def mission(
    config: Path | None = CONFIG,
    out: Path = typer.Option(Path("out/mission"), "-o", "--out", help="output directory"),
    overrides: list[str] = SET,
    data_dir: Path | None = DATA_DIR,
    plan: Path | None = PLAN,
    show_tree: bool = typer.Option(False, "--show-tree", help="print the behaviour tree and exit"),
    figures: bool = typer.Option(
        True, "--figures/--no-figures", help="draw the figures (--no-figures: `bloomtrack report` draws them later)"
    ),
) -> None:
    """Run a mission end to end: kernel, simulation by the tracker core and its tree, log, metrics, figures, report."""
    from ..mission.pipeline import run_pipeline

    if show_tree:
        from ..mission.tree import ascii_tree, for_display

        say(ascii_tree(for_display("surface")))
        return
    from ..outputs import check_output_dir

    t0 = time.perf_counter()
    check_output_dir(out)  # before the scenario, the data or training: nothing is computed to be lost
    cfg = mission_config(config, out, overrides, plan)

    def on_kernel(stage: str, payload) -> None:
        if stage == "start":
            say(f"kernel: {cfg.data.kernel or f'training on the {cfg.data.days_before} days before {cfg.data.day}'}")
        elif stage == "fit":
            k, n, r = payload
            say(f"  start {k}/{n}: nll {r.nll:.2f} ({r.wall_time_s:.1f} s)")
        else:
            say(
                f"  variance {payload.variance:.3f}, length scales {payload.lengthscales_m[0]:.0f} m, "
                f"{payload.lengthscales_m[1]:.0f} m"
            )

    if cfg.fleet.vehicles > 1:
        from ..mission.fleet import fleet_parallelism, run_fleet
        from ..mission.report import fleet_summary

        say(
            f"a fleet of {cfg.fleet.vehicles} vehicles, one simulation loop each, in lock step, "
            + ("in forked processes" if fleet_parallelism(cfg) == "processes" else "taking turns in this process")
            + " (fleet.parallel)"
        )
        fr = run_fleet(cfg, out, data_dir=data_dir, figures=figures)
        for line in fleet_summary(fr.metrics, fr.end_reasons):
            say(line)
        say(f"wrote fleet.json, report.md{', fleet.png' if figures else ''} and vehicle_<k>/log in {out} "
             f"({fr.wall_time_s:.1f} s)")  # fmt: skip
        if any(r.startswith("interrupted") for r in fr.end_reasons):
            say("interrupted: the logs, metrics and report above are of the steps flown")
            raise typer.Exit(code=130)
        return
    with mission_progress() as tick:
        res = run_pipeline(cfg, out, data_dir=data_dir, on_kernel=on_kernel, progress=tick, figures=figures)
    say(
        f"mission ended after {res.mission.steps} steps: {res.mission.end_reason} "
        f"({res.mission.wall_time_s:.1f} s wall time)"
    )
    metrics_table("mission metrics", res.metrics)
    written = ", ".join(["metrics.json", "report.md"] + [p.name for p in res.figures.values()])
    say(f"wrote {written} in {out} and the log in {out / 'log'} (total {time.perf_counter() - t0:.1f} s)")
    if res.mission.end_reason.startswith("interrupted"):
        say(f"interrupted: the log, metrics and report above are of the {res.mission.steps} steps flown")
        raise typer.Exit(code=130)


@command(
    app,
    "report",
    example="bloomtrack report out/paper/log -o out/paper",
)
def report(
    log: Path = typer.Argument(..., help="a mission log directory"),
    out: Path | None = typer.Option(None, "-o", "--out", help="output directory (default: the log's parent)"),
    data_dir: Path | None = typer.Option(None, "--data-dir", help="where to find the world file"),
) -> None:
    """Recompute metrics and figures from any mission log."""
    from ..mission.report import write_report

    metrics, _ = write_report(log, out or log.parent, data_dir=data_dir)
    for k, v in metrics.items():
        say(f"{k}: {v}")


@command(
    app,
    "bloom-map",
    example="bloomtrack bloom-map out/paper/log",
)
def bloom_map_cmd(
    log: Path = typer.Argument(..., help="a mission log directory"),
    out: Path | None = typer.Option(
        None, "-o", "--out", help="the NetCDF to write (default: LOG/../bloom_map.nc; its figure beside it, .png)"
    ),
    spacing_m: float = typer.Option(100.0, "--spacing-m", min=1.0, help="the map's cell size (m)"),
    data_dir: Path | None = typer.Option(None, "--data-dir", help="where to find the world file"),
) -> None:
    """Write the bloom map of a mission: the previous days' mean conditioned on the log's samples (CF NetCDF),
    and print how far it and the prior alone are from the mission day's image near the track."""
    from ..mission.bloom import write_bloom_map

    w = write_bloom_map(log, out or log.parent / "bloom_map.nc", data_dir, spacing_m)
    bmap, err = w.bloom_map, w.error
    n_lat, n_lon = bmap.mean.shape
    say(
        f"{bmap.n_samples} samples in {bmap.n_cells_sampled} cells of {w.bin_m:.0f} m; "
        f"map {n_lon} x {n_lat} cells of {spacing_m:g} m, updated in {w.update_s * 1e3:.0f} ms"
    )
    say(
        f"RMS against the mission day's image within {err.within_m:.0f} m of the track ({err.n_cells} cells): "
        f"posterior {err.rms_posterior:.3f}, prior alone {err.rms_prior:.3f} mg m-3"
    )
    say(f"wrote {w.netcdf} and {w.figure}")


@command(
    app,
    "export",
    example="bloomtrack export out/paper/log out/paper/track.parquet",
)
def export(
    log: Path = typer.Argument(..., help="a mission log directory"),
    out: Path = typer.Argument(..., help="the file to write: .csv, .parquet or .arrow"),
) -> None:
    """Write a mission log as CSV, Parquet or an Arrow IPC file (units in the column metadata)."""
    from ..missionlog import export_log

    say(f"wrote {export_log(log, out)}")


@command(
    app,
    "sweep",
    example="bloomtrack sweep configs/paper_mission.toml --noise 0.001,0.01,0.1 --seeds 5 --duration 2h -o out/sweep",
)
def sweep(
    config: Path | None = CONFIG,
    noise: str = typer.Option("0.001,0.002,0.005,0.01,0.02,0.05,0.1", "--noise", help="sensor noise levels"),
    estimators: str = typer.Option("gp,lsq", "--estimators", help="the gradient estimators compared: gp and/or lsq"),
    seeds: int = typer.Option(10, "--seeds", min=1, help="seeds per noise level and estimator"),
    duration: str = typer.Option("6h", "--duration", help="simulated duration per run: 6h, 90min, 3600s"),
    scheduler: str | None = typer.Option(None, "--scheduler", help="address of a running Dask scheduler"),
    workers: int = typer.Option(0, "--workers", help="LocalCluster workers (0: one per core)"),
    out: Path = typer.Option(Path("results"), "-o", "--out", help="the sweep's folder (resumed if it exists)"),
    overrides: list[str] = SET,
    data_dir: Path | None = DATA_DIR,
    keep_logs: bool = typer.Option(False, "--keep-logs", help="keep every run's log in OUT/logs"),
    gp_noise: str = typer.Option(
        "config", "--gp-noise", help="the GP's noise parameter: 'config' (default: learned) or 'true' (the sensor's)"
    ),
) -> None:
    """GP vs LSQ over sensor noise: one mission per (noise, estimator, seed), on Dask, resumable."""
    require_extra("distributed", "sweep")
    from ..analysis.sweep import (
        GP_NOISE,
        Cluster,
        SweepError,
        already_done,
        grid,
        parse_duration,
        run_sweep,
        study_kernel,
    )
    from ..mission.pipeline import load_world

    try:
        noise_levels = list(numbers("--noise", noise, "sensor noise levels in mg m-3, e.g. 0.001,0.01,0.1"))
        kinds = [e.strip() for e in estimators.split(",") if e.strip()]
        if not kinds or any(k not in ("gp", "lsq") for k in kinds):
            raise InputError(f"--estimators must be gp and/or lsq (got {kinds})")
        duration_s = parse_duration(duration)
        cfg = mission_config(config, out, overrides, None)
        world = load_world(cfg, data_dir)
        specs = grid(noise_levels, kinds, seeds)
        kernel = study_kernel(cfg, kinds, out, data_dir, world, say)
        if gp_noise not in GP_NOISE:
            raise SweepError(f"--gp-noise must be one of {', '.join(GP_NOISE)} (got {gp_noise!r})")
        already = already_done(cfg, specs, out, kernel, duration_s, gp_noise)
    except SweepError as exc:
        fail(exc)
    with Cluster(scheduler, workers) as cluster:
        say(
            f"{len(specs)} runs ({len(noise_levels)} noise levels x {len(kinds)} estimators x {seeds} seeds, "
            f"{duration_s:.0f} s each) on {cluster.where}; {already} already done in {out}"
        )
        t0 = time.perf_counter()

        def progress(done: int, total: int, row: dict) -> None:
            if row:
                status = row.get("status", "")
                error = str(row.get("error", "") or "").splitlines()[:1]
                say(
                    f"run {done}/{total}: {row['run_id']} {status}"
                    + (f": {error[0]}" if status != "ok" and error else "")
                )

        table = run_sweep(
            cfg,
            specs,
            out,
            kernel=kernel,
            data_dir=str(data_dir) if data_dir else None,
            duration_s=duration_s,
            client=cluster.client,
            keep_logs=keep_logs,
            progress=progress,
            gp_noise=gp_noise,
        )
    say(
        f"{len(table)} runs in {out}/runs ({(table['status'] == 'ok').sum()} ok); this start took "
        f"{time.perf_counter() - t0:.1f} s. Next: bloomtrack sweep-report {out}"
    )


@command(
    app,
    "sweep-report",
    example="bloomtrack sweep-report out/sweep",
)
def sweep_report(results: Path = typer.Argument(..., help="a sweep output directory")) -> None:
    """Mean and 95 % interval per noise level and estimator, the GP-vs-LSQ test, and the two figures."""
    from ..analysis.sweep_report import write_study_report

    rep = write_study_report(results)
    for title, header, rows in rep["tables"]:
        table(title, header, rows)
    if rep["not_ok"]:
        say(f"{len(rep['not_ok'])} run(s) not ok: " + ", ".join(rep["not_ok"]))
    for text in rep["warnings"]:
        say(f"warning: {text}")
    say("wrote " + ", ".join(str(p) for p in rep["written"]))
