"""Mission files: QGroundControl ``.plan`` (JSON) and ``QGC WPL 110`` (text), load and save.

Both load into the list of :class:`~ruvifist_hil.mission.items.MissionItem` that the MAVLink
mission service stores, and every item is checked with
:func:`~ruvifist_hil.mission.items.check_item`. Errors name the file, the item and what was
expected (:class:`MissionFileError`).

``.plan`` keeps latitude/longitude as float degrees; items hold them as degE7 integers (the
MISSION_ITEM_INT resolution, about 1 cm), and saving writes every digit of that back.
A ``.plan`` is read as MAVSDK's importer reads it (``mission_raw/mission_import.cpp``), item for
item: ``null`` params are NaN, except x/y of items without a position, which are 0; degrees
become degE7 rounded half away from zero; in ``MAV_FRAME_MISSION`` x/y are param5/6 unscaled.
Beyond it: its ``geoFence`` (polygons, then circles) and ``rallyPoints`` (version 2 arrays and
version 3 objects) load as fence and rally items (:func:`loads_plan_file`, :class:`Plan`); QGC's
complex items whose generated items QGC stores in the file (``TransectStyleComplexItem.Items``:
``survey`` of any version, ``CorridorScan``) are expanded into those items; a ``StructureScan``,
whose items QGC does not store, is refused saying so. A null latitude of a waypoint is an error
(MAVSDK makes it 0).
``QGC WPL 110`` lines are ``seq current frame command p1 p2 p3 p4 x y z autocontinue``,
tab-separated; in the files ArduPilot writes, line 0 is the home position (it becomes an item at
home, which the path passes at once). Local frames (MAV_FRAME_LOCAL_NED) carry metres.
"""
from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.geo import Home
from ruvifist_hil.mission.fence import check_fence
from ruvifist_hil.mission.items import (CIRCLE_COMMANDS, FENCE, GLOBAL_REL_FRAMES, HOME_CIRCLE_INCLUSION,
                                        INCLUSION_COMMANDS, LOCAL_FRAMES, LOCAL_SCALE, POLYGON_COMMANDS, coordinate_scale,
                                        POSITION_COMMANDS, RALLY, MissionItem, MissionItemError, check_item)

WPL_HEADER = "QGC WPL 110"
#: QGC's vehicleType for a submarine (MAV_TYPE_SUBMARINE) and firmwareType ArduPilot.
PLAN_VEHICLE_TYPE = mavlink.MAV_TYPE_SUBMARINE
PLAN_FIRMWARE_TYPE = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA


class MissionFileError(ValueError):
    """A mission file that cannot be used; ``item`` is the item's index in the file, or None."""

    def __init__(self, source: str, reason: str, item: int | None = None) -> None:
        where = f"{source}: item {item}" if item is not None else source
        super().__init__(f"{where}: {reason}")
        self.source = source
        self.item = item
        self.reason = reason


def _number(value, source: str, index: int, what: str, allow_nan: bool = False) -> float:
    if value is None and allow_nan:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MissionFileError(source, f"{what} must be a number, got {value!r}", index)
    value = float(value)
    if not math.isfinite(value) and not (allow_nan and math.isnan(value)):
        raise MissionFileError(source, f"{what} must be a finite number, got {value!r}", index)
    return value


def _to_int(value: float, frame: int) -> int:
    """As MAVSDK: degrees x 1e7 rounded half away from zero; MAV_FRAME_MISSION truncated."""
    if frame == mavlink.MAV_FRAME_MISSION:
        return int(value)
    v = value * coordinate_scale(frame)
    return int(math.copysign(math.floor(abs(v) + 0.5), v))


