"""Parameter microservice, vehicle side (https://mavlink.io/en/services/parameter.html).

``PARAM_REQUEST_LIST`` streams every ``PARAM_VALUE(index, count)``; ``PARAM_REQUEST_READ``
by index, or by id with index -1; ``PARAM_SET`` is answered by broadcasting the new
``PARAM_VALUE``. Out-of-range, non-finite or non-integral (for whole-number parameters) values
are refused: the unchanged value is sent back and a STATUSTEXT says why.

Every parameter travels as ``MAV_PARAM_TYPE_REAL32``, whole numbers included (all below 2**24,
so exact in float32): ground stations disagree on how an INT32 sits in the float field -
MAVSDK reads it byte-wise from any autopilot but ArduPilot (5000 came back as 1167867904 in
tests/system/mavlink/test_mavsdk.py), MAVProxy and pymavlink scripts C-cast it - and a REAL32 reads the
same in all of them. AUTOPILOT_VERSION declares ``PARAM_ENCODE_C_CAST`` (the spec wants one
bit; with no integer types on the wire both encodings agree).

Values persist to a JSON file with an atomic write (survive restart and ``kill -9``). REAL32
values are stored rounded to float32, exactly what the wire carries - except the frame origin
(HOME_LAT / HOME_LON / HOME_ALT, ``exact``): float32 would move a latitude by up to ~0.2 m, so
the vehicle keeps the value it was given (a PARAM_SET's float32, or SET_GPS_GLOBAL_ORIGIN's
degE7) and PARAM_VALUE shows it rounded; GPS_GLOBAL_ORIGIN and HOME_POSITION carry it to 1 cm.
"""
from __future__ import annotations

import logging
import math
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.control.guidance.path import DEFAULT_ACCEPTANCE_M
from ruvifist_hil.control.params import CONTROL_PARAMS
from ruvifist_hil.mavlink import persist
from ruvifist_hil.mavlink.message import Out, Peer, Scope, statustext
from ruvifist_hil.mission.sanity import DEFAULT_MAX_DIST_M

log = logging.getLogger(__name__)

HANDLES = frozenset({mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST,
                     mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
                     mavlink.MAVLINK_MSG_ID_PARAM_SET})

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
ID_LEN = 16


def f32(value: float) -> float:
    """``value`` rounded to IEEE single precision (what PARAM_VALUE carries)."""
    return struct.unpack("<f", struct.pack("<f", value))[0]


@dataclass(frozen=True)
class ParamDef:
    """One parameter: id (<= 16 chars), type, default, range, unit and meaning."""

    name: str
    type: int
    default: float
    min: float
    max: float
    unit: str
    doc: str
    read_only: bool = False  # set by the vehicle itself; a PARAM_SET is refused
    whole: bool = False  # a whole number (still REAL32 on the wire, see the module docstring)
    exact: bool = False  # kept at full precision (REAL32 on the wire, see the module docstring)

    def check(self, value: float) -> str | None:
        """None if ``value`` is acceptable, else the reason in words."""
        if not math.isfinite(value):
            return f"{value!r} is not a number"
        if self.whole and value != int(value):
            return f"{value:g} is not a whole number"
        if not self.min <= value <= self.max:
            return f"{value:g} is outside {self.min:g}..{self.max:g} {self.unit}".rstrip()
        return None


def _r(name, default, lo, hi, unit, doc):
    return ParamDef(name, REAL32, f32(default), lo, hi, unit, doc)


def _x(name, default, lo, hi, unit, doc):
    return ParamDef(name, REAL32, float(default), lo, hi, unit, doc, exact=True)


def _i(name, default, lo, hi, unit, doc, read_only=False):
    return ParamDef(name, REAL32, default, lo, hi, unit, doc, read_only, whole=True)


