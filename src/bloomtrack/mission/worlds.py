"""The mission's world and what the vehicle knows before it dives, from its config: the mission day's map (a
field trial's scaled map, a drifting or interpolated field), the previous days' front and smoothed mean, a
current forecast.  The pipeline, the drivers and the report build them here."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..data.loader import open_chlorophyll
from ..field import Field
from .config import MissionConfig, MissionConfigError, changing_field, map_interpolation


def resolve(path_text: str, data_dir: Path | None) -> Path:
    """A config's data path: relative names are looked up in data_dir (when given, else the working folder),
    then among the example data bloomtrack ships (the paper's two files, its kernels by name:
    bloomtrack.examples)."""
    from ..examples import example_file

    p = Path(path_text)
    if not p.is_absolute() and data_dir is not None:
        p = Path(data_dir) / p
    if not p.exists() and not Path(path_text).is_absolute():
        shipped = example_file(str(path_text))
        if shipped is not None:
            return shipped
    return p


def field_drift(cfg: MissionConfig, data_dir: Path | None = None):
    """How the chlorophyll field moves ([environment] field_drift_*, field_tide_*, field_current_file),
    or None for the frozen map of the day."""
    from ..moving import drift_of

    env = cfg.environment
    return drift_of(env, (file_current(cfg, data_dir, "environment"),) if env.field_current_file else ())


def file_current(cfg: MissionConfig, data_dir: Path | None, section: str):
    """The current of [section] field_current_file (a CMEMS physics NetCDF): its surface velocity averaged
    over field_current_radius_m around the start at each of its times, as a CurrentSeriesDrift."""
    from ..data.currents import area_mean_current
    from ..moving import CurrentSeriesDrift

    sec = getattr(cfg, section)
    if cfg.start.lon is None or cfg.start.lat is None or not cfg.data.day:
        raise MissionConfigError(f"{section}.field_current_file needs start.lon, start.lat and data.day")
    path = resolve(sec.field_current_file, data_dir)
    t_s, u, v = area_mean_current(path, cfg.start.lon, cfg.start.lat, sec.field_current_radius_m, cfg.data.day)
    return CurrentSeriesDrift(t_s, u, v)


def world_settings(cfg: MissionConfig) -> dict:
    """The settings load_world reads: two configs with the same ones have the same world (and prior front)."""
    d = cfg.to_dict()
    env = {k: v for k, v in d["environment"].items() if k.startswith("field_")}
    return {"data": d["data"], "trial": d["trial"], "start": d["start"], "control": d["control"], "environment": env}


def load_world(cfg: MissionConfig, data_dir: Path | None = None):
    """The world: the mission day's Field, or with [trial] enabled the scaled map placed at the start."""
    if not cfg.data.world:
        raise MissionConfigError("data.world is empty: name the chlorophyll NetCDF of the mission day")
    da = open_chlorophyll(resolve(cfg.data.world, data_dir))
    tr = cfg.trial
    world = Field.from_dataarray(da, day=cfg.data.day or None, interpolation=map_interpolation(cfg))
    env = cfg.environment
    drift = field_drift(cfg, data_dir)
    changing = changing_field(env)
    if tr.enabled and changing:
        raise MissionConfigError(
            f"environment.{', '.join(changing)}: a changing field is not built for field trials (trial.enabled)"
        )
    if env.field_images == "interpolated":
        world = image_series(cfg, da, world)
    if drift is not None:
        from ..moving import MovingWorld

        return MovingWorld(world, drift)
    if not tr.enabled:
        return world
    from ..trial import ScaledMapWorld

    origin = (tr.origin_lon, tr.origin_lat)
    if origin[0] is None or origin[1] is None:
        origin = (float(world.lon[0]), float(world.lat[0]))
    if tr.anchor_lat is None or tr.anchor_lon is None:
        raise MissionConfigError("trial.anchor_lat and trial.anchor_lon are needed when trial.enabled")
    if cfg.start.lon is None or cfg.start.lat is None:
        raise MissionConfigError("a field trial needs its real start: start.lat and start.lon")
    return ScaledMapWorld(world, tr.scale, origin, (tr.anchor_lon, tr.anchor_lat), (cfg.start.lon, cfg.start.lat))


def image_series(cfg: MissionConfig, da, day_field: Field):
    """The world file's images as one field linear in time (environment.field_images = "interpolated"):
    mission time 0 is data.day 00:00 UTC + field_start_h; the images keep the file's time stamps."""
    import warnings

    import numpy as np

    from ..moving import ImageSeriesWorld

    env, source = cfg.environment, da.attrs.get("source_file", cfg.data.world)
    if not cfg.data.day:
        raise MissionConfigError("environment.field_images = 'interpolated' needs data.day (the mission's date)")
    t0 = np.datetime64(cfg.data.day, "s") + np.timedelta64(round(env.field_start_h * 3600), "s")
    t_s = (da["time"].values.astype("datetime64[s]") - t0).astype(float)
    if np.any(np.diff(t_s) <= 0):
        raise MissionConfigError(f"{source}: time: the images' times must be strictly ascending to interpolate them")
    land = day_field.land_mask
    fields = [
        Field(da.isel(time=k), frame=day_field.frame, land_mask=land, interpolation=day_field.interpolation)
        for k in range(t_s.size)
    ]
    if t_s[-1] <= 0:
        warnings.warn(
            f"{source}: environment.field_images = 'interpolated' but its last image "
            f"({np.datetime_as_string(da['time'].values[-1], unit='m')}) is not after the mission start "
            f"({np.datetime_as_string(t0, unit='m')}): the field is that image, frozen",
            stacklevel=2,
        )
    return ImageSeriesWorld(fields, t_s, front_step_s=env.field_front_step_s)


