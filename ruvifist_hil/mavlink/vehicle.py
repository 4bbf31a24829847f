"""The vehicle's MAVLink face: every microservice behind one sans-IO router.

:class:`Autopilot` owns the vehicle state (arming, mode), the parameters and the mission, routes
each received message to the one service that declares its id (``handles``), applies the
target and signing policies, and decides the ESC outputs:

* disarmed -> every ESC at 1500 µs;
* MANUAL -> the joystick (MANUAL_CONTROL), neutral after its timeout;
* HOLD / AUTO -> the controller's HIL_ACTUATOR_CONTROLS, neutral (failsafe, STATUSTEXT,
  SYS_STATUS motor-output health cleared) once they stop for FS_TIMEOUT.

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
from ruvifist_hil.mavlink.heartbeat import CustomMode, HeartbeatService, VehicleState, heartbeat_message
from ruvifist_hil.mavlink.hil import OPTIONAL_STATE, HilService
from ruvifist_hil.mavlink.manual import ManualControlService
from ruvifist_hil.mavlink.message import COMPONENT_ID, Out, Peer, Scope, addressed_to_us, statustext
from ruvifist_hil.mavlink.mission import MissionService, MissionTimeouts
from ruvifist_hil.mavlink.param import ParamService, ParamStore
from ruvifist_hil.mavlink.telemetry import PlantSnapshot, TelemetryService

NEUTRAL = np.full(8, 1500.0)
REFUSAL_TEXT_PERIOD_S = 5.0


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
                 mission_timeouts: MissionTimeouts = MissionTimeouts()) -> None:
        state_dir = Path(state_dir) if state_dir is not None else None
        self.signing_key = signing_key
        self.state = VehicleState()
        self.params = ParamStore(state_dir / "params.json" if state_dir else None)
        #: MAV_SYS_ID as it was at start (a change applies at the next start, like an autopilot)
        self.system_id = int(self.params["MAV_SYS_ID"])
        self._home: Home | None = None
        self.params.subscribe(self._on_param)
        self.heartbeat = HeartbeatService(self.state)
        self.mission = MissionService(self.state, lambda: self.params["MIS_CAPACITY"],
                                      state_dir / "mission.json" if state_dir else None,
                                      mission_timeouts)
        self.param = ParamService(self.params)
        self.telemetry = TelemetryService(lambda name: self.params[name], self.home)
        self.hil = HilService(self.params, self.home, dt_s)
        self.manual = ManualControlService(tcm, self.params["SIM_VOLTAGE"]) if tcm is not None else None
        self.command = CommandService(self.heartbeat, self.mission, self.produce,
                                      self._set_interval, self._get_interval)
        self.services = [s for s in (self.heartbeat, self.mission, self.param, self.command,
                                     self.telemetry, self.hil, self.manual) if s is not None]
        self.routes: dict[int, object] = {}
        for svc in self.services:
            for mid in svc.handles:
                if mid in self.routes:
                    raise RuntimeError(f"message {mid} claimed by two services")
                self.routes[mid] = svc
        self.snapshot = PlantSnapshot()
        self._refusal_text: dict[tuple, float] = {}
        self._pwm_source = "disarmed"

    # ------------------------------------------------------------------ params
    def home(self) -> Home:
        if self._home is None:
            p = self.params
            self._home = Home(p["HOME_LAT"], p["HOME_LON"], p["HOME_ALT"])
        return self._home

    def _on_param(self, name: str, value: float) -> None:
        if name.startswith("HOME_"):
            self._home = None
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
        before = self._progress_inputs()
        version = self.mission.version
        outs = svc.handle(msg, peer, now)
        if self._progress_inputs() != before and not any(
                o.msg.get_msgId() == mavlink.MAVLINK_MSG_ID_MISSION_CURRENT for o in outs):
            # mission_state follows mode and arming, and the current item may have moved (a
            # MISSION_START at another item while flying): every link, the controller too, hears it
            outs.append(self.mission.current_out())
        if self.mission.version != version:
            outs += self._bump_mission_version()
        return outs

    def _progress_inputs(self) -> tuple:
        """What MISSION_CURRENT (seq, mission_state) and HEARTBEAT depend on (cheaper to compare
        than the message itself, on the per-item path of a mission transfer)."""
        st, m = self.state, self.mission
        return st.armed, st.mode, not m.items, m.started, m.complete, m.current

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
        return self.telemetry.builder.build(msg_id, self.snapshot, self._ctx())

    def home_position_message(self):
        """HOME_POSITION: the origin of the local frame (the HOME_* parameters)."""
        h = self.home()
        return mavlink.MAVLink_home_position_message(
            int(round(h.lat_deg * 1e7)), int(round(h.lon_deg * 1e7)), int(round(h.alt_m * 1000)),
            0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0)

    def _ctx(self) -> dict:
        return {"armed": self.state.armed, "failsafe": self.state.failsafe,
                "mission_current": self.mission.current_message}

    def poll(self, now: float) -> list[Out]:
        """Timers: heartbeat, mission retries, telemetry streams, failsafe."""
        outs = self.heartbeat.poll(now) + self.mission.poll(now)
        outs += self._check_failsafe(now)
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
