"""The vehicle's MAVLink face: every microservice behind one sans-IO router.

:class:`Autopilot` owns the vehicle state (arming, mode), the parameters and the mission, routes
each received message to the one service that declares its id (``handles``), applies the
target and signing policies, and decides the ESC outputs:

* disarmed -> every ESC at 1500 µs;
* MANUAL -> the joystick (MANUAL_CONTROL), neutral after its timeout;
* every other mode (ArduSub's AUTO, GUIDED, SURFACE, POSHOLD, ALT_HOLD: :mod:`.modes`) -> the
  controller's HIL_ACTUATOR_CONTROLS, neutral (failsafe, STATUSTEXT, SYS_STATUS motor-output
  health cleared) once they stop for FS_TIMEOUT.

:meth:`Autopilot.reboot` (PREFLIGHT_REBOOT_SHUTDOWN) resets the vehicle's state in place: disarmed,
POSHOLD, mission not started at item 0, home on the frame origin, no target, default telemetry
rates; the mission, fence, rally, parameters, links and the controller's HIL settings are kept.

No sockets and no clock here: ``handle(msg, peer, now)`` and ``poll(now)`` return
:class:`~ruvifist_hil.mavlink.message.Out` values; ``ruvifist_hil/simulator/server.py`` does the I/O.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.geo import Home
from ruvifist_hil.mavlink import signing
from ruvifist_hil.mavlink.command import CommandService, autopilot_version_message
from ruvifist_hil.mavlink.fence import FenceService
from ruvifist_hil.mavlink.ftp import FtpService
from ruvifist_hil.mavlink.heartbeat import CustomMode, HeartbeatService, VehicleState, heartbeat_message
from ruvifist_hil.mavlink.hil import NEUTRAL_US, OPTIONAL_STATE, HilService
from ruvifist_hil.mavlink.home import ORIGIN_IDS, HomeService
from ruvifist_hil.mavlink.manual import ManualControlService
from ruvifist_hil.mavlink.message import COMPONENT_ID, Out, Peer, Scope, addressed_to_us, statustext
from ruvifist_hil.mavlink.mission import MissionService, MissionTimeouts
from ruvifist_hil.mavlink.modes import Modes
from ruvifist_hil.mavlink.param import ParamService, ParamStore
from ruvifist_hil.mavlink.spec_messages import PROTOCOL_VERSION_ID, protocol_version_message
from ruvifist_hil.mavlink.telemetry import PlantSnapshot, TelemetryService

NEUTRAL = np.full(8, NEUTRAL_US)
REFUSAL_TEXT_PERIOD_S = 5.0
_MISSION_ITEMS = (mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT, mavlink.MAVLINK_MSG_ID_MISSION_ITEM)
GUIDED_ITEM = 2  # MISSION_ITEM(_INT).current of ArduPilot's "guided mode waypoint"


class _VehicleMission(MissionService):
    """The mission service, with DO_PAUSE_CONTINUE's pause (VehicleState.paused) reported as
    MISSION_STATE_PAUSED while in AUTO."""

    @property
    def mission_state(self) -> int:
        state = MissionService.mission_state.fget(self)
        if state == mavlink.MISSION_STATE_ACTIVE and self.state.paused:
            return mavlink.MISSION_STATE_PAUSED
        return state


class Autopilot:
    """All services of the simulated vehicle.

    Parameters
    ----------
    state_dir : Path, optional
        Where ``mission.json`` and ``params.json`` persist; None = nothing persists.
    dt_s : float
        Physics step, s (HIL ``time_usec`` = step x dt).
    tcm : array (6, 8), optional
        Thrust configuration matrix, for MANUAL_CONTROL; None disables manual control.
    signing_key : bytes, optional
        32-byte MAVLink 2 signing key; with it, writes must be signed (see :mod:`.signing`).
    mission_timeouts : MissionTimeouts
    """

    def __init__(self, state_dir: Path | None = None, dt_s: float = 0.01, tcm=None,
                 signing_key: bytes | None = None,
                 mission_timeouts: MissionTimeouts = MissionTimeouts(), t200=None) -> None:
        state_dir = Path(state_dir) if state_dir is not None else None
        self.signing_key = signing_key
        self.state = VehicleState()
        self.params = ParamStore(state_dir / "params.json" if state_dir else None)
        #: MAV_SYS_ID as it was at start (a change applies at the next start, like an autopilot)
        self.system_id = int(self.params["MAV_SYS_ID"])
        self.snapshot = PlantSnapshot()
        self.homes = HomeService(self.params, lambda: tuple(map(float, self.snapshot.x[0:3])))
        self.params.subscribe(self._on_param)
        self.heartbeat = HeartbeatService(self.state)
        self.mission = _VehicleMission(self.state, lambda: self.params["MIS_CAPACITY"],
                                      state_dir / "mission.json" if state_dir else None,
                                      mission_timeouts, area=self.homes.area,
                                      on_fence_change=lambda items: self.fence.set_items(items))
        # the fence (stored by the mission service) against the plant's position; FENCE_ACTION
        # switches mode through the vehicle's own mode logic, as a ground station's request would
        self.fence = FenceService(self.home, lambda: self.params["FENCE_ACTION"], lambda: self.state.armed,
                                  self._fence_mode, lambda: self.state.mode,
                                  lambda: self.homes.home_ned()[:2], self.homes.key,
                                  lambda: self.params["FENCE_ENABLE"] == 1,
                                  lambda value: self.params.set("FENCE_ENABLE", value))
        self.fence.set_items(self.mission.fence_items)
        self.param = ParamService(self.params)
        self.telemetry = TelemetryService(lambda name: self.params[name], self.home)
        self.hil = HilService(self.params, self.home, dt_s)
        self.manual = ManualControlService(tcm, self.params["SIM_VOLTAGE"], t200) if tcm is not None else None
        self.modes = Modes(self.state, self.heartbeat, self.mission, self.homes,
                           lambda: (self.snapshot.x[0:3], self.snapshot.x[3:7]),
                           lambda: self.params["SURFACE_DEPTH"], lambda: self.snapshot.t,
                           area=self.homes.area)
        self.command = CommandService(self.heartbeat, self.mission, self.produce,
                                      self._set_interval, self._get_interval, self.modes, self.homes)
        self.command.arm_check = self.fence.arm_refusal  # no arming outside the fence (hold/surface)
        self.command.fence_enable = self.fence.enable_command
        self.ftp = FtpService()
        self.services = [s for s in (self.heartbeat, self.mission, self.param, self.command,
                                     self.telemetry, self.hil, self.manual, self.homes, self.modes,
                                     self.ftp) if s is not None]
        self.routes: dict[int, object] = {}
        for svc in self.services:
            for mid in svc.handles:
                if mid in self.routes:
                    raise RuntimeError(f"message {mid} claimed by two services")
                self.routes[mid] = svc
        self._refusal_text: dict[tuple, float] = {}
        self._pwm_source = "disarmed"

    def _fence_mode(self, *request) -> tuple[int, list[Out]]:
        """FENCE_ACTION's mode change: the heartbeat service's mode logic (MAV_RESULT, outs)."""
        ask = getattr(self.heartbeat, "mode_request", None)
        return ask(*request) if ask is not None else (mavlink.MAV_RESULT_UNSUPPORTED, [])

    # ------------------------------------------------------------------ params
    def home(self) -> Home:
        """The origin of the local frame (HOME_* parameters; see :mod:`.home` for home itself)."""
        return self.homes.origin()

    def _on_param(self, name: str, value: float) -> None:
        if name.startswith("HOME_"):
            self.homes.origin_changed()
        if name == "MIS_MAX_DIST_M":
            self.homes.area_changed()
        if name.startswith("SR_"):
            self.telemetry.rates_changed()
        if name == "SIM_VOLTAGE" and self.manual is not None:
            self.manual.set_voltage(value)

    # ------------------------------------------------------------------ messages
    def handle(self, msg, peer: Peer, now: float) -> list[Out]:
        """Route one received message; returns what to send."""
        svc = self.routes.get(msg.get_msgId())
        if (svc is None or not addressed_to_us(msg, self.system_id)
                or (peer.sysid, peer.compid) == (self.system_id, COMPONENT_ID)):
            return []  # not ours, not for us, or our own frame looped back by a bridge
        if not signing.is_authorised(msg, self.signing_key is not None):
            return self._refuse(msg, peer, now)
        before, home = self._progress_inputs(), self.homes.key()
        version = self.mission.version
        if (msg.get_msgId() in _MISSION_ITEMS and getattr(msg, "current", 0) == GUIDED_ITEM
                and getattr(msg, "mission_type", 0) == mavlink.MAV_MISSION_TYPE_MISSION):
            outs = self.modes.guided_item(msg, peer, now)  # not a mission item: a GUIDED target
        else:
            outs = svc.handle(msg, peer, now)
        if self.command.reboot_requested:  # after its ACK, which is in outs
            outs += self.reboot(now)
        if self.homes.key() != home:
            outs += self._home_changed(home)
        if self._progress_inputs() != before and not any(
                o.msg.get_msgId() == mavlink.MAVLINK_MSG_ID_MISSION_CURRENT for o in outs):
            # mission_state follows mode and arming, and the current item may have moved (a
            # MISSION_START at another item while flying): every link, the controller too, hears it
            outs.append(self.mission.current_out())
        if self.mission.version != version:
            outs += self._bump_mission_version()
        return outs

    def _home_changed(self, before: tuple) -> list[Out]:
        """HOME_POSITION (and, if the frame moved, GPS_GLOBAL_ORIGIN and the HOME_* values) to all."""
        moved = self.homes.key()[0] != before[0]
        outs = [Out(self.param.value_message(self.params.index[n]), None, Scope.ALL)
                for n in ORIGIN_IDS] if moved else []
        return outs + self.homes.broadcast(origin_too=moved)

    def reboot(self, now: float) -> list[Out]:
        """PREFLIGHT_REBOOT_SHUTDOWN, in the same process (see the module docstring)."""
        self.command.reboot_requested = False
        st = self.state
        st.armed, st.mode, st.failsafe, st.paused = False, CustomMode.POSHOLD, False, False
        m = self.mission
        m.current, m.started, m.complete, m.upload = 0, False, False, None
        self.homes.reset()
        self.modes.reset()
        self.fence.reset()  # no breach seen or counted since boot; the fence kept
        self.telemetry.override_us.clear()
        self.telemetry.rates_changed()
        self.heartbeat.peers_seen.clear()
        self._refusal_text.clear()
        return ([Out(heartbeat_message(st), None, Scope.ALL), self.mission.current_out()]
                + self.homes.broadcast(origin_too=True) + [Out(self.modes.target_message(), None, Scope.ALL)]
                + statustext("Rebooted: disarmed, POSHOLD; mission, parameters and links kept",
                             mavlink.MAV_SEVERITY_NOTICE))

    def _progress_inputs(self) -> tuple:
        """What MISSION_CURRENT (seq, mission_state) and HEARTBEAT depend on (cheaper to compare
        than the message itself, on the per-item path of a mission transfer)."""
        st, m = self.state, self.mission
        return st.armed, st.mode, st.paused, not m.items, m.started, m.complete, m.current

    def _bump_mission_version(self) -> list[Out]:
        """MIS_VERSION + 1 after an accepted upload or clear, broadcast as PARAM_VALUE.

        A companion computer following the parameters downloads the mission again: this
        MAVLink version's MISSION_CURRENT has no ``mission_id``, so a new mission with the same
        item count uploaded while the current item is 0 would otherwise look unchanged."""
        value = (int(self.params["MIS_VERSION"]) + 1) % 2**24
        why = self.params.set("MIS_VERSION", value, by_vehicle=True)
        outs = []
        if why is not None:  # params.json not writable: the mission changed all the same
            self.params.values["MIS_VERSION"] = value
            outs = statustext(f"MIS_VERSION {value} not stored: {why}", mavlink.MAV_SEVERITY_WARNING)
        return outs + [Out(self.param.value_message(self.params.index["MIS_VERSION"]), None, Scope.ALL)]

    def _refuse(self, msg, peer: Peer, now: float) -> list[Out]:
        mid = msg.get_msgId()
        why = f"{msg.get_type()} refused: unsigned (signing is on; sign with the vehicle key)"
        key = (peer.link, peer.key, mid)
        text = []
        if now - self._refusal_text.get(key, -1e9) >= REFUSAL_TEXT_PERIOD_S:
            self._refusal_text[key] = now
            text = statustext(why, mavlink.MAV_SEVERITY_WARNING, peer)
        if mid in (mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_COMMAND_INT):
            return text + [CommandService.ack(msg.command, mavlink.MAV_RESULT_DENIED, peer)]
        if mid == mavlink.MAVLINK_MSG_ID_SET_MODE:
            return text + [CommandService.ack(mid, mavlink.MAV_RESULT_DENIED, peer)]
        if mid in (mavlink.MAVLINK_MSG_ID_MISSION_COUNT, mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL):
            return text + [Out(mavlink.MAVLink_mission_ack_message(
                peer.sysid, peer.compid, mavlink.MAV_MISSION_DENIED, getattr(msg, "mission_type", 0)), peer)]
        if mid == mavlink.MAVLINK_MSG_ID_PARAM_SET:
            from ruvifist_hil.mavlink.param import param_id_str
            name = param_id_str(msg.param_id)
            if name in self.params.index:
                return text + [Out(self.param.value_message(self.params.index[name]), peer)]
        return text

    def _set_interval(self, msg_id: int, interval_us: float) -> int:
        """SET_MESSAGE_INTERVAL: ground-station streams, or the HIL state messages."""
        if msg_id in OPTIONAL_STATE:
            return self.hil.set_interval(msg_id, interval_us)
        return self.telemetry.set_interval(msg_id, interval_us)

    def _get_interval(self, msg_id: int) -> int:
        if msg_id in OPTIONAL_STATE:
            return self.hil.get_interval(msg_id)
        return self.telemetry.get_interval(msg_id)

    def produce(self, msg_id: int):
        """A message for REQUEST_MESSAGE, or None."""
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return autopilot_version_message()
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return heartbeat_message(self.state)
        if msg_id == mavlink.MAVLINK_MSG_ID_MISSION_CURRENT:
            return self.mission.current_message()
        if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            return self.home_position_message()
        if msg_id == mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
            return self.homes.origin_message()
        if msg_id == PROTOCOL_VERSION_ID:
            return protocol_version_message()
        if msg_id == mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED:
            return self.modes.target_message()
        return self.telemetry.builder.build(msg_id, self.snapshot, self._ctx())

    def home_position_message(self):
        """HOME_POSITION: home (DO_SET_HOME; until then the frame origin), see :mod:`.home`."""
        return self.homes.home_position_message()

    def _ctx(self) -> dict:
        return {"armed": self.state.armed, "failsafe": self.state.failsafe,
                "fence_present": self.fence.present, "fence_enabled": self.fence.checking,
                "fence_breached": self.fence.breached,
                "mission_current": self.mission.current_message}

    def poll(self, now: float) -> list[Out]:
        """Timers: heartbeat, mission retries, telemetry streams, failsafe."""
        outs = self.heartbeat.poll(now) + self.mission.poll(now)
        mode = self.state.mode
        if self.fence.items:  # (checked every 0.1 s of simulated time; nothing to do without a fence)
            snap = self.snapshot
            outs += self.fence.poll(now, float(snap.x[0]), float(snap.x[1]), snap.t)
        outs += self._check_failsafe(now)
        if mode is CustomMode.SURFACE:
            outs += self.modes.poll(now)  # SURFACE -> ALT_HOLD at the surface
        if self.state.mode is not mode:  # the vehicle changed mode itself (fence action, surfaced)
            outs.append(self.mission.current_out())
        if now >= self.telemetry.next_deadline():  # (the context is built only when a stream is due)
            outs += self.telemetry.poll(now, self.snapshot, self._ctx())
        return outs

    def next_deadline(self) -> float:
        return min(self.heartbeat.next_deadline(), self.mission.next_deadline(),
                   self.telemetry.next_deadline())

    # ------------------------------------------------------------------ outputs
    def _controller_expected(self) -> bool:
        return self.state.armed and self.state.mode is not CustomMode.MANUAL and self.hil.last_rx_s is not None

    def _check_failsafe(self, now: float) -> list[Out]:
        lost = self._controller_expected() and not self.hil.fresh(now, self.params["FS_TIMEOUT"])
        if lost == self.state.failsafe:
            return []
        self.state.failsafe = lost
        if lost:
            return statustext(f"Failsafe: no actuator commands for {self.params['FS_TIMEOUT']:g} s, "
                              "all thrusters at 1500 us", mavlink.MAV_SEVERITY_CRITICAL)
        return statustext("Actuator commands back: failsafe cleared", mavlink.MAV_SEVERITY_NOTICE)

    def output_pwm(self, now: float) -> np.ndarray:
        """ESC commands (µs) to apply now."""
        if not self.state.armed:
            return NEUTRAL.copy()
        if self.state.mode is CustomMode.MANUAL:
            pwm = self.manual.pwm(now) if self.manual is not None else None
            return NEUTRAL.copy() if pwm is None else pwm
        if self.hil.controls_pwm is not None and self.hil.fresh(now, self.params["FS_TIMEOUT"]):
            return self.hil.controls_pwm.copy()
        return NEUTRAL.copy()