def _previous_days_mean(cfg: MissionConfig, data_dir: Path | None):
    """The mean of the `days_before` days before the mission day in the world file (clouds of one day
    filled by the others; all-NaN cells stay NaN), or None when the file holds no earlier day."""
    import warnings

    import numpy as np

    da = open_chlorophyll(resolve(cfg.data.world, data_dir))
    days = da["time"].values.astype("datetime64[D]")
    earlier = np.flatnonzero(days < np.datetime64(cfg.data.day, "D")) if cfg.data.day else np.array([], int)
    if earlier.size == 0:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return da.isel(time=earlier[-cfg.data.days_before :]).mean("time", skipna=True)


def prior_front(cfg: MissionConfig, data_dir: Path | None, world) -> list:
    """The front as the previous days saw it: the delta_ref level set of the mean of the `days_before` days
    before the mission day in the world file (clouds of one day filled by the others), as polylines (N, 2) in
    the world's frame.  [] when the file holds no earlier day.  Prior knowledge, like the chart."""
    mean = _previous_days_mean(cfg, data_dir)
    if mean is None:
        return []
    base = world.source_map  # a field trial's map, far from the trial
    prior = Field(mean, frame=base.frame, land_mask=base.land_mask, interpolation=base.interpolation)
    lines = world.at_sea(prior.front(cfg.control.delta_ref))  # a field trial's: scaled and placed at sea
    return [line.xy for line in lines if len(line.xy) >= 2]


def smoothed_prior(cfg: MissionConfig, data_dir: Path | None, world) -> Field | None:
    """The previous days' mean, its log smoothed by a Gaussian of plan.seek_smoothing_m (normalised over the
    cells with a value: land and clouds do not count), as a Field of the world's frame: the large-scale
    shape of the bloom, whose gradient the "prior_gradient" seek follows.  None without an earlier day."""
    import numpy as np
    import xarray as xr
    from scipy.ndimage import gaussian_filter

    if world.field_trial:
        raise MissionConfigError("plan.seek = 'prior_gradient' is not built for field trials (trial.enabled)")
    mean = _previous_days_mean(cfg, data_dir)
    if mean is None:
        return None
    base = world.base
    v = np.log(np.where(mean.values > 0, mean.values, np.nan))
    ok = np.isfinite(v)
    dx, dy = base.grid_spacing_m()
    sigma = (cfg.plan.seek_smoothing_m / dy, cfg.plan.seek_smoothing_m / dx)  # (lat, lon) in cells
    num = gaussian_filter(np.where(ok, v, 0.0), sigma, mode="constant")
    den = gaussian_filter(ok.astype(float), sigma, mode="constant")
    smooth = np.where(den > 1e-3, num / np.maximum(den, 1e-12), np.nan)
    smooth[base.land()] = np.nan
    image = xr.DataArray(smooth, coords={"lat": mean["lat"].values, "lon": mean["lon"].values}, dims=("lat", "lon"))
    return Field(image, frame=base.frame, land_mask=base.land_mask)


@dataclass(frozen=True)
class Prior:
    """What the vehicle knows before the mission, like the chart: the previous days' front (polylines;
    plan.seek = "prior_front" heads for its nearest point) and their smoothed log mean (whose gradient
    "prior_gradient" follows from the start, "prior_front" from that point on), and a current forecast.
    Empty by default."""

    front: list = field(default_factory=list)
    field: Field | None = None
    current: object | None = None  # a current forecast (estimator.field_current_file): the field's motion


def prior_knowledge(cfg: MissionConfig, data_dir: Path | None, world) -> Prior:
    """The Prior a mission needs: for its seek (plan.seek, none with waypoints) and the current forecast the
    tracker is given (estimator.field_current_file)."""
    current = file_current(cfg, data_dir, "estimator") if cfg.estimator.field_current_file else None
    if cfg.plan.waypoints or cfg.plan.seek == "bearing":
        return Prior(current=current)
    if cfg.plan.seek == "prior_front":  # the smoothed prior too, for after its point (not built for a field trial)
        smooth = None if world.field_trial else smoothed_prior(cfg, data_dir, world)
        return Prior(front=prior_front(cfg, data_dir, world), field=smooth, current=current)
    return Prior(field=smoothed_prior(cfg, data_dir, world), current=current)


def prior_mean(cfg: MissionConfig, data_dir: Path | None, world) -> Field | None:
    """The previous days' mean (chlorophyll, mg m-3) as a Field of the map's frame and land (world.source_map: a
    field trial's map, far from the trial): the bloom map's prior mean.  None without an earlier day in data.world."""
    mean = _previous_days_mean(cfg, data_dir)
    if mean is None:
        return None
    base = world.source_map
    return Field(mean, frame=base.frame, land_mask=base.land_mask, interpolation=base.interpolation)