#: Every parameter of the vehicle, in PARAM_VALUE index order.
PARAMS: tuple[ParamDef, ...] = (
    _i("MAV_SYS_ID", 1, 1, 250, "", "MAVLink system id (takes effect at the next start)"),
    _x("HOME_LAT", 43.7680, -89.9, 89.9, "deg", "latitude of the origin of the local NED frame "
       "(SET_GPS_GLOBAL_ORIGIN sets it; DO_SET_HOME moves home, not the frame)"),
    _x("HOME_LON", 11.2531, -180, 180, "deg", "longitude of the frame origin"),
    _x("HOME_ALT", 0.0, -500, 9000, "m", "altitude AMSL of the frame origin (the water surface)"),
    _i("MIS_CAPACITY", 5000, 1, 65535, "items", "largest mission accepted (else MAV_MISSION_NO_SPACE)"),
    _i("MIS_VERSION", 0, 0, 2**24 - 1, "", "read-only: +1 at every accepted mission upload or clear "
       "(a companion computer downloads again when it changes)", read_only=True),
    _r("WP_ACCEPT_RAD", DEFAULT_ACCEPTANCE_M, 0.01, 100, "m", "acceptance radius for items whose param2 "
       "is 0 (the controller process follows it)"),
    _r("WP_SPEED", 0.0, 0, 3, "m/s", "a mission's cruise speed cap until its first DO_CHANGE_SPEED, applied "
       "as that item's is (the controller process reads it); 0: no cap, the surge PID alone (thesis (3.27))"),
    _r("MIS_MAX_DIST_M", DEFAULT_MAX_DIST_M, 1, 100000, "m", "a waypoint or rally point farther than this "
       "from home is refused at upload (MAV_MISSION_INVALID_PARAM5_X / 6_Y), docs/missions.md"),
    _i("FENCE_ACTION", 1, 0, 2, "", "on a fence breach (armed): 0 report only, 1 hold (POSHOLD), "
       "2 surface (SURFACE); FENCE_STATUS and STATUSTEXT always"),
    _i("FENCE_ENABLE", 1, 0, 1, "", "1: a stored fence is checked (breaches, FENCE_ACTION, no arming outside); "
       "0: kept but not checked; MAV_CMD_DO_FENCE_ENABLE sets it (MAVProxy fence enable/disable)"),
    # the controller's tunables (thesis table 3.1 gains...): ruvifist_hil/control/params.py, the
    # one table of the sim and the controller process (a limit's NaN, "capacity", travels as 0)
    *(_r(p.mavlink_id, p.wire_default, p.lo, p.hi, p.unit, p.doc) for p in CONTROL_PARAMS),
    _r("FS_TIMEOUT", 0.5, 0.02, 60, "s", "thrusters neutral when actuator commands stop this long"),
    _r("SIM_VOLTAGE", 16.0, 10, 20, "V", "thruster supply voltage (T200 table range)"),
    _r("SIM_CUR_N", 0.0, -3, 3, "m/s", "water current, north component"),
    _r("SIM_CUR_E", 0.0, -3, 3, "m/s", "water current, east component"),
    _r("SIM_CUR_D", 0.0, -3, 3, "m/s", "water current, down component"),
    _r("SIM_BOTTOM_M", 0.0, 0, 11000, "m", "depth of a flat sea floor (0: the vehicle YAML's, none if it has none)"),
    _r("SIM_ACC_NOISE", 0.0, 0, 10, "m/s2", "HIL_SENSOR accelerometer white noise, std"),
    _r("SIM_ACC_BIAS_X", 0.0, -5, 5, "m/s2", "HIL_SENSOR accelerometer bias, x"),
    _r("SIM_ACC_BIAS_Y", 0.0, -5, 5, "m/s2", "HIL_SENSOR accelerometer bias, y"),
    _r("SIM_ACC_BIAS_Z", 0.0, -5, 5, "m/s2", "HIL_SENSOR accelerometer bias, z"),
    _r("SIM_GYR_NOISE", 0.0, 0, 1, "rad/s", "HIL_SENSOR gyro white noise, std"),
    _r("SIM_GYR_BIAS_X", 0.0, -0.5, 0.5, "rad/s", "HIL_SENSOR gyro bias, x"),
    _r("SIM_GYR_BIAS_Y", 0.0, -0.5, 0.5, "rad/s", "HIL_SENSOR gyro bias, y"),
    _r("SIM_GYR_BIAS_Z", 0.0, -0.5, 0.5, "rad/s", "HIL_SENSOR gyro bias, z"),
    _r("SIM_MAG_NOISE", 0.0, 0, 1, "gauss", "HIL_SENSOR magnetometer white noise, std"),
    _r("SIM_BARO_NOISE", 0.0, 0, 100, "hPa", "HIL_SENSOR pressure white noise, std"),
    _i("SIM_NOISE_SEED", 1, 0, 2**24 - 1, "", "seed of the sensor noise generator"),
    _r("SR_SYS_STATUS", 1.0, 0, 50, "Hz", "SYS_STATUS and EXTENDED_SYS_STATE rate"),
    _r("SR_ATTITUDE", 10.0, 0, 50, "Hz", "ATTITUDE and ATTITUDE_QUATERNION rate"),
    _r("SR_POSITION", 5.0, 0, 50, "Hz", "LOCAL_POSITION_NED and GLOBAL_POSITION_INT rate"),
    _r("SR_PRESSURE", 2.0, 0, 50, "Hz", "SCALED_PRESSURE rate"),
    _r("SR_VFR_HUD", 4.0, 0, 50, "Hz", "VFR_HUD rate"),
    _r("SR_OUTPUTS", 4.0, 0, 50, "Hz", "SERVO_OUTPUT_RAW and RC_CHANNELS rate"),
    _r("SR_MISSION", 1.0, 0, 50, "Hz", "MISSION_CURRENT rate"),
)
assert all(len(p.name) <= ID_LEN for p in PARAMS)
assert len({p.name for p in PARAMS}) == len(PARAMS)


