"""Mission files: QGroundControl ``.plan`` (JSON) and ``QGC WPL 110`` (text), load and save.

Both load into the list of :class:`~ruvifist_hil.mission.items.MissionItem` that the MAVLink
mission service stores, and every item is checked with
:func:`~ruvifist_hil.mission.items.check_item`. Errors name the file, the item and what was
expected (:class:`MissionFileError`).

``.plan`` keeps latitude/longitude as float degrees; items hold them as degE7 integers (the
MISSION_ITEM_INT resolution, about 1 cm), and saving writes every digit of that back.
``QGC WPL 110`` lines are ``seq current frame command p1 p2 p3 p4 x y z autocontinue``,
tab-separated; in the files ArduPilot writes, line 0 is the home position (it becomes an item at
home, which the path passes at once). Local frames (MAV_FRAME_LOCAL_NED) carry metres.
"""
from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.geo import Home
from ruvifist_hil.mission.items import LOCAL_FRAMES, LOCAL_SCALE, MissionItem, MissionItemError, check_item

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


def _make_item(source: str, index: int, seq: int, frame: int, command: int,
               params: Sequence, x: float, y: float, z: float, current: int,
               autocontinue: int) -> MissionItem:
    """An item from file values (degrees or metres), checked; errors name ``index``."""
    p = [_number(v, source, index, f"param{i + 1}", allow_nan=True) for i, v in enumerate(params)]
    scale = LOCAL_SCALE if frame in LOCAL_FRAMES else 1e7
    if not (math.isfinite(x * scale) and math.isfinite(y * scale)):
        raise MissionFileError(source, f"x/y ({x!r}, {y!r}) are not usable coordinates", index)
    xi, yi = round(x * scale), round(y * scale)
    item = MissionItem(seq, frame, command, p[0], p[1], p[2], p[3], xi, yi, z, current,
                       autocontinue)
    try:
        check_item(item)
    except MissionItemError as exc:
        raise MissionFileError(source, exc.reason, index) from None
    return item


# ------------------------------------------------------------------------------------ .plan
def loads_plan(text: str, source: str = "<plan>") -> tuple[list[MissionItem], Home | None]:
    """Items and planned home position of a QGroundControl ``.plan`` document."""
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
    items = []
    for index, raw in enumerate(mission["items"]):
        if not isinstance(raw, dict):
            raise MissionFileError(source, f"expected an object, got {raw!r}", index)
        kind = raw.get("type")
        if kind != "SimpleItem":
            raise MissionFileError(source, f"item type {kind!r} is not supported (only "
                                           f"SimpleItem; split complex items in QGC first)", index)
        for key in ("command", "frame", "params"):
            if key not in raw:
                raise MissionFileError(source, f'missing "{key}"', index)
        params = raw["params"]
        if not isinstance(params, list) or len(params) != 7:
            raise MissionFileError(source, f"params must be a list of 7 values, got {params!r}",
                                   index)
        command = raw["command"]
        frame = raw["frame"]
        for what, value in (("command", command), ("frame", frame)):
            if isinstance(value, bool) or not isinstance(value, int):
                raise MissionFileError(source, f"{what} must be an integer, got {value!r}", index)
        x, y, z = (_number(v, source, index, name, allow_nan=True)
                   for v, name in zip(params[4:], ("latitude/x", "longitude/y", "altitude/z")))
        positioned = command in (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME)
        for value, name in ((x, "latitude/x"), (y, "longitude/y")):
            if math.isnan(value) and positioned:
                raise MissionFileError(source, f"{name} must be a finite number, got null/NaN",
                                       index)
        if not positioned:  # QGC writes 0 or null where a DO_* item has no position
            x, y, z = (0.0 if math.isnan(v) else v for v in (x, y, z))
        items.append(_make_item(source, index, len(items), frame, command, params[:4], x, y, z,
                                0, int(bool(raw.get("autoContinue", True)))))
    return items, home


def dumps_plan(items: Sequence[MissionItem], home: Home) -> str:
    """A QGroundControl ``.plan`` document for ``items`` (global or local frames)."""
    out = []
    for i, item in enumerate(items):
        if item.frame in LOCAL_FRAMES:
            x, y = item.x / LOCAL_SCALE, item.y / LOCAL_SCALE
        else:
            x, y = item.x / 1e7, item.y / 1e7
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
        "geoFence": {"circles": [], "polygons": [], "version": 2},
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
        "rallyPoints": {"points": [], "version": 2},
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
        if item.frame in LOCAL_FRAMES:
            x, y = item.x / LOCAL_SCALE, item.y / LOCAL_SCALE
        else:
            x, y = item.x / 1e7, item.y / 1e7
        values = (item.param1, item.param2, item.param3, item.param4, x, y, item.z)
        lines.append("\t".join([str(i), str(item.current), str(item.frame), str(item.command)]
                               + [repr(float(v)) for v in values] + [str(item.autocontinue)]))
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------ files
def load_mission_with_home(path: str | Path) -> tuple[list[MissionItem], Home | None]:
    """Items of a ``.plan`` or ``QGC WPL 110`` file (told apart by content), and the plan's home
    position (``None`` for WPL files, which have none)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise MissionFileError(str(path), f"cannot read the file ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise MissionFileError(str(path), "not a text file (expected .plan JSON or QGC WPL 110)") \
            from None
    if text.lstrip().startswith("QGC WPL"):
        return loads_wpl(text, str(path)), None
    return loads_plan(text, str(path))


def load_mission(path: str | Path) -> list[MissionItem]:
    """Items of a ``.plan`` or ``QGC WPL 110`` file."""
    return load_mission_with_home(path)[0]


def save_mission(items: Sequence[MissionItem], path: str | Path, home: Home) -> None:
    """Write ``items`` as ``.plan`` (suffix ``.plan``) or ``QGC WPL 110`` (any other suffix)."""
    path = Path(path)
    text = dumps_plan(items, home) if path.suffix == ".plan" else dumps_wpl(items)
    path.write_text(text, encoding="utf-8")