def _make_item(source: str, index, seq: int, frame: int, command: int,
               params: Sequence, x: float, y: float, z: float, current: int,
               autocontinue: int, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> MissionItem:
    """An item from file values (degrees or metres), checked; errors name ``index``."""
    p = [_number(v, source, index, f"param{i + 1}", allow_nan=True) for i, v in enumerate(params)]
    scale = coordinate_scale(frame)
    if not (math.isfinite(x * scale) and math.isfinite(y * scale) and abs(x * scale) < 2**31
            and abs(y * scale) < 2**31):
        raise MissionFileError(source, f"x/y ({x!r}, {y!r}) are not usable coordinates", index)
    item = MissionItem(seq, frame, command, p[0], p[1], p[2], p[3], _to_int(x, frame), _to_int(y, frame), z,
                       current, autocontinue, mission_type)
    try:
        check_item(item)
    except MissionItemError as exc:
        raise MissionFileError(source, exc.reason, index) from None
    return item


# ------------------------------------------------------------------------------------ .plan
@dataclass
class Plan:
    """What a ``.plan`` holds: mission, fence and rally items (each numbered from 0), and the
    planned home position (None: the file has none; WPL files never have one)."""

    mission: list[MissionItem]
    fence: list[MissionItem] = field(default_factory=list)
    rally: list[MissionItem] = field(default_factory=list)
    home: Home | None = None


#: complex items whose generated mission items QGC writes into the file
TRANSECT_STYLE = ("survey", "CorridorScan")


def _simple_item(raw, source: str, index, seq: int) -> MissionItem:
    """A ``SimpleItem`` object as the item numbered ``seq``; errors name ``index``."""
    if not isinstance(raw, dict):
        raise MissionFileError(source, f"expected an object, got {raw!r}", index)
    for key in ("command", "frame", "params"):
        if key not in raw:
            raise MissionFileError(source, f'missing "{key}"', index)
    params = raw["params"]
    if not isinstance(params, list) or len(params) != 7:
        raise MissionFileError(source, f"params must be a list of 7 values, got {params!r}", index)
    command = raw["command"]
    frame = raw["frame"]
    for what, value in (("command", command), ("frame", frame)):
        if isinstance(value, bool) or not isinstance(value, int):
            raise MissionFileError(source, f"{what} must be an integer, got {value!r}", index)
    x, y, z = (_number(v, source, index, name, allow_nan=True)
               for v, name in zip(params[4:], ("latitude/x", "longitude/y", "altitude/z")))
    positioned = command in POSITION_COMMANDS
    for value, name in ((x, "latitude/x"), (y, "longitude/y")):
        if math.isnan(value) and positioned:
            raise MissionFileError(source, f"{name} must be a finite number, got null/NaN", index)
    if not positioned:  # QGC writes 0 or null where a DO_* item has no position; MAVSDK: x/y 0, z NaN
        x, y = (0.0 if math.isnan(v) else v for v in (x, y))
    return _make_item(source, index, seq, frame, command, params[:4], x, y, z, 0,
                      int(bool(raw.get("autoContinue", True))))


def _complex_items(raw: dict, source: str, index: int, seq: int) -> list[MissionItem]:
    """The items QGC generated for a complex item and stored in the file."""
    kind = raw.get("complexItemType")
    if kind == "StructureScan":
        raise MissionFileError(source, "a StructureScan: QGC does not store its mission items in the "
                                       "file (it computes them when it loads the plan); upload the plan "
                                       "from QGC, or save it from QGC's mission download", index)
    if kind not in TRANSECT_STYLE:
        raise MissionFileError(source, f"complex item {kind!r} is not supported (supported: "
                                       f"{', '.join(TRANSECT_STYLE)}, flown from their stored items)", index)
    transect = raw.get("TransectStyleComplexItem")
    stored = transect.get("Items") if isinstance(transect, dict) else None
    if not isinstance(stored, list) or not stored:
        raise MissionFileError(source, f"{kind} without TransectStyleComplexItem.Items (the mission items "
                                       "QGC generated for it); save the plan again from QGC", index)
    out = []
    for k, sub in enumerate(stored):
        try:
            out.append(_simple_item(sub, source, index, seq + k))
        except MissionFileError as exc:
            raise MissionFileError(source, f"{kind} item {k}: {exc.reason}", index) from None
    return out


def _versioned(doc: dict, key: str, source: str, versions: tuple[int, ...]) -> dict | None:
    part = doc.get(key)
    if part is None:
        return None
    if not isinstance(part, dict) or part.get("version") not in versions:
        raise MissionFileError(source, f'"{key}" must be an object with "version" '
                                       f"{' or '.join(map(str, versions))}, got {part!r:.80}")
    return part


def _latlon(value, source: str, what: str) -> tuple[float, float]:
    if not (isinstance(value, list) and len(value) >= 2):
        raise MissionFileError(source, f"{what}: expected [latitude, longitude], got {value!r}")
    lat, lon = (_number(v, source, None, what) for v in value[:2])
    return lat, lon


def _list(part: dict, key: str, source: str, where: str) -> list:
    value = part.get(key)
    if value is None:
        return []
    if not isinstance(value, list):
        raise MissionFileError(source, f'{where} "{key}" must be a list, got {value!r:.60}')
    return value


def _flag(obj: dict, key: str, default: bool, source: str, what: str) -> bool:
    value = obj.get(key, default)
    if not isinstance(value, bool):
        raise MissionFileError(source, f'{what}: "{key}" must be true or false, got {value!r:.40}')
    return value


def _fence_items(doc: dict, source: str, home: Home | None) -> list[MissionItem]:
    """geoFence polygons, then circles (MAVSDK's order), as fence items in MAV_FRAME_GLOBAL."""
    fence = _versioned(doc, "geoFence", source, (1, 2))
    if fence is None:
        return []
    out: list[MissionItem] = []

    def add(command: int, p1: float, lat: float, lon: float, what: str) -> None:
        try:
            out.append(_make_item(source, None, len(out), mavlink.MAV_FRAME_GLOBAL, command, (p1, 0, 0, 0),
                                  lat, lon, 0.0, 0, 0, FENCE))  # (autocontinue 0, as MAVSDK)
        except MissionFileError as exc:
            raise MissionFileError(source, f"{what}: {exc.reason}") from None

    for k, poly in enumerate(_list(fence, "polygons", source, "geoFence")):
        what = f"geoFence polygon {k}"
        pts = poly.get("polygon") if isinstance(poly, dict) else None
        if not isinstance(pts, list) or len(pts) < 3:
            raise MissionFileError(source, f"{what}: expected \"polygon\": [[lat, lon], ...] of 3 or more points")
        inclusion = _flag(poly, "inclusion", True, source, what)
        command = (mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION if inclusion
                   else mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
        for pt in pts:
            add(command, float(len(pts)), *_latlon(pt, source, what), what)
    for k, circ in enumerate(_list(fence, "circles", source, "geoFence")):
        what = f"geoFence circle {k}"
        c = circ.get("circle") if isinstance(circ, dict) else None
        if not isinstance(c, dict):
            raise MissionFileError(source, f'{what}: expected "circle": {{"center": [lat, lon], "radius": m}}')
        radius = _number(c.get("radius"), source, None, f"{what} radius")
        if _flag(circ, "homeCentered", False, source, what):  # QGC: centred on home, its saved centre ignored
            if home is None:
                raise MissionFileError(source, f"{what} is centred on home and the plan has no plannedHomePosition")
            lat, lon = home.lat_deg, home.lon_deg
        else:
            lat, lon = _latlon(c.get("center"), source, f"{what} center")
        inclusion = _flag(circ, "inclusion", True, source, what) or circ.get("homeCentered") is True
        command = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION if inclusion else mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
        add(command, radius, lat, lon, what)
    if fence.get("breachReturn") is not None:
        # QGC's GeoFenceController: [lat, lon, alt]; its GeoFenceManager uploads it last as
        # NAV_FENCE_RETURN_POINT in MAV_FRAME_GLOBAL_RELATIVE_ALT with z = that altitude
        ret = fence["breachReturn"]
        what = "geoFence breachReturn"
        if not (isinstance(ret, list) and len(ret) == 3):
            raise MissionFileError(source, f"{what}: expected [latitude, longitude, altitude], got {ret!r:.80}")
        lat, lon, alt = (_number(v, source, None, what) for v in ret)
        try:
            out.append(_make_item(source, None, len(out), mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                  mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT, (0, 0, 0, 0), lat, lon, alt, 0, 0, FENCE))
        except MissionFileError as exc:
            raise MissionFileError(source, f"{what}: {exc.reason}") from None
    try:
        check_fence(out)
    except MissionItemError as exc:
        raise MissionFileError(source, f"fence item {exc.seq}: {exc.reason}") from None
    return out


def _rally_items(doc: dict, source: str) -> list[MissionItem]:
    """rallyPoints: version 2 ``[lat, lon, alt]`` (relative to home), version 3 objects."""
    rally = _versioned(doc, "rallyPoints", source, (1, 2, 3))
    if rally is None:
        return []
    out = []
    for k, pt in enumerate(_list(rally, "points", source, "rallyPoints")):
        what = f"rally point {k}"
        frame = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
        if isinstance(pt, dict):
            frame = pt.get("frame", frame)
            pt = pt.get("coordinate")
        if not (isinstance(pt, list) and len(pt) == 3):
            raise MissionFileError(source, f"{what}: expected [latitude, longitude, altitude], got {pt!r}")
        if frame not in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT):
            raise MissionFileError(source, f"{what}: frame {frame!r} is not supported (0 AMSL or 3 relative to home)")
        lat, lon, alt = (_number(v, source, None, what) for v in pt)
        try:
            out.append(_make_item(source, None, k, frame, mavlink.MAV_CMD_NAV_RALLY_POINT, (0, 0, 0, 0),
                                  lat, lon, alt, 0, 0, RALLY))
        except MissionFileError as exc:
            raise MissionFileError(source, f"{what}: {exc.reason}") from None
    return out


def loads_plan_file(text: str, source: str = "<plan>") -> Plan:
    """Mission, fence, rally and planned home of a QGroundControl ``.plan`` document."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MissionFileError(source, f"not valid JSON ({exc.msg} at line {exc.lineno} "
                                       f"column {exc.colno})") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise MissionFileError(source, 'expected a QGroundControl plan ({"fileType": "Plan", ...})')
    mission = doc.get("mission")
    if not isinstance(mission, dict) or not isinstance(mission.get("items"), list):
        raise MissionFileError(source, 'expected "mission": {"items": [...]}')
    home = None
    planned = mission.get("plannedHomePosition")
    if planned is not None:
        if not (isinstance(planned, list) and len(planned) == 3):
            raise MissionFileError(source, "plannedHomePosition must be [lat, lon, alt]")
        try:
            home = Home(*(_number(v, source, 0, "plannedHomePosition") for v in planned))
        except ValueError as exc:
            raise MissionFileError(source, f"plannedHomePosition: {exc}") from None
    items: list[MissionItem] = []
    for index, raw in enumerate(mission["items"]):
        if not isinstance(raw, dict):
            raise MissionFileError(source, f"expected an object, got {raw!r}", index)
        kind = raw.get("type")
        if kind == "SimpleItem":
            items.append(_simple_item(raw, source, index, len(items)))
        elif kind == "ComplexItem":
            items += _complex_items(raw, source, index, len(items))
        else:
            raise MissionFileError(source, f"item type {kind!r} is not SimpleItem or ComplexItem", index)
    return Plan(items, _fence_items(doc, source, home), _rally_items(doc, source), home)


def loads_plan(text: str, source: str = "<plan>") -> tuple[list[MissionItem], Home | None]:
    """Mission items and planned home position of a QGroundControl ``.plan`` document."""
    plan = loads_plan_file(text, source)
    return plan.mission, plan.home


def _xy(item: MissionItem) -> tuple[float, float]:
    scale = coordinate_scale(item.frame)
    return item.x / scale, item.y / scale


def _relative_point(item: MissionItem, home: Home) -> list[float]:
    """[lat, lon, altitude relative to home] of a positioned item in any frame (a local NED
    point through ``home``, an AMSL altitude minus ``home.alt_m``), as QGC's version-2 rally
    points and ``breachReturn`` hold them."""
    if item.frame in LOCAL_FRAMES:
        lat, lon, _ = home.to_geodetic(item.x / LOCAL_SCALE, item.y / LOCAL_SCALE, 0.0)
        return [lat, lon, -float(item.z)]  # z is down
    alt = float(item.z) if item.frame in GLOBAL_REL_FRAMES else float(item.z) - home.alt_m
    return [*_xy(item), alt]


def _fence_json(items: Sequence[MissionItem], home: Home) -> dict:
    polygons, circles, i = [], [], 0
    ret = next((it for it in items if it.command == mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT), None)
    while i < len(items):
        it = items[i]
        inclusion = it.command in INCLUSION_COMMANDS
        if it.command in POLYGON_COMMANDS:
            n = max(int(it.param1), 1)  # (checked items have >= 3; never stall on others)
            polygons.append({"inclusion": inclusion, "polygon": [list(_xy(v)) for v in items[i:i + n]],
                             "version": 1})
            i += n
            continue
        if it.command in CIRCLE_COMMANDS:
            center = [home.lat_deg, home.lon_deg] if it.command == HOME_CIRCLE_INCLUSION else list(_xy(it))
            circles.append({"circle": {"center": center, "radius": float(it.param1)},
                            "inclusion": inclusion, "version": 1})
        i += 1
    doc = {"circles": circles, "polygons": polygons, "version": 2}
    if ret is not None:
        doc["breachReturn"] = _relative_point(ret, home)
    return doc


def _rally_json(items: Sequence[MissionItem], home: Home) -> dict:
    """Version 2, ``[lat, lon, alt]`` relative to home, whatever the points' frames: the only
    version QGC's RallyPointController loads, and the one MAVSDK 4.1 imports."""
    return {"points": [_relative_point(it, home) for it in items], "version": 2}


def dumps_plan(items: Sequence[MissionItem], home: Home, fence: Sequence[MissionItem] = (),
               rally: Sequence[MissionItem] = ()) -> str:
    """A QGroundControl ``.plan`` document for ``items`` (global or local frames), with the
    fence and rally points (fence items in a global frame, as the vehicle stores them)."""
    out = []
    for i, item in enumerate(items):
        x, y = _xy(item)
        params = [item.param1, item.param2, item.param3, item.param4, x, y, item.z]
        out.append({
            "autoContinue": bool(item.autocontinue),
            "command": item.command,
            "doJumpId": i + 1,
            "frame": item.frame,
            "params": [None if isinstance(v, float) and math.isnan(v) else v for v in params],
            "type": "SimpleItem",
        })
    doc = {
        "fileType": "Plan",
        "geoFence": _fence_json(fence, home),
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": 1,
            "firmwareType": PLAN_FIRMWARE_TYPE,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": 1,
            "items": out,
            "plannedHomePosition": [home.lat_deg, home.lon_deg, home.alt_m],
            "vehicleType": PLAN_VEHICLE_TYPE,
            "version": 2,
        },
        "rallyPoints": _rally_json(rally, home),
        "version": 1,
    }
    return json.dumps(doc, indent=4) + "\n"


