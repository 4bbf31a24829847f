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

    Numbered as ArduSub numbers the modes of the same meaning, so that tools which name modes by
    vehicle type (MAVProxy shows MANUAL / POSHOLD / AUTO for a submarine) show the right names.
    """

    #: follow the mission (entered by MAV_CMD_MISSION_START or DO_SET_MODE)
    AUTO = 3
    #: hold: the controller keeps the current position and depth (ArduSub POSHOLD)
    HOLD = 16
    #: thrusters follow MANUAL_CONTROL (a QGC joystick), neutral when it stops
    MANUAL = 19


MODE_HELP = ", ".join(f"{m.value} {m.name}" for m in sorted(CustomMode, key=int))


@dataclass
class VehicleState:
    """Arming, mode and health, shared by the services."""

    armed: bool = False
    mode: CustomMode = CustomMode.HOLD
    failsafe: bool = False
    booted: bool = True

    @property
    def base_mode(self) -> int:
        bm = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            bm |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode is CustomMode.MANUAL:
            bm |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        elif self.mode is CustomMode.AUTO:
            bm |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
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


class HeartbeatService:
    """Sends HEARTBEAT at 1 Hz; remembers peers' heartbeats; handles legacy SET_MODE."""

    handles = HANDLES

    def __init__(self, state: VehicleState) -> None:
        self.state = state
        self._next_s = 0.0
        self.peers_seen: dict[tuple, float] = {}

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
        mode = mode_from_request(msg.base_mode, msg.custom_mode)
        ack_result = mavlink.MAV_RESULT_ACCEPTED
        outs: list[Out] = []
        if mode is None:
            ack_result = mavlink.MAV_RESULT_DENIED
            outs += statustext(f"Mode {msg.custom_mode} unknown: use {MODE_HELP}",
                               mavlink.MAV_SEVERITY_WARNING, peer)
        else:
            outs += self.set_mode(mode, now)
        # ArduPilot answers SET_MODE with a COMMAND_ACK for command id 11; do the same.
        outs.append(Out(mavlink.MAVLink_command_ack_message(
            mavlink.MAVLINK_MSG_ID_SET_MODE, ack_result, 0, 0, peer.sysid, peer.compid), peer))
        return outs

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
