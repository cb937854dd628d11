"""The mission config: frozen, typed sections; one parser for TOML files, plan files and --set overrides.

Every setting has one owner and one place: a section of `MissionConfig`.  A mission TOML holds any of
the sections below; a plan file (plan.py) holds the operator's part ([plan], [limits], [sanity],
[faults], [environment]) and is merged over the config; `--set SECTION.KEY=VALUE` comes last.
Errors name the source, the key and the value, and say what was expected.  "No value" is `None`
(never a NaN or 0 sentinel): `limits.max_lat = None` is no latitude bound.

Defaults are the paper's settings (delta_ref 7.45, alpha_seek 10, alpha_follow 1, 1 m/s, n = 200,
noise 1e-3, filters [0.2, 0.3, 0.5] and 0.97, 1 Hz).  Bearings at this operator-facing edge are
compass degrees (0 = north, 90 = east); inside the library angles are radians from east.
"""

from __future__ import annotations

import datetime
import json
import math
import tomllib
import types
import typing
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from ..errors import InputError


class MissionConfigError(InputError):
    """A mission config that cannot be run; the message names the key and the value."""


def _spec(default, check: Callable | None = None, wants: str = "", **kw):
    """A config field: its default, a range check and what the check wants (for the error message)."""
    factory = kw.pop("factory", None)
    meta = {"check": check, "wants": wants}
    if factory is not None:
        return field(default_factory=factory, metadata=meta)
    return field(default=default, metadata=meta)


def _pos(v) -> bool:
    return v > 0


def _nonneg(v) -> bool:
    return v >= 0


def _is_iso_day(text: str) -> bool:
    try:
        datetime.date.fromisoformat(str(text)[:10])
    except ValueError:
        return False
    return len(str(text)) == 10 or str(text)[10] in "T "


@dataclass(frozen=True)
class DataConfig:
    world: str = _spec("")  # chlorophyll NetCDF whose mission day is the world
    training: str = _spec("")  # NetCDF with the days before (kernel training); "" = the world file (its scale)
    day: str = _spec("", lambda v: v == "" or _is_iso_day(v), "a date as YYYY-MM-DD (e.g. 2021-04-17)")  # mission day
    days_before: int = _spec(3, lambda v: v >= 1, ">= 1")
    training_points: int = _spec(1000, lambda v: 10 <= v <= 20_000, "in [10, 20000] (the ML fit is cubic in it)")
    training_starts: int = _spec(4, lambda v: 1 <= v <= 100, "in [1, 100]")
    kernel: str | None = _spec(None)  # a kernel JSON to use instead of training
    interpolation: str = _spec("bicubic", lambda v: v in ("bicubic", "bilinear"), "'bicubic' or 'bilinear'")
    synthetic_seed: int = _spec(0)  # for the built-in scenario


@dataclass(frozen=True)
class StartConfig:
    lat: float | None = _spec(None, lambda v: -90 < v < 90, "a latitude in (-90, 90)")
    lon: float | None = _spec(None, lambda v: -180 <= v <= 360, "a longitude")
    bearing_deg: float = _spec(90.0, lambda v: 0 <= v < 360, "a compass bearing in [0, 360)")


@dataclass(frozen=True)
class ControlConfig:
    delta_ref: float = _spec(7.45, _pos, "> 0")  # the front's level, mg m-3 (the one owner of it)
    alpha_seek: float = _spec(10.0, _nonneg, ">= 0")
    alpha_follow: float = _spec(1.0, _nonneg, ">= 0")
    follow_side: int = _spec(1, lambda v: v in (1, -1), "+1 or -1")
    measurement_weights: tuple[float, ...] = _spec(
        (0.2, 0.3, 0.5),
        lambda v: all(w >= 0 for w in v) and (not v or sum(v) > 0),
        "non-negative numbers with a positive sum ([] turns the filter off)",
    )
    # the chlorophyll the law, engagement and return band read: "estimate" (the default), the gradient estimator's
    # value at the vehicle once it gives a gradient (the GP's posterior mean, the LSQ plane's value), the average
    # before; "average", the weighted average of the last samples (measurement_weights, the paper's)
    measurement: str = _spec("estimate", lambda v: v in ("average", "estimate"), "'average' or 'estimate'")
    gradient_filter: str = _spec("kalman", lambda v: v in ("lowpass", "kalman"), "'lowpass' or 'kalman'")
    gradient_alpha: float = _spec(0.97, lambda v: 0 <= v < 1, "in [0, 1)")  # the lowpass (paper eq. 14)
    kalman_inflation: float = _spec(1.0, _pos, "> 0")  # the kalman filter's estimate covariance multiplier
    engage_fraction: float = _spec(0.95, lambda v: 0 < v <= 1, "in (0, 1]")
    # tracking, the filtered measurement further than return_band from delta_ref: head for the point return_ahead_m
    # along the front (the law's follow direction) from where it was last within the band (off the front the law
    # follows the local gradient, which can point anywhere; a vehicle that turns slowly may never come back);
    # none: the law alone.  A field drift the estimator knows of ([estimator] field motion) carries the point.
    return_band: float | None = _spec(None, _pos, "> 0 mg m-3 (none: off)")
    return_ahead_m: float = _spec(10.0, _nonneg, ">= 0 m")
    # a closed contour (limits.loop_escapes): leave it for leave_loop_m of travel, on a course "away" from the
    # loop's centre, along the "prior_front" (the previous days' front, in the direction the law followed), or the
    # "plan"'s (the start bearing), then back to the front
    leave_loop: str = _spec("away", lambda v: v in ("away", "prior_front", "plan"), "'away', 'prior_front' or 'plan'")
    leave_loop_m: float = _spec(250.0, _pos, "> 0 m")


