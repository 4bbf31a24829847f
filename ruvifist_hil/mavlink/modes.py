"""ArduSub's flight modes with ArduSub's meaning, vehicle side (sans-IO).

The custom-mode numbers are ArduSub's (:class:`~.heartbeat.CustomMode`); what entering and being in
each mode does follows ArduPilot's ``ArduSub/mode_*.cpp`` and ``commands_logic.cpp``:

* **AUTO**: entering it starts the mission, or resumes it from MISSION_CURRENT (AP_Mission
  ``start_or_resume`` with MIS_RESTART 0; a completed mission starts again from item 0); refused
  without a mission (``ModeAuto::init``). After the last item the vehicle stays in AUTO and holds
  at the last waypoint (``Sub::exit_mission`` -> ``auto_loiter_start``); MISSION_CURRENT says
  COMPLETE. DO_PAUSE_CONTINUE holds and resumes it (mission_state PAUSED / ACTIVE).
* **GUIDED**: holds where it was entered (``ModeGuided::init``: position target at the current
  position), then flies to each position target of SET_POSITION_TARGET_LOCAL_NED,
  SET_POSITION_TARGET_GLOBAL_INT (accepted only in GUIDED, as ArduSub), MAV_CMD_DO_REPOSITION
  (MAVProxy's ``guided``, QGC's "go to location"; its CHANGE_MODE flag enters GUIDED) and a guided
  MISSION_ITEM_INT (``current`` = 2), and holds there. A target above the water or farther than
  MIS_MAX_DIST_M from home is refused as a mission item there is (:mod:`~ruvifist_hil.mission.sanity`,
  the same words): DO_REPOSITION DENIED, a guided item's MISSION_ACK with the item's code,
  SET_POSITION_TARGET_* ignored; each with a STATUSTEXT, the previous target kept.
* **SURFACE**: rises at the current north/east to depth 0; once within ``SURFACE_DEPTH`` of
  the surface it switches to ALT_HOLD holding the surface (``ModeSurface::run``: ``at_surface``
  -> ALT_HOLD, ModeReason SURFACE_COMPLETE).
* **POSHOLD / ALT_HOLD**: hold position and depth where entered (with no pilot input ArduSub's
  ALT_HOLD keeps depth and heading; this vehicle has no pilot input outside MANUAL).
* **MANUAL**: thrusters follow MANUAL_CONTROL.
* NAV_RETURN_TO_LAUNCH (a command; ArduSub has no RTL mode): GUIDED to home's north/east at the
  current depth.

The modes are listed for the standard modes protocol (AVAILABLE_MODES, :func:`available_modes`).

The vehicle's position target is broadcast as POSITION_TARGET_LOCAL_NED whenever it changes (a
"no position" type_mask when the mode has none) and sent on REQUEST_MESSAGE; the controller
process flies it with the same control code as the mission.
"""
from __future__ import annotations

import math
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.heartbeat import CustomMode, HeartbeatService, VehicleState, mode_from_request, unknown_mode_text
from ruvifist_hil.mavlink.home import HomeService
from ruvifist_hil.mavlink.message import Out, Peer, Scope, statustext
from ruvifist_hil.mavlink.mission import MissionService
from ruvifist_hil.mavlink.spec_messages import MAVLink_available_modes_message
from ruvifist_hil.mavlink.telemetry import euler
from ruvifist_hil.mission.items import LOCAL_SCALE, MissionItem, MissionItemError
from ruvifist_hil.mission.sanity import Area

HANDLES = frozenset({mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
                     mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT})

#: ArduSub's SURFACE_DEPTH is -10 cm at the pressure sensor; here it is the parameter of the same
#: name, shared with the controller's depth loop (ruvifist_hil/control/params.py), 0.10 m by
#: default (the hull floats with its origin 0.069 m down). This is the value for a Modes built
#: without the parameter store (sans-IO tests).
SURFACE_DEPTH_M = 0.10

_POS_IGNORE = (mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
               | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE)