def _num(value: float) -> str:
    return str(int(value)) if value == int(value) else f"{value:g}"


def markdown_table(defs: tuple[ParamDef, ...] = PARAMS) -> str:
    """The parameter table of docs/mavlink.md (``python -m ruvifist_hil.mavlink.param`` prints it;
    a test keeps the two equal)."""
    rows = ["| id | type | default | range | unit | meaning |", "| --- | --- | --- | --- | --- | --- |"]
    for p in defs:
        # (read-only: its meaning says so)
        kind = "REAL32, whole" if p.whole else "REAL32, kept exact" if p.exact else "REAL32"
        cells = (f"`{p.name}`", kind, _num(p.default), f"{_num(p.min)} .. {_num(p.max)}", p.unit, p.doc)
        rows.append("| " + " | ".join(c.replace("|", r"\|") for c in cells) + " |")
    return "\n".join(rows) + "\n"


def param_id_str(raw) -> str:
    """PARAM_* ``param_id`` as text (pymavlink may hand bytes; ids of 16 chars have no NUL)."""
    if isinstance(raw, (bytes, bytearray)):
        raw = bytes(raw).split(b"\0", 1)[0].decode("ascii", "replace")
    return str(raw).split("\0", 1)[0]


class ParamStore:
    """Current values, validation and persistence (no protocol)."""

    def __init__(self, path: Path | None = None, defs: tuple[ParamDef, ...] = PARAMS) -> None:
        self.defs = defs
        self.index = {p.name: i for i, p in enumerate(defs)}
        self.values: dict[str, float] = {p.name: p.default for p in defs}
        self.path = Path(path) if path is not None else None
        self._listeners: list[Callable[[str, float], None]] = []
        #: what was wrong with the stored parameters at start, for the operator (empty: nothing)
        self.problems: list[str] = []
        if self.path is not None:
            self._load()

    def _load(self) -> None:
        """Stored values over the defaults. An unusable file is moved aside (not overwritten at
        the next PARAM_SET); a value that is unknown, not a number or out of range is skipped;
        either way :attr:`problems` says so."""
        try:
            saved = persist.read_json(self.path)
            if saved is not None and not (isinstance(saved, dict) and isinstance(saved.get("params"), dict)):
                raise persist.StateFileError(f"{self.path} is not a parameter file (no 'params' table)")
        except persist.StateFileError as exc:
            self.problems.append(persist.set_aside(self.path, f"Stored parameters not loaded: {exc}"))
            log.warning("%s", self.problems[-1])
            return
        skipped = []
        for name, value in (saved or {}).get("params", {}).items():
            p = self.defs[self.index[name]] if name in self.index else None
            number = isinstance(value, (int, float)) and not isinstance(value, bool)
            try:
                why = "unknown" if p is None else p.check(float(value)) if number else "not a number"
            except OverflowError:
                why = "not a number"
            if why:
                skipped.append(f"{name}={value!r:.20} ({why})")
                continue
            self.values[name] = self._coerce(p, float(value))
        if skipped:  # the next write drops them from params.json: keep the file as it was
            kept = persist.keep_copy(self.path)
            self.problems.append(f"Stored parameters skipped, defaults used: {'; '.join(skipped)}"
                                 + (f" (file kept as {kept})" if kept else ""))
            log.warning("%s (in %s)", self.problems[-1], self.path)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def subscribe(self, listener: Callable[[str, float], None]) -> None:
        """``listener(name, value)`` after every accepted change."""
        self._listeners.append(listener)

    @staticmethod
    def _coerce(p: ParamDef, value: float) -> float:
        return int(value) if p.whole else float(value) if p.exact else f32(value)

    def set(self, name: str, value: float, *, by_vehicle: bool = False) -> str | None:
        """Set and persist; None on success, else why it was refused (value unchanged).

        Parameters marked "takes effect at the next start" are stored now and used then; read-only
        ones change only ``by_vehicle``."""
        if name not in self.index:
            return f"unknown parameter {name}"
        p = self.defs[self.index[name]]
        if p.read_only and not by_vehicle:
            return "it is read-only (the vehicle sets it)"
        reason = p.check(float(value))
        if reason:
            return reason
        new = self._coerce(p, float(value))
        old = self.values[name]
        self.values[name] = new
        if self.path is not None:
            try:
                self.save()
            except OSError as exc:
                self.values[name] = old
                return f"cannot store parameters ({exc.strerror})"
        for fn in self._listeners:
            fn(name, new)
        return None

    def save(self) -> None:
        persist.atomic_write_json(self.path, {"format": 1, "params": dict(self.values)})