@dataclass(frozen=True)
class FieldMotion:
    """How the chlorophyll field moves (moving.drift_of): in [environment] the simulated world's motion, in
    [estimator] what the tracker knows of it (a current product, a tide prediction, a current forecast:
    its samples go to the estimator in the drifting frame, x - D(t), and its course is crabbed).  The parts
    add up; all zero and no file: a frozen field."""

    # a steady drift (a front advected by a current)
    field_drift_m_s: float = _spec(0.0, lambda v: 0 <= v <= 5, "in [0, 5] m/s (0: a frozen field)")
    field_drift_bearing_deg: float = _spec(0.0, lambda v: 0 <= v < 360, "a compass bearing in [0, 360)")
    # a tide: amplitude cos(2 pi t / period + phase) towards the bearing (the other way on the ebb)
    field_tide_m_s: float = _spec(0.0, lambda v: 0 <= v <= 5, "in [0, 5] m/s (0: no tide)")
    field_tide_bearing_deg: float = _spec(0.0, lambda v: 0 <= v < 360, "a compass bearing in [0, 360) (the flood)")
    field_tide_period_s: float = _spec(44_714.0, _pos, "> 0 (s; the M2 tide by default)")
    field_tide_phase_deg: float = _spec(0.0, lambda v: -360 <= v <= 360, "in [-360, 360] degrees")
    # a CMEMS physics NetCDF (eastward/northward sea water velocity by standard_name): its surface current,
    # averaged over field_current_radius_m around the start ("": none)
    field_current_file: str = _spec("")
    field_current_radius_m: float = _spec(10_000.0, _pos, "> 0 (m around the start)")


@dataclass(frozen=True)
class EstimatorConfig(FieldMotion):
    kind: str = _spec("gp", lambda v: v in ("gp", "lsq"), "'gp' or 'lsq'")
    # the GP's cost per sample grows as window^2, its memory as window^2 x 8 bytes: 5000 is 200 MB
    window: int = _spec(200, lambda v: 3 <= v <= 5000, "in [3, 5000]")
    lsq_window: int = _spec(20, lambda v: 3 <= v <= 100_000, "in [3, 100000]")
    # the online GP's Matern smoothness: 2.5 (the default: the trained variance and length scales in a Matern 5/2,
    # smoother at the vehicle's scale, benchmarks/kernel_smoothness.py) or 1.5 (the paper's, the trained kernel's)
    kernel_nu: float = _spec(2.5, lambda v: v in (1.5, 2.5), "1.5 or 2.5")
    noise_std: float | None = _spec(None, _pos, "> 0 (the GP's noise std; none: learned from the samples)")
    position_noise_m: float | None = _spec(None, _nonneg, ">= 0 (the GP's position noise; none: sensor.gps_noise_m)")
    # a fleet's GP re-fits its kernel on the pooled samples (GPGradientEstimator.refit_every)
    refit_kernel_s: float | None = _spec(None, _pos, "> 0 s between kernel re-fits (none: never)")
    refit_samples: int = _spec(600, lambda v: 10 <= v <= 5000, "in [10, 5000] (the last samples a re-fit uses)")
    # ... at most this many of them, drawn at random: the fit's cost grows as its cube
    refit_points: int = _spec(200, lambda v: 10 <= v <= 5000, "in [10, 5000] (the most samples one re-fit takes)")


@dataclass(frozen=True)
class SensorConfig:
    noise_std: float = _spec(1e-3, _nonneg, ">= 0")
    rate_hz: float = _spec(1.0, lambda v: 0 < v <= 100, "in (0, 100]")
    gps_noise_m: float = _spec(0.0, _nonneg, ">= 0")
    gps_noise_tau_s: float = _spec(0.0, _nonneg, ">= 0 (the GPS error's correlation time; 0: white)")


