"""Heartbeat microservice and the vehicle's arming / mode state.

HEARTBEAT at 1 Hz: ``MAV_TYPE_SUBMARINE``, ``MAV_AUTOPILOT_GENERIC`` (a real autopilot value;
claiming ArduPilot or PX4 would make QGC apply their mode tables and item-0-is-home rules,
which this vehicle does not follow), ``base_mode`` with ``CUSTOM_MODE_ENABLED`` and the armed
flag, ``custom_mode`` one of :class:`CustomMode`, and ``system_status``.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.message import Out, Peer, Scope, statustext

HANDLES = frozenset({mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_SET_MODE})

HEARTBEAT_PERIOD_S = 1.0


class CustomMode(enum.IntEnum):
    """``HEARTBEAT.custom_mode`` / ``DO_SET_MODE`` param2 values of the RUVIFIST vehicle.

    ArduSub's numbers and meanings (ArduPilot ``ArduSub/mode.h``), so that MAVProxy and QGC, which
    name a submarine's modes the ArduSub way, show and send the right ones. What each mode does
    here is in :mod:`ruvifist_hil.mavlink.modes`; ArduSub's other modes are :data:`OTHER_ARDUSUB_MODES`.
    """

    #: hold depth (and, with no pilot input, position, as POSHOLD)
    ALT_HOLD = 2
    #: fly the mission: entering it starts or resumes the mission (``mode_auto.cpp``)
    AUTO = 3
    #: fly to the target of SET_POSITION_TARGET_* / DO_REPOSITION, hold there
    GUIDED = 4
    #: rise to the surface, then ALT_HOLD there (``mode_surface.cpp``)
    SURFACE = 9
    #: hold position and depth
    POSHOLD = 16
    HOLD = 16  # (the name this vehicle used before it followed ArduSub: an alias of POSHOLD)
    #: thrusters follow MANUAL_CONTROL (a QGC joystick), neutral when it stops
    MANUAL = 19


#: ArduSub modes this vehicle does not fly (refused with DENIED and a STATUSTEXT naming the others)
OTHER_ARDUSUB_MODES = {0: "STABILIZE", 1: "ACRO", 7: "CIRCLE", 20: "MOTOR_DETECT"}

MODE_HELP = ", ".join(f"{m.value} {m.name}" for m in sorted(set(CustomMode), key=int))


@dataclass
class VehicleState:
    """Arming, mode and health, shared by the services."""

    armed: bool = False
    mode: CustomMode = CustomMode.HOLD
    failsafe: bool = False
    booted: bool = True
    #: the mission is held by DO_PAUSE_CONTINUE (in AUTO: MISSION_CURRENT says PAUSED)
    paused: bool = False

    @property
    def base_mode(self) -> int:
        bm = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            bm |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode is CustomMode.MANUAL:
            bm |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        elif self.mode is CustomMode.AUTO:
            bm |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        elif self.mode is CustomMode.GUIDED:
            bm |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        else:
            bm |= mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        return bm

    @property
    def system_status(self) -> int:
        if not self.booted:
            return mavlink.MAV_STATE_BOOT
        if self.failsafe:
            return mavlink.MAV_STATE_CRITICAL
        return mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY


def heartbeat_message(state: VehicleState) -> mavlink.MAVLink_heartbeat_message:
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_GENERIC, state.base_mode,
        int(state.mode), state.system_status, 3)


def mode_from_request(base_mode: int, custom_mode: int) -> CustomMode | None:
    """The custom mode a SET_MODE / DO_SET_MODE asks for, or None if it is not one of ours."""
    if not int(base_mode) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return None
    try:
        return CustomMode(int(custom_mode))
    except ValueError:
        return None


def unknown_mode_text(base_mode: float, custom_mode: float) -> str:
    """Why a mode request is refused, and which modes exist."""
    try:
        name = OTHER_ARDUSUB_MODES.get(int(custom_mode))
    except (ValueError, OverflowError):
        name = None
    if not int(base_mode) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        what = f"base_mode {base_mode:g} without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED"
    elif name is not None:
        what = f"ArduSub mode {name} ({custom_mode:g}) is not flown by this vehicle"
    else:
        what = f"mode {custom_mode:g} does not exist"
    return f"Mode refused: {what}. Modes: {MODE_HELP}"


class HeartbeatService:
    """Sends HEARTBEAT at 1 Hz; remembers peers' heartbeats; handles legacy SET_MODE."""

    handles = HANDLES

    def __init__(self, state: VehicleState) -> None:
        self.state = state
        self._next_s = 0.0
        self.peers_seen: dict[tuple, float] = {}
        #: ``(base_mode, custom_mode, peer, now) -> (MAV_RESULT, outs)`` for SET_MODE; the vehicle
        #: installs its mode logic (:class:`~ruvifist_hil.mavlink.modes.Modes`) here
        self.mode_request = self.request_mode

    def handle(self, msg, peer: Peer, now: float) -> list[Out]:
        if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            key = (peer.link, peer.key, peer.sysid, peer.compid)
            new = key not in self.peers_seen
            if new and len(self.peers_seen) > 1024:  # many short-lived UDP ports: forget old ones
                self.peers_seen.clear()
            self.peers_seen[key] = now
            # a newcomer hears us at once, not at the next 1 Hz beat: a controller (or a ground
            # station) waiting for our HEARTBEAT before it starts would otherwise lose up to 1 s
            return [Out(heartbeat_message(self.state), peer)] if new else []
        # SET_MODE (deprecated but still sent by MAVProxy's `mode` and older GCS)
        ack_result, outs = self.mode_request(msg.base_mode, msg.custom_mode, peer, now)
        # ArduPilot answers SET_MODE with a COMMAND_ACK for command id 11; do the same.
        outs.append(Out(mavlink.MAVLink_command_ack_message(
            mavlink.MAVLINK_MSG_ID_SET_MODE, ack_result, 0, 0, peer.sysid, peer.compid), peer))
        return outs

    def request_mode(self, base_mode: float, custom_mode: float, peer: Peer | None,
                     now: float) -> tuple[int, list[Out]]:
        """A mode asked for by SET_MODE or DO_SET_MODE: (MAV_RESULT, messages). The vehicle
        replaces this with its mode logic (:class:`~ruvifist_hil.mavlink.modes.Modes`)."""
        mode = mode_from_request(base_mode, custom_mode)
        if mode is None:
            return mavlink.MAV_RESULT_DENIED, statustext(
                unknown_mode_text(base_mode, custom_mode), mavlink.MAV_SEVERITY_WARNING, peer)
        return mavlink.MAV_RESULT_ACCEPTED, self.set_mode(mode, now)

    def set_mode(self, mode: CustomMode, now: float) -> list[Out]:
        """Switch mode; the new HEARTBEAT goes out at once so every GCS sees it."""
        if mode is self.state.mode:
            return []
        self.state.mode = mode
        self._next_s = now + HEARTBEAT_PERIOD_S
        return [Out(heartbeat_message(self.state))] + statustext(f"Mode {mode.name}")

    def set_armed(self, armed: bool, now: float) -> list[Out]:
        if armed == self.state.armed:
            return []
        self.state.armed = armed
        self._next_s = now + HEARTBEAT_PERIOD_S
        return [Out(heartbeat_message(self.state))] + statustext(
            "Armed" if armed else "Disarmed: all thrusters at 1500 us")

    def poll(self, now: float) -> list[Out]:
        if now < self._next_s:
            return []
        nxt = self._next_s + HEARTBEAT_PERIOD_S
        self._next_s = nxt if nxt > now else now + HEARTBEAT_PERIOD_S
        return [Out(heartbeat_message(self.state), None, Scope.ALL)]

    def next_deadline(self) -> float:
        return self._next_s
