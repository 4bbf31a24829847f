"""Geofence: the fence items as shapes, and a monitor that says inside / breach (sans-IO).

Fence items (``mission_type`` FENCE, MAVLink common.xml ``MAV_CMD_NAV_FENCE_*``):

* ``FENCE_POLYGON_VERTEX_INCLUSION`` / ``_EXCLUSION``: one item per vertex, param1 = the
  polygon's vertex count, the vertices of one polygon consecutive;
* ``FENCE_CIRCLE_INCLUSION`` / ``_EXCLUSION``: centre in x/y, param1 = radius, m;
* ``FENCE_HOME_CIRCLE_INCLUSION`` (ArduPilot's 5005): an inclusion circle centred on home, x/y ignored.

The vehicle is inside the fence when it is outside every exclusion zone and inside **every**
inclusion zone of at least one inclusion group (param2 of the inclusion items, common.xml:
"Vehicle must be inside ALL inclusion zones in a single group, vehicle must be inside at least
one group"). With every group 0, as QGC, MAVSDK and MAVProxy send them, that is ArduPilot's rule
(inside every inclusion zone, ``AC_PolyFence_loader::breached``; it ignores param2). Shapes are horizontal (the fence has no altitude); points are compared in the
local NED frame around home (:class:`~ruvifist_hil.mission.geo.Home`), exact to well under a
millimetre over a basin.

:class:`FenceMonitor` turns positions into FENCE_STATUS fields and breach / return events; what
the vehicle does on a breach is the parameter ``FENCE_ACTION`` (:data:`ACTIONS`), applied by
:mod:`ruvifist_hil.mavlink.fence`.
"""
from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.geo import Home
from ruvifist_hil.mission.items import (CIRCLE_COMMANDS, HOME_CIRCLE_INCLUSION, INCLUSION_COMMANDS, POLYGON_COMMANDS,
                                        MissionItem, MissionItemError, to_local_ned)


class FenceAction(enum.IntEnum):
    """Parameter ``FENCE_ACTION``: what a breach does (the STATUSTEXT and FENCE_STATUS always)."""

    REPORT = 0  #: report only
    HOLD = 1  #: switch to POSHOLD (hold position where the breach was seen)
    SURFACE = 2  #: switch to SURFACE (rise to the surface and stay)


ACTIONS = ", ".join(f"{a.value} {a.name.lower()}" for a in FenceAction)


def check_fence(items: Sequence[MissionItem]) -> None:
    """The whole fence: vertices of each polygon consecutive, as many as its param1 says, of one
    kind (inclusion or exclusion), enclosing an area. Raises :class:`MissionItemError` naming
    the first item of the polygon at fault (``MAV_MISSION_INVALID_PARAM1``; a run of vertices of
    one kind and count that is no whole number of polygons is named from its first item, since
    any polygon in it may be the short one); at most one return point."""
    returns = [it for it in items if it.command == mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT]
    if len(returns) > 1:
        raise MissionItemError(returns[1].seq, mavlink.MAV_MISSION_DENIED,
                               f"a second FENCE_RETURN_POINT (the first is item {returns[0].seq}); a fence has one")
    i = 0
    while i < len(items):
        first = items[i]
        if first.command not in POLYGON_COMMANDS:
            i += 1
            continue
        n = max(int(first.param1), 1)
        run = next((k for k, it in enumerate(items[i:]) if it.command != first.command or it.param1 != first.param1),
                   len(items) - i)
        if run % n:
            what = (f"polygon of {n} vertices (param1) starting here has {run}" if run < n else
                    f"{run} consecutive vertices of polygons of {n} (param1) starting here are not a whole "
                    f"number of polygons: one has fewer")
            raise MissionItemError(first.seq, mavlink.MAV_MISSION_INVALID_PARAM1,
                                   f"{what} consecutive vertices of its kind" if run < n else what)
        for k in range(i, i + run, n):
            if len({_group(v) for v in items[k:k + n]}) > 1:
                raise MissionItemError(items[k].seq, mavlink.MAV_MISSION_INVALID_PARAM2,
                                       f"polygon of {n} vertices starting here has vertices in different "
                                       "inclusion groups (param2); one polygon is in one group")
            if _twice_area(items[k:k + n]) == 0:
                raise MissionItemError(items[k].seq, mavlink.MAV_MISSION_INVALID_PARAM1,
                                       f"polygon of {n} vertices starting here encloses no area (its vertices "
                                       "are on one line or the same point)")
        i += run


def _group(item: MissionItem) -> int:
    """The inclusion group of a fence item (param2; not a whole number: 0)."""
    p2 = item.param2
    return int(p2) if math.isfinite(p2) and p2 == int(p2) else 0


def _twice_area(vertices: Sequence[MissionItem]) -> int:
    """Twice the signed area of a polygon in degE7 units (shoelace; exact integers)."""
    return sum(a.x * b.y - b.x * a.y for a, b in zip(vertices, [*vertices[1:], vertices[0]]))