@dataclass(frozen=True)
class VehicleConfig:
    kind: str = _spec("kinematic", lambda v: v in ("kinematic", "auv3dof"), "'kinematic' or 'auv3dof'")
    model: str = _spec("sam", lambda v: v in ("sam", "remus100"), "'sam' or 'remus100' (for auv3dof)")
    substep_hz: float = _spec(10.0, lambda v: 10 <= v <= 200, "in [10, 200] (RK4 substeps of auv3dof)")
    carrot_m: float | None = _spec(None, _pos, "> 0 (none: the model's default)")
    speed_m_s: float = _spec(1.0, lambda v: 0 < v <= 10, "in (0, 10]")
    max_turn_rate_deg_s: float | None = _spec(None, _pos, "> 0 (none: unlimited)")


@dataclass(frozen=True)
class PlanConfig:
    """The operator's route: waypoints (lon, lat) or, with none, one open leg from the start on its bearing."""

    waypoints: tuple[tuple[float, float], ...] = _spec(
        (), lambda v: all(len(w) == 2 for w in v), "a list of [lon, lat]"
    )
    area: tuple[tuple[float, float], ...] = _spec(
        (),
        lambda v: all(len(w) == 2 for w in v) and (len(v) == 0 or len(v) >= 3),
        "a polygon of at least 3 [lon, lat] vertices (or [])",
    )
    end_action: str = _spec("surface", lambda v: v in ("surface", "return_to_start"), "'surface' or 'return_to_start'")
    waypoint_radius_m: float = _spec(20.0, _pos, "> 0")
    # false: a survey: fly the waypoints (and the end action) and never engage the front tracking
    track_front: bool = _spec(True, lambda v: isinstance(v, bool), "true or false (false: a survey, never track)")
    # with no waypoints, before the front is found: head for the nearest front of the previous days' images,
    # and from there follow the gradient of their smoothed log mean, up it below delta_ref and down it above
    # ("prior_front"); follow that gradient from the start ("prior_gradient"); or keep the start bearing ("bearing")
    seek: str = _spec(
        "prior_front",
        lambda v: v in ("prior_front", "prior_gradient", "bearing"),
        "'prior_front', 'prior_gradient' or 'bearing'",
    )
    seek_smoothing_m: float = _spec(6000.0, _pos, "> 0 (m: the Gaussian that smooths the prior for 'prior_gradient')")
    # "prior_front": if no measurement came within limits.front_band of delta_ref this long after the start, follow
    # the smoothed prior's gradient from there on (as from the prior front's point, when that is reached first)
    seek_prior_gradient_after_s: float | None = _spec(1800.0, _pos, "> 0 (s after the start; none: never)")
    seek_radius_m: float = _spec(300.0, _pos, "> 0 (near the prior front: seek along the estimated gradient)")
    zigzag_deg: float = _spec(30.0, lambda v: 0 <= v < 90, "in [0, 90) (0: no cross-track excitation)")
    zigzag_period_s: float = _spec(120.0, _pos, "> 0")
    zigzag_within_m: float = _spec(2000.0, _nonneg, ">= 0 (zig-zag only this near the prior front)")


@dataclass(frozen=True)
class Limits:
    """When the tracker ends the mission (safety and stop conditions); None is no such limit."""

    max_time_s: float = _spec(86_400.0, _pos, "> 0 (seconds)")
    max_lat: float | None = _spec(None, lambda v: -90 <= v <= 90, "a latitude")
    min_lat: float | None = _spec(None, lambda v: -90 <= v <= 90, "a latitude")
    max_lon: float | None = _spec(None, lambda v: -180 <= v <= 360, "a longitude")
    min_lon: float | None = _spec(None, lambda v: -180 <= v <= 360, "a longitude")
    min_land_distance_m: float = _spec(0.0, _nonneg, ">= 0")
    max_distance_from_start_m: float | None = _spec(None, _pos, "> 0")
    energy_wh: float | None = _spec(None, _pos, "> 0 (battery budget)")
    hotel_w: float = _spec(15.0, _nonneg, ">= 0")
    drag_w_per_m3s3: float = _spec(10.0, _nonneg, ">= 0")
    max_fix_age_s: float = _spec(120.0, _pos, "> 0")
    max_sample_gap_s: float = _spec(120.0, _pos, "> 0 (seconds without a chlorophyll sample before aborting)")
    front_lost_s: float | None = _spec(300.0, _pos, "> 0 (none: never fall back to the plan)")
    no_progress_s: float | None = _spec(1800.0, _pos, "> 0 (the window of the circling check; none: off)")
    no_progress_returns: int = _spec(3, lambda v: v >= 2, ">= 2 (returns to one spot in the window that abort)")
    # circling while tracking (a closed contour: an island of the bloom's level set): leave the loop (control.
    # leave_loop) and re-engage the front further on, this many times; the next circling aborts (0: at once)
    loop_escapes: int = _spec(6, lambda v: v >= 0, ">= 0 (closed contours left before the no-progress abort)")
    front_band: float = _spec(1.0, _nonneg, ">= 0 (mg m-3 around delta_ref that counts as on the front)")
    max_wp_ack_s: float | None = _spec(
        60.0,
        _pos,
        "> 0 (s a live vehicle may leave waypoints unacknowledged before the abort, once it acked one; none: off)",
    )

    def power_w(self, speed_m_s: float) -> float:
        """The vehicle's power draw (W) at a speed: hotel load plus drag, hotel_w + drag_w_per_m3s3 * speed^3."""
        return self.hotel_w + self.drag_w_per_m3s3 * speed_m_s**3


