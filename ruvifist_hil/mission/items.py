"""The mission as the vehicle stores it: MAVLink mission items, plus their meaning in NED.

One type is shared by every path a mission takes: the MAVLink mission service stores
:class:`MissionItem` values exactly as MISSION_ITEM_INT carries them (bit-exact, NaN yaw
included), mission files (QGC ``.plan``, ``QGC WPL 110``) load into the same type, and the
guidance turns them into a path with :func:`to_local_ned`.

Coordinates follow MISSION_ITEM_INT: for global frames ``x``/``y`` are latitude/longitude in
degE7 and ``z`` is altitude in metres (positive up, so depth is ``-z`` relative to home); for
``MAV_FRAME_LOCAL_NED`` ``x``/``y`` are north/east in metres x 1e4 and ``z`` is down in metres.
"""
from __future__ import annotations

import math
import operator
import struct
from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.geo import Home

#: Camera commands QGC's survey, corridor scan and structure scan put between their waypoints.
#: The sim has no camera: they are stored, downloaded as uploaded, and passed at once in flight
#: (ArduSub forwards them to a camera if there is one, and flies on either way).
CAMERA_COMMANDS = {
    mavlink.MAV_CMD_DO_DIGICAM_CONTROL: "DO_DIGICAM_CONTROL",
    mavlink.MAV_CMD_DO_SET_CAM_TRIGG_DIST: "DO_SET_CAM_TRIGG_DIST",
    mavlink.MAV_CMD_DO_SET_CAM_TRIGG_INTERVAL: "DO_SET_CAM_TRIGG_INTERVAL",
    mavlink.MAV_CMD_SET_CAMERA_MODE: "SET_CAMERA_MODE",
    mavlink.MAV_CMD_IMAGE_START_CAPTURE: "IMAGE_START_CAPTURE",
    mavlink.MAV_CMD_IMAGE_STOP_CAPTURE: "IMAGE_STOP_CAPTURE",
    mavlink.MAV_CMD_VIDEO_START_CAPTURE: "VIDEO_START_CAPTURE",
    mavlink.MAV_CMD_VIDEO_STOP_CAPTURE: "VIDEO_STOP_CAPTURE",
}
#: Commands the vehicle executes in a mission (anything else is MAV_MISSION_UNSUPPORTED).
SUPPORTED_COMMANDS = {
    mavlink.MAV_CMD_NAV_WAYPOINT: "NAV_WAYPOINT",
    mavlink.MAV_CMD_NAV_LOITER_TIME: "NAV_LOITER_TIME",
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: "NAV_RETURN_TO_LAUNCH",
    mavlink.MAV_CMD_DO_CHANGE_SPEED: "DO_CHANGE_SPEED",
    **CAMERA_COMMANDS,
}
#: Commands that carry a position in x/y/z.
POSITION_COMMANDS = {mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME}
#: Commands that give the vehicle somewhere to go: a position, or home (NAV_RETURN_TO_LAUNCH:
#: home at the surface, then the items after it, as ArduSub flies it).
NAV_COMMANDS = POSITION_COMMANDS | {mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH}

#: Fence items (mission_type FENCE), MAVLink common.xml: param1 = vertex count / radius.
POLYGON_COMMANDS = {mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION: "FENCE_POLYGON_VERTEX_INCLUSION",
                    mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION: "FENCE_POLYGON_VERTEX_EXCLUSION"}
#: ArduPilot's MAV_CMD_NAV_FENCE_HOME_CIRCLE_INCLUSION (development.xml, not in common.xml): an
#: inclusion circle of radius param1 centred on home, x/y ignored (MAVProxy ``fence addhomecircle``)
HOME_CIRCLE_INCLUSION = getattr(mavlink, "MAV_CMD_NAV_FENCE_HOME_CIRCLE_INCLUSION", 5005)
CIRCLE_COMMANDS = {mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION: "FENCE_CIRCLE_INCLUSION",
                   mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: "FENCE_CIRCLE_EXCLUSION",
                   HOME_CIRCLE_INCLUSION: "FENCE_HOME_CIRCLE_INCLUSION"}
