"""Data and kernel commands: `data info`, `data plot`, `synth`, `fetch`, `train`, `fit`."""

from __future__ import annotations

from pathlib import Path

import typer

from .common import (
    app,
    command,
    data_app,
    say,
    table,
)


@command(
    data_app,
    "info",
    example="bloomtrack data info finland_ocean_color_14_04_17_04.nc   (the paper's map, shipped: found by its name)",
)
def data_info(
    paths: list[Path] = typer.Argument(
        ..., metavar="FILE", help="CMEMS chlorophyll NetCDF file(s) (or a shipped one's name)"
    ),
) -> None:
    """Times, bbox, grid spacing in m, NaN fraction per day and value range of each file."""
    from ..data.loader import describe, open_chlorophyll, summary
    from ..mission.worlds import resolve

    for path in paths:
        s = summary(open_chlorophyll(resolve(str(path), None)))
        table(f"{path.name}  ({s['product']})", None, describe(s))


@command(
    data_app,
    "plot",
    example="bloomtrack data plot finland_ocean_color_14_04_17_04.nc --time 2021-04-17 -o map.png",
)
def data_plot(
    path: Path = typer.Argument(..., help="chlorophyll NetCDF file"),
    time_: str = typer.Option(..., "--time", help="the day to draw, e.g. 2021-04-17"),
    level: float = typer.Option(7.45, "--level", help="front level (mg m-3) drawn in black"),
    out: Path = typer.Option(Path("map.png"), "-o", "--out", help="output PNG"),
) -> None:
    """Map of one day: cmocean algae, land grey, the front contour in black, lon/lat axes."""
    import numpy as np

    from ..data.loader import day_slice, open_chlorophyll
    from ..mission.worlds import resolve
    from ..plots import plot_chlorophyll_map

    da = open_chlorophyll(resolve(str(path), None))
    image = day_slice(da, time_)
    land = np.all(np.isnan(da.values), axis=0)
    say(f"wrote {plot_chlorophyll_map(image, out, land_mask=land, level=level, title=f'{path.name}: {time_}')}")


@command(
    app,
    "synth",
    example="bloomtrack synth out/synthetic",
)
def synth(
    outdir: Path = typer.Argument(..., help="directory for the two NetCDF files"),
    seed: int = typer.Option(0, "--seed", help="random seed; the same seed gives the same files"),
) -> None:
    """Write the synthetic default scenario (model + 300 m L3 files, 4 days) into OUTDIR."""
    from ..data.synthetic import generate

    scen = generate(outdir, seed=seed)
    say(
        f"wrote {scen.model_path}\nwrote {scen.l3_path}\ndays {', '.join(scen.days)}; mission day "
        f"{scen.mission_day}; start {scen.start_lat:.4f} N {scen.start_lon:.4f} E"
    )


@command(
    app,
    "fetch",
    example="bloomtrack fetch cmems_obs_oc_bal_bgc_tur-spm-chl_nrt_l3-olci-300m_P1D --bbox 21.0,61.4,21.4,61.7 "
    "--start 2021-04-14 --end 2021-04-17",
)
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
    from ..data.fetch import DEFAULT_CACHE, SubsetRequest, fetch_subset, parse_bbox

    req = SubsetRequest(dataset_id=dataset_id, variable=variable, bbox=parse_bbox(bbox), start=start, end=end)
    say(f"cached {fetch_subset(req, cache or DEFAULT_CACHE, overwrite=overwrite)}")