@dataclass(frozen=True)
class Sanity:
    """Checks of every input before the estimator sees it."""

    valid_range: tuple[float, float] = _spec(
        (0.0, 300.0), lambda v: len(v) == 2 and v[0] < v[1], "[low, high] with low < high (mg m-3)"
    )
    stuck_s: float = _spec(60.0, _pos, "> 0")
    spike_window: int = _spec(15, lambda v: v >= 5, ">= 5")
    spike_threshold: float = _spec(5.0, _pos, "> 0 (mg m-3 off the running median)")
    gps_jump_m: float = _spec(50.0, _pos, "> 0")


def _rows(width: int, ordered: bool = False) -> Callable:
    """A check: every row has `width` numbers (and, ordered, rows are [t0, t1] with t0 < t1)."""

    def check(v) -> bool:
        return all(len(row) == width for row in v) and (not ordered or all(a < b for a, b in v))

    return check


@dataclass(frozen=True)
class Faults:
    """Simulated faults of the sensor and of the position fix, for rehearsal and tests."""

    chl_nan: tuple[tuple[float, ...], ...] = _spec((), _rows(2, True), "a list of [t0, t1] with t0 < t1 (s)")
    chl_spike: tuple[tuple[float, ...], ...] = _spec((), _rows(2), "a list of [t, value]")
    chl_stuck: tuple[tuple[float, ...], ...] = _spec((), _rows(2, True), "a list of [t0, t1] with t0 < t1 (s)")
    gps_dropout: tuple[tuple[float, ...], ...] = _spec((), _rows(2, True), "a list of [t0, t1] with t0 < t1 (s)")
    gps_jump: tuple[tuple[float, ...], ...] = _spec((), _rows(3), "a list of [t, dx_m, dy_m]")


@dataclass(frozen=True)
class EnvironmentConfig(FieldMotion):
    """The simulated sea around the vehicle: a steady current, or a tidal one reversing every half period,
    that carries the vehicle (current_*); the chlorophyll field's own motion (FieldMotion's field_*); the
    field between the daily images (field_images)."""

    current_m_s: float = _spec(0.0, _nonneg, ">= 0")
    current_bearing_deg: float = _spec(0.0, lambda v: 0 <= v < 360, "a compass bearing in [0, 360) it flows towards")
    tidal_period_s: float | None = _spec(None, _pos, "> 0 (none: a steady current)")
    # "day": the frozen image of data.day; "interpolated": linear in time between the world file's images
    # (held before the first and after the last), the mission starting field_start_h after data.day 00:00
    field_images: str = _spec("day", lambda v: v in ("day", "interpolated"), "'day' or 'interpolated'")
    field_start_h: float = _spec(0.0, lambda v: -240 <= v <= 240, "hours after data.day 00:00 UTC, in [-240, 240]")
    field_front_step_s: float = _spec(900.0, lambda v: 60 <= v <= 86_400, "in [60, 86400] s (the front's time step)")


def changing_field(env: EnvironmentConfig) -> list[str]:
    """The [environment] settings that make the world's field change in time (none: the frozen map of the day)."""
    names = [n for n in ("field_drift_m_s", "field_tide_m_s", "field_current_file") if getattr(env, n)]
    return names + (["field_images"] if env.field_images != "day" else [])