#: POSITION_TARGET_LOCAL_NED.type_mask of a position target (velocity, acceleration, yaw ignored)
POSITION_ONLY = 0x0DF8
#: ... and of "no position target" (the mode holds where the controller is, or flies a mission)
NO_TARGET = POSITION_ONLY | _POS_IGNORE
_REL_FRAMES = {mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
_ABS_FRAMES = {mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT}
_BODY_FRAMES = {mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED}

Ned = tuple[float, float, float]

#: the standard mode (MAV_STANDARD_MODE) each of ours is; the others are custom only
STANDARD = {CustomMode.POSHOLD: mavlink.MAV_STANDARD_MODE_POSITION_HOLD,
            CustomMode.ALT_HOLD: mavlink.MAV_STANDARD_MODE_ALTITUDE_HOLD,
            CustomMode.AUTO: mavlink.MAV_STANDARD_MODE_MISSION}
MODES = sorted(set(CustomMode), key=int)


def available_modes(index: int) -> list:
    """AVAILABLE_MODES for mode ``index`` (1..n), or for every mode (0); [] if there is no such index."""
    if not 0 <= index <= len(MODES):
        return []
    chosen = range(1, len(MODES) + 1) if index == 0 else [index]
    return [MAVLink_available_modes_message(len(MODES), i, STANDARD.get(MODES[i - 1], 0), int(MODES[i - 1]),
                                            0, MODES[i - 1].name) for i in chosen]


class Modes:
    """Mode changes, the GUIDED / SURFACE target, mission pause, RTL.

    Parameters
    ----------
    state : VehicleState
    heartbeat : HeartbeatService
        Announces every mode change.
    mission : MissionService
    home : HomeService
        Frame origin (for global targets) and home (for RTL).
    pose : callable
        ``pose() -> (position NED (3,), quaternion (4,))`` of the plant now.
    surface_depth_m : callable
        The SURFACE_DEPTH parameter, m: shallower than this the vehicle is at the surface.
    time_s : callable
        Simulated time since boot, s (POSITION_TARGET_LOCAL_NED.time_boot_ms, as the telemetry's).
    area : callable, optional
        ``area() -> Area`` (home, MIS_MAX_DIST_M): targets are checked as mission items are
        (:func:`~ruvifist_hil.mission.sanity.check_ned`); None: not checked (sans-IO tests).
    """

    handles = HANDLES

    def __init__(self, state: VehicleState, heartbeat: HeartbeatService, mission: MissionService,
                 home: HomeService, pose: Callable[[], tuple],
                 surface_depth_m: Callable[[], float] = lambda: SURFACE_DEPTH_M,
                 time_s: Callable[[], float] = lambda: 0.0,
                 area: Callable[[], Area] | None = None) -> None:
        self.surface_depth_m = surface_depth_m  # the SURFACE_DEPTH parameter
        self.time_s = time_s
        self.area = area
        self.state = state
        self.heartbeat = heartbeat
        self.mission = mission
        self.home = home
        self.pose = pose
        #: where GUIDED / SURFACE (and ALT_HOLD after SURFACE) fly to, (north, east, down) m
        self.target: Ned | None = None
        heartbeat.mode_request = self.request

    def _here(self) -> Ned:
        p = self.pose()[0]
        return float(p[0]), float(p[1]), float(p[2])

    # ------------------------------------------------------------------ mode changes
    def request(self, base_mode: float, custom_mode: float, peer: Peer | None,
                now: float) -> tuple[int, list[Out]]:
        """SET_MODE / DO_SET_MODE: (MAV_RESULT, messages)."""
        mode = mode_from_request(base_mode, custom_mode)
        if mode is None:
            return mavlink.MAV_RESULT_DENIED, statustext(
                unknown_mode_text(base_mode, custom_mode), mavlink.MAV_SEVERITY_WARNING, peer)
        return self.enter(mode, now)

    def enter(self, mode: CustomMode, now: float, first: int = 0) -> tuple[int, list[Out]]:
        """Switch to ``mode`` as ArduSub does (module docstring); AUTO starts at ``first``
        (0: start or resume)."""
        if mode is CustomMode.AUTO:
            result, outs = self.mission.start(first)
            if result != mavlink.MAV_RESULT_ACCEPTED:
                return result, outs
            self.state.paused = False
            # the MISSION_CURRENT built by start() predates the mode change; the Autopilot
            # broadcasts the current one (ACTIVE) after any change of mode, arming or state
            outs = self.heartbeat.set_mode(mode, now) + [
                o for o in outs if o.msg.get_type() != "MISSION_CURRENT"] + self._set_target(None)
            if not self.state.armed:
                outs += statustext("Mission started while disarmed: thrusters stay at 1500 us until armed",
                                   mavlink.MAV_SEVERITY_NOTICE)
            return result, outs
        changed = mode is not self.state.mode
        outs = self.heartbeat.set_mode(mode, now)
        if changed:
            if mode is CustomMode.GUIDED:
                outs += self._set_target(self._here())  # hold here until a target comes
            elif mode is CustomMode.SURFACE:
                n, e, _ = self._here()
                outs += self._set_target((n, e, 0.0))
            else:
                outs += self._set_target(None)
        return mavlink.MAV_RESULT_ACCEPTED, outs

    def poll(self, now: float) -> list[Out]:
        """SURFACE -> ALT_HOLD at the surface once there (armed, as ArduSub's ``at_surface``)."""
        if self.state.mode is not CustomMode.SURFACE or not self.state.armed:
            return []
        n, e, d = self._here()
        if d > self.surface_depth_m():
            return []
        outs = self.heartbeat.set_mode(CustomMode.ALT_HOLD, now)
        return outs + self._set_target((n, e, 0.0)) + statustext(
            f"Surfaced (depth {d:.2f} m): ALT_HOLD at the surface, as ArduSub")

    def reset(self) -> None:
        """Reboot: no target."""
        self.target = None

    # ------------------------------------------------------------------ targets
    def target_message(self):
        """POSITION_TARGET_LOCAL_NED of the current target (NO_TARGET mask when there is none),
        stamped with the simulated time since boot as every telemetry message is."""
        t = self.target
        n, e, d = t if t is not None else (0.0, 0.0, 0.0)
        return mavlink.MAVLink_position_target_local_ned_message(
            int(self.time_s() * 1000) & 0xFFFFFFFF, mavlink.MAV_FRAME_LOCAL_NED,
            POSITION_ONLY if t is not None else NO_TARGET, n, e, d, 0, 0, 0, 0, 0, 0, 0, 0)

    def _set_target(self, target: Ned | None) -> list[Out]:
        if target == self.target:
            return []
        self.target = target
        return [Out(self.target_message(), None, Scope.ALL)]

    def _global_ned(self, frame: int, lat_deg: float, lon_deg: float, alt_m: float) -> Ned | str:
        """A global position as local NED (current values for what is not given), or why not."""
        here = self._here()
        origin = self.home.origin()
        if frame in _REL_FRAMES:
            down = -alt_m  # relative to the frame origin's altitude (the surface), as missions are
        elif frame in _ABS_FRAMES:
            down = origin.alt_m - alt_m
        else:
            return (f"frame {frame} is not flown (use MAV_FRAME_GLOBAL_RELATIVE_ALT_INT (6) or "
                    "MAV_FRAME_GLOBAL_INT (5))")
        if not math.isfinite(down):
            down = here[2]
        if (lat_deg == 0 and lon_deg == 0) or not (math.isfinite(lat_deg) and math.isfinite(lon_deg)):
            return here[0], here[1], down  # no position given: here (ArduSub's do_nav_wp)
        if not (-90 < lat_deg < 90 and -180 <= lon_deg <= 180):
            return f"latitude {lat_deg:g} / longitude {lon_deg:g} are not a position"
        n, e, _ = origin.to_ned(lat_deg, lon_deg, origin.alt_m)
        return n, e, down

    def out_of_area(self, ned: Ned) -> MissionItemError | None:
        """Why a target at ``ned`` is refused - above the surface, or farther than MIS_MAX_DIST_M
        from home - with the mission upload's code and words (the same decision,
        :meth:`~ruvifist_hil.mission.sanity.Area.check`, of a LOCAL_NED waypoint there); None: fine."""
        if self.area is None:
            return None
        n, e, d = ned
        item = MissionItem(0, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_CMD_NAV_WAYPOINT,
                           x=round(n * LOCAL_SCALE), y=round(e * LOCAL_SCALE), z=d)
        try:
            self.area().check(item)
        except MissionItemError as exc:
            return exc
        return None

    def _fly_to(self, ned: Ned | str, what: str, peer: Peer | None,
                checked: bool = True) -> tuple[bool, list[Out]]:
        if not isinstance(ned, str) and checked and (err := self.out_of_area(ned)) is not None:
            ned = f"{err.reason}; the vehicle keeps its target"
        if isinstance(ned, str):
            return False, statustext(f"{what} refused: {ned}", mavlink.MAV_SEVERITY_WARNING, peer)
        outs = self._set_target(ned)
        if outs:
            outs += statustext(f"GUIDED to north {ned[0]:.2f} m, east {ned[1]:.2f} m, depth {ned[2]:.2f} m")
        return True, outs

    def handle(self, msg, peer: Peer, now: float) -> list[Out]:
        """SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT: a new GUIDED target (position only)."""
        what = msg.get_type()
        if self.state.mode is not CustomMode.GUIDED:
            return statustext(f"{what} ignored: targets are flown in GUIDED only (now "
                              f"{self.state.mode.name})", mavlink.MAV_SEVERITY_WARNING, peer)
        mask = int(msg.type_mask)
        if mask & _POS_IGNORE == _POS_IGNORE:
            return statustext(f"{what} ignored: only position targets are flown (type_mask {mask:#x} "
                              "ignores x, y and z)", mavlink.MAV_SEVERITY_WARNING, peer)
        base = self.target if self.target is not None else self._here()
        if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT:
            ned = self._global_ned(msg.coordinate_frame, msg.lat_int / 1e7, msg.lon_int / 1e7, msg.alt)
        else:
            ned = self._local_ned(msg.coordinate_frame, msg.x, msg.y, msg.z)
        if not isinstance(ned, str):  # axes the mask ignores keep the current target's value
            ned = tuple(base[i] if mask & (1 << i) else ned[i] for i in range(3))
        return self._fly_to(ned, what, peer)[1]

    def _local_ned(self, frame: int, x: float, y: float, z: float) -> Ned | str:
        if not all(math.isfinite(v) for v in (x, y, z)):
            return f"position {x!r}, {y!r}, {z!r} is not a number"
        if frame == mavlink.MAV_FRAME_LOCAL_NED:
            return float(x), float(y), float(z)
        here = self._here()
        if frame == mavlink.MAV_FRAME_LOCAL_OFFSET_NED:
            return here[0] + x, here[1] + y, here[2] + z
        if frame in _BODY_FRAMES:  # offset from here, x forward / y right at the current heading
            yaw = euler(self.pose()[1])[2]
            c, s = math.cos(yaw), math.sin(yaw)
            return here[0] + c * x - s * y, here[1] + s * x + c * y, here[2] + z
        return f"frame {frame} is not flown (use LOCAL_NED 1, LOCAL_OFFSET_NED 7 or BODY_NED 8)"

    def guided_item(self, msg, peer: Peer, now: float) -> list[Out]:
        """MISSION_ITEM(_INT) with ``current`` = 2: ArduPilot's guided waypoint -> MISSION_ACK."""
        ack = mavlink.MAV_MISSION_ACCEPTED
        if self.state.mode is not CustomMode.GUIDED:
            ok, outs = False, statustext("Guided waypoint refused: enter GUIDED first",
                                         mavlink.MAV_SEVERITY_WARNING, peer)
        else:
            scale = 1e7 if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT else 1.0
            ned = self._global_ned(msg.frame, msg.x / scale, msg.y / scale, msg.z)
            if not isinstance(ned, str) and (err := self.out_of_area(ned)) is not None:
                ack = err.result  # the code a mission item there gets (INVALID_PARAM5_X, 6_Y, 7)
            ok, outs = self._fly_to(ned, "Guided waypoint", peer)
        if not ok and ack == mavlink.MAV_MISSION_ACCEPTED:
            ack = mavlink.MAV_MISSION_ERROR
        return [Out(mavlink.MAVLink_mission_ack_message(peer.sysid, peer.compid, ack, 0), peer)] + outs

    # ------------------------------------------------------------------ commands
    def reposition(self, frame: int, is_int: bool, params, peer: Peer, now: float) -> tuple[int, list[Out]]:
        """MAV_CMD_DO_REPOSITION: param2 flags (CHANGE_MODE enters GUIDED), x/y lat/lon
        (COMMAND_INT degE7; COMMAND_LONG degrees, altitude above the frame origin), z altitude."""
        flags = int(params[1]) if math.isfinite(params[1]) else 0
        outs: list[Out] = []
        if self.state.mode is not CustomMode.GUIDED and not flags & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
            return mavlink.MAV_RESULT_DENIED, statustext(
                f"DO_REPOSITION refused in {self.state.mode.name}: enter GUIDED, or set param2 "
                "MAV_DO_REPOSITION_FLAGS_CHANGE_MODE (1)", mavlink.MAV_SEVERITY_WARNING, peer)
        scale = 1e7 if is_int else 1.0
        if not is_int:
            frame = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
        ned = self._global_ned(frame, params[4] / scale, params[5] / scale, params[6])
        if not isinstance(ned, str) and (err := self.out_of_area(ned)) is not None:
            ned = f"{err.reason}; the vehicle keeps its mode and target"
        if isinstance(ned, str):
            return mavlink.MAV_RESULT_DENIED, statustext(f"DO_REPOSITION refused: {ned}",
                                                         mavlink.MAV_SEVERITY_WARNING, peer)
        if self.state.mode is not CustomMode.GUIDED:
            outs += self.enter(CustomMode.GUIDED, now)[1]
        return mavlink.MAV_RESULT_ACCEPTED, outs + self._fly_to(ned, "DO_REPOSITION", peer)[1]

    def return_to_launch(self, peer: Peer, now: float) -> tuple[int, list[Out]]:
        """NAV_RETURN_TO_LAUNCH: GUIDED to home's north/east at the current depth."""
        n, e, _ = self.home.home_ned()
        depth = self._here()[2]
        outs = self.enter(CustomMode.GUIDED, now)[1]
        outs += self._fly_to((n, e, depth), "RTL", peer, checked=False)[1]  # home: never refused
        return mavlink.MAV_RESULT_ACCEPTED, outs + statustext(
            f"RTL: GUIDED to home at the current depth {depth:.2f} m (ArduSub has no RTL mode; "
            "SURFACE there to recover the vehicle)")

    def pause_continue(self, p1: float, peer: Peer, now: float) -> tuple[int, list[Out]]:
        """MAV_CMD_DO_PAUSE_CONTINUE: param1 0 holds the mission where the vehicle is, 1 resumes it."""
        m = self.mission
        if self.state.mode is not CustomMode.AUTO or not m.started or m.complete:
            return mavlink.MAV_RESULT_DENIED, statustext(
                f"DO_PAUSE_CONTINUE: no mission under way (mode {self.state.mode.name}, mission "
                f"{'complete' if m.complete else 'not started' if not m.started else 'paused'}); "
                "enter AUTO to start or resume it", mavlink.MAV_SEVERITY_WARNING, peer)
        if p1 not in (0.0, 1.0):
            return mavlink.MAV_RESULT_DENIED, statustext(
                f"DO_PAUSE_CONTINUE param1 must be 0 (pause) or 1 (continue), got {p1:g}",
                mavlink.MAV_SEVERITY_WARNING, peer)
        pause = p1 == 0.0
        if pause != self.state.paused:
            self.state.paused = pause
            return mavlink.MAV_RESULT_ACCEPTED, statustext(
                f"Mission {'paused at' if pause else 'continues from'} item {m.current}")
        return mavlink.MAV_RESULT_ACCEPTED, []
