"""How long a mission may take, and how far from done a run that ran out of time was.

Every command that flies a mission (``run``, ``demo``, ``control --record``) stops at a time
budget, so that a mission whose first waypoint is 55 km away ends with a reason instead of
filling the disk. The default budget allows 6 s per metre (RUVIFIST cruises at ~0.3-0.5 m/s)
of the transit from where the vehicle starts to the first waypoint and of the path, plus the
hold times and a minute of margin; above :data:`DEFAULT_CAP_S` it is capped (an estimate of
hours means a mission to look at, not to fly unattended: give ``--t-max`` to fly it anyway).
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ruvifist_hil.control.guidance.path import Path

S_PER_M = 6.0
MARGIN_S = 60.0
#: The default budget never exceeds this, s of simulated time (an explicit --t-max may).
DEFAULT_CAP_S = 3600.0


def transit_m(path: Path, start_ned: Sequence[float] | None) -> float:
    """Straight-line distance from the start position to the first waypoint, m (0 if unknown)."""
    if start_ned is None:
        return 0.0
    return float(np.linalg.norm(np.asarray(path.ned[0], dtype=float) - np.asarray(start_ned, dtype=float)))


def estimate_s(path: Path, start_ned: Sequence[float] | None = None) -> float:
    """Time the mission should take at most: margin + 6 s/m of transit and path + holds."""
    metres = transit_m(path, start_ned) + float(path.cumulative_m[-1])
    holds = float(np.sum(path.hold_s[np.isfinite(path.hold_s)]))
    return MARGIN_S + S_PER_M * metres + holds


def default_t_max(path: Path, start_ned: Sequence[float] | None = None, cap_s: float = DEFAULT_CAP_S) -> float:
    """The default budget: :func:`estimate_s`, at most ``cap_s``."""
    return min(estimate_s(path, start_ned), cap_s)


def capped_note(path: Path, start_ned: Sequence[float] | None, t_max_s: float) -> str | None:
    """A warning to print at the start when the default budget was capped, else None."""
    estimate = estimate_s(path, start_ned)
    if estimate <= t_max_s:
        return None
    return (f"the mission needs about {estimate:.0f} s ({_km(transit_m(path, start_ned))} to the first "
            f"waypoint, {_km(float(path.cumulative_m[-1]))} of path); the run stops after {t_max_s:.0f} s "
            f"unless --t-max says otherwise")


def remaining_m(path: Path, target_index: int, position_ned: Sequence[float]) -> float:
    """Horizontal distance still to fly: to waypoint ``target_index``, then along the path."""
    k = min(max(int(target_index), 0), len(path) - 1)
    n, e = float(position_ned[0]), float(position_ned[1])
    to_target = math.hypot(path.ned[k, 0] - n, path.ned[k, 1] - e)
    cum = path.cumulative_m
    return to_target + float(cum[-1] - cum[k])


def out_of_time(path: Path, t_max_s: float, target_index: int, position_ned: Sequence[float]) -> str:
    """The one-line reason of a run stopped by its budget: which waypoint, how far left."""
    k = min(max(int(target_index), 0), len(path) - 1)
    return (f"mission not completed within --t-max {t_max_s:g} s: flying to waypoint {k + 1} of "
            f"{len(path)} (item {int(path.seq[k])}), {_km(remaining_m(path, k, position_ned))} left")


def _km(metres: float) -> str:
    return f"{metres / 1000:.1f} km" if metres >= 1000 else f"{metres:.1f} m"


__all__ = ["DEFAULT_CAP_S", "default_t_max", "estimate_s", "capped_note", "remaining_m", "out_of_time", "transit_m"]