@dataclass(frozen=True)
class TrialConfig:
    """The field-trial world: the map shrunk by `scale` about `origin`, placed so the start maps to `anchor`."""

    enabled: bool = _spec(False)
    scale: float = _spec(100.0, _pos, "> 0")
    origin_lat: float | None = _spec(None, lambda v: -90 < v < 90, "a latitude (none: the map's south-west corner)")
    origin_lon: float | None = _spec(None, lambda v: -180 <= v <= 360, "a longitude")
    anchor_lat: float | None = _spec(None, lambda v: -90 < v < 90, "a latitude")
    anchor_lon: float | None = _spec(None, lambda v: -180 <= v <= 360, "a longitude")
    # where the virtual sensor reads the map: at the vehicle's navigation position, as on SAM at sea (its
    # look-up-table sampler knows no other position), or at the simulated true position (a real bloom)
    sensor_position: str = _spec(
        "navigation",
        lambda v: v in ("navigation", "actual"),
        "'navigation' or 'actual' (the vehicle's simulated true position)",
    )
    # how the virtual sensor (and the log's truth, and a replay's recomputed samples) reads the map: "linear",
    # bilinear in the map's lon/lat degrees, as the paper's trial code did (RegularGridInterpolator((lon, lat),
    # chl) in smarc_algal_bloom_tracking/util.py, read_mat_data); "smooth", the library's C1 bicubic surface
    sensor_interpolation: str = _spec(
        "linear",
        lambda v: v in ("linear", "smooth"),
        "'linear' (bilinear in lon/lat degrees, as SAM's sampler read the map) or 'smooth' (bicubic)",
    )


@dataclass(frozen=True)
class RunConfig:
    seed: int = _spec(0)
    flush_every_s: float = _spec(60.0, lambda v: 0 < v <= 60, "in (0, 60]")
    fsync: bool = _spec(False)
    stop_on_leaving_data: bool = _spec(True)  # simulation: end when the vehicle is on land or off the grid


@dataclass(frozen=True)
class FleetConfig:
    """Several vehicles in one mission (mission.fleet): each its own tracker core, sharing samples and
    positions over a simulated acoustic/radio link."""

    vehicles: int = _spec(1, lambda v: 1 <= v <= 16, "in [1, 16]")
    # [lon, lat] of each vehicle's start; empty: the config's start, the others start_spacing_m apart
    # to the left of the start bearing
    starts: tuple[tuple[float, float], ...] = _spec((), lambda v: all(len(w) == 2 for w in v), "a list of [lon, lat]")
    start_spacing_m: float = _spec(1000.0, _pos, "> 0")
    share_samples: bool = _spec(True)  # each GP also takes the samples it hears
    # ... those taken within this distance of it: farther ones say nothing of its local gradient (beyond
    # the kernel's length scales) and would only push its own samples out of the window
    share_radius_m: float = _spec(3000.0, _pos, "> 0")
    link_range_m: float = _spec(10_000.0, _pos, "> 0 (m: beyond it nothing is heard)")
    link_delay_s: float = _spec(0.0, lambda v: 0 <= v <= 3600, "in [0, 3600] s")
    # messages go out in batches every link_period_s (an acoustic modem's slot): what was sampled since
    # the last batch; the vehicles wait for each other only at these instants
    link_period_s: float = _spec(10.0, lambda v: 0 < v <= 600, "in (0, 600] s")
    link_loss: float = _spec(0.0, lambda v: 0 <= v < 1, "in [0, 1) (share of messages lost)")
    spacing_m: float = _spec(1000.0, _pos, "> 0 (along the front: a nearer neighbour ahead slows, behind speeds up)")
    spacing_gain: float = _spec(0.5, lambda v: 0 <= v <= 1, "in [0, 1] (0: no spacing control)")
    min_separation_m: float = _spec(50.0, _nonneg, ">= 0 (nearer: steer away; 0: no check)")
    # steer away already this much farther out than min_separation_m: the neighbour's position is an
    # estimate, and the vehicles close in while they turn
    separation_margin_m: float = _spec(10.0, _nonneg, ">= 0 (m beyond min_separation_m)")
    # ... and farther out still by this much per second since the neighbour's last fix that came over the link
    # (its position carried forward from there grows uncertain: a delayed, lossy link)
    separation_growth_m_s: float = _spec(0.3, _nonneg, ">= 0 (m of keep-out per second since the last fix)")
    # a level-set formation: vehicle k tracks delta_ref + delta_ref_offsets[k] (mg m-3), so the fleet
    # runs along the front on both sides of it; empty: every vehicle tracks delta_ref
    delta_ref_offsets: tuple[float, ...] = _spec((), lambda v: True, "a list of mg m-3 offsets, one per vehicle")
    # at its first engagement a vehicle takes the follow side that leads away from its nearest neighbour (else
    # control.follow_side for all): vehicles that meet the front together spread both ways along it
    follow_away: bool = _spec(False)
    # how the vehicles run: "turns" (all in this process, one core: the fastest measured), "processes" (forked,
    # one per core, each taking its vehicles in turns): mission.fleet.fleet_parallelism; the same tracks.
    # "auto" and "threads" (the names of earlier versions) are "turns"
    parallel: str = _spec("turns", lambda v: v in ("turns", "processes", "auto", "threads"), "'turns' or 'processes'")


