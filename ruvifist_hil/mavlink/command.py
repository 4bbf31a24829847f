"""Command microservice, vehicle side (https://mavlink.io/en/services/command.html).

Every COMMAND_LONG and COMMAND_INT addressed to the vehicle gets exactly one COMMAND_ACK
(resends with a higher ``confirmation`` are executed again, idempotently, and ACKed again).
Handlers return a MAV_RESULT value; unknown commands get ``MAV_RESULT_UNSUPPORTED``.

Supported: COMPONENT_ARM_DISARM, MISSION_START, DO_SET_MODE, DO_SET_MISSION_CURRENT,
REQUEST_MESSAGE, SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL, REQUEST_AUTOPILOT_CAPABILITIES,
GET_HOME_POSITION. DO_SET_MODE also takes PX4's AUTO.MISSION (= MISSION_START from the current
item) and AUTO.LOITER (= HOLD), which MAVSDK sends to any autopilot but ArduPilot.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

from .heartbeat import MODE_HELP, CustomMode, HeartbeatService, mode_from_request
from .message import Out, Peer, statustext
from .mission import MissionService

HANDLES = frozenset({mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_COMMAND_INT})

#: PX4's main mode AUTO and its sub modes MISSION and LOITER (px4_custom_mode.h), as MAVSDK
#: sends them in DO_SET_MODE params 2 and 3 (4 is none of this vehicle's own custom modes)
PX4_MAIN_AUTO, PX4_SUB_LOITER, PX4_SUB_MISSION = 4, 3, 4

CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)

#: flight_sw_version 0.1.0, FIRMWARE_VERSION_TYPE_DEV (major << 24 | minor << 16 | patch << 8 | type)
FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 0


def autopilot_version_message():
    return mavlink.MAVLink_autopilot_version_message(
        CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, b"ruvifist"[:8], bytes(8), bytes(8), 0, 0, 0,
        bytes(18))


@dataclass(frozen=True)
class Command:
    """A command with its seven parameters, whichever message carried it."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    is_int: bool
    frame: int = 0


def command_from_message(msg) -> Command:
    if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_COMMAND_INT:
        return Command(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4,
                                     float(msg.x), float(msg.y), msg.z), True, msg.frame)
    return Command(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5,
                                 msg.param6, msg.param7), False)


