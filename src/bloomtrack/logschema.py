"""The one mission-log schema: columns with units, and the coded columns' CF flag tables.

Every driver (simulation, replay, a live vehicle) writes these columns; what a driver cannot know
is NaN (a live vehicle has no true field).  Rows are filled by name: `COL.x` is the index of column
`x`.  Phase, branch and reason are integer codes with CF `flag_values` / `flag_meanings`, so a
NetCDF reader sees what they mean; the text behind each logged event is in the log's events file.
"""

from __future__ import annotations

from types import SimpleNamespace

PHASES = ("seek", "track")
BRANCHES = ("plan", "track", "abort", "end", "hold", "idle", "leave")
# One code per step: the most important thing that happened in it (see core.TrackerCore.step).
REASONS = (
    "none",
    # sanity of the chlorophyll input: the sample is skipped
    "nan_sample_skipped",
    "out_of_range_sample_skipped",
    "spike_sample_skipped",
    "no_sample",
    # navigation
    "gps_fix_rejected_dead_reckoning",
    "no_gps_fix_dead_reckoning",
    # engagement
    "front_engaged",
    "front_lost",
    # aborts (sanity, safety)
    "stuck_sensor",
    "left_operating_area",
    "off_the_chart",
    "on_land",
    "too_near_land",
    "energy_spent",
    "no_position_fix",
    "too_far_from_start",
    "no_sample_timeout",
    # planned ends
    "time_limit",
    "stop_bound",
    "plan_complete_surfaced",
    "plan_complete_returned",
    # operator
    "operator_start",
    "operator_pause",
    "operator_resume",
    "operator_abort",
    "operator_set",
    "operator_plan",
    "operator_refused",
    # the driver
    "left_the_data",
    "error",
    "no_progress",
    # the fleet
    "vehicle_too_close",
    # a live vehicle's waypoint acknowledgements (ros.bridge)
    "waypoints_unacknowledged",
    "waypoints_acknowledged_again",
    "waypoint_ack_timeout",
    # the seek (plan.seek_prior_gradient_after_s): no front yet, the prior's gradient from here on
    "seek_prior_gradient",
    # tracking (control.return_band): off the front by more than the band, back to it (return_ahead_m along it)
    "return_to_front",
    # a live link (ros.bridge): an outage that healed (with what it cost), a link that failed, no acknowledgements
    "link_outage",
    "link_failed",
    "link_has_no_acknowledgement",
    # the operator stopped the run (Ctrl-C): the log, metrics and report hold what was flown
    "interrupted",
    # tracking (limits.loop_escapes): circling a closed contour, leaving it (control.leave_loop)
    "leave_loop",
)
PHASE = SimpleNamespace(**{n: i for i, n in enumerate(PHASES)})
BRANCH = SimpleNamespace(**{n: i for i, n in enumerate(BRANCHES)})
REASON = SimpleNamespace(**{n: i for i, n in enumerate(REASONS)})
FLAGS = {"phase": PHASES, "branch": BRANCHES, "reason_code": REASONS}

