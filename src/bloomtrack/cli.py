"""The `bloomtrack` command.  Thin: it parses, calls the library, prints plain text.

Every command reports bad input as one line `error: ...` (exit code 2), never a traceback; user data
(paths, keys, values) is printed as it is, never read as markup.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import replace
from pathlib import Path

import typer
from rich.console import Console

# plain click help (rich_markup_mode=None): an option's value type is shown, a flag's is not (Typer's rich panels
# print "<bool>" beside every flag)
app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    context_settings={"max_content_width": 120},
    help="Find and follow algal-bloom fronts with an AUV, using CMEMS chlorophyll as prior.",
)
data_app = typer.Typer(no_args_is_help=True, rich_markup_mode=None, help="Inspect and plot chlorophyll NetCDF files.")
app.add_typer(data_app, name="data")
console = Console(highlight=False)


def _version(value: bool) -> None:
    if value:
        from . import __version__

        console.print(f"bloomtrack {__version__}", markup=False, highlight=False)
        raise typer.Exit()


@app.callback()
def _main(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print bloomtrack's version and exit."
    ),
) -> None:
    """Find and follow algal-bloom fronts with an AUV, using CMEMS chlorophyll as prior."""


# bad input, named: one line, exit code 2.  bloomtrack's own (data.DataError, mission.config.MissionConfigError,
# mission.plan.PlanError) are ValueErrors, so this module needs none of the heavy packages until a command runs:
# `bloomtrack --help` starts in a fraction of the time
INPUT_ERRORS = (
    ValueError,
    FileNotFoundError,
    NotADirectoryError,
    PermissionError,
    IsADirectoryError,
)


def _say(text: str) -> None:
    """Print plain text: user data (paths, keys, values) is never read as markup."""
    console.print(text, markup=False, highlight=False, soft_wrap=True)


def _fail(exc: BaseException) -> None:
    console.print(f"error: {exc}", markup=False, highlight=False, soft_wrap=True, style="bold red")
    raise typer.Exit(code=2)


def _table(title: str, header, rows) -> None:
    """An aligned plain-text table."""
    rows = [tuple(str(c) for c in r) for r in rows]
    cols = list(zip(*([tuple(header)] + rows))) if header else list(zip(*rows))
    widths = [max(len(c) for c in col) for col in cols]
    _say(title)
    for k, r in enumerate(([tuple(header)] if header else []) + rows):
        _say("  " + "  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
        if header and k == 0:
            _say("  " + "  ".join("-" * w for w in widths))


def _metrics_table(title: str, metrics: dict) -> None:
    """The mission metrics table (mission.report.METRIC_LABELS): what `mission` and `replay` print.  A replay
    has no wall time of its own: its steps-per-second row is left out."""
    from .mission.report import METRIC_LABELS, format_value

    rate = metrics.get("steps_per_second")
    unmeasured = {"steps_per_second"} if rate is None or rate != rate else set()  # None or NaN
    rows = [(label, format_value(metrics.get(k)), units) for k, label, units in METRIC_LABELS if k not in unmeasured]
    _table(title, ("metric", "value", "units"), rows)


# the packages of each extra (pyproject.toml) that a command may need
EXTRA_MODULES = {
    "console": ("starlette", "uvicorn", "websockets", "foxglove"),
    "ros": ("zenoh", "roslibpy", "websockets"),
    "distributed": ("distributed",),
}


def _install_line(command_name: str, module: str, extra: str) -> str:
    return f"`bloomtrack {command_name}` needs {module}, of the [{extra}] extra: pip install 'bloomtrack[{extra}]'"


def _needs(extra: str, command_name: str) -> None:
    """Before any work: the packages of `extra` are installed, else one line saying what to install."""
    import importlib

    for module in EXTRA_MODULES[extra]:
        try:
            importlib.import_module(module)
        except ImportError:
            raise MissingExtraError(_install_line(command_name, module, extra)) from None


class MissingExtraError(ValueError):
    """A command needs a package of an extra that is not installed."""


def missing_extra(exc: ModuleNotFoundError, command_name: str) -> str | None:
    """What to install when a package of an extra is found missing under way (None: not an extra's package)."""
    module = (exc.name or "").split(".")[0]
    extras = [e for e, modules in EXTRA_MODULES.items() if module in modules]
    return _install_line(command_name, module, extras[0]) if extras else None


def command(typer_app: typer.Typer, name: str):
    """A CLI command whose bad input (INPUT_ERRORS) ends as one line of error, as does a missing extra."""

    def wrap(fn):
        @functools.wraps(fn)
        def run(*args, **kwargs):
            import shutil

            from . import outputs

            outputs.CREATED.clear()
            try:
                return fn(*args, **kwargs)
            except (*INPUT_ERRORS, ModuleNotFoundError) as exc:
                why = missing_extra(exc, name) if isinstance(exc, ModuleNotFoundError) else str(exc)
                if why is None:
                    raise
                for made in reversed(outputs.CREATED):  # what this failed run made: no empty folder left
                    shutil.rmtree(made, ignore_errors=True)
                _fail(why)
            except KeyboardInterrupt:  # Ctrl-C outside a mission loop (training, loading): no empty folder left
                empty = [d for d in outputs.CREATED if d.is_dir() and not any(p.is_file() for p in d.rglob("*"))]
                for made in reversed(empty):
                    shutil.rmtree(made, ignore_errors=True)
                gone = f" (nothing was written: {', '.join(map(str, empty))} removed)" if empty else ""
                _say(f"interrupted: `bloomtrack {name}` stopped{gone}")
                raise typer.Exit(code=130) from None

        return typer_app.command(name)(run)

    return wrap


class mission_progress:
    """A progress bar towards the mission's nearest planned end in a terminal; a plain line every 10 % otherwise."""

    def __init__(self) -> None:
        self.bar = None
        self.last_decile = -1

    def __enter__(self):
        if console.is_terminal:
            from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

            self.bar = Progress(
                TextColumn("mission"),
                BarColumn(),
                TextColumn("{task.percentage:>3.0f} %"),
                TimeRemainingColumn(),
                console=console,
                transient=True,
            )
            self.bar.__enter__()
            self.task = self.bar.add_task("mission", total=1.0)
        return self.tick

    def tick(self, t: float, fraction: float) -> None:
        if self.bar is not None:
            self.bar.update(self.task, completed=fraction)
        elif int(fraction * 10) > self.last_decile:
            self.last_decile = int(fraction * 10)
            _say(f"mission {100 * fraction:.0f} % ({t:.0f} s simulated)")

    def __exit__(self, *exc) -> None:
        if self.bar is not None:
            self.bar.__exit__(*exc)


def _mission_config(config: Path | None, out: Path, overrides: list[str], plan: Path | None):
    from .mission.config import load_config
    from .mission.scenario import synthetic_config

    if config is None:
        _say(f"no config given: the built-in synthetic scenario, written to {out / 'scenario'}")
        return synthetic_config(out, overrides=overrides, plan=plan)
    return load_config(config, overrides, plan=plan)


CONFIG = typer.Argument(None, help="mission TOML; none: the built-in synthetic scenario")
SET = typer.Option([], "--set", metavar="SECTION.KEY=VALUE", help="a config setting, repeatable (TOML values)")
DATA_DIR = typer.Option(None, "--data-dir", help="where the config's data file names are")


@command(data_app, "info")
def data_info(
    paths: list[Path] = typer.Argument(..., metavar="FILE", help="CMEMS chlorophyll NetCDF file(s)"),
) -> None:
    """Times, bbox, grid spacing in m, NaN fraction per day and value range of each file."""
    from .data.loader import describe, open_chlorophyll, summary

    for path in paths:
        s = summary(open_chlorophyll(path))
        _table(f"{path.name}  ({s['product']})", None, describe(s))


@command(data_app, "plot")
def data_plot(
    path: Path = typer.Argument(..., help="chlorophyll NetCDF file"),
    time_: str = typer.Option(..., "--time", help="the day to draw, e.g. 2021-04-17"),
    level: float = typer.Option(7.45, "--level", help="front level (mg m-3) drawn in black"),
    out: Path = typer.Option(Path("map.png"), "-o", "--out", help="output PNG"),
) -> None:
    """Map of one day: cmocean algae, land grey, the front contour in black, lon/lat axes."""
    import numpy as np

    from .data.loader import day_slice, open_chlorophyll
    from .plots import plot_chlorophyll_map

    da = open_chlorophyll(path)
    image = day_slice(da, time_)
    land = np.all(np.isnan(da.values), axis=0)
    _say(f"wrote {plot_chlorophyll_map(image, out, land_mask=land, level=level, title=f'{path.name}: {time_}')}")


@command(app, "synth")
def synth(
    outdir: Path = typer.Argument(..., help="directory for the two NetCDF files"),
    seed: int = typer.Option(0, "--seed", help="random seed; the same seed gives the same files"),
) -> None:
    """Write the synthetic default scenario (model + 300 m L3 files, 4 days) into OUTDIR."""
    from .data.synthetic import generate

    scen = generate(outdir, seed=seed)
    _say(
        f"wrote {scen.model_path}\nwrote {scen.l3_path}\ndays {', '.join(scen.days)}; mission day "
        f"{scen.mission_day}; start {scen.start_lat:.4f} N {scen.start_lon:.4f} E"
    )


@command(app, "fetch")
def fetch(
    dataset_id: str = typer.Argument(
        ..., help="CMEMS dataset id, e.g. cmems_obs_oc_bal_bgc_tur-spm-chl_nrt_l3-olci-300m_P1D"
    ),
    variable: str = typer.Option("CHL", "--variable", help="variable name in the dataset"),
    bbox: str = typer.Option(..., "--bbox", help="west,south,east,north in degrees"),
    start: str = typer.Option(..., "--start", help="first day (ISO)"),
    end: str = typer.Option(..., "--end", help="last day (ISO)"),
    cache: Path | None = typer.Option(None, "--cache", help="cache directory (default ~/.cache/bloomtrack)"),
    overwrite: bool = typer.Option(False, "--overwrite", help="download again even if cached"),
) -> None:
    """Download a CMEMS subset with the copernicusmarine toolbox (extra 'cmems') into the cache."""
    from .data.fetch import DEFAULT_CACHE, SubsetRequest, fetch_subset, parse_bbox

    req = SubsetRequest(dataset_id=dataset_id, variable=variable, bbox=parse_bbox(bbox), start=start, end=end)
    _say(f"cached {fetch_subset(req, cache or DEFAULT_CACHE, overwrite=overwrite)}")


@command(app, "train")
def train(
    data: Path = typer.Option(..., "--data", help="chlorophyll NetCDF with the days before the mission"),
    day: str = typer.Option(..., "--day", help="the mission day; training uses the days before it"),
    days_before: int = typer.Option(3, "--days-before", min=1, help="how many days before --day to train on"),
    points: int = typer.Option(1000, "--points", min=10, help="random water points per day"),
    noise_std: float = typer.Option(1e-3, "--noise-std", help="measurement noise std (mg m-3)"),
    starts: int = typer.Option(10, "--starts", min=1, help="multi-start count (Latin hypercube)"),
    workers: int = typer.Option(0, "--workers", help="parallel processes (0: one per core)"),
    seed: int = typer.Option(0, "--seed", help="seed of the random draws (training points and starts; samples)"),
    time_scale_cells: int = typer.Option(
        0, "--time-scale-cells", min=0, help="also fit the space-time kernel's time scale on this many cells (0: no)"
    ),
    out: Path = typer.Option(Path("kernel.json"), "-o", "--out", help="the kernel JSON written"),
) -> None:
    """Maximum-likelihood Matern 3/2 hyperparameters from the days before DAY (paper eq. 3)."""
    import os

    from .data.loader import open_chlorophyll
    from .gp.training import train_kernel, training_days
    from .outputs import check_output_file

    check_output_file(out)
    da = open_chlorophyll(data)
    days, frame, labels = training_days(da, day, days_before=days_before, n_points=points, seed=seed)
    n_workers = workers or min(starts, os.cpu_count() or 1)
    _say(f"training on {', '.join(labels)}: {points} points a day, {starts} starts, {n_workers} workers")

    def progress(k: int, n: int, r) -> None:
        _say(
            f"  start {k}/{n}: nll {r.nll:.3f} after {r.evaluations} evaluations ({r.wall_time_s:.1f} s)"
            + ("" if r.success else f" (not converged: {r.message})")
        )

    try:
        fit = train_kernel(
            days, noise_std, n_starts=starts, seed=seed, workers=n_workers, frame=frame, progress=progress
        )
    except KeyboardInterrupt:
        _say(f"interrupted: training stopped, nothing written to {out}")
        raise typer.Exit(code=130) from None
    if time_scale_cells:
        from .gp.training import fit_time_scale
        from .gp.training import time_scale_cells as cells_of

        X, Y, t_s = cells_of(da, day, days_before=days_before, n_cells=time_scale_cells, frame=frame, seed=seed)
        ts = fit_time_scale(X, Y, t_s, fit.kernel, noise_std)
        fit.time_scale_s = ts.tau_s
        _say(
            f"space-time kernel on {ts.n_cells} cells x {len(t_s)} days: tau {ts.tau_s / 3600:.1f} h "
            f"(correlation {ts.correlation(86_400.0):.3f} at 1 day, 1 - {1 - ts.correlation(200.0):.1e} at 200 s); "
            f"NLL {ts.nll:.1f} against {ts.nll_independent_days:.1f} for independent days"
        )
    fit.save(out)
    lon_deg, lat_deg = fit.lengthscales_deg
    _table(
        "Matern 3/2 kernel (maximum likelihood)",
        ("", "variance", "l_east (lon)", "l_north (lat)"),
        [
            ("metres", f"{fit.variance:.4f}", f"{fit.lengthscales_m[0]:.0f} m", f"{fit.lengthscales_m[1]:.0f} m"),
            ("degrees", f"{fit.variance:.4f}", f"{lon_deg:.4f} deg", f"{lat_deg:.4f} deg"),
        ],
    )
    _say(f"summed NLL {fit.nll:.3f}; wall time {fit.wall_time_s:.1f} s; wrote {out}")


@command(app, "fit")
def fit_check(
    data: Path = typer.Option(..., "--data", help="chlorophyll NetCDF holding the day to reconstruct"),
    day: str = typer.Option(..., "--day", help="the day to reconstruct, e.g. 2021-04-17"),
    kernel_path: Path = typer.Option(..., "--kernel", help="kernel JSON from 'bloomtrack train'"),
    fraction: float = typer.Option(0.1, "--fraction", help="share of water cells used as samples"),
    noise_std: float = typer.Option(1e-3, "--noise-std", help="the GP's noise std (mg m-3)"),
    bbox: str | None = typer.Option(None, "--bbox", help="west,south,east,north: restrict to this region"),
    seed: int = typer.Option(0, "--seed", help="seed of the random draws (training points and starts; samples)"),
    out: Path = typer.Option(Path("reconstruction.png"), "-o", "--out", help="the figure written (PNG)"),
) -> None:
    """The paper's reconstruction check: scattered noisy samples of DAY predict the rest of it."""
    from .gp.reconstruction import reconstruct_file

    rec = reconstruct_file(data, day, kernel_path, out, fraction=fraction, noise_std=noise_std, bbox=bbox, seed=seed)
    _say(
        f"{rec.n_train} samples, {rec.n_test} held-out water cells\naverage relative error |pred - truth| / truth: "
        f"{100 * rec.mean_relative_error:.1f} % (median {100 * rec.median_relative_error:.1f} %)\nwrote {out}"
    )


@command(app, "mission")
def mission(
    config: Path | None = CONFIG,
    out: Path = typer.Option(Path("out/mission"), "-o", "--out", help="output directory"),
    overrides: list[str] = SET,
    data_dir: Path | None = DATA_DIR,
    plan: Path | None = typer.Option(None, "--plan", help="a mission plan (TOML/JSON) merged over the config"),
    show_tree: bool = typer.Option(False, "--show-tree", help="print the behaviour tree and exit"),
    figures: bool = typer.Option(
        True, "--figures/--no-figures", help="draw the figures (--no-figures: `bloomtrack report` draws them later)"
    ),
) -> None:
    """Run a mission end to end: kernel, simulation by the tracker core and its tree, log, metrics, figures, report."""
    from .mission.pipeline import run_pipeline

    if show_tree:
        from .mission.tree import ascii_tree, for_display

        _say(ascii_tree(for_display("surface")))
        return
    from .outputs import check_output_dir

    t0 = time.perf_counter()
    check_output_dir(out)  # before the scenario, the data or training: nothing is computed to be lost
    cfg = _mission_config(config, out, overrides, plan)

    def on_kernel(stage: str, payload) -> None:
        if stage == "start":
            _say(f"kernel: {cfg.data.kernel or f'training on the {cfg.data.days_before} days before {cfg.data.day}'}")
        elif stage == "fit":
            k, n, r = payload
            _say(f"  start {k}/{n}: nll {r.nll:.2f} ({r.wall_time_s:.1f} s)")
        else:
            _say(
                f"  variance {payload.variance:.3f}, length scales {payload.lengthscales_m[0]:.0f} m, "
                f"{payload.lengthscales_m[1]:.0f} m"
            )

    if cfg.fleet.vehicles > 1:
        from .mission.fleet import fleet_parallelism, run_fleet
        from .mission.report import fleet_summary

        _say(
            f"a fleet of {cfg.fleet.vehicles} vehicles, one simulation loop each, in lock step, "
            + ("in forked processes" if fleet_parallelism(cfg) == "processes" else "taking turns in this process")
            + " (fleet.parallel)"
        )
        fr = run_fleet(cfg, out, data_dir=data_dir, figures=figures)
        for line in fleet_summary(fr.metrics, fr.end_reasons):
            _say(line)
        _say(f"wrote fleet.json, report.md{', fleet.png' if figures else ''} and vehicle_<k>/log in {out} "
             f"({fr.wall_time_s:.1f} s)")  # fmt: skip
        if any(r.startswith("interrupted") for r in fr.end_reasons):
            _say("interrupted: the logs, metrics and report above are of the steps flown")
            raise typer.Exit(code=130)
        return
    with mission_progress() as tick:
        res = run_pipeline(cfg, out, data_dir=data_dir, on_kernel=on_kernel, progress=tick, figures=figures)
    _say(
        f"mission ended after {res.mission.steps} steps: {res.mission.end_reason} "
        f"({res.mission.wall_time_s:.1f} s wall time)"
    )
    _metrics_table("mission metrics", res.metrics)
    written = ", ".join(["metrics.json", "report.md"] + [p.name for p in res.figures.values()])
    _say(f"wrote {written} in {out} and the log in {out / 'log'} (total {time.perf_counter() - t0:.1f} s)")
    if res.mission.end_reason.startswith("interrupted"):
        _say(f"interrupted: the log, metrics and report above are of the {res.mission.steps} steps flown")
        raise typer.Exit(code=130)


@command(app, "report")
def report(
    log: Path = typer.Argument(..., help="a mission log directory"),
    out: Path | None = typer.Option(None, "-o", "--out", help="output directory (default: the log's parent)"),
    data_dir: Path | None = typer.Option(None, "--data-dir", help="where to find the world file"),
) -> None:
    """Recompute metrics and figures from any mission log."""
    from .mission.report import write_report

    metrics, _ = write_report(log, out or log.parent, data_dir=data_dir)
    for k, v in metrics.items():
        _say(f"{k}: {v}")


@command(app, "bloom-map")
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
    from .mission.bloom import write_bloom_map

    w = write_bloom_map(log, out or log.parent / "bloom_map.nc", data_dir, spacing_m)
    bmap, err = w.bloom_map, w.error
    n_lat, n_lon = bmap.mean.shape
    _say(
        f"{bmap.n_samples} samples in {bmap.n_cells_sampled} cells of {w.bin_m:.0f} m; "
        f"map {n_lon} x {n_lat} cells of {spacing_m:g} m, updated in {w.update_s * 1e3:.0f} ms"
    )
    _say(
        f"RMS against the mission day's image within {err.within_m:.0f} m of the track ({err.n_cells} cells): "
        f"posterior {err.rms_posterior:.3f}, prior alone {err.rms_prior:.3f} mg m-3"
    )
    _say(f"wrote {w.netcdf} and {w.figure}")


@command(app, "export")
def export(
    log: Path = typer.Argument(..., help="a mission log directory"),
    out: Path = typer.Argument(..., help="the file to write: .csv, .parquet or .arrow"),
) -> None:
    """Write a mission log as CSV, Parquet or an Arrow IPC file (units in the column metadata)."""
    from .missionlog import export_log

    _say(f"wrote {export_log(log, out)}")


@command(app, "sweep")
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
    _needs("distributed", "sweep")
    from .analysis.sweep import (
        GP_NOISE,
        Cluster,
        SweepError,
        already_done,
        grid,
        parse_duration,
        run_sweep,
        study_kernel,
    )
    from .mission.pipeline import load_world

    try:
        noise_levels = [float(v) for v in noise.split(",") if v.strip()]
        kinds = [e.strip() for e in estimators.split(",") if e.strip()]
        if not noise_levels or any(k not in ("gp", "lsq") for k in kinds):
            raise ValueError(f"--estimators must be gp and/or lsq (got {kinds}); --noise needs numbers (got {noise!r})")
        duration_s = parse_duration(duration)
        cfg = _mission_config(config, out, overrides, None)
        world = load_world(cfg, data_dir)
        specs = grid(noise_levels, kinds, seeds)
        needs = any(cfg.needs_kernel(k) for k in kinds)
        kernel = study_kernel(cfg, out, data_dir, world, _say) if needs else None
        if gp_noise not in GP_NOISE:
            raise SweepError(f"--gp-noise must be one of {', '.join(GP_NOISE)} (got {gp_noise!r})")
        already = already_done(cfg, specs, out, kernel, duration_s, gp_noise)
    except SweepError as exc:
        _fail(exc)
    with Cluster(scheduler, workers) as cluster:
        _say(
            f"{len(specs)} runs ({len(noise_levels)} noise levels x {len(kinds)} estimators x {seeds} seeds, "
            f"{duration_s:.0f} s each) on {cluster.where}; {already} already done in {out}"
        )
        t0 = time.perf_counter()

        def progress(done: int, total: int, row: dict) -> None:
            if row:
                status = row.get("status", "")
                error = str(row.get("error", "") or "").splitlines()[:1]
                _say(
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
    _say(
        f"{len(table)} runs in {out}/runs ({(table['status'] == 'ok').sum()} ok); this start took "
        f"{time.perf_counter() - t0:.1f} s. Next: bloomtrack sweep-report {out}"
    )


@command(app, "sweep-report")
def sweep_report(results: Path = typer.Argument(..., help="a sweep output directory")) -> None:
    """Mean and 95 % interval per noise level and estimator, the GP-vs-LSQ test, and the two figures."""
    from .analysis.sweep import write_study_report

    rep = write_study_report(results)
    for title, header, rows in rep["tables"]:
        _table(title, header, rows)
    if rep["not_ok"]:
        _say(f"{len(rep['not_ok'])} run(s) not ok: " + ", ".join(rep["not_ok"]))
    for text in rep["warnings"]:
        _say(f"warning: {text}")
    _say("wrote " + ", ".join(str(p) for p in rep["written"]))


@command(app, "export-rostopics")
def export_rostopics_cmd(
    log: Path = typer.Argument(..., help="a field-trial mission log directory"),
    outdir: Path = typer.Argument(..., help="where to write the topic CSV files"),
    prefix: str = typer.Option("bloomtrack", "--prefix", help="file name prefix"),
):
    """Write a simulated field trial in the SMaRC ROS-topic CSV layout, with a replay.toml sidecar."""
    from .analysis.replay import export_rostopics

    for p in export_rostopics(log, outdir, prefix=prefix).values():
        _say(f"wrote {p}")


@command(app, "export-bag")
def export_bag_cmd(
    source: Path = typer.Argument(..., help="a field-trial mission log, or a folder of ROS-topic CSV files"),
    out: Path = typer.Argument(..., help="OUT.bag (ROS 1), OUT.mcap (ROS 2, MCAP) or a new folder (ROS 2, sqlite3)"),
    profile: str = typer.Option(
        "smarc-2022", "--profile", help="the topic names and types: smarc-2022 (the paper's), smarc-ros1, smarc2"
    ),
):
    """Write a mission (simulated or recorded as CSV) as the vehicle's ROS topics in a bag."""
    from .ros.bags import export_bag

    _say(f"wrote {export_bag(source, out, profile=profile)}")


@command(app, "replay")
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

    from .analysis.replay import replay

    org = None
    if origin:
        org = tuple(float(v) for v in origin.split(","))
        if len(org) != 2:
            raise ValueError(f"--origin {origin!r}: expected lon,lat")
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
            _say(f"warning: {w.message}")
    from .mission.report import format_value

    _say(f"replayed {metrics['steps']} steps ({metrics['end_reason']})")
    _metrics_table("mission metrics (the recorded gradient, against the map)", metrics)
    estimators = {"onboard": "on board (recorded)", "gp": "GP (recomputed)", "lsq": "LSQ (recomputed)"}
    _table(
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
        _table(
            "topics (times from the first sample)",
            ("topic", "messages", "first s", "last s", "longest gap s"),
            [
                (name, c["messages"], f"{c['first_s']:.1f}", f"{c['last_s']:.1f}", f"{c['max_gap_s']:.1f}")
                if c["messages"]
                else (name, 0, "-", "-", "-")
                for name, c in topics.items()
            ],
        )
    _say(f"wrote {out}/metrics.json, comparison.json, figures and the recomputed log in {out}/log")


@command(app, "serve")
def serve(
    config: Path | None = CONFIG,
    plan: Path | None = typer.Option(None, "--plan", help="a mission plan (TOML/JSON) to start from"),
    overrides: list[str] = SET,
    data_dir: Path | None = DATA_DIR,
    out: Path = typer.Option(Path("out/console"), "-o", "--out", help="missions, plans and logs go here"),
    host: str = typer.Option("127.0.0.1", "--host", help="address to bind (default: this machine only)"),
    port: int = typer.Option(8765, "--port", min=0, max=65535, help="port to serve on (0: any free one)"),
    token: str | None = typer.Option(None, "--token", help="access token for control (default: a random one)"),
    no_token: bool = typer.Option(False, "--no-token", help="no token: any local page may control"),
    logs: list[Path] = typer.Option(
        [], "--logs", metavar="DIR", help="a folder of recorded mission logs to offer for replay, repeatable"
    ),
    foxglove_port: int | None = typer.Option(
        None,
        "--foxglove",
        min=0,
        max=65535,
        help="also stream missions to Foxglove on a WebSocket at PORT, and to MCAP",
    ),
    foxglove_host: str = typer.Option(
        "127.0.0.1",
        "--foxglove-host",
        help="address the Foxglove stream binds (default: this machine only, whatever --host is: it has no token)",
    ),
) -> None:
    """The operator console: plan, run (x1 to x1000), watch and replay missions in the browser."""
    _needs("console", "serve")
    import secrets

    import uvicorn

    from .console.app import LOOPBACK, build_console, create_app
    from .outputs import check_output_dir

    if no_token and token:
        raise ValueError("--token and --no-token: give one of them")
    if no_token and host not in LOOPBACK:
        raise ValueError(f"--host {host} with --no-token: a console reachable from other machines needs a token")
    if token is not None and len(token) < 16:
        raise ValueError("--token: at least 16 characters")
    access = None if no_token else (token or secrets.token_urlsafe(24))
    check_output_dir(out)
    cfg = _mission_config(config, out, overrides, plan)
    _say("loading the world, its layers and the kernel ...")
    console_state = build_console(
        cfg,
        out,
        data_dir=data_dir,
        token=access,
        log_dirs=list(logs),
        progress=lambda k, n, r: _say(f"  kernel start {k}/{n}: nll {r.nll:.2f}"),
    )
    shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
    if port == 0:  # any free port: chosen here, so the URL printed is the one served
        import socket

        with socket.socket() as sock:
            sock.bind((host, 0))
            port = sock.getsockname()[1]
    if foxglove_port is not None:
        from .console.foxglove_stream import FoxgloveStream
        from .console.session import code_tables

        console_state.foxglove = FoxgloveStream(foxglove_host, foxglove_port, codes=code_tables())
        fox_shown = "127.0.0.1" if foxglove_host in ("0.0.0.0", "::") else foxglove_host
        _say(
            f"Foxglove: open ws://{fox_shown}:{console_state.foxglove.port} "
            "(watch only; each mission is also recorded to its mission.mcap)"
        )
        if foxglove_host not in LOOPBACK:
            _say(
                f"warning: the Foxglove stream on {foxglove_host} has no token: anyone who reaches that address "
                "can watch every mission"
            )
        elif host not in LOOPBACK:
            _say(f"the Foxglove stream stays on {foxglove_host} (no token); --foxglove-host to serve it wider")
    _say(f"bloomtrack console on http://{shown}:{port}/" + (f"?token={access}" if access else ""))
    _say("open that URL in a browser (the token gives control; without it a page may only watch); Ctrl-C stops")
    try:
        uvicorn.run(create_app(console_state, host), host=host, port=port, log_level="warning")
    finally:
        console_state.stop_all()


TRANSPORT = typer.Option(..., "--transport", help="zenoh (ROS 2, rmw_zenoh layout) or rosbridge (ROS 1 or 2)")
ENDPOINT = typer.Option(
    ..., "--endpoint", help="zenoh: tcp/HOST:PORT of the vehicle's Zenoh router; rosbridge: HOST:PORT of rosbridge"
)


PROFILE = typer.Option(
    None,
    "--profile",
    help="the vehicle's interface: smarc-2022 (the paper's trial, ROS 1), smarc-ros1, smarc2 (ROS 2) or a profile "
    "file (.toml); default: the config's link.profile",
)
NAMESPACE = typer.Option(None, "--namespace", help="the vehicle's ROS namespace (default: the profile's, /sam)")


def _profile(cfg, name: str | None):
    """The vehicle profile: --profile, else the config's link.profile."""
    from .ros.profiles import load_profile

    return load_profile(name or cfg.link.profile)


def _host_port(endpoint: str) -> tuple[str, int]:
    text = endpoint.removeprefix("ws://").rstrip("/")
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(f"--endpoint {endpoint!r}: expected HOST:PORT (e.g. 127.0.0.1:9090)")
    return host, int(port)


def _check_transport(transport: str) -> None:
    if transport not in ("zenoh", "rosbridge"):
        raise ValueError(f"--transport {transport!r}: expected zenoh or rosbridge")


@command(app, "bridge")
def bridge_cmd(
    config: Path | None = CONFIG,
    transport: str = TRANSPORT,
    endpoint: str = ENDPOINT,
    plan: Path | None = typer.Option(None, "--plan", help="a mission plan (TOML/JSON) merged over the config"),
    overrides: list[str] = SET,
    data_dir: Path | None = DATA_DIR,
    out: Path = typer.Option(Path("out/bridge"), "-o", "--out", help="where the mission's log goes"),
    profile: str | None = PROFILE,
    namespace: str | None = NAMESPACE,
    clock_rate: float = typer.Option(
        1.0, "--clock-rate", help="vehicle seconds per wall second (a simulator's speed-up)"
    ),
    max_wall: float = typer.Option(1e9, "--max-wall", help="s of wall time before the bridge gives up"),
    console_port: int | None = typer.Option(
        None, "--console", min=0, max=65535, help="serve the operator console on 127.0.0.1:PORT, showing this mission"
    ),
    token: str | None = typer.Option(None, "--token", help="the console's access token (default: a random one)"),
    console_linger: float = typer.Option(
        math.inf, "--console-linger", min=0.0, help="s the console stays up after the mission (default: until Ctrl-C)"
    ),
) -> None:
    """Run the tracker core on a live vehicle: its ROS topics in, waypoints out, the log written as it goes."""
    _needs("ros", "bridge")
    if console_port is not None:
        _needs("console", "bridge --console")
    from .outputs import check_output_dir
    from .ros.bridge import run_bridge
    from .ros.transport import RosbridgeTransport, ZenohTransport

    _check_transport(transport)
    if token is not None and len(token) < 16:
        raise ValueError("--token: at least 16 characters")
    check_output_dir(out)
    cfg = _mission_config(config, out, overrides, plan)
    vehicle = _profile(cfg, profile)
    con = None
    if console_port is not None:
        import secrets

        from .console.app import build_console

        _say("console: loading the world, its layers and the kernel ...")
        con = build_console(
            cfg, out / "console", data_dir=data_dir, token=token or secrets.token_urlsafe(24), log_dirs=[out]
        )
    if transport == "zenoh":
        link = ZenohTransport(endpoint, namespace=namespace, profile=vehicle, distro=cfg.link.distro)
    else:
        host, port = _host_port(endpoint)
        link = RosbridgeTransport(host, port, namespace=namespace, profile=vehicle)
    _say(
        f"bridge: {transport} at {endpoint}, vehicle profile {vehicle.name} ({vehicle.description or 'a file'}), "
        f"namespace {link.namespace}; waiting for the vehicle's topics"
    )

    def fly(hooks=None):
        return run_bridge(
            cfg,
            link,
            out,
            data_dir=data_dir,
            kernel=con.kernel if con is not None else None,
            clock_rate=clock_rate,
            max_wall_s=max_wall,
            hooks=hooks,
            on_ready=lambda _: _say("bridge: the tracker core is listening"),
        )

    try:
        if con is None:
            result, bl = fly()
        else:
            result, bl = _bridge_with_console(con, fly, out / "log", console_port, console_linger)
    finally:
        link.close()
    lat = sorted(bl.stats.latency_s)
    if lat:
        _say(
            f"sample in -> waypoint out: p50 {1e3 * lat[len(lat) // 2]:.2f} ms, "
            f"p99 {1e3 * lat[min(len(lat) - 1, int(0.99 * len(lat)))]:.2f} ms over {len(lat)} steps"
        )
    _say(f"mission ended after {result.steps} steps: {result.end_reason}; the log is in {out / 'log'}")


def _bridge_with_console(con, fly, logdir: Path, port: int, linger_s: float):
    """The bridged mission as the console's live session, served on 127.0.0.1:port while it flies and
    linger_s after; returns what the bridge returned."""
    from .console.app import ServerThread, create_app

    with ServerThread(create_app(con), port=port) as srv:
        _say(f"console on {srv.url}/?token={con.token} (the token gives control; without it a page may only watch)")
        session = con.attach_live("bridge", fly, logdir)
        try:
            while session.alive:
                session.join(0.5)
            if session.result is None:
                raise RuntimeError(f"the bridged mission failed: {session.end_reason}")
            if linger_s > 0:
                _say(
                    "mission over; the console stays up for review" + ("; Ctrl-C stops" if math.isinf(linger_s) else "")
                )
                time.sleep(min(linger_s, 1e9))
        finally:
            con.stop_all()
    return session.result


@command(app, "vehicle-sim")
def vehicle_sim_cmd(
    config: Path | None = CONFIG,
    transport: str = TRANSPORT,
    endpoint: str = ENDPOINT,
    plan: Path | None = typer.Option(None, "--plan", help="a mission plan (TOML/JSON) merged over the config"),
    overrides: list[str] = SET,
    data_dir: Path | None = DATA_DIR,
    out: Path = typer.Option(Path("out/vehicle"), "-o", "--out", help="where the vehicle's track goes"),
    speedup: float = typer.Option(10.0, "--speedup", min=0.01, help="mission seconds per wall second"),
    profile: str | None = PROFILE,
    namespace: str | None = NAMESPACE,
    silence: list[str] = typer.Option(
        [], "--silence", metavar="T0,T1", help="the link is down from T0 to T1 (s of mission time), repeatable"
    ),
    deaf: list[str] = typer.Option(
        [], "--deaf", metavar="T0,T1", help="the vehicle takes (and acknowledges) no waypoint from T0 to T1, repeatable"
    ),
) -> None:
    """A simulated vehicle on the middleware (the bridge's partner): its topics from the world, it follows waypoints."""
    _needs("ros", "vehicle-sim")
    from .mission.pipeline import load_world
    from .outputs import check_output_dir
    from .ros.transport import ZenohTransport
    from .ros.vehicle_sim import RosbridgeServer, RosbridgeServerTransport, VehicleSim, write_track

    _check_transport(transport)
    silences, deafness = _intervals("--silence", silence), _intervals("--deaf", deaf)
    check_output_dir(out)
    cfg = _mission_config(config, out, overrides, plan)
    vehicle = _profile(cfg, profile)
    if namespace is not None:
        vehicle = replace(vehicle, namespace=namespace)
    world = load_world(cfg, data_dir)
    if transport == "zenoh":
        link = ZenohTransport(
            endpoint, listen=True, profile=vehicle, node_name="bloomtrack_vehicle_sim", distro=cfg.link.distro
        )
    else:
        host, port = _host_port(endpoint)
        link = RosbridgeServerTransport(RosbridgeServer(host, port), vehicle)
    _say(f"vehicle-sim: {transport} on {endpoint}, x{speedup:g} real time")
    try:
        run = VehicleSim(cfg, world, link, speedup=speedup, silences=silences, deaf=deafness).run()
    finally:
        link.close()
    path = write_track(run, out / "vehicle_track.csv")
    _say(f"vehicle-sim: {len(run.track)} steps, {run.end_reason}; {run.waited_steps} unanswered; wrote {path}")


def _intervals(option: str, texts: list[str]) -> list[tuple[float, float]]:
    """Repeated T0,T1 options as (t0, t1) pairs of mission time."""
    out = []
    for text in texts:
        parts = text.split(",")
        try:
            t0, t1 = (float(v) for v in parts)
        except ValueError:
            raise ValueError(f"{option} {text!r}: expected T0,T1 in s of mission time") from None
        if not t0 < t1:
            raise ValueError(f"{option} {text!r}: expected T0 < T1")
        out.append((t0, t1))
    return out


def main() -> None:  # pragma: no cover
    app()