class CommandService:
    """Dispatch of COMMAND_LONG / COMMAND_INT to the vehicle's services.

    Parameters
    ----------
    heartbeat : HeartbeatService
        Arming and mode.
    mission : MissionService
    produce : callable
        ``produce(msg_id)`` -> a message for REQUEST_MESSAGE, or None if not available.
    set_interval : callable
        ``set_interval(msg_id, interval_us)`` -> MAV_RESULT (SET_MESSAGE_INTERVAL semantics).
    get_interval : callable
        ``get_interval(msg_id)`` -> interval in µs (-1 = disabled, 0 = not available).
    """

    handles = HANDLES

    def __init__(self, heartbeat: HeartbeatService, mission: MissionService,
                 produce: Callable[[int], object], set_interval: Callable[[int, float], int],
                 get_interval: Callable[[int], int]) -> None:
        self.heartbeat = heartbeat
        self.mission = mission
        self.produce = produce
        self.set_interval = set_interval
        self.get_interval = get_interval
        self._table: dict[int, Callable[[Command, Peer, float], tuple[int, list[Out]]]] = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._arm,
            mavlink.MAV_CMD_MISSION_START: self._mission_start,
            mavlink.MAV_CMD_DO_SET_MODE: self._set_mode,
            mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: self._set_current,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_interval,
            mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_interval,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._capabilities,
            mavlink.MAV_CMD_GET_HOME_POSITION: self._home_position,
        }

    def execute(self, cmd: Command, peer: Peer, now: float) -> tuple[int, list[Out]]:
        """Run a command: (MAV_RESULT, messages to send before the ACK)."""
        fn = self._table.get(cmd.command)
        if fn is None:
            return mavlink.MAV_RESULT_UNSUPPORTED, []
        return fn(cmd, peer, now)

    def handle(self, msg, peer: Peer, now: float) -> list[Out]:
        cmd = command_from_message(msg)
        result, outs = self.execute(cmd, peer, now)
        return outs + [self.ack(cmd.command, result, peer)]

    @staticmethod
    def ack(command: int, result: int, peer: Peer) -> Out:
        return Out(mavlink.MAVLink_command_ack_message(command, result, 0, 0, peer.sysid, peer.compid), peer)

    # ------------------------------------------------------------------ handlers
    def _arm(self, cmd: Command, peer: Peer, now: float):
        p1 = cmd.params[0]
        if p1 not in (0.0, 1.0):
            return mavlink.MAV_RESULT_DENIED, statustext(
                f"ARM_DISARM param1 must be 1 (arm) or 0 (disarm), got {p1:g}",
                mavlink.MAV_SEVERITY_WARNING, peer)
        return mavlink.MAV_RESULT_ACCEPTED, self.heartbeat.set_armed(p1 == 1.0, now)

    def _mission_start(self, cmd: Command, peer: Peer, now: float):
        first = cmd.params[0]
        if first != int(first) or first < 0:
            return mavlink.MAV_RESULT_DENIED, statustext(
                f"MISSION_START first item {first:g} is not an item number", mavlink.MAV_SEVERITY_WARNING, peer)
        return self._start(int(first), now)

    def _start(self, first: int, now: float):
        result, outs = self.mission.start(first)
        if result == mavlink.MAV_RESULT_ACCEPTED:
            # the MISSION_CURRENT built by start() predates the mode change; the Autopilot
            # broadcasts the current one (ACTIVE) after any change of mode, arming or state
            outs = self.heartbeat.set_mode(CustomMode.AUTO, now) + [
                o for o in outs if o.msg.get_type() != "MISSION_CURRENT"]
            if not self.heartbeat.state.armed:
                outs += statustext("Mission started while disarmed: thrusters stay at 1500 us until armed",
                                   mavlink.MAV_SEVERITY_NOTICE)
        return result, outs

    def _set_mode(self, cmd: Command, peer: Peer, now: float):
        base, custom, sub = cmd.params[0], cmd.params[1], cmd.params[2]
        if int(base) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and custom == PX4_MAIN_AUTO:
            # MAVSDK speaks PX4's modes to every autopilot but ArduPilot: its start_mission() is
            # AUTO.MISSION (start or resume, as in PX4), its pause_mission() / hold() AUTO.LOITER
            if sub == PX4_SUB_MISSION:
                return self._start(0, now)
            if sub == PX4_SUB_LOITER:
                return mavlink.MAV_RESULT_ACCEPTED, self.heartbeat.set_mode(CustomMode.HOLD, now)
        mode = mode_from_request(base, custom)
        if mode is None:
            return mavlink.MAV_RESULT_DENIED, statustext(
                f"Mode {cmd.params[1]:g} unknown (base_mode {cmd.params[0]:g}): use custom mode "
                f"{MODE_HELP} with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED",
                mavlink.MAV_SEVERITY_WARNING, peer)
        return mavlink.MAV_RESULT_ACCEPTED, self.heartbeat.set_mode(mode, now)

    def _set_current(self, cmd: Command, peer: Peer, now: float):
        seq = cmd.params[0]
        if seq != int(seq):
            return mavlink.MAV_RESULT_DENIED, statustext(
                f"DO_SET_MISSION_CURRENT item {seq:g} is not an item number", mavlink.MAV_SEVERITY_WARNING, peer)
        return self.mission.set_current(int(seq), peer)

    def _request_message(self, cmd: Command, peer: Peer, now: float):
        msg_id = cmd.params[0]
        msg = self.produce(int(msg_id)) if msg_id == int(msg_id) else None
        if msg is None:
            return mavlink.MAV_RESULT_DENIED, statustext(
                f"Message {msg_id:g} cannot be sent on request", mavlink.MAV_SEVERITY_WARNING, peer)
        return mavlink.MAV_RESULT_ACCEPTED, [Out(msg, peer)]

    def _set_interval(self, cmd: Command, peer: Peer, now: float):
        msg_id, interval = cmd.params[0], cmd.params[1]
        result = self.set_interval(int(msg_id), interval)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            return result, statustext(f"Message {msg_id:g} has no stream, or interval {interval:g} us "
                                      "is invalid", mavlink.MAV_SEVERITY_WARNING, peer)
        return result, []

    def _get_interval(self, cmd: Command, peer: Peer, now: float):
        msg_id = int(cmd.params[0])
        return mavlink.MAV_RESULT_ACCEPTED, [
            Out(mavlink.MAVLink_message_interval_message(msg_id, int(self.get_interval(msg_id))), peer)]

    def _home_position(self, cmd: Command, peer: Peer, now: float):  # deprecated; QGC still sends it
        return mavlink.MAV_RESULT_ACCEPTED, [Out(self.produce(mavlink.MAVLINK_MSG_ID_HOME_POSITION), peer)]

    def _capabilities(self, cmd: Command, peer: Peer, now: float):
        return mavlink.MAV_RESULT_ACCEPTED, [Out(autopilot_version_message(), peer)]