@dataclass(frozen=True)
class Zone:
    """One inclusion or exclusion zone in local north/east metres."""

    inclusion: bool
    first_seq: int
    group: int = 0  # inclusion group (param2)
    polygon: tuple[tuple[float, float], ...] = ()  # vertices (north, east)
    center: tuple[float, float] = (0.0, 0.0)
    radius_m: float = 0.0

    def contains(self, north: float, east: float) -> bool:
        if not self.polygon:
            return math.hypot(north - self.center[0], east - self.center[1]) <= self.radius_m
        return _in_polygon(north, east, self.polygon)

    def describe(self) -> str:
        kind = "inclusion" if self.inclusion else "exclusion"
        shape = f"polygon of {len(self.polygon)}" if self.polygon else f"circle of {self.radius_m:g} m"
        return f"{kind} {shape} (item {self.first_seq})"


def _in_polygon(x: float, y: float, poly: Sequence[tuple[float, float]]) -> bool:
    """Even-odd ray casting (W. R. Franklin's PNPOLY); points on an edge count as either side."""
    inside = False
    j = len(poly) - 1
    for i in range(len(poly)):
        xi, yi = poly[i]
        xj, yj = poly[j]
        if (yi > y) != (yj > y) and x < (xj - xi) * (y - yi) / (yj - yi) + xi:
            inside = not inside
        j = i
    return inside


@dataclass(frozen=True)
class Fence:
    """The zones of a fence (empty: no fence)."""

    zones: tuple[Zone, ...] = ()

    @classmethod
    def from_items(cls, items: Sequence[MissionItem], home: Home,
                   home_ne: tuple[float, float] = (0.0, 0.0)) -> "Fence":
        """Zones of checked fence items (:func:`check_fence`), in the NED frame around ``home``
        (the frame origin); ``home_ne`` is where home-centred circles are (home moved by
        DO_SET_HOME, north/east of the origin)."""
        zones, i = [], 0
        while i < len(items):
            it = items[i]
            inclusion = it.command in INCLUSION_COMMANDS
            if it.command in POLYGON_COMMANDS:
                n = max(int(it.param1), 1)  # (checked items have >= 3; never stall on others)
                pts = tuple(to_local_ned(v, home)[:2] for v in items[i:i + n])
                zones.append(Zone(inclusion, it.seq, _group(it), polygon=pts))
                i += n
                continue
            if it.command == HOME_CIRCLE_INCLUSION:
                zones.append(Zone(True, it.seq, _group(it), center=tuple(map(float, home_ne)),
                                  radius_m=float(it.param1)))
            elif it.command in CIRCLE_COMMANDS:
                zones.append(Zone(inclusion, it.seq, _group(it), center=to_local_ned(it, home)[:2],
                                  radius_m=float(it.param1)))
            i += 1
        return cls(tuple(zones))

    def __bool__(self) -> bool:
        return bool(self.zones)

    def violated(self, north: float, east: float) -> Zone | None:
        """The zone the point violates, or None: the first exclusion zone it is in, else (no
        inclusion group holds it) the earliest inclusion zone it is outside of."""
        first_out: dict[int, Zone] = {}
        groups = set()
        for z in self.zones:
            if not z.inclusion:
                if z.contains(north, east):
                    return z
                continue
            groups.add(z.group)
            if z.group not in first_out and not z.contains(north, east):
                first_out[z.group] = z
        if not groups or len(first_out) < len(groups):
            return None  # no inclusion zone, or one group holds the point
        return min(first_out.values(), key=lambda z: z.first_seq)


@dataclass(frozen=True)
class FenceEvent:
    """A change of the breach state: ``breached`` True on a breach, False on the way back in."""

    breached: bool
    zone: Zone | None
    north: float
    east: float


@dataclass
class FenceMonitor:
    """Breach state from positions, with the fields of FENCE_STATUS.

    ``update(north, east, now_ms)`` returns a :class:`FenceEvent` when the state changes, else
    None. ``breach_count`` counts breaches (uint16, wraps), ``breach_time_ms`` is the time of the
    last one (the caller's boot-relative clock).
    """

    fence: Fence = field(default_factory=Fence)
    breached: bool = False
    breach_count: int = 0
    breach_time_ms: int = 0
    zone: Zone | None = None

    def set_fence(self, fence: Fence) -> None:
        """A new fence: the breach state is decided afresh at the next position."""
        self.fence = fence
        self.breached = False
        self.zone = None

    def update(self, north: float, east: float, now_ms: int) -> FenceEvent | None:
        zone = self.fence.violated(north, east) if self.fence else None
        breached = zone is not None
        if breached == self.breached:
            return None
        self.breached, self.zone = breached, zone
        if breached:
            self.breach_count = (self.breach_count + 1) & 0xFFFF
            self.breach_time_ms = int(now_ms) & 0xFFFFFFFF
        return FenceEvent(breached, zone, north, east)

    def status_fields(self, action: FenceAction) -> tuple[int, int, int, int, int]:
        """(breach_status, breach_count, breach_type, breach_time, breach_mitigation) of FENCE_STATUS."""
        kind = mavlink.FENCE_BREACH_BOUNDARY if self.breached else mavlink.FENCE_BREACH_NONE
        # FENCE_MITIGATE has NONE and VEL_LIMIT only: a mode change (hold, surface) is neither
        mitigation = mavlink.FENCE_MITIGATE_NONE if action is FenceAction.REPORT else mavlink.FENCE_MITIGATE_UNKNOWN
        return int(self.breached), self.breach_count, kind, self.breach_time_ms, mitigation