@dataclass(frozen=True)
class LinkConfig:
    """The live link to a vehicle (ros.bridge, vehicle-sim, bags): which SMaRC version's interface it speaks."""

    # a built-in vehicle profile (ros.profiles: "smarc-2022", the paper's trial; "smarc-ros1"; "smarc2") or the
    # path of a user's profile file (.toml)
    profile: str = _spec(
        "smarc-2022",
        lambda v: v in ("smarc-2022", "smarc-ros1", "smarc2") or str(v).endswith(".toml"),
        "'smarc-2022', 'smarc-ros1', 'smarc2' or a profile file (.toml)",
    )
    # ROS 2 over Zenoh: the distribution's key expressions (Humble's rmw_zenoh has no type hashes)
    distro: str = _spec("jazzy", lambda v: v in ("jazzy", "humble"), "'jazzy' or 'humble'")


@dataclass(frozen=True)
class MissionConfig:
    data: DataConfig = field(default_factory=DataConfig)
    start: StartConfig = field(default_factory=StartConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    plan: PlanConfig = field(default_factory=PlanConfig)
    limits: Limits = field(default_factory=Limits)
    sanity: Sanity = field(default_factory=Sanity)
    faults: Faults = field(default_factory=Faults)
    environment: EnvironmentConfig = field(default_factory=EnvironmentConfig)
    trial: TrialConfig = field(default_factory=TrialConfig)
    run: RunConfig = field(default_factory=RunConfig)
    fleet: FleetConfig = field(default_factory=FleetConfig)
    link: LinkConfig = field(default_factory=LinkConfig)

    @property
    def dt_s(self) -> float:
        return 1.0 / self.sensor.rate_hz

    def needs_kernel(self, estimator: str | None = None) -> bool:
        """Whether a mission of this config (with `estimator` instead of estimator.kind, if given) needs the
        field's kernel: the GP's, or the Kalman gradient filter's increments whatever the estimator."""
        return (estimator or self.estimator.kind) == "gp" or self.control.gradient_filter == "kalman"

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Every setting as plain TOML/JSON data (tuples as lists, None kept): what the log's metadata holds."""
        return _plain(asdict(self))

    def set(self, values: dict[str, Any], source: str = "--set") -> MissionConfig:
        """A copy with 'section.key' -> value set, validated like a file."""
        raw: dict[str, dict] = {}
        for dotted, value in values.items():
            sec, key = dotted.split(".", 1)
            raw.setdefault(sec, {})[key] = value
        return merge(self, raw, source)


SECTIONS: dict[str, type] = typing.get_type_hints(MissionConfig)
# sections that moved: a clear pointer instead of "unknown section"
MOVED = {
    "stop": "the stop conditions are in [limits] now (duration_s -> max_time_s; max_lat, min_lat, max_lon, "
    "min_lon as before; on_leaving_data -> run.stop_on_leaving_data)"
}


def _plain(value):
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _describe(tp) -> str:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in typing.get_args(tp) if a is not type(None)]
        return _describe(inner[0])
    if origin is tuple:
        args = typing.get_args(tp)
        if args and typing.get_origin(args[0]) is tuple:
            return "a list of lists of numbers"
        return "a list of numbers"
    return {float: "a number", int: "an integer", str: "a string", bool: "true or false"}.get(tp, str(tp))