class ParamService:
    """PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET over a :class:`ParamStore`."""

    handles = HANDLES

    def __init__(self, store: ParamStore) -> None:
        self.store = store

    def value_message(self, i: int):
        p = self.store.defs[i]
        return mavlink.MAVLink_param_value_message(
            p.name.encode("ascii"), float(self.store.values[p.name]), p.type, len(self.store.defs), i)

    def handle(self, msg, peer: Peer, now: float) -> list[Out]:
        mid = msg.get_msgId()
        if mid == mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            return [Out(self.value_message(i), peer) for i in range(len(self.store.defs))]
        if mid == mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            if msg.param_index >= 0:
                if msg.param_index < len(self.store.defs):
                    return [Out(self.value_message(msg.param_index), peer)]
                return statustext(f"No parameter with index {msg.param_index} "
                                  f"(there are {len(self.store.defs)})", mavlink.MAV_SEVERITY_WARNING, peer)
            name = param_id_str(msg.param_id)
            if name in self.store.index:
                return [Out(self.value_message(self.store.index[name]), peer)]
            return statustext(f"No parameter named {name!r}", mavlink.MAV_SEVERITY_WARNING, peer)
        # PARAM_SET
        name = param_id_str(msg.param_id)
        reason = self.store.set(name, msg.param_value)
        if name not in self.store.index:
            return statustext(f"PARAM_SET refused: {reason}", mavlink.MAV_SEVERITY_WARNING, peer)
        i = self.store.index[name]
        if reason:
            return [Out(self.value_message(i), peer)] + statustext(
                f"{name} not changed: {reason}", mavlink.MAV_SEVERITY_WARNING, peer)
        return [Out(self.value_message(i), None, Scope.ALL)]


if __name__ == "__main__":
    print(markdown_table(), end="")
