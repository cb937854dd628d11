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
    console.print(f"[bold red]error:[/] {exc}")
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


def main() -> None:  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
