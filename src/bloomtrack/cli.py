"""The `bloomtrack` command.  Thin: it parses, calls the library, prints."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.table import Table

from .data.loader import DataError

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Find and follow algal-bloom fronts with an AUV, using CMEMS chlorophyll as prior.")
data_app = typer.Typer(no_args_is_help=True, help="Inspect and plot chlorophyll NetCDF files.")
app.add_typer(data_app, name="data")
console = Console()


def _fail(exc: Exception) -> None:
    console.print(f"[bold red]error:[/] {exc}", soft_wrap=True)
    raise typer.Exit(code=2)


@data_app.command("info")
def data_info(paths: list[Path] = typer.Argument(..., help="CMEMS chlorophyll NetCDF file(s)")) -> None:
    """Times, bbox, grid spacing in m, NaN fraction per day and value range of each file."""
    from .data.loader import open_chlorophyll, summary

    for path in paths:
        try:
            s = summary(open_chlorophyll(path))
        except DataError as exc:
            _fail(exc)
        table = Table(title=f"{path.name}  ({s['product']})", show_header=False)
        w, so, e, n = s["bbox"]
        table.add_row("grid (time, lat, lon)", " x ".join(map(str, s["shape"])))
        table.add_row("bbox (W, S, E, N)", f"{w:.4f}, {so:.4f}, {e:.4f}, {n:.4f} deg")
        table.add_row("spacing lon x lat", f"{s['spacing_deg'][0]:.5f} x {s['spacing_deg'][1]:.5f} deg = "
                      f"{s['spacing_m'][0]:.0f} m x {s['spacing_m'][1]:.0f} m")
        table.add_row("value range", f"{s['value_range'][0]:.3g} .. {s['value_range'][1]:.3g} {s['units']}")
        for t, frac in zip(s["times"], s["nan_fraction"]):
            table.add_row(f"  {t}", f"NaN (land/cloud) {100 * frac:.1f} %")
        console.print(table)


@data_app.command("plot")
def data_plot(
    path: Path = typer.Argument(..., help="chlorophyll NetCDF file"),
    time: str = typer.Option(..., "--time", help="the day to draw, e.g. 2021-04-17"),
    level: float = typer.Option(7.45, "--level", help="front level (mg m-3) drawn in black"),
    out: Path = typer.Option(Path("map.png"), "-o", "--out", help="output PNG"),
) -> None:
    """Map of one day: cmocean algae, land grey, the front contour in black, lon/lat axes."""
    import numpy as np

    from .data.loader import day_slice, open_chlorophyll
    from .plots import plot_chlorophyll_map

    try:
        da = open_chlorophyll(path)
        image = day_slice(da, time)
    except DataError as exc:
        _fail(exc)
    land = np.all(np.isnan(da.values), axis=0)
    written = plot_chlorophyll_map(image, out, land_mask=land, level=level,
                                   title=f"{path.name}: chlorophyll-a, {time}")
    console.print(f"wrote {written}")


@app.command("synth")
def synth(outdir: Path = typer.Argument(..., help="directory for the two NetCDF files"),
          seed: int = typer.Option(0, "--seed", help="random seed; the same seed gives the same files")) -> None:
    """Write the synthetic default scenario (model + 300 m L3 files, 4 days) into OUTDIR."""
    from .data.synthetic import generate

    scen = generate(outdir, seed=seed)
    console.print(f"wrote {scen.model_path}\nwrote {scen.l3_path}")
    console.print(f"days {', '.join(scen.days)}; mission day {scen.mission_day}; "
                  f"start {scen.start_lat:.4f} N {scen.start_lon:.4f} E")


@app.command("fetch")
def fetch(
    dataset_id: str = typer.Argument(..., help="CMEMS dataset id, e.g. cmems_obs_oc_bal_bgc_tur-spm-chl_nrt_l3-olci-300m_P1D"),
    variable: str = typer.Option("CHL", "--variable", help="variable name in the dataset"),
    bbox: str = typer.Option(..., "--bbox", help="west,south,east,north in degrees"),
    start: str = typer.Option(..., "--start", help="first day (ISO)"),
    end: str = typer.Option(..., "--end", help="last day (ISO)"),
    cache: Optional[Path] = typer.Option(None, "--cache", help="cache directory (default ~/.cache/bloomtrack)"),
    overwrite: bool = typer.Option(False, "--overwrite", help="download again even if cached"),
) -> None:
    """Download a CMEMS subset with the copernicusmarine toolbox (extra 'cmems') into the cache."""
    from .data.fetch import DEFAULT_CACHE, SubsetRequest, fetch_subset, parse_bbox

    try:
        req = SubsetRequest(dataset_id=dataset_id, variable=variable, bbox=parse_bbox(bbox), start=start, end=end)
        path = fetch_subset(req, cache or DEFAULT_CACHE, overwrite=overwrite)
    except DataError as exc:
        _fail(exc)
    console.print(f"cached {path}")


@app.command("train")
def train(
    data: Path = typer.Option(..., "--data", help="chlorophyll NetCDF with the days before the mission"),
    day: str = typer.Option(..., "--day", help="the mission day; training uses the days before it"),
    days_before: int = typer.Option(3, "--days-before", min=1),
    points: int = typer.Option(1000, "--points", min=10, help="random water points per day"),
    noise_std: float = typer.Option(1e-3, "--noise-std", help="measurement noise std (mg m-3)"),
    starts: int = typer.Option(10, "--starts", min=1, help="multi-start count (Latin hypercube)"),
    workers: int = typer.Option(0, "--workers", help="parallel processes (0: one per core)"),
    seed: int = typer.Option(0, "--seed"),
    out: Path = typer.Option(Path("kernel.json"), "-o", "--out"),
) -> None:
    """Maximum-likelihood Matern 3/2 hyperparameters from the days before DAY (paper eq. 3)."""
    import os

    from .data.loader import open_chlorophyll
    from .gp.training import train_kernel, training_days

    try:
        da = open_chlorophyll(data)
        days, frame, labels = training_days(da, day, days_before=days_before, n_points=points, seed=seed)
    except (DataError, ValueError) as exc:
        _fail(exc)
    n_workers = workers or min(starts, os.cpu_count() or 1)
    console.print(f"training on {', '.join(labels)}: {points} points a day, {starts} starts, {n_workers} workers")

    def progress(k: int, n: int, res) -> None:
        console.print(f"  start {k}/{n}: nll {res.nll:.3f} after {res.evaluations} evaluations "
                      f"({res.wall_time_s:.1f} s){'' if res.success else ' [not converged: ' + res.message + ']'}")

    fit = train_kernel(days, noise_std, n_starts=starts, seed=seed, workers=n_workers, frame=frame, progress=progress)
    fit.save(out)
    lon_deg, lat_deg = fit.lengthscales_deg
    table = Table(title="Matern 3/2 kernel (maximum likelihood)")
    for col in ("", "variance", "l_east (lon)", "l_north (lat)"):
        table.add_column(col)
    table.add_row("metres", f"{fit.variance:.4f}", f"{fit.lengthscales_m[0]:.0f} m", f"{fit.lengthscales_m[1]:.0f} m")
    table.add_row("degrees", f"{fit.variance:.4f}", f"{lon_deg:.4f} deg", f"{lat_deg:.4f} deg")
    console.print(table)
    console.print(f"summed NLL {fit.nll:.3f}; wall time {fit.wall_time_s:.1f} s; wrote {out}")


@app.command("fit")
def fit_check(
    data: Path = typer.Option(..., "--data", help="chlorophyll NetCDF holding the day to reconstruct"),
    day: str = typer.Option(..., "--day"),
    kernel_path: Path = typer.Option(..., "--kernel", help="kernel JSON from 'bloomtrack train'"),
    fraction: float = typer.Option(0.1, "--fraction", help="share of water cells used as samples"),
    noise_std: float = typer.Option(1e-3, "--noise-std"),
    bbox: Optional[str] = typer.Option(None, "--bbox", help="west,south,east,north: restrict to this region"),
    seed: int = typer.Option(0, "--seed"),
    out: Path = typer.Option(Path("reconstruction.png"), "-o", "--out"),
) -> None:
    """The paper's reconstruction check: scattered noisy samples of DAY predict the rest of it."""
    from .data.fetch import parse_bbox
    from .data.loader import day_slice, open_chlorophyll
    from .geo import LocalFrame
    from .gp.reconstruction import plot_reconstruction, reconstruct_day
    from .gp.training import KernelFit

    try:
        fit = KernelFit.load(kernel_path)
        da = open_chlorophyll(data, bbox=parse_bbox(bbox) if bbox else None)
        image = day_slice(da, day)
    except (DataError, ValueError, FileNotFoundError) as exc:
        _fail(exc)
    frame = LocalFrame.centred_on(float(da.lon.min()), float(da.lon.max()), float(da.lat.min()), float(da.lat.max()))
    rec = reconstruct_day(image, fit.kernel, frame, fraction=fraction, noise_std=noise_std, seed=seed)
    plot_reconstruction(rec, out)
    console.print(f"{rec.n_train} samples, {rec.n_test} held-out water cells")
    console.print(f"average relative error |pred - truth| / truth: {100 * rec.mean_relative_error:.1f} % "
                  f"(median {100 * rec.median_relative_error:.1f} %)")
    console.print(f"wrote {out}")


