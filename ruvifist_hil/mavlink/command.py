"""Command microservice, vehicle side (https://mavlink.io/en/services/command.html).

Every COMMAND_LONG and COMMAND_INT addressed to the vehicle gets exactly one COMMAND_ACK
(resends with a higher ``confirmation`` are executed again, idempotently, and ACKed again).
Handlers return a MAV_RESULT value; unknown commands get ``MAV_RESULT_UNSUPPORTED``.

Supported: COMPONENT_ARM_DISARM, MISSION_START, DO_SET_MODE (ArduSub's modes, see
:mod:`.modes`), DO_SET_MISSION_CURRENT, DO_PAUSE_CONTINUE, DO_REPOSITION, NAV_RETURN_TO_LAUNCH,
DO_SET_HOME, PREFLIGHT_REBOOT_SHUTDOWN, DO_FENCE_ENABLE (parameter FENCE_ENABLE), REQUEST_MESSAGE,
SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL, REQUEST_AUTOPILOT_CAPABILITIES, GET_HOME_POSITION.
DO_SET_MODE also takes PX4's AUTO.MISSION (= AUTO, start or resume), AUTO.LOITER (= POSHOLD)
and AUTO.RTL (= RTL), which MAVSDK sends to any autopilot but ArduPilot.

PREFLIGHT_REBOOT_SHUTDOWN param1 1 reboots the vehicle in the same process after the ACK (state
reset, mission and parameters kept, links kept); refused while armed unless param6 is
ArduPilot's force value 20190226.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.heartbeat import CustomMode, HeartbeatService
from ruvifist_hil.mavlink.message import Out, Peer, statustext
from ruvifist_hil.mavlink.mission import MissionService
from ruvifist_hil.mavlink.modes import MODES, available_modes
from ruvifist_hil.mavlink.spec_messages import AVAILABLE_MODES_ID

if TYPE_CHECKING:
    from ruvifist_hil.mavlink.home import HomeService
    from ruvifist_hil.mavlink.modes import Modes

log = logging.getLogger(__name__)

HANDLES = frozenset({mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_COMMAND_INT})

#: PX4's main mode AUTO and its sub modes MISSION and LOITER (px4_custom_mode.h), as MAVSDK
#: sends them in DO_SET_MODE params 2 and 3 (4 is none of this vehicle's own custom modes)
PX4_MAIN_AUTO, PX4_SUB_LOITER, PX4_SUB_MISSION, PX4_SUB_RTL = 4, 3, 4, 5

CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
                # fence and rally through the mission protocol: QGC's GeoFenceController and
                # RallyPointController transfer them only if these bits are set
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)

#: PREFLIGHT_REBOOT_SHUTDOWN param6 that allows a reboot while armed (ArduPilot's value)
FORCE_REBOOT = 20190226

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


def whole(value: float, low: int, high: int) -> int | None:
    """A command parameter that must be a whole number in [low, high] (an item, a message id),
    or None if it is not (NaN, infinite, fractional, out of range)."""
    if not math.isfinite(value) or value != int(value) or not low <= value <= high:
        return None
    return int(value)


_SEQ_MAX = 2**16 - 1  # mission item numbers and MESSAGE_INTERVAL.message_id are uint16
_MSG_ID_MAX = 2**24 - 1  # MAVLink 2 message ids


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
    modes : Modes
        Mode changes, GUIDED targets, pause, RTL.
    home : HomeService
    """

    handles = HANDLES

    def __init__(self, heartbeat: HeartbeatService, mission: MissionService,
                 produce: Callable[[int], object], set_interval: Callable[[int, float], int],
                 get_interval: Callable[[int], int], modes: "Modes", home: "HomeService") -> None:
        self.heartbeat = heartbeat
        self.mission = mission
        self.produce = produce
        self.set_interval = set_interval
        self.get_interval = get_interval
        self.modes = modes
        self.home = home
        #: set by an accepted PREFLIGHT_REBOOT_SHUTDOWN: the vehicle reboots after sending the ACK
        self.reboot_requested = False
        #: pre-arm check: returns why arming is refused now, or None (the vehicle sets the fence's)
        self.arm_check: Callable[[], str | None] = lambda: None
        #: MAV_CMD_DO_FENCE_ENABLE: ``(param1, peer) -> (MAV_RESULT, outs)`` (the vehicle sets the fence's)
        self.fence_enable: Callable | None = None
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
            mavlink.MAV_CMD_DO_SET_HOME: self._set_home,
            mavlink.MAV_CMD_DO_REPOSITION: self._reposition,
            mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: self._rtl,
            mavlink.MAV_CMD_DO_PAUSE_CONTINUE: self._pause_continue,
            mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: self._reboot,
            mavlink.MAV_CMD_DO_FENCE_ENABLE: self._fence_enable,
        }

    def execute(self, cmd: Command, peer: Peer, now: float) -> tuple[int, list[Out]]:
        """Run a command: (MAV_RESULT, messages to send before the ACK)."""
        fn = self._table.get(cmd.command)
        if fn is None:
            return mavlink.MAV_RESULT_UNSUPPORTED, []
        return fn(cmd, peer, now)

    def handle(self, msg, peer: Peer, now: float) -> list[Out]:
        cmd = command_from_message(msg)
        try:
            result, outs = self.execute(cmd, peer, now)
        except Exception:  # every command gets its ACK, a bug here too
            log.exception("command %d with params %s failed", cmd.command, cmd.params)
            result, outs = mavlink.MAV_RESULT_FAILED, statustext(
                f"Command {cmd.command} failed inside the vehicle (see its log)", mavlink.MAV_SEVERITY_ERROR, peer)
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
        why = self.arm_check() if p1 == 1.0 and not self.heartbeat.state.armed else None
        if why is not None:
            return mavlink.MAV_RESULT_DENIED, statustext(why, mavlink.MAV_SEVERITY_WARNING, peer)
        return mavlink.MAV_RESULT_ACCEPTED, self.heartbeat.set_armed(p1 == 1.0, now)

    def _mission_start(self, cmd: Command, peer: Peer, now: float):
        first = whole(cmd.params[0], 0, _SEQ_MAX)
        if first is None:
            return mavlink.MAV_RESULT_DENIED, statustext(
                f"MISSION_START first item {cmd.params[0]:g} is not an item number", mavlink.MAV_SEVERITY_WARNING, peer)
        return self._start(first, now)

    def _start(self, first: int, now: float):
        return self.modes.enter(CustomMode.AUTO, now, first)

    def _set_mode(self, cmd: Command, peer: Peer, now: float):
        base, custom, sub = whole(cmd.params[0], 0, 255), cmd.params[1], cmd.params[2]
        if base is None or whole(custom, 0, 2**32 - 1) is None:
            return mavlink.MAV_RESULT_DENIED, statustext(
                f"DO_SET_MODE base mode {cmd.params[0]:g} / custom mode {custom:g} are not mode numbers",
                mavlink.MAV_SEVERITY_WARNING, peer)
        if base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and custom == PX4_MAIN_AUTO and sub:
            # MAVSDK speaks PX4's modes to every autopilot but ArduPilot: its start_mission() is
            # AUTO.MISSION (start or resume, as in PX4), its pause_mission() / hold() AUTO.LOITER,
            # its return_to_launch() AUTO.RTL. PX4's main mode AUTO is ArduSub's GUIDED (4); a
            # sub mode (param3) tells them apart.
            if sub == PX4_SUB_MISSION:
                return self._start(0, now)
            if sub == PX4_SUB_LOITER:
                return self.modes.enter(CustomMode.POSHOLD, now)
            if sub == PX4_SUB_RTL:
                return self.modes.return_to_launch(peer, now)
            return mavlink.MAV_RESULT_DENIED, statustext(
                f"DO_SET_MODE: PX4 AUTO sub mode {sub:g} is not flown here (4 MISSION, 3 LOITER, 5 RTL); "
                "ArduSub GUIDED is custom mode 4 with param3 0", mavlink.MAV_SEVERITY_WARNING, peer)
        return self.modes.request(base, custom, peer, now)

    def _set_current(self, cmd: Command, peer: Peer, now: float):
        if cmd.params[0] == -1:  # the spec's "current item unchanged" (we have no mission reset)
            return mavlink.MAV_RESULT_ACCEPTED, [self.mission.current_out(peer)]
        seq = whole(cmd.params[0], 0, _SEQ_MAX)
        if seq is None:
            return mavlink.MAV_RESULT_DENIED, [self.mission.current_out(peer)] + statustext(
                f"DO_SET_MISSION_CURRENT item {cmd.params[0]:g} is not an item number",
                mavlink.MAV_SEVERITY_WARNING, peer)
        return self.mission.set_current(seq, peer)

    def _request_message(self, cmd: Command, peer: Peer, now: float):
        msg_id = whole(cmd.params[0], 0, _MSG_ID_MAX)
        if msg_id == AVAILABLE_MODES_ID:  # param2: the mode's index (1..n), 0 = all
            index = whole(cmd.params[1], 0, 255)
            msgs = available_modes(index) if index is not None else []
            if not msgs:
                return mavlink.MAV_RESULT_DENIED, statustext(
                    f"AVAILABLE_MODES: no mode with index {cmd.params[1]:g} (1 to {len(MODES)}, 0 = all)",
                    mavlink.MAV_SEVERITY_WARNING, peer)
            return mavlink.MAV_RESULT_ACCEPTED, [Out(m, peer) for m in msgs]
        msg = self.produce(msg_id) if msg_id is not None else None
        if msg is None:
            return mavlink.MAV_RESULT_DENIED, statustext(
                f"Message {cmd.params[0]:g} cannot be sent on request", mavlink.MAV_SEVERITY_WARNING, peer)
        return mavlink.MAV_RESULT_ACCEPTED, [Out(msg, peer)]

    def _set_interval(self, cmd: Command, peer: Peer, now: float):
        msg_id, interval = whole(cmd.params[0], 0, _MSG_ID_MAX), cmd.params[1]
        result = self.set_interval(msg_id, interval) if msg_id is not None else mavlink.MAV_RESULT_DENIED
        if result != mavlink.MAV_RESULT_ACCEPTED:
            return result, statustext(f"SET_MESSAGE_INTERVAL: message {cmd.params[0]:g} has no stream here, or "
                                      f"interval {interval:g} us is not possible", mavlink.MAV_SEVERITY_WARNING, peer)
        return result, []

    def _get_interval(self, cmd: Command, peer: Peer, now: float):
        msg_id = whole(cmd.params[0], 0, _SEQ_MAX)  # MESSAGE_INTERVAL carries a 16-bit id
        if msg_id is None:
            return mavlink.MAV_RESULT_DENIED, statustext(
                f"GET_MESSAGE_INTERVAL: {cmd.params[0]:g} is not a message id", mavlink.MAV_SEVERITY_WARNING, peer)
        return mavlink.MAV_RESULT_ACCEPTED, [
            Out(mavlink.MAVLink_message_interval_message(msg_id, int(self.get_interval(msg_id))), peer)]

    def _home_position(self, cmd: Command, peer: Peer, now: float):  # deprecated; QGC still sends it
        return mavlink.MAV_RESULT_ACCEPTED, [Out(self.produce(mavlink.MAVLINK_MSG_ID_HOME_POSITION), peer)]

    def _set_home(self, cmd: Command, peer: Peer, now: float):
        """DO_SET_HOME: param1 1 = here; else params 5-7 (COMMAND_INT x/y degE7), full precision."""
        p = cmd.params
        if p[0] not in (0.0, 1.0):
            return mavlink.MAV_RESULT_DENIED, statustext(
                f"DO_SET_HOME param1 must be 1 (current position) or 0 (the position given), got {p[0]:g}",
                mavlink.MAV_SEVERITY_WARNING, peer)
        scale = 1e7 if cmd.is_int else 1.0
        return self.home.set_home(p[0] == 1.0, p[4] / scale, p[5] / scale, p[6], peer)

    def _reposition(self, cmd: Command, peer: Peer, now: float):
        return self.modes.reposition(cmd.frame, cmd.is_int, cmd.params, peer, now)

    def _rtl(self, cmd: Command, peer: Peer, now: float):
        return self.modes.return_to_launch(peer, now)

    def _pause_continue(self, cmd: Command, peer: Peer, now: float):
        return self.modes.pause_continue(cmd.params[0], peer, now)

    def _reboot(self, cmd: Command, peer: Peer, now: float):
        action = cmd.params[0]
        if action == 0.0:
            return mavlink.MAV_RESULT_ACCEPTED, []  # "do nothing for the autopilot"
        if action != 1.0:
            return mavlink.MAV_RESULT_UNSUPPORTED, statustext(
                f"PREFLIGHT_REBOOT_SHUTDOWN param1 {action:g}: only 1 (reboot) is supported; the sim "
                "process is stopped with Ctrl-C", mavlink.MAV_SEVERITY_WARNING, peer)
        if self.heartbeat.state.armed and cmd.params[5] != FORCE_REBOOT:
            return mavlink.MAV_RESULT_DENIED, statustext(
                "Reboot refused while armed: disarm first (or param6 20190226 to force)",
                mavlink.MAV_SEVERITY_WARNING, peer)
        self.reboot_requested = True
        return mavlink.MAV_RESULT_ACCEPTED, []

    def _fence_enable(self, cmd: Command, peer: Peer, now: float):
        if self.fence_enable is None:
            return mavlink.MAV_RESULT_UNSUPPORTED, []
        return self.fence_enable(cmd.params[0], peer)

    def _capabilities(self, cmd: Command, peer: Peer, now: float):
        return mavlink.MAV_RESULT_ACCEPTED, [Out(autopilot_version_message(), peer)]