# ------------------------------------------------------------------------------ QGC WPL 110
def loads_wpl(text: str, source: str = "<wpl>") -> list[MissionItem]:
    """Items of a ``QGC WPL 110`` text file."""
    lines = text.splitlines()
    if not lines or lines[0].strip() != WPL_HEADER:
        raise MissionFileError(source, f"first line must be {WPL_HEADER!r}, got "
                                       f"{lines[0].strip() if lines else ''!r}")
    items = []
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        index = len(items)
        fields = line.split()
        if len(fields) != 12:
            raise MissionFileError(source, f"line {lineno}: expected 12 fields (seq current frame "
                                           f"command p1 p2 p3 p4 x y z autocontinue), got "
                                           f"{len(fields)}", index)
        try:
            seq, current, frame, command = (int(f) for f in fields[:4])
            autocontinue = int(fields[11])
        except ValueError:
            raise MissionFileError(source, f"line {lineno}: seq, current, frame, command and "
                                           f"autocontinue must be integers", index) from None
        try:
            values = [float(f) for f in fields[4:11]]
        except ValueError:
            raise MissionFileError(source, f"line {lineno}: params and x y z must be numbers",
                                   index) from None
        for value, name in zip(values[4:], ("latitude/x", "longitude/y", "altitude/z")):
            if not math.isfinite(value):
                raise MissionFileError(source, f"line {lineno}: {name} must be a finite number, "
                                               f"got {value!r}", index)
        if seq != index:
            raise MissionFileError(source, f"line {lineno}: sequence number {seq}, expected "
                                           f"{index}", index)
        items.append(_make_item(source, index, seq, frame, command, values[:4], values[4],
                                values[5], values[6], current, autocontinue))
    return items