@app.command("mission")
def mission(
    config: Optional[Path] = typer.Argument(None, help="mission TOML; none: the built-in synthetic scenario"),
    out: Path = typer.Option(Path("out/mission"), "-o", "--out", help="output directory"),
    overrides: list[str] = typer.Option([], "--set", help="SECTION.KEY=VALUE, repeatable (TOML values)"),
    data_dir: Optional[Path] = typer.Option(None, "--data-dir", help="where the config's data file names are"),
    plan_path: Optional[Path] = typer.Option(None, "--plan", help="a mission plan (TOML/JSON): run it with the behaviour tree"),
    show_tree: bool = typer.Option(False, "--show-tree", help="print the behaviour tree and exit"),
) -> None:
    """Run a mission end to end: kernel, simulation, log, metrics, figures, report."""
    import time

    if show_tree:
        from .mission.tree import ascii_tree, build_tree
        from .mission.plan import plan_from_dict

        demo = plan_from_dict({"plan": {"start": [0.0, 0.0]}})
        root = build_tree(plan=demo, law=None, lowpass=None, estimator=None, wma=None, speed_m_s=1.0, dt=1.0,
                          engage_fraction=0.95, waypoints_xy=[], start_xy=(0.0, 0.0), bearing_rad=0.0)
        console.print(ascii_tree(root), markup=False, highlight=False)
        raise typer.Exit(0)

    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from .mission.config import MissionConfigError, load_config
    from .mission.report import METRIC_LABELS, _fmt, write_report
    from .mission.scenario import synthetic_config
    from .mission.simulation import load_world, prepare_kernel, run_mission

    t0 = time.perf_counter()
    try:
        if config is None:
            console.print(f"no config given: the built-in synthetic scenario, written to {out / 'scenario'}")
            cfg = synthetic_config(out, overrides=overrides)
        else:
            cfg = load_config(config, overrides)
        world = load_world(cfg, data_dir)
    except (MissionConfigError, DataError) as exc:
        _fail(exc)
    kernel = None
    if cfg["estimator"]["kind"] == "gp":
        console.print("kernel: " + (cfg["data"]["kernel"] or f"training on the {cfg['data']['days_before']} days "
                                    f"before {cfg['data']['day']} ({cfg['data']['training_starts']} starts)"))
        try:
            kernel = prepare_kernel(cfg, data_dir, world, progress=lambda k, n, r: console.print(
                f"  start {k}/{n}: nll {r.nll:.2f} ({r.wall_time_s:.1f} s)"))
        except (DataError, ValueError, FileNotFoundError) as exc:
            _fail(exc)
        console.print(f"  variance {kernel.variance:.3f}, length scales {kernel.lengthscales_m[0]:.0f} m, "
                      f"{kernel.lengthscales_m[1]:.0f} m")
        kernel.save(out / "kernel.json")
    log_dir = out / "log"
    plan = None
    if plan_path is not None:
        from .mission.bt_simulation import run_bt_mission
        from .mission.plan import load_plan

        try:
            plan = load_plan(plan_path)
        except MissionConfigError as exc:
            _fail(exc)
    total = plan.limits["max_time_s"] if plan is not None else cfg["stop"]["duration_s"]
    with Progress(TextColumn("mission"), BarColumn(), TextColumn("{task.completed:.0f}/{task.total:.0f} s simulated"),
                  TimeRemainingColumn(), console=console, transient=True) as bar:
        task = bar.add_task("mission", total=total)
        tick = lambda t, _total: bar.update(task, completed=t)  # noqa: E731
        t_run = time.perf_counter()
        if plan is not None:
            try:
                end_reason, steps = run_bt_mission(cfg, plan, log_dir, world=world, kernel=kernel, progress=tick)
            except MissionConfigError as exc:
                _fail(exc)
        else:
            result = run_mission(cfg, log_dir, data_dir=data_dir, world=world, kernel=kernel, progress=tick)
            end_reason, steps = result.end_reason, result.steps
    console.print(f"mission ended after {steps} steps: {end_reason} ({time.perf_counter() - t_run:.1f} s wall time)")
    metrics = write_report(log_dir, out, data_dir=data_dir)
    table = Table(title="mission metrics")
    table.add_column("metric")
    table.add_column("value", justify="right")
    table.add_column("units")
    for key, label, units in METRIC_LABELS:
        table.add_row(label, _fmt(metrics.get(key)), units)
    console.print(table)
    console.print(f"wrote {out}/metrics.json, report.md, overview.png, zooms.png, timeseries.png and the log in "
                  f"{log_dir} (total {time.perf_counter() - t0:.1f} s)")