def _convert(value, tp, name: str, source: str):
    """value (from TOML/JSON) as type tp, or a MissionConfigError naming it."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):  # Optional[X]
        if value is None:
            return None
        inner = [a for a in typing.get_args(tp) if a is not type(None)][0]
        return _convert(value, inner, name, source)
    wrong = MissionConfigError(f"{source}: {name} = {value!r} has the wrong type; expected {_describe(tp)}")
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise wrong
        if not math.isfinite(value):
            raise MissionConfigError(f"{source}: {name} = {value!r} is not a finite number; expected {_describe(tp)}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise wrong
        return int(value)
    if tp is bool:
        if not isinstance(value, bool):
            raise wrong
        return value
    if tp is str:
        if isinstance(value, datetime.date):  # a TOML date written bare (day = 2021-04-17): its ISO text
            return value.isoformat()
        if not isinstance(value, str):
            raise wrong
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise wrong
        args = typing.get_args(tp)
        item = args[0]
        return tuple(_convert(v, item, f"{name}[{k}]", source) for k, v in enumerate(value))
    raise wrong  # pragma: no cover - a field type this parser does not know


def did_you_mean(name: str, known, prefix: str = "") -> str:
    """' (did you mean X?)' for the nearest known name (difflib), or ''."""
    import difflib

    close = difflib.get_close_matches(str(name), list(known), n=1, cutoff=0.6)
    return f" (did you mean {prefix}{close[0]}?)" if close else ""


def _section(cls, current, raw: dict, sec: str, source: str):
    if not isinstance(raw, dict):
        raise MissionConfigError(f"{source}: [{sec}] must be a table; got {raw!r}")
    hints = typing.get_type_hints(cls)
    known = [f.name for f in fields(cls)]
    changes = {}
    for key, value in raw.items():
        if key not in hints:
            raise MissionConfigError(
                f"{source}: unknown key {sec}.{key} = {value!r}{did_you_mean(key, known, sec + '.')}; "
                f"known in [{sec}]: {', '.join(known)}"
            )
        v = _convert(value, hints[key], f"{sec}.{key}", source)
        meta = next(f.metadata for f in fields(cls) if f.name == key)
        check = meta.get("check")
        if v is not None and check is not None and not check(v):
            raise MissionConfigError(f"{source}: {sec}.{key} = {value!r} is out of range; expected {meta['wants']}")
        changes[key] = v
    return replace(current, **changes)


def map_interpolation(cfg: MissionConfig) -> str:
    """The Field interpolant the world's map is read with: a field trial's trial.sensor_interpolation ("linear":
    the bilinear interpolant in lon/lat degrees, the paper's look-up), else data.interpolation ("smooth": it)."""
    if cfg.trial.enabled and cfg.trial.sensor_interpolation == "linear":
        return "bilinear"
    return cfg.data.interpolation


def merge(cfg: MissionConfig, raw: dict, source: str) -> MissionConfig:
    """cfg with the sections and keys of raw (a parsed TOML/JSON document) set, each checked."""
    changes = {}
    for sec, keys in raw.items():
        if sec in MOVED:
            raise MissionConfigError(f"{source}: [{sec}] is no longer a section: {MOVED[sec]}")
        if sec not in SECTIONS:
            raise MissionConfigError(
                f"{source}: unknown section [{sec}]{did_you_mean(sec, SECTIONS)}; known: {', '.join(SECTIONS)}"
            )
        changes[sec] = _section(SECTIONS[sec], changes.get(sec, getattr(cfg, sec)), keys, sec, source)
    return replace(cfg, **changes)


def from_dict(raw: dict, source: str = "config") -> MissionConfig:
    """A MissionConfig from plain data (a parsed file, or `to_dict()` from a log's metadata)."""
    return merge(MissionConfig(), raw, source)


# Settings added with a default that acts differently from the code before them: a log's config without
# one was flown as this value (its replay must not take today's default).
BEFORE_THE_SETTING = {
    ("plan", "seek_prior_gradient_after_s"): None,  # 14 Dec 2026: 1800 s since
    ("trial", "sensor_position"): "actual",  # 14 Dec 2026: "navigation" since
    ("trial", "sensor_interpolation"): "smooth",  # 24 Dec 2026: "linear" since
    ("limits", "loop_escapes"): 0,  # 24 Dec 2026: 6 since (a closed contour was the no-progress abort)
}


def from_log_dict(raw: dict, source: str = "the log's config") -> MissionConfig:
    """from_dict for the config in a log's metadata: a setting of BEFORE_THE_SETTING the log does not
    hold takes the value the code that wrote it acted on."""
    raw = {sec: dict(keys) if isinstance(keys, dict) else keys for sec, keys in raw.items()}
    for (sec, key), value in BEFORE_THE_SETTING.items():
        section = raw.setdefault(sec, {})
        if isinstance(section, dict):  # else from_dict names the malformed section
            section.setdefault(key, value)
    return from_dict(raw, source)


# ------------------------------------------------------------------------------- plan files
class PlanError(MissionConfigError):
    """A mission plan that cannot be flown; the message names the field and the value."""


# every [plan] setting of the config, and the three a plan moves to their owners
PLAN_KEYS = {f.name for f in fields(PlanConfig)} | {"start", "bearing_deg", "delta_ref"}
PLAN_SECTIONS = {"plan", "limits", "sanity", "faults", "environment"}


def plan_sections(raw: dict, source: str = "plan") -> dict:
    """A plan document as config sections ([plan] start/bearing/delta_ref moved to their owners)."""
    for sec in raw:
        if sec not in PLAN_SECTIONS:
            raise PlanError(f"{source}: unknown section [{sec}]; known: {', '.join(sorted(PLAN_SECTIONS))}")
    p = dict(raw.get("plan", {}))
    for k in p:
        if k not in PLAN_KEYS:
            raise PlanError(f"{source}: unknown key plan.{k} = {p[k]!r}; known: {', '.join(sorted(PLAN_KEYS))}")
    if "current" in raw.get("faults", {}):
        raise PlanError(
            f"{source}: faults.current = {raw['faults']['current']!r}: the current is set in "
            "[environment] (current_m_s, current_bearing_deg, tidal_period_s)"
        )
    out = {sec: dict(v) for sec, v in raw.items() if sec != "plan"}
    start = p.pop("start", None)
    waypoints = p.get("waypoints", [])
    first = waypoints[0] if isinstance(waypoints, list) and waypoints else None
    if start is None and isinstance(first, (list, tuple)) and len(first) == 2:
        start = first  # the default start: the first waypoint
    if start is None and first is None:
        raise PlanError(f"{source}: plan.start is required when plan.waypoints is empty")
    if start is not None:
        if not (isinstance(start, (list, tuple)) and len(start) == 2):
            raise PlanError(f"{source}: plan.start = {start!r}: expected [lon, lat]")
        out.setdefault("start", {}).update(lon=start[0], lat=start[1])
    if "bearing_deg" in p:
        out["start"]["bearing_deg"] = p.pop("bearing_deg")
    if "delta_ref" in p:
        out.setdefault("control", {})["delta_ref"] = p.pop("delta_ref")
    p.setdefault("waypoints", [])
    out["plan"] = p
    return out


def apply_plan(raw: dict, cfg: MissionConfig, source: str = "plan") -> MissionConfig:
    """cfg with a plan document merged over it; errors say 'plan.<key>' as written in the plan file."""
    sections = plan_sections(raw, source)
    try:
        return merge(cfg, sections, source)
    except MissionConfigError as exc:
        text = str(exc).replace("start.lon", "plan.start").replace("start.lat", "plan.start")
        text = text.replace("start.bearing_deg", "plan.bearing_deg").replace("control.delta_ref", "plan.delta_ref")
        raise PlanError(text) from None


def load_plan(path: str | Path, cfg: MissionConfig | None = None) -> MissionConfig:
    """The config (default: the defaults) with the plan file at path merged over it."""
    path = Path(path)
    if path.suffix == ".json":
        if not path.exists():
            raise PlanError(f"{path}: no such mission plan")
        try:
            raw = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise PlanError(f"{path}: not valid JSON: {exc}") from None
    else:
        try:
            raw = read_toml(path, "mission plan")
        except MissionConfigError as exc:
            raise PlanError(str(exc)) from None
    if not isinstance(raw, dict):
        raise PlanError(f"{path}: expected a table of sections ([plan], [limits], ...)")
    return apply_plan(raw, cfg or MissionConfig(), str(path))


def plan_document(cfg: MissionConfig) -> dict:
    """The plan file a config corresponds to (for saving a plan drawn in the console)."""
    d = cfg.to_dict()
    plan = dict(
        d["plan"],
        start=[d["start"]["lon"], d["start"]["lat"]],
        bearing_deg=d["start"]["bearing_deg"],
        delta_ref=d["control"]["delta_ref"],
    )
    return {"plan": plan, "limits": {k: v for k, v in d["limits"].items() if v is not None}, "sanity": d["sanity"]}


def parse_override(text: str) -> tuple[str, str, Any]:
    """'section.key=value' (value in TOML syntax, bare words as strings) -> (section, key, value)."""
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise MissionConfigError(f"--set {text!r}: expected SECTION.KEY=VALUE, e.g. estimator.kind=lsq")
    lhs, rhs = text.split("=", 1)
    sec, key = lhs.strip().split(".", 1)
    try:
        value = tomllib.loads(f"v = {rhs.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = rhs.strip()
    if isinstance(value, str) and value.lower() in ("none", "null"):
        value = None
    return sec, key, value


def read_toml(path: str | Path, what: str = "mission config") -> dict:
    path = Path(path)
    if not path.exists():
        raise MissionConfigError(f"{path}: no such {what}")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise MissionConfigError(f"{path}: not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MissionConfigError(f"{path}: cannot be read: {exc}") from None


def apply_overrides(cfg: MissionConfig, overrides: list[str] | None) -> MissionConfig:
    """cfg with each 'SECTION.KEY=VALUE' of overrides set, in order."""
    for text in overrides or []:
        sec, key, value = parse_override(text)
        cfg = merge(cfg, {sec: {key: value}}, f"--set {text}")
    return cfg


def load_config(
    path: str | Path | None = None,
    overrides: list[str] | None = None,
    *,
    plan: str | Path | None = None,
    base: MissionConfig | None = None,
) -> MissionConfig:
    """Read and check a mission TOML over base (default: the defaults), merge a plan file over it, then
    the --set overrides."""
    cfg = base or MissionConfig()
    if path is not None:
        cfg = merge(cfg, read_toml(path), str(path))
    if plan is not None:
        cfg = load_plan(plan, cfg)
    return apply_overrides(cfg, overrides)
