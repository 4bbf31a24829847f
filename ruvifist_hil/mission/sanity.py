"""Mission sanity: where the vehicle can go. One decision for the upload and the CLI.

:class:`Area` (:func:`check_in_area`) refuses an item the vehicle cannot fly to although the item itself is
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
from ruvifist_hil.mission.items import (GLOBAL_REL_FRAMES, MISSION, POSITION_COMMANDS, RALLY, TYPE_NAMES, MissionItem,
                                        MissionItemError, to_local_ned)

#: Default of MIS_MAX_DIST_M, m: a lake or harbour survey; the thesis missions stay within 50 m.
DEFAULT_MAX_DIST_M = 1000.0
#: float32 z and the degE7 rounding leave a position at the surface within this of z = 0, m.
SURFACE_TOLERANCE_M = 1e-3


class Area:
    """Where the vehicle can go: at or below the surface, within ``max_dist_m`` of ``home``.
    The vehicle keeps one per home and ``MIS_MAX_DIST_M`` (:meth:`check` runs on every item of
    an upload)."""

    __slots__ = ("home", "max_dist_m", "_max2", "_lat_e7", "_lon_e7", "_half_lat_e7", "_half_lon_e7")

    def __init__(self, home: Home, max_dist_m: float = DEFAULT_MAX_DIST_M) -> None:
        self.home = home
        self.max_dist_m = max_dist_m
        self._max2 = max_dist_m * max_dist_m
        # a latitude/longitude box (degE7, as MISSION_ITEM_INT carries them) inside the circle
        # of max_dist_m: a point in it is in the circle without converting it to NED (its corner
        # is 1e-6 of the radius inside, far more than the rounding of the conversion)
        r_n, r_e = home.radii
        half_m = max_dist_m / math.sqrt(2.0) * (1.0 - 1e-6)
        self._lat_e7, self._lon_e7 = home.lat_deg * 1e7, home.lon_deg * 1e7
        self._half_lat_e7 = math.degrees(half_m / r_n) * 1e7
        self._half_lon_e7 = math.degrees(half_m / r_e) * 1e7

    def check(self, item: MissionItem) -> None:
        """Raise :class:`MissionItemError` if the item's position is above the surface or
        farther than ``max_dist_m`` from home; items without a position pass."""
        if item.command in POSITION_COMMANDS or item.mission_type == RALLY:
            if (item.frame in GLOBAL_REL_FRAMES and item.z <= SURFACE_TOLERANCE_M
                    and abs(item.x - self._lat_e7) <= self._half_lat_e7
                    and abs(item.y - self._lon_e7) <= self._half_lon_e7):
                return  # at or below the surface, well inside the circle: QGC's usual item
            north, east, down = to_local_ned(item, self.home)
            if not (down >= -SURFACE_TOLERANCE_M and north * north + east * east <= self._max2):
                self._refuse(item, north, east, down)

    def _refuse(self, item: MissionItem, north: float, east: float, down: float) -> None:
        what = "rally point" if item.mission_type == RALLY else "waypoint"
        if down < -SURFACE_TOLERANCE_M:
            raise MissionItemError(item.seq, mavlink.MAV_MISSION_INVALID_PARAM7,
                                   f"{what} {-down:.2f} m above the water surface (z = {item.z:g} in frame "
                                   f"{item.frame}); depth must be >= 0 m, the surface is NED z = 0")
        dist = math.hypot(north, east)
        if dist > self.max_dist_m:
            code = (mavlink.MAV_MISSION_INVALID_PARAM5_X if abs(north) >= abs(east)
                    else mavlink.MAV_MISSION_INVALID_PARAM6_Y)
            raise MissionItemError(item.seq, code, f"{what} {dist:.0f} m from home, farther than "
                                   f"MIS_MAX_DIST_M = {self.max_dist_m:g} m")


def check_in_area(item: MissionItem, home: Home, max_dist_m: float = DEFAULT_MAX_DIST_M) -> None:
    """:meth:`Area.check` of ``item`` (one item; for many, make one :class:`Area`)."""
    Area(home, max_dist_m).check(item)


def first_problem(items: Iterable[MissionItem], home: Home, max_dist_m: float = DEFAULT_MAX_DIST_M,
                  ) -> MissionItemError | None:
    """The first item :func:`check_in_area` refuses (as the upload would), or None."""
    area = Area(home, max_dist_m)
    for item in items:
        try:
            area.check(item)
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