@app.command("report")
def report(
    log: Path = typer.Argument(..., help="a mission log directory"),
    out: Optional[Path] = typer.Option(None, "-o", "--out", help="output directory (default: the log's parent)"),
    data_dir: Optional[Path] = typer.Option(None, "--data-dir", help="where to find the world file"),
) -> None:
    """Recompute metrics and figures from any mission log."""
    from .mission.report import write_report

    try:
        metrics = write_report(log, out or log.parent, data_dir=data_dir)
    except (FileNotFoundError, ValueError) as exc:
        _fail(exc)
    for k, v in metrics.items():
        console.print(f"{k}: {v}")


@app.command("sweep")
def sweep(
    config: Optional[Path] = typer.Argument(None, help="mission TOML; none: the built-in synthetic scenario"),
    noise: str = typer.Option("0.001,0.002,0.005,0.01,0.02,0.05,0.1", "--noise", help="sensor noise levels (mg m-3)"),
    estimators: str = typer.Option("gp,lsq", "--estimators"),
    seeds: int = typer.Option(10, "--seeds", min=1),
    duration: str = typer.Option("6h", "--duration", help="simulated duration per run: 6h, 90min, 3600s"),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="address of a running Dask scheduler"),
    workers: int = typer.Option(0, "--workers", help="LocalCluster workers (0: one per core)"),
    out: Path = typer.Option(Path("results"), "-o", "--out"),
    overrides: list[str] = typer.Option([], "--set", help="SECTION.KEY=VALUE for the base config"),
    data_dir: Optional[Path] = typer.Option(None, "--data-dir"),
    keep_logs: bool = typer.Option(False, "--keep-logs", help="keep every run's mission log under OUT/logs"),
) -> None:
    """GP vs LSQ over sensor noise: one mission per (noise, estimator, seed), on Dask, resumable."""
    import os

    try:
        import distributed  # noqa: F401
        import pyarrow  # noqa: F401
    except ImportError as exc:
        _fail(RuntimeError(f"the sweep needs Dask and Parquet support ({exc.name} is missing): "
                           "pip install 'bloomtrack[distributed]'"))
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from .analysis.sweep import done_run_ids, grid, kernel_payload, parse_duration, run_sweep
    from .mission.config import MissionConfigError, load_config
    from .mission.scenario import synthetic_config
    from .mission.simulation import load_world, prepare_kernel

    try:
        noise_levels = [float(v) for v in noise.split(",") if v.strip()]
        kinds = [e.strip() for e in estimators.split(",") if e.strip()]
        bad = [k for k in kinds if k not in ("gp", "lsq")]
        if bad or not noise_levels:
            raise ValueError(f"--estimators must be gp and/or lsq (got {bad}); --noise needs numbers")
        duration_s = parse_duration(duration)
        cfg = synthetic_config(out, overrides=overrides) if config is None else load_config(config, overrides)
        world = load_world(cfg, data_dir)
    except (MissionConfigError, DataError, ValueError) as exc:
        _fail(exc)
    specs = grid(noise_levels, kinds, seeds)
    kernel = None
    if "gp" in kinds:
        kernel_file = out / "kernel.json"
        from .gp.training import KernelFit

        if kernel_file.exists():
            fit = KernelFit.load(kernel_file)
            console.print(f"kernel: {kernel_file} (from an earlier start of this sweep)")
        else:
            console.print("kernel: " + (cfg["data"]["kernel"] or "training on the days before the mission day, "
                                        "once for the whole sweep"))
            fit = prepare_kernel(cfg, data_dir, world)
            fit.save(kernel_file)
        kernel = kernel_payload(fit)
    client = None
    cluster = None
    if scheduler:
        from distributed import Client

        client = Client(scheduler, timeout="20s")
        where = f"scheduler {scheduler} ({len(client.scheduler_info()['workers'])} workers)"
    else:
        from distributed import Client, LocalCluster

        n = workers or os.cpu_count() or 1
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
        where = f"a LocalCluster of {n} worker processes"
    already = len(done_run_ids(out) & {s.run_id for s in specs})
    console.print(f"{len(specs)} runs ({len(noise_levels)} noise levels x {len(kinds)} estimators x {seeds} seeds, "
                  f"{duration_s:.0f} s each) on {where}; {already} already done in {out}")
    try:
        with Progress(TextColumn("sweep"), BarColumn(), MofNCompleteColumn(), TextColumn("runs"),
                      TimeRemainingColumn(), console=console) as bar:
            task = bar.add_task("sweep", total=len(specs), completed=already)
            failed = []

            def progress(done: int, total: int, row: dict) -> None:
                bar.update(task, completed=done)
                if row and row.get("status") != "ok":
                    failed.append(row)

            import time

            t0 = time.perf_counter()
            table = run_sweep(cfg, specs, out, kernel=kernel, data_dir=str(data_dir) if data_dir else None,
                              duration_s=duration_s, client=client, keep_logs=keep_logs, progress=progress)
            wall = time.perf_counter() - t0
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    for row in failed:
        console.print(f"[yellow]{row['run_id']}: {row['status']}[/] {str(row.get('error', '')).splitlines()[0]}",
                      soft_wrap=True)
    console.print(f"{len(table)} runs in {out}/runs ({(table['status'] == 'ok').sum()} ok); this start took "
                  f"{wall:.1f} s. Next: bloomtrack sweep-report {out}")