def dumps_wpl(items: Sequence[MissionItem]) -> str:
    """A ``QGC WPL 110`` text for ``items`` (degrees with every digit of the degE7 values)."""
    lines = [WPL_HEADER]
    for i, item in enumerate(items):
        x, y = _xy(item)
        values = (item.param1, item.param2, item.param3, item.param4, x, y, item.z)
        lines.append("\t".join([str(i), str(item.current), str(item.frame), str(item.command)]
                               + [repr(float(v)) for v in values] + [str(item.autocontinue)]))
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------ files
def load_mission_with_home(path: str | Path) -> tuple[list[MissionItem], Home | None]:
    """Items of a ``.plan`` or ``QGC WPL 110`` file (told apart by content), and the plan's home
    position (``None`` for WPL files, which have none)."""
    plan = load_plan(path)
    return plan.mission, plan.home


def load_plan(path: str | Path, text: str | None = None) -> Plan:
    """Mission, fence, rally and home of a ``.plan``, or the mission of a ``QGC WPL 110`` file
    (told apart by content)."""
    path = Path(path)
    if text is None:
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise MissionFileError(str(path), f"cannot read the file ({exc.strerror})") from None
        except UnicodeDecodeError:
            raise MissionFileError(str(path), "not a text file (expected .plan JSON or QGC WPL 110)") from None
    if text.lstrip().startswith("QGC WPL"):
        return Plan(loads_wpl(text, str(path)))
    return loads_plan_file(text, str(path))


def save_plan(plan: Plan, path: str | Path, home: Home) -> None:
    """Write a :class:`Plan` as ``.plan`` (``home`` if the plan has none)."""
    Path(path).write_text(dumps_plan(plan.mission, plan.home or home, plan.fence, plan.rally), encoding="utf-8")


def load_mission(path: str | Path) -> list[MissionItem]:
    """Items of a ``.plan`` or ``QGC WPL 110`` file."""
    return load_mission_with_home(path)[0]


def save_mission(items: Sequence[MissionItem], path: str | Path, home: Home) -> None:
    """Write ``items`` as ``.plan`` (suffix ``.plan``) or ``QGC WPL 110`` (any other suffix)."""
    path = Path(path)
    text = dumps_plan(items, home) if path.suffix == ".plan" else dumps_wpl(items)
    path.write_text(text, encoding="utf-8")