#: ArduPilot's fence return point: stored and sent back (MAVProxy's fence files have one); this
#: vehicle does not fly to it (``FENCE_ACTION`` decides what a breach does).
RETURN_POINT = {mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT: "FENCE_RETURN_POINT"}
FENCE_COMMANDS = {**POLYGON_COMMANDS, **CIRCLE_COMMANDS, **RETURN_POINT}
INCLUSION_COMMANDS = {mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                      HOME_CIRCLE_INCLUSION}
RALLY_COMMANDS = {mavlink.MAV_CMD_NAV_RALLY_POINT: "NAV_RALLY_POINT"}
MISSION, FENCE, RALLY = (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE,
                         mavlink.MAV_MISSION_TYPE_RALLY)
#: What each mission type is called in messages to the operator.
TYPE_NAMES = {MISSION: "mission", FENCE: "fence", RALLY: "rally points"}

GLOBAL_ABS_FRAMES = {mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT}
GLOBAL_REL_FRAMES = {mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
LOCAL_FRAMES = {mavlink.MAV_FRAME_LOCAL_NED}
#: MAV_FRAME_MISSION (2) is the frame of items without a position (DO_* commands).
SUPPORTED_FRAMES = GLOBAL_ABS_FRAMES | GLOBAL_REL_FRAMES | LOCAL_FRAMES | {mavlink.MAV_FRAME_MISSION}
#: Frames whose z is a depth relative to home (down or up), so the depth range applies.
_DEPTH_FRAMES = GLOBAL_REL_FRAMES | LOCAL_FRAMES

#: Deepest position item accepted, m (the vehicle is rated far shallower; this catches sign errors).
MAX_DEPTH_M = 300.0
LOCAL_SCALE = 1e4  # MISSION_ITEM_INT local frames: metres * 1e4
GLOBAL_SCALE = 1e7  # MISSION_ITEM_INT global frames: degrees * 1e7


def coordinate_scale(frame: int) -> float:
    """MISSION_ITEM_INT x/y per unit of a float coordinate (legacy MISSION_ITEM, files): degE7
    for global frames, 1e-4 m for local ones, unscaled in MAV_FRAME_MISSION (the spec's rule)."""
    return LOCAL_SCALE if frame in LOCAL_FRAMES else 1.0 if frame == mavlink.MAV_FRAME_MISSION else GLOBAL_SCALE


class MissionItem(NamedTuple):
    """One mission item with the fields of MISSION_ITEM_INT (without the target ids).

    Immutable; a NamedTuple (not a dataclass) because a mission transfer builds one per item on
    its hot path. ``item._replace(seq=3)`` makes a changed copy."""

    seq: int
    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    current: int = 0
    autocontinue: int = 1
    mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION

    @property
    def has_position(self) -> bool:
        return self.command in POSITION_COMMANDS

    @property
    def is_nav(self) -> bool:
        """A position to go to, or home (NAV_RETURN_TO_LAUNCH)."""
        return self.command in NAV_COMMANDS


#: An item's fields packed with MISSION_ITEM_INT's own types, in field order (the bits it has on
#: the wire: float32 params and z, int32 x/y). The mission file stores items this way.
ITEM_LAYOUT = "<HBH4fiifBBB"
_ITEM = struct.Struct(ITEM_LAYOUT)


def item_bits(item: MissionItem) -> bytes:
    """The item's fields as MISSION_ITEM_INT carries them (NaN payloads and rounding included)."""
    return _ITEM.pack(*item)


_ITEM_FIELDS = operator.attrgetter(*MissionItem._fields)


def item_from_int(msg) -> MissionItem:
    """A MissionItem carrying a MISSION_ITEM_INT message's fields exactly."""
    return MissionItem._make(_ITEM_FIELDS(msg))


def item_from_bits(data: bytes) -> MissionItem:
    """The item :func:`item_bits` packed. Raises struct.error if ``data`` has the wrong size."""
    return MissionItem._make(_ITEM.unpack(data))


def same_mission(a, b) -> bool:
    """True if two item sequences are the same mission bit for bit, ignoring the ``current``
    flag (it marks the vehicle's current item at download time, not the mission)."""
    return len(a) == len(b) and all(item_bits(x._replace(current=0)) == item_bits(y._replace(current=0))
                                    for x, y in zip(a, b))


class MissionItemError(ValueError):
    """An item the vehicle cannot accept; ``result`` is the MAV_MISSION_RESULT to send back."""

    def __init__(self, seq: int, result: int, reason: str) -> None:
        super().__init__(f"mission item {seq}: {reason}")
        self.seq = seq
        self.result = result
        self.reason = reason


def check_item(item: MissionItem) -> None:
    """Raise :class:`MissionItemError` (with the spec's result code) if the item is unusable.

    Position checks apply to position commands only; param4 (yaw) may be NaN, as QGC sends it.
    Fence and rally items (their ``mission_type``) are checked by :func:`check_fence_item` and
    :func:`check_rally_item`.
    """
    if item.mission_type != MISSION:
        if item.mission_type == FENCE:
            return check_fence_item(item)
        if item.mission_type == RALLY:
            return check_rally_item(item)
        raise MissionItemError(item.seq, mavlink.MAV_MISSION_UNSUPPORTED,
                               f"mission_type {item.mission_type} is not one of 0 (mission), 1 (fence), 2 (rally)")
    name = SUPPORTED_COMMANDS.get(item.command)
    if name is None:
        raise MissionItemError(item.seq, mavlink.MAV_MISSION_UNSUPPORTED,
                               f"command {item.command} is not supported "
                               f"(supported: {', '.join(sorted(SUPPORTED_COMMANDS.values()))})")
    if item.frame not in SUPPORTED_FRAMES:
        raise MissionItemError(item.seq, mavlink.MAV_MISSION_UNSUPPORTED_FRAME,
                               f"frame {item.frame} is not supported for {name}")
    if not item.has_position:
        return
    if item.frame == mavlink.MAV_FRAME_MISSION:
        raise MissionItemError(item.seq, mavlink.MAV_MISSION_UNSUPPORTED_FRAME,
                               f"{name} needs a position frame, got MAV_FRAME_MISSION")
    _check_position(item, name)
    if item.command == mavlink.MAV_CMD_NAV_WAYPOINT and not (
            math.isfinite(item.param2) and item.param2 >= 0.0):
        raise MissionItemError(item.seq, mavlink.MAV_MISSION_INVALID_PARAM2,
                               f"acceptance radius {item.param2!r} m must be a number >= 0")


def _check_position(item: MissionItem, name: str, depth: bool = True) -> None:
    """x/y in range for the frame, z a number, and (``depth``) not deeper than MAX_DEPTH_M in
    home-relative frames. What is above the surface or too far from home is refused by
    :mod:`.sanity`, which knows home and the limit."""
    if item.frame in LOCAL_FRAMES:
        limit = 1e5 * LOCAL_SCALE  # 100 km from home
        if not abs(item.x) <= limit:
            raise MissionItemError(item.seq, mavlink.MAV_MISSION_INVALID_PARAM5_X,
                                   f"north {item.x / LOCAL_SCALE} m is more than 100 km from home")
        if not abs(item.y) <= limit:
            raise MissionItemError(item.seq, mavlink.MAV_MISSION_INVALID_PARAM6_Y,
                                   f"east {item.y / LOCAL_SCALE} m is more than 100 km from home")
    else:
        if not -90e7 <= item.x <= 90e7:
            raise MissionItemError(item.seq, mavlink.MAV_MISSION_INVALID_PARAM5_X,
                                   f"latitude {item.x / 1e7} deg is outside [-90, 90]")
        if not -180e7 <= item.y <= 180e7:
            raise MissionItemError(item.seq, mavlink.MAV_MISSION_INVALID_PARAM6_Y,
                                   f"longitude {item.y / 1e7} deg is outside [-180, 180]")
    if not math.isfinite(item.z):
        raise MissionItemError(item.seq, mavlink.MAV_MISSION_INVALID_PARAM7,
                               f"altitude/depth {item.z!r} is not a number")
    d = item.z if item.frame in LOCAL_FRAMES else -item.z
    if depth and item.frame in _DEPTH_FRAMES and not d <= MAX_DEPTH_M:
        raise MissionItemError(item.seq, mavlink.MAV_MISSION_INVALID_PARAM7,
                               f"depth {d} m is deeper than {MAX_DEPTH_M} m")


def check_fence_item(item: MissionItem) -> None:
    """One fence item on its own: a fence command, a global frame, a valid latitude/longitude,
    param1 a vertex count >= 3 (polygons) or a radius > 0 m (circles). How vertices group into
    polygons is checked over the whole fence by :func:`ruvifist_hil.mission.fence.check_fence`."""
    name = FENCE_COMMANDS.get(item.command)
    if name is None:
        raise MissionItemError(item.seq, mavlink.MAV_MISSION_UNSUPPORTED,
                               f"command {item.command} is not a fence item "
                               f"(supported: {', '.join(sorted(FENCE_COMMANDS.values()))})")
    if item.frame not in GLOBAL_ABS_FRAMES | GLOBAL_REL_FRAMES:
        raise MissionItemError(item.seq, mavlink.MAV_MISSION_UNSUPPORTED_FRAME,
                               f"frame {item.frame} is not supported for {name} (a global frame: 0, 3, 5 or 6)")
    _check_position(item._replace(z=0.0), name, depth=False)  # z is unused by fence items
    p1 = item.param1
    if item.command in POLYGON_COMMANDS:
        if not (math.isfinite(p1) and p1 == int(p1) and p1 >= 3):
            raise MissionItemError(item.seq, mavlink.MAV_MISSION_INVALID_PARAM1,
                                   f"{name}: vertex count (param1) {p1!r} must be a whole number >= 3")
    elif item.command in CIRCLE_COMMANDS and not (math.isfinite(p1) and p1 > 0):
        raise MissionItemError(item.seq, mavlink.MAV_MISSION_INVALID_PARAM1,
                               f"{name}: radius (param1) {p1!r} m must be a number > 0")


def check_rally_item(item: MissionItem) -> None:
    """One rally point: NAV_RALLY_POINT in a position frame with a valid position."""
    name = RALLY_COMMANDS.get(item.command)
    if name is None:
        raise MissionItemError(item.seq, mavlink.MAV_MISSION_UNSUPPORTED,
                               f"command {item.command} is not a rally item (supported: NAV_RALLY_POINT)")
    if item.frame not in SUPPORTED_FRAMES - {mavlink.MAV_FRAME_MISSION}:
        raise MissionItemError(item.seq, mavlink.MAV_MISSION_UNSUPPORTED_FRAME,
                               f"frame {item.frame} is not supported for {name}")
    _check_position(item, name)


def to_local_ned(item: MissionItem, home: Home) -> tuple[float, float, float]:
    """(north, east, down) in metres of a position item, relative to ``home``."""
    if item.frame in LOCAL_FRAMES:
        return item.x / LOCAL_SCALE, item.y / LOCAL_SCALE, float(item.z)
    n, e, _ = home.to_ned(item.x / 1e7, item.y / 1e7, home.alt_m)
    if item.frame in GLOBAL_REL_FRAMES:
        return n, e, -float(item.z)
    if item.frame in GLOBAL_ABS_FRAMES:
        return n, e, home.alt_m - float(item.z)
    raise MissionItemError(item.seq, mavlink.MAV_MISSION_UNSUPPORTED_FRAME,
                           f"frame {item.frame} has no position")


def waypoint_from_local(seq: int, north_m: float, east_m: float, depth_m: float, home: Home,
                        acceptance_radius_m: float = 0.5,
                        frame: int = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) -> MissionItem:
    """A NAV_WAYPOINT at a local NED point, in a global-relative frame as QGC writes it."""
    if frame in LOCAL_FRAMES:
        return MissionItem(seq, frame, mavlink.MAV_CMD_NAV_WAYPOINT, 0.0, acceptance_radius_m,
                           0.0, math.nan, round(north_m * LOCAL_SCALE), round(east_m * LOCAL_SCALE),
                           depth_m)
    lat, lon, _ = home.to_geodetic(north_m, east_m, 0.0)
    z = -depth_m if frame in GLOBAL_REL_FRAMES else home.alt_m - depth_m
    return MissionItem(seq, frame, mavlink.MAV_CMD_NAV_WAYPOINT, 0.0, acceptance_radius_m, 0.0,
                       math.nan, round(lat * 1e7), round(lon * 1e7), z)