@app.command("sweep-report")
def sweep_report(results: Path = typer.Argument(..., help="a sweep output directory")) -> None:
    """Mean and 95 % interval per noise level and estimator, the GP-vs-LSQ test, and the two figures."""
    from .analysis.sweep import collect, compare_gp_lsq, plot_sweep, summarise

    try:
        df = collect(results)
    except FileNotFoundError as exc:
        _fail(exc)
    summary = summarise(df)
    summary.to_csv(results / "summary.csv", index=False)
    table = Table(title=f"sweep {results}: mean [95 % interval] over seeds, successful runs")
    for col in ("noise", "estimator", "runs", "tracking RMS (mg m-3)", "gradient median (rad)"):
        table.add_column(col)
    for _, r in summary.iterrows():
        table.add_row(f"{r['noise_std']:g}", r["estimator"], str(r["runs"]),
                      f"{r['tracking_rms_mean']:.4f} [{r['tracking_rms_lo']:.4f}, {r['tracking_rms_hi']:.4f}]",
                      f"{r['gradient_median_rad_mean']:.3f} [{r['gradient_median_rad_lo']:.3f}, "
                      f"{r['gradient_median_rad_hi']:.3f}]")
    console.print(table)
    cmp = compare_gp_lsq(df)
    if not cmp.empty:
        cmp.to_csv(results / "gp_vs_lsq.csv", index=False)
        t2 = Table(title="is GP's gradient error lower than LSQ's? (one-sided Welch t-test, 95 %)")
        for col in ("noise", "GP mean (rad)", "LSQ mean (rad)", "p", "GP lower"):
            t2.add_column(col)
        for _, r in cmp.iterrows():
            t2.add_row(f"{r['noise_std']:g}", f"{r['gp_mean']:.3f}", f"{r['lsq_mean']:.3f}", f"{r['p_value']:.2g}",
                       "yes" if r["gp_lower_95"] else "no")
        console.print(t2)
    bad = df[df["status"] != "ok"]
    if len(bad):
        console.print(f"{len(bad)} run(s) not ok: " + ", ".join(f"{r.run_id} ({r.status})" for r in bad.itertuples()),
                      soft_wrap=True)
    figures = plot_sweep(summary, results)
    console.print("wrote " + ", ".join(str(p) for p in figures.values()) + f", {results / 'summary.csv'}")


