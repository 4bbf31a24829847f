"""Home and frame origin, vehicle side (https://mavlink.io/en/messages/common.html#HOME_POSITION).

Two positions, as in ArduPilot:

* the **origin** of the local NED frame (``GPS_GLOBAL_ORIGIN``): the HOME_LAT / HOME_LON /
  HOME_ALT parameters, kept at full precision (see :mod:`.param`). ``SET_GPS_GLOBAL_ORIGIN`` sets
  them; the plant's NED state stays, so the vehicle's latitude/longitude move with the frame (as
  a PARAM_SET of HOME_LAT does). Mission altitudes in relative frames are relative to it.
* **home** (``HOME_POSITION``): where NAV_RETURN_TO_LAUNCH goes. ``MAV_CMD_DO_SET_HOME`` sets
  it - param1 1: the current position; 0: the lat/lon/alt given (COMMAND_INT degE7, or
  COMMAND_LONG degrees) - at full precision, without moving the frame. Until then home is the
  origin. It is not persisted: a reboot puts it back on the origin (ArduPilot sets it anew at
  every boot).

HOME_POSITION and GPS_GLOBAL_ORIGIN are broadcast when they change, and sent on request
(REQUEST_MESSAGE, GET_HOME_POSITION).
"""
from __future__ import annotations

from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.message import Out, Peer, Scope, statustext
from ruvifist_hil.mavlink.param import ParamStore
from ruvifist_hil.mission.geo import Home
from ruvifist_hil.mission.sanity import Area

HANDLES = frozenset({mavlink.MAVLINK_MSG_ID_SET_GPS_GLOBAL_ORIGIN})
ORIGIN_IDS = ("HOME_LAT", "HOME_LON", "HOME_ALT")


def _i32(value: float) -> int:
    return int(max(-(2**31), min(2**31 - 1, round(value))))


class HomeService:
    """Origin (the HOME_* parameters) and home (DO_SET_HOME), and their messages.

    Parameters
    ----------
    params : ParamStore
    position : callable
        The vehicle's current (north, east, down), m, in the local frame.
    """

    handles = HANDLES

    def __init__(self, params: ParamStore, position: Callable[[], tuple[float, float, float]]) -> None:
        self.params = params
        self.position = position
        self._origin: Home | None = None
        self._area: Area | None = None
        self._home: Home | None = None  # None: home is the origin

    # ------------------------------------------------------------------ values
    def origin(self) -> Home:
        if self._origin is None:
            p = self.params
            self._origin = Home(p["HOME_LAT"], p["HOME_LON"], p["HOME_ALT"])
        return self._origin

    def origin_changed(self) -> None:
        """A HOME_* parameter changed."""
        self._origin = None
        self._area = None

    def area(self) -> Area:
        """Where mission items and GUIDED targets may lie: below the surface, within
        MIS_MAX_DIST_M of the origin (one :class:`Area` until either changes)."""
        if self._area is None:
            self._area = Area(self.origin(), self.params["MIS_MAX_DIST_M"])
        return self._area

    def area_changed(self) -> None:
        """MIS_MAX_DIST_M changed."""
        self._area = None

    def home(self) -> Home:
        return self._home if self._home is not None else self.origin()

    def home_ned(self) -> tuple[float, float, float]:
        """Home in the local frame (north, east, down), m."""
        h = self.home()
        return self.origin().to_ned(h.lat_deg, h.lon_deg, h.alt_m)

    def key(self) -> tuple:
        """What HOME_POSITION depends on (compared before and after a message)."""
        return self.origin(), self._home

    def reset(self) -> None:
        """Reboot: home back on the origin."""
        self._home = None

    # ------------------------------------------------------------------ messages
    def home_position_message(self):
        h = self.home()
        n, e, d = self.home_ned()
        return mavlink.MAVLink_home_position_message(
            _i32(h.lat_deg * 1e7), _i32(h.lon_deg * 1e7), _i32(h.alt_m * 1000), n, e, d,
            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0)

    def origin_message(self):
        o = self.origin()
        return mavlink.MAVLink_gps_global_origin_message(
            _i32(o.lat_deg * 1e7), _i32(o.lon_deg * 1e7), _i32(o.alt_m * 1000), 0)

    def broadcast(self, origin_too: bool) -> list[Out]:
        outs = [Out(self.origin_message(), None, Scope.ALL)] if origin_too else []
        return outs + [Out(self.home_position_message(), None, Scope.ALL)]

    # ------------------------------------------------------------------ commands
    def set_home(self, use_current: bool, lat_deg: float, lon_deg: float, alt_m: float,
                 peer: Peer | None) -> tuple[int, list[Out]]:
        """MAV_CMD_DO_SET_HOME; the HOME_POSITION broadcast follows from the vehicle's change check."""
        if use_current:
            n, e, d = self.position()
            lat_deg, lon_deg, alt_m = self.origin().to_geodetic(n, e, d)
        try:
            new = Home(lat_deg, lon_deg, alt_m)
        except ValueError as exc:
            return mavlink.MAV_RESULT_DENIED, statustext(f"DO_SET_HOME refused: {exc}; home unchanged",
                                                         mavlink.MAV_SEVERITY_WARNING, peer)
        self._home = new
        return mavlink.MAV_RESULT_ACCEPTED, statustext(
            f"Home set to {new.lat_deg:.7f}, {new.lon_deg:.7f}, {new.alt_m:.2f} m AMSL")

    def handle(self, msg, peer: Peer, now: float) -> list[Out]:
        """SET_GPS_GLOBAL_ORIGIN (degE7, mm): the frame origin, stored in HOME_* at full precision."""
        lat, lon, alt = msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0
        why = None
        try:
            Home(lat, lon, alt)
        except ValueError as exc:
            why = str(exc)
        for name, value in zip(ORIGIN_IDS, (lat, lon, alt)):
            why = why or self.params.defs[self.params.index[name]].check(value)
        if why is None:
            old = {name: self.params[name] for name in ORIGIN_IDS}
            for name, value in zip(ORIGIN_IDS, (lat, lon, alt)):
                why = self.params.set(name, value, by_vehicle=True)
                if why is not None:  # not stored: put back what was there
                    for n, v in old.items():
                        self.params.values[n] = v
                    self.origin_changed()
                    break
        if why is not None:
            return [Out(self.origin_message(), peer)] + statustext(
                f"SET_GPS_GLOBAL_ORIGIN refused: {why}; origin unchanged", mavlink.MAV_SEVERITY_WARNING, peer)
        return statustext(f"Frame origin set to {lat:.7f}, {lon:.7f}, {alt:.3f} m AMSL "
                          "(the vehicle's local position is kept)")
