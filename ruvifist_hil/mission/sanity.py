"""Mission sanity: where the vehicle can go. One decision for the upload and the CLI.

:func:`check_in_area` refuses an item the vehicle cannot fly to although the item itself is
well formed (:func:`~ruvifist_hil.mission.items.check_item`):

* **above the surface**: a position whose NED down is negative (the sea surface is z = 0 at
  home; altitude above home in the relative frames, AMSL above ``home.alt_m`` in the absolute
  ones) -> ``MAV_MISSION_INVALID_PARAM7`` (z is the item's param7);
* **too far from home**: horizontal distance from home above ``max_dist_m`` (parameter
  ``MIS_MAX_DIST_M``) -> ``MAV_MISSION_INVALID_PARAM5_X`` or ``_PARAM6_Y``, whichever of north
  and east is the larger part of the offset (the spec has no code for a distance).

Mission items with a position and rally points are checked; fence vertices and circles are
not (a fence may well reach beyond the missions flown inside it). The mission service
(:mod:`ruvifist_hil.mavlink.mission`) refuses such an upload at the item with the code above and
a STATUSTEXT ``Mission rejected, item N: <reason>`` (``Rally points rejected, ...`` for a rally
point); ``ruvifist-hil run`` and ``demo`` print the same words for a plan's mission and rally
points (:func:`plan_refusal`) and do not fly.
"""
from __future__ import annotations

import math
from collections.abc import Iterable

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.geo import Home
from ruvifist_hil.mission.items import (MISSION, POSITION_COMMANDS, RALLY, TYPE_NAMES, MissionItem, MissionItemError,
                                        to_local_ned)

#: Default of MIS_MAX_DIST_M, m: a lake or harbour survey; the thesis missions stay within 50 m.
DEFAULT_MAX_DIST_M = 1000.0
#: float32 z and the degE7 rounding leave a position at the surface within this of z = 0, m.
SURFACE_TOLERANCE_M = 1e-3


def check_in_area(item: MissionItem, home: Home, max_dist_m: float = DEFAULT_MAX_DIST_M) -> None:
    """Raise :class:`MissionItemError` if the item's position is above the surface or farther
    than ``max_dist_m`` from ``home``; items without a position pass."""
    if not (item.command in POSITION_COMMANDS or item.mission_type == RALLY):
        return
    north, east, down = to_local_ned(item, home)
    if down >= -SURFACE_TOLERANCE_M and north * north + east * east <= max_dist_m * max_dist_m:
        return  # (the usual case, on the per-item path of an upload: no more work)
    what = "rally point" if item.mission_type == RALLY else "waypoint"
    if down < -SURFACE_TOLERANCE_M:
        raise MissionItemError(item.seq, mavlink.MAV_MISSION_INVALID_PARAM7,
                               f"{what} {-down:.2f} m above the water surface (z = {item.z:g} in frame "
                               f"{item.frame}); depth must be >= 0 m, the surface is NED z = 0")
    dist = math.hypot(north, east)
    if dist > max_dist_m:
        code = (mavlink.MAV_MISSION_INVALID_PARAM5_X if abs(north) >= abs(east)
                else mavlink.MAV_MISSION_INVALID_PARAM6_Y)
        raise MissionItemError(item.seq, code,
                               f"{what} {dist:.0f} m from home, farther than MIS_MAX_DIST_M = {max_dist_m:g} m")


def first_problem(items: Iterable[MissionItem], home: Home, max_dist_m: float = DEFAULT_MAX_DIST_M,
                  ) -> MissionItemError | None:
    """The first item :func:`check_in_area` refuses (as the upload would), or None."""
    for item in items:
        try:
            check_in_area(item, home, max_dist_m)
        except MissionItemError as exc:
            return exc
    return None


def refusal_text(err: MissionItemError, mission_type: int = MISSION) -> str:
    """What the vehicle says (STATUSTEXT) and the CLI prints for a refused item of ``mission_type``."""
    return f"{TYPE_NAMES[mission_type].capitalize()} rejected, item {err.seq}: {err.reason}"


def plan_refusal(mission: Iterable[MissionItem], rally: Iterable[MissionItem], home: Home,
                 max_dist_m: float = DEFAULT_MAX_DIST_M) -> str | None:
    """What the vehicle would say refusing a plan's mission or, that passing, its rally points
    (the fence's items are checked when the plan loads), or None."""
    for mtype, items in ((MISSION, mission), (RALLY, rally)):
        if (err := first_problem(items, home, max_dist_m)) is not None:
            return refusal_text(err, mtype)
    return None
