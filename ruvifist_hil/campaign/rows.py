"""A flown case as one row of the results table, judged against the success criterion.

Columns: ``case_id``, ``mission``, ``seed``, every factor of the campaign, the current in NED,
``success``, ``failure_reason`` (empty for a success), then every metric of ``metrics.json``
except those that depend on the machine (``wall_s``, ``real_time_factor``) or are already
columns (``params``, ``current_ned_mps``); ``waypoints_reached`` is a count.
"""
from __future__ import annotations

import math

from .cases import Case
from .spec import Campaign

#: metrics.json keys kept as columns, in this order
METRIC_COLUMNS = ("completed", "duration_s", "steps", "max_cross_track_m", "rms_cross_track_m",
                  "max_depth_error_m", "min_depth_m", "max_depth_m", "depth_reached_s", "max_depth_error_steady_m",
                  "rms_depth_error_steady_m", "energy_wh", "final_position_error_m",
                  "max_roll_deg", "max_pitch_deg", "path_length_m", "waypoints",
                  "waypoints_reached", "voltage_v", "t_max_s", "stop_reason")
#: metrics.json keys that are not columns: machine-dependent, or columns already (factors)
NOT_COLUMNS = ("wall_s", "real_time_factor", "params", "current_ned_mps", "allocation",
               "depth_reached_tolerance_m")
#: The metrics columns that are floats (NaN where there is no value).
FLOAT_METRICS = tuple(c for c in METRIC_COLUMNS if c not in ("completed", "steps", "waypoints",
                                                             "waypoints_reached", "stop_reason"))


def columns(campaign: Campaign) -> list[str]:
    return (["case_id", "mission", "seed"] + [f.name for f in campaign.factors]
            + ["current_n_mps", "current_e_mps", "current_d_mps", "success", "failure_reason"]
            + list(METRIC_COLUMNS))


def judge(campaign: Campaign, metrics: dict, failure: str | None) -> str:
    """Why the case is not a success ('' if it is): the first unmet part of the criterion."""
    if failure:
        return failure
    crit = campaign.success
    if crit.get("completed", False) and not metrics["completed"]:
        return f"not completed: {metrics['stop_reason']}"
    for key, limit in crit.items():
        if key == "completed":
            continue
        value = metrics.get(key)
        if value is None or not value <= limit:
            return f"{key} {value if value is None else format(value, '.4g')} > {limit:g}"
    return ""


def row(campaign: Campaign, case: Case, metrics: dict | None, failure: str | None) -> dict:
    """The row of a case; ``metrics`` None when the case could not even be set up."""
    from .setup import current_ned

    r = {"case_id": case.case_id, "mission": campaign.missions[case.mission].name, "seed": case.seed}
    r.update(case.values)
    c = current_ned(case.values)
    r["current_n_mps"], r["current_e_mps"], r["current_d_mps"] = c
    if metrics is None:
        r["success"] = False
        r["failure_reason"] = failure or "failed"
        for key in METRIC_COLUMNS:
            r[key] = math.nan if key in FLOAT_METRICS else None
        r["completed"], r["steps"], r["waypoints_reached"] = False, 0, 0
        r["stop_reason"] = failure
        r["waypoints"] = 0
        return r
    reason = judge(campaign, metrics, failure)
    r["success"] = not reason
    r["failure_reason"] = reason
    for key in METRIC_COLUMNS:
        value = metrics.get(key)
        if key == "waypoints_reached":
            value = len(value or ())
        elif key in FLOAT_METRICS:
            value = math.nan if value is None else float(value)
        r[key] = value
    return r