@app.command("export-rostopics")
def export_rostopics_cmd(
    log: Path = typer.Argument(..., help="a field-trial mission log directory"),
    outdir: Path = typer.Argument(..., help="where to write the topic CSV files"),
    prefix: str = typer.Option("bloomtrack", "--prefix", help="file name prefix (the bag's name)"),
) -> None:
    """Write a simulated field trial in the SMaRC ROS-topic CSV layout, with a replay.toml sidecar."""
    from .analysis.replay import ReplayError, export_rostopics

    try:
        paths = export_rostopics(log, outdir, prefix=prefix)
    except (ReplayError, FileNotFoundError) as exc:
        _fail(exc)
    for p in paths.values():
        console.print(f"wrote {p}")


@app.command("replay")
def replay_cmd(
    logdir: Path = typer.Argument(..., help="a mission log, or a directory of ROS-topic CSV files"),
    out: Path = typer.Option(Path("out/replay"), "-o", "--out"),
    map_path: Optional[Path] = typer.Option(None, "--map", help="the chlorophyll map (else replay.toml)"),
    day: Optional[str] = typer.Option(None, "--day"),
    scale: Optional[float] = typer.Option(None, "--scale"),
    origin: Optional[str] = typer.Option(None, "--origin", help="lon,lat of the scaling origin"),
    kernel: Optional[Path] = typer.Option(None, "--kernel", help="kernel JSON (map scale) for the GP recompute"),
    data_dir: Optional[Path] = typer.Option(None, "--data-dir"),
) -> None:
    """Recompute a recorded mission: true field and gradient, GP and LSQ estimates, metrics, figures."""
    import warnings

    from .analysis.replay import ReplayError, replay

    org = None
    if origin:
        try:
            org = tuple(float(v) for v in origin.split(","))
            assert len(org) == 2
        except (ValueError, AssertionError):
            _fail(ValueError(f"--origin {origin!r}: expected lon,lat"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            metrics = replay(logdir, out, map_path=map_path, day=day, scale=scale, origin=org, kernel_path=kernel,
                             data_dir=data_dir)
        except (ReplayError, DataError, FileNotFoundError) as exc:
            _fail(exc)
    for w in caught:
        if not issubclass(w.category, DeprecationWarning):    # a library's deprecations are not the data's
            console.print(f"[yellow]warning:[/] {w.message}", soft_wrap=True)
    for k, v in metrics.items():
        console.print(f"{k}: {v}", soft_wrap=True)
    console.print(f"wrote {out}/metrics.json, comparison.json, figures and the recomputed log in {out}/log")


def main() -> None:  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