# name -> (units, long name); the order is the column order.
COLUMNS: dict[str, tuple[str, str]] = {
    "time": ("s", "time since mission start"),
    # the vehicle (true position in simulation; the reported position live)
    "x": ("m", "position east of the frame origin"),
    "y": ("m", "position north of the frame origin"),
    "lon": ("degrees_east", "longitude"),
    "lat": ("degrees_north", "latitude"),
    "heading": ("rad", "heading, counter-clockwise from east"),
    "speed": ("m s-1", "speed through the water"),
    # truth (simulation only), where the sensor read: the vehicle's position, or in a field trial with
    # trial.sensor_position = "navigation" (its default) the navigation position nav_x, nav_y
    "chl_true": ("mg m-3", "true chlorophyll-a where the sensor read"),
    "grad_true_x": ("mg m-4", "true gradient, east"),
    "grad_true_y": ("mg m-4", "true gradient, north"),
    # the world's truth above is the exact derivative of the surface the sensor reads; the paper's truth is the
    # direction its figures take (field.PaperTruth: the grid nodes' central differences, normalised, bilinearly
    # blended): compare directions only
    "grad_paper_x": ("1", "true gradient direction as the paper's figures take it, east"),
    "grad_paper_y": ("1", "true gradient direction as the paper's figures take it, north"),
    "front_dist": ("m", "distance to the delta_ref front (true field)"),
    # inputs of the tracker core
    "chl_measured": ("mg m-3", "the chlorophyll-a sample given to the tracker (NaN: a NaN reading or none)"),
    "fix_x": ("m", "the position fix given to the tracker, east (NaN: none)"),
    "fix_y": ("m", "the position fix given to the tracker, north (NaN: none)"),
    "nav_x": ("m", "position the tracker used, east (GPS fix or dead reckoning)"),
    "nav_y": ("m", "position the tracker used, north"),
    "fix_age": ("s", "age of the last accepted position fix"),
    # the tracker core's decision
    "chl_filtered": ("mg m-3", "the chlorophyll-a the law reads (control.measurement: weighted average or estimate)"),
    "grad_raw_x": ("mg m-4", "the estimator's gradient this step, east"),
    "grad_raw_y": ("mg m-4", "the estimator's gradient this step, north"),
    "grad_est_x": ("mg m-4", "estimated gradient used by the law, east (filtered direction at the raw norm)"),
    "grad_est_y": ("mg m-4", "estimated gradient used by the law, north"),
    "grad_std_along": ("mg m-4", "posterior std of the gradient along its direction (GP only)"),
    "grad_std_across": ("mg m-4", "posterior std of the gradient across its direction (GP only)"),
    "seek_x": ("1", "seek component, east"),
    "seek_y": ("1", "seek component, north"),
    "follow_x": ("1", "follow component, east"),
    "follow_y": ("1", "follow component, north"),
    "course": ("rad", "commanded course, counter-clockwise from east"),
    "speed_cmd": ("m s-1", "commanded speed"),
    "wp_x": ("m", "commanded waypoint, east"),
    "wp_y": ("m", "commanded waypoint, north"),
    "phase": ("1", "mission phase"),
    "branch": ("1", "active branch of the behaviour tree"),
    "reason_code": ("1", "what happened in the step"),
    "energy_wh": ("Wh", "energy used"),
    "delta_ref": ("mg m-3", "the front's level in force"),
    "compute_s": ("s", "wall time spent computing the step"),
}
NAMES = tuple(COLUMNS)
COL = SimpleNamespace(**{n: i for i, n in enumerate(NAMES)})
N_COLUMNS = len(NAMES)
TRUTH = (
    "lon",
    "lat",
    "grad_true_x",
    "grad_true_y",
    "grad_paper_x",
    "grad_paper_y",
    "front_dist",
)  # filled per block at each flush
# A row in three named parts, in column order: what the driver knows, the core's decision (core.Decision
# has these field names), and the compute time.  A driver builds a row as driver + decision + (compute,).
DRIVER_COLUMNS = (
    "time",
    "x",
    "y",
    "lon",
    "lat",
    "heading",
    "speed",
    "chl_true",
    "grad_true_x",
    "grad_true_y",
    "grad_paper_x",
    "grad_paper_y",
    "front_dist",
    "chl_measured",
    "fix_x",
    "fix_y",
)
DECISION_COLUMNS = (
    "nav_x",
    "nav_y",
    "fix_age",
    "chl_filtered",
    "grad_raw_x",
    "grad_raw_y",
    "grad_est_x",
    "grad_est_y",
    "grad_std_along",
    "grad_std_across",
    "seek_x",
    "seek_y",
    "follow_x",
    "follow_y",
    "course",
    "speed_cmd",
    "wp_x",
    "wp_y",
    "phase",
    "branch",
    "reason_code",
    "energy_wh",
    "delta_ref",
)
assert NAMES == DRIVER_COLUMNS + DECISION_COLUMNS + ("compute_s",)


def column_attrs(name: str) -> dict:
    """The variable attributes of a column: units, long_name and, for coded columns, the CF flags."""
    units, long_name = COLUMNS[name]
    attrs = {"units": units, "long_name": long_name}
    if name in FLAGS:
        attrs.pop("units")
        attrs["flag_values"] = list(range(len(FLAGS[name])))
        attrs["flag_meanings"] = " ".join(FLAGS[name])
    return attrs


def tables() -> dict:
    """The code tables, for the log's metadata."""
    return {
        "phases": {n: i for i, n in enumerate(PHASES)},
        "branches": {n: i for i, n in enumerate(BRANCHES)},
        "reasons": {n: i for i, n in enumerate(REASONS)},
    }