@command(
    app,
    "train",
    example="bloomtrack train --data finland_forecast_14_04_17_04.nc --day 2021-04-17 -o kernel.json",
)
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

    from ..data.loader import open_chlorophyll
    from ..gp.training import train_kernel, training_days
    from ..mission.worlds import resolve
    from ..outputs import check_output_file

    check_output_file(out)
    da = open_chlorophyll(resolve(str(data), None))
    days, frame, labels = training_days(da, day, days_before=days_before, n_points=points, seed=seed)
    n_workers = workers or min(starts, os.cpu_count() or 1)
    say(f"training on {', '.join(labels)}: {points} points a day, {starts} starts, {n_workers} workers")

    def progress(k: int, n: int, r) -> None:
        say(
            f"  start {k}/{n}: nll {r.nll:.3f} after {r.evaluations} evaluations ({r.wall_time_s:.1f} s)"
            + ("" if r.success else f" (not converged: {r.message})")
        )

    try:
        fit = train_kernel(
            days, noise_std, n_starts=starts, seed=seed, workers=n_workers, frame=frame, progress=progress
        )
    except KeyboardInterrupt:
        say(f"interrupted: training stopped, nothing written to {out}")
        raise typer.Exit(code=130) from None
    if time_scale_cells:
        from ..gp.training import fit_time_scale
        from ..gp.training import time_scale_cells as cells_of

        X, Y, t_s = cells_of(da, day, days_before=days_before, n_cells=time_scale_cells, frame=frame, seed=seed)
        ts = fit_time_scale(X, Y, t_s, fit.kernel, noise_std)
        fit.time_scale_s = ts.tau_s
        say(
            f"space-time kernel on {ts.n_cells} cells x {len(t_s)} days: tau {ts.tau_s / 3600:.1f} h "
            f"(correlation {ts.correlation(86_400.0):.3f} at 1 day, 1 - {1 - ts.correlation(200.0):.1e} at 200 s); "
            f"NLL {ts.nll:.1f} against {ts.nll_independent_days:.1f} for independent days"
        )
    fit.save(out)
    lon_deg, lat_deg = fit.lengthscales_deg
    table(
        "Matern 3/2 kernel (maximum likelihood)",
        ("", "variance", "l_east (lon)", "l_north (lat)"),
        [
            ("metres", f"{fit.variance:.4f}", f"{fit.lengthscales_m[0]:.0f} m", f"{fit.lengthscales_m[1]:.0f} m"),
            ("degrees", f"{fit.variance:.4f}", f"{lon_deg:.4f} deg", f"{lat_deg:.4f} deg"),
        ],
    )
    say(f"summed NLL {fit.nll:.3f}; wall time {fit.wall_time_s:.1f} s; wrote {out}")


@command(
    app,
    "fit",
    example="bloomtrack fit --data finland_ocean_color_14_04_17_04.nc --day 2021-04-17 "
    "--kernel pori_2021-04-17_olci300m",
)
def fit_check(
    data: Path = typer.Option(..., "--data", help="chlorophyll NetCDF holding the day to reconstruct"),
    day: str = typer.Option(..., "--day", help="the day to reconstruct, e.g. 2021-04-17"),
    kernel_path: Path = typer.Option(
        ..., "--kernel", help="kernel JSON from 'bloomtrack train' (or a shipped one's name)"
    ),
    fraction: float = typer.Option(0.1, "--fraction", help="share of water cells used as samples"),
    noise_std: float = typer.Option(1e-3, "--noise-std", help="the GP's noise std (mg m-3)"),
    bbox: str | None = typer.Option(None, "--bbox", help="west,south,east,north: restrict to this region"),
    seed: int = typer.Option(0, "--seed", help="seed of the random draws (training points and starts; samples)"),
    out: Path = typer.Option(Path("reconstruction.png"), "-o", "--out", help="the figure written (PNG)"),
) -> None:
    """The paper's reconstruction check: scattered noisy samples of DAY predict the rest of it."""
    from ..gp.reconstruction import reconstruct_file
    from ..mission.worlds import resolve

    data, kernel_path = resolve(str(data), None), resolve(str(kernel_path), None)  # or a shipped one, by name
    rec = reconstruct_file(data, day, kernel_path, out, fraction=fraction, noise_std=noise_std, bbox=bbox, seed=seed)
    say(
        f"{rec.n_train} samples, {rec.n_test} held-out water cells\naverage relative error |pred - truth| / truth: "
        f"{100 * rec.mean_relative_error:.1f} % (median {100 * rec.median_relative_error:.1f} %)\nwrote {out}"
    )
