"""The controller process's logic, sans-IO: MAVLink messages in, MAVLink messages out.

It behaves like a companion computer of the vehicle (component ``MAV_COMP_ID_ONBOARD_COMPUTER``,
the vehicle's own system id):

* waits for an autopilot's HEARTBEAT - the first one heard (a HEARTBEAT whose MAV_TYPE is not a
  ground station or an onboard controller, and whose autopilot is not MAV_AUTOPILOT_INVALID), or
  the one of system ``target_system`` - and from then on talks to that system and component only,
  sending as that system id; reads its parameters (home position and the controller
  tunables of :mod:`ruvifist_hil.control.params`) and follows their PARAM_VALUE broadcasts, so a
  ground station's PARAM_SET takes effect at the next step;
* downloads the mission with the mission protocol at connect, and again when MISSION_CURRENT
  shows another item count, a reset to item 0 (a new upload), or a mission start, and when the
  vehicle's MIS_VERSION parameter changes (every accepted upload, also one of the same count);
* on every state (ODOMETRY of step k, ``time_usec`` = k dt) answers one HIL_ACTUATOR_CONTROLS
  with the same ``time_usec``: neutral while disarmed or in MANUAL, the mission controller
  (:class:`~ruvifist_hil.control.controller.Controller`, unchanged from the offline run) in AUTO while the
  mission is active, and otherwise the same controller on a one-point path (ArduSub's modes, see
  :mod:`ruvifist_hil.mavlink.modes`): to the vehicle's position target (POSITION_TARGET_LOCAL_NED,
  broadcast on every change and asked for after a mode change) in GUIDED, SURFACE and ALT_HOLD
  after SURFACE; to the surface above where SURFACE began until that target is heard; station
  keeping at the point where it stopped otherwise (POSHOLD, ALT_HOLD, mission paused, or at the
  last waypoint once complete). ``mode`` carries what the command was computed for (SAFETY_ARMED,
  AUTO_ENABLED): a lockstep sim steps only on a command that matches its own state, so a run does
  not depend on how fast the ground station clicks;
* takes the frame origin from the HOME_* parameters, refined by GPS_GLOBAL_ORIGIN (degE7, asked
  for at connect and broadcast on change) where the vehicle holds a value float32 cannot carry:
  the vehicle keeps the origin at full precision;
* reports each waypoint reached with MISSION_ITEM_REACHED (repeated until the vehicle's
  MISSION_CURRENT moves past it); the vehicle broadcasts it and MISSION_CURRENT to ground
  stations, and a restarted controller resumes from the vehicle's MISSION_CURRENT;
* commands neutral when states stop arriving for ``state_timeout_s``;
* tells its operator (``on_event``) what changes: the vehicle found, armed or disarmed and its
  mode, lost (no HEARTBEAT for :data:`VEHICLE_LOST_S`) and back - then asked for its origin, home
  and parameters again, as a restarted vehicle needs -, the mission downloaded.
"""
from __future__ import annotations

import math
import struct

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission import budget as mission_budget
from ruvifist_hil.control.allocation import PwmMap
from ruvifist_hil.control.controller import D, DEFAULT_PARAMS, Controller
from ruvifist_hil.control.params import BY_ID
from ruvifist_hil.mission.geo import Home
from ruvifist_hil.control.guidance.path import DEFAULT_ACCEPTANCE_M, Path, path_from_mission
from ruvifist_hil.mavlink.heartbeat import CustomMode
from ruvifist_hil.mavlink.hil import NEUTRAL_US, controls_from_pwm  # the HIL wire mapping, one place
from ruvifist_hil.mission.items import MissionItemError, same_mission
from ruvifist_hil.mavlink.mission_client import Download
from ruvifist_hil.companion.record import Record

#: the node's own system id until it has found its vehicle (then: the vehicle's, as a companion
#: computer's is); its HEARTBEAT goes out before, so that a vehicle waiting for it learns its address
DEFAULT_SYSTEM_ID = 1
#: HEARTBEAT types that are not a vehicle's autopilot: ground stations, companion computers
NOT_A_VEHICLE = frozenset({mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER})
HOME_IDS = ("HOME_LAT", "HOME_LON", "HOME_ALT")
AUTO_MODE = int(CustomMode.AUTO)
MANUAL_MODE = int(CustomMode.MANUAL)
SURFACE_MODE = int(CustomMode.SURFACE)
#: modes in which the vehicle may publish a position target to fly to
TARGET_MODES = frozenset({int(CustomMode.GUIDED), SURFACE_MODE, int(CustomMode.ALT_HOLD), int(CustomMode.POSHOLD)})
#: POSITION_TARGET_LOCAL_NED.type_mask bits x, y, z ignored: no position target
_POS_IGNORE = 0x7
TARGET_POLL_S = 1.0  # after a mode change, the target is asked for this often until it is heard
ARMED_FLAG = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
AUTO_FLAG = mavlink.MAV_MODE_FLAG_AUTO_ENABLED
HOLD_RADIUS_M = 0.3
DOWNLOAD_BACKOFF_S = 5.0  # after a failed mission download, before the next try
CURRENT_POLL_S = 2.0  # MISSION_CURRENT is asked for this often (a lost broadcast heals)
INTERVAL_RETRY_S = 1.0  # SET_MESSAGE_INTERVAL is sent again until the vehicle answers it
#: no HEARTBEAT for this long (the vehicle sends one a second): the vehicle is lost (MAVSDK: 3 s)
VEHICLE_LOST_S = 3.0


def _same_f32(a: float, b: float) -> bool:
    """Equal once rounded to float32 (what PARAM_VALUE carries); NaN equals NaN."""
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return struct.pack("<f", a) == struct.pack("<f", b)


def _mode_name(custom_mode: int) -> str:
    """ArduSub's name of a HEARTBEAT custom_mode, or the number."""
    try:
        return CustomMode(custom_mode).name
    except ValueError:
        return str(custom_mode)


def _has_rtl(items) -> bool:
    return any(it.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH for it in items)


def _state_values(msg) -> list[float]:
    """Plant state ``[x y z, q, u v w, p q r]`` from ODOMETRY (LOCAL_NED position, BODY_FRD velocity)."""
    return [msg.x, msg.y, msg.z, *msg.q, msg.vx, msg.vy, msg.vz, msg.rollspeed, msg.pitchspeed, msg.yawspeed]


class CompanionNode:
    """Sans-IO controller process.

    Parameters
    ----------
    vehicle : sim.Vehicle
        The controller's knowledge of the vehicle: TCM, T200 table, supply voltage.
    lockstep : bool
        Ask the sim for lockstep (HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP).
    params : dict, optional
        Controller parameter overrides applied before the vehicle's values arrive.
    state_timeout_s : float
        Command neutral when no state arrived for this long.
    allocation : {"bounded", "pinv"}
    record : bool or callable
        Keep what was flown for the CSV, plots and metrics: True in memory (:class:`.Record`),
        or a factory of records (``lambda: StreamRecord(path)``), called anew for each mission.
    t_max_s : float, optional
        Time budget of a mission, simulated s from its first step; None: no budget, "auto": the
        default of :mod:`~ruvifist_hil.mission.budget` from where the vehicle starts it. Past it
        :attr:`finished` holds the reason (which waypoint, how far left) and the node commands
        neutral; the process then ends.
    hil_state : {"odometry", "all"}
        "odometry": this controller flies on ODOMETRY alone, so it asks the vehicle (when found)
        to stop HIL_STATE_QUATERNION and HIL_SENSOR (SET_MESSAGE_INTERVAL -1); "all" asks for
        them at every step (0), undoing an earlier controller's request.
    on_event : callable, optional
        ``on_event(text)`` for each event worth telling the operator (also kept in ``events``).
    target_system : int, optional
        The vehicle's system id (MAV_SYS_ID): only its autopilot is flown. None: the first
        autopilot heard.
    """

    def __init__(self, vehicle, lockstep: bool = True, params: dict | None = None,
                 state_timeout_s: float = 0.5, allocation: str = "bounded",
                 record=False, on_event=None, hil_state: str = "odometry",
                 t_max_s: float | str | None = None, target_system: int | None = None) -> None:
        if hil_state not in ("odometry", "all"):
            raise ValueError(f"hil_state must be 'odometry' or 'all', not {hil_state!r}")
        if target_system is not None and not 1 <= target_system <= 255:
            raise ValueError(f"target_system must be a MAVLink system id, 1 to 255, not {target_system!r}")
        self.vehicle = vehicle
        self.target_system = target_system
        #: (system, component) of the vehicle's autopilot once its HEARTBEAT was heard, else None
        self.target: tuple[int, int] | None = None
        self._ignored: set[int] = set()  # systems heard that are not target_system
        self.hil_state = hil_state
        self.lockstep = lockstep
        self.allocation = allocation
        self.state_timeout_s = state_timeout_s
        self.pwm_map = PwmMap.from_t200(vehicle.t200, vehicle.voltage_v)
        self.overrides = dict(params or {})
        self.tunables: dict[str, float] = {}  # controller param name -> value from the vehicle
        self.wp_speed = 0.0  # the vehicle's WP_SPEED: the mission's cruise speed cap, m/s (0: none)
        self.wp_accept_rad = DEFAULT_ACCEPTANCE_M  # the vehicle's WP_ACCEPT_RAD: radius of items without one
        self.home_values: dict[str, float] = {}
        self.origin: tuple[float, float, float] | None = None  # GPS_GLOBAL_ORIGIN (deg, deg, m), once heard
        #: the vehicle's position target (north, east, down) for the current mode, None: none;
        #: ``target_known`` False until the vehicle said it for the current mode
        self.vehicle_target: tuple[float, float, float] | None = None
        self.target_known = False
        self._next_target_request = 0.0
        self._hold_setpoint: tuple | None = None  # what hold_ctl was built for
        self.mission_version: int | None = None  # the vehicle's MIS_VERSION parameter
        self.connected = False
        self.lost = False  # connected, but no HEARTBEAT for VEHICLE_LOST_S
        self._last_heartbeat_rx = -math.inf
        self.armed = False
        self.custom_mode: int | None = None
        self.mission_seq: int | None = None
        self.mission_total: int | None = None
        self.mission_state: int | None = None
        self.mission_items: list | None = None
        self._path_home: tuple | None = None  # (origin, home) the mission's path was built with
        #: home (HOME_POSITION x, y: north, east of the origin), where NAV_RETURN_TO_LAUNCH goes
        self.home_ned: tuple[float, float] | None = None
        self.mission_path: Path | None = None
        self.mission_ctl: Controller | None = None
        self.hold_ctl: Controller | None = None
        self.download: Download | None = None
        self.download_wanted = False
        self.pending_reached: dict[int, float] = {}
        self.last_state_rx: float | None = None
        self.last_time_usec = 0
        self.steps = 0
        self._new_record = (record if callable(record) else Record) if record else None
        self.record = self._new_record() if self._new_record else None
        self.t_max_s = t_max_s
        self._budget: tuple[float, float] | None = None  # (t of the mission's first step, budget s)
        self.finished: str | None = None  # why this node stopped flying (budget), else None
        self.events: list[str] = []
        self.on_event = on_event
        self._adopted_seq: int | None = None
        self._next_heartbeat = 0.0
        self._next_param_request = 0.0
        self._neutral_sent_at = -math.inf
        self._download_not_before = -math.inf
        self._next_current_request = 0.0
        self._interval_retry_at = math.inf  # when to ask again for the HIL message intervals
        self._reported: set[int] = set()  # items reported reached in this mission
        self._bad_state_noted = False
        self._last_key: tuple | None = None  # the state last answered, and the answer
        self._last_answer: list = []
        self._warm_up()

    def _warm_up(self) -> None:
        """Compile (or load) the controller's kernels now, not at the first armed step."""
        ctl = self._new_controller(self._hold_path((0.0, 0.0, 1.0)))
        x = np.zeros(13)
        x[3] = 1.0
        ctl.step(0.0, x)

    # ------------------------------------------------------------------ inputs
    @property
    def system_id(self) -> int:
        """The system id this node sends as: its vehicle's (a companion computer shares it)."""
        if self.target is not None:
            return self.target[0]
        return self.target_system if self.target_system is not None else DEFAULT_SYSTEM_ID

    def handle(self, msg, now: float) -> list:
        """One received message; returns the messages to send."""
        if (msg.get_srcSystem(), msg.get_srcComponent()) != self.target and not self._adopt(msg):
            return []
        out = self.download.handle(msg, now) if self.download is not None else []
        mtype = msg.get_type()
        if mtype == "ODOMETRY":
            return out + self._on_state(msg, now)
        if mtype == "HEARTBEAT":
            silent_s, self._last_heartbeat_rx = now - self._last_heartbeat_rx, now
            if not self.connected or self.lost:  # found, or back (perhaps restarted): ask anew
                if self.lost:
                    self._note(f"vehicle back after {silent_s:.1f} s without HEARTBEAT")
                else:
                    self._note(f"vehicle found: system {self.target[0]}, component {self.target[1]}")
                self.connected, self.lost = True, False
                out += ([self._request(mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN),
                         self._request(mavlink.MAVLINK_MSG_ID_HOME_POSITION)] + self._request_params(now)
                        + self._unsubscribe(now) + self.poll(now))
            armed = bool(msg.base_mode & ARMED_FLAG)
            if armed != self.armed or msg.custom_mode != self.custom_mode:
                self._note(f"vehicle {'armed' if armed else 'disarmed'}, mode {_mode_name(msg.custom_mode)}")
            self.armed = armed
            if msg.custom_mode != self.custom_mode:  # the target (if any) belongs to the old mode
                self.vehicle_target, self.target_known = None, False
                self._next_target_request = now
            self.custom_mode = msg.custom_mode
        elif mtype == "POSITION_TARGET_LOCAL_NED":
            self.target_known = True
            self.vehicle_target = (None if msg.type_mask & _POS_IGNORE == _POS_IGNORE
                                   else (float(msg.x), float(msg.y), float(msg.z)))
        elif mtype == "GPS_GLOBAL_ORIGIN":
            self._on_origin(msg)
        elif mtype == "HOME_POSITION":
            home_ned = (float(msg.x), float(msg.y))
            if home_ned != self.home_ned:
                self.home_ned = home_ned
                if _has_rtl(self.mission_items or ()):
                    self.download_wanted = True  # the mission's RTL goes somewhere else now
        elif mtype == "MISSION_CURRENT":
            out += self._on_mission_current(msg, now)
        elif mtype == "COMMAND_ACK" and msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._interval_retry_at = math.inf  # answered (accepted or not): nothing to repeat
        elif mtype == "PARAM_VALUE":
            self._on_param(msg.param_id, msg.param_value)
        if self.download is not None and (self.download.done or self.download.error):
            self._finish_download()
        if self.download_wanted and self.download is None and self.home is not None:
            out += self._start_download(now)
        return out

    def _adopt(self, msg) -> bool:
        """Before a vehicle is found: True (and :attr:`target` set) for the HEARTBEAT of an
        autopilot - the first heard, or target_system's; everything else is ignored."""
        if (self.target is not None or msg.get_type() != "HEARTBEAT" or msg.type in NOT_A_VEHICLE
                or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID):
            return False
        sysid = msg.get_srcSystem()
        if self.target_system is not None and sysid != self.target_system:
            if sysid not in self._ignored:
                self._ignored.add(sysid)
                self._note(f"vehicle {sysid} ignored: waiting for system {self.target_system} (--target-system)")
            return False
        self.target = (sysid, msg.get_srcComponent())
        return True

    def lost_due(self, now: float) -> bool:
        """True if :meth:`poll` at ``now`` would call the vehicle lost (read what is waiting first)."""
        return self.connected and not self.lost and now - self._last_heartbeat_rx > VEHICLE_LOST_S

    def poll(self, now: float) -> list:
        out = []
        if self.lost_due(now):
            self.lost = True
            self._note(f"vehicle lost: no HEARTBEAT for {VEHICLE_LOST_S:g} s; waiting for it"
                       + (" (commanding neutral while its states are missing)" if self.last_state_rx is not None else ""))
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + 1.0
            out.append(mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                mavlink.MAV_STATE_ACTIVE, 3))
        if self.connected and now >= self._interval_retry_at:  # the request or its answer was lost
            out += self._unsubscribe(now)
        if self.connected and now >= self._next_param_request and self._missing_params():
            out += self._request_params(now)
        if (self.connected and not self.target_known and self.custom_mode in TARGET_MODES
                and now >= self._next_target_request):
            self._next_target_request = now + TARGET_POLL_S
            out.append(self._request(mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED))
        if self.connected and now >= self._next_current_request:
            # The vehicle broadcasts MISSION_CURRENT on changes (which UDP may lose) and streams
            # it to ground stations only: ask for it, often until we know it, then every 2 s.
            self._next_current_request = now + (1.0 if self.mission_state is None else CURRENT_POLL_S)
            out.append(mavlink.MAVLink_command_long_message(
                *self.target, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                mavlink.MAVLINK_MSG_ID_MISSION_CURRENT, 0, 0, 0, 0, 0, 0))
            if self.mission_version is not None:  # (a vehicle from before MIS_VERSION has none)
                out.append(mavlink.MAVLink_param_request_read_message(*self.target, b"MIS_VERSION", -1))
        if self.download is not None:
            out += self.download.poll(now)
            if self.download.error:
                self._finish_download()
                self._download_not_before = now + DOWNLOAD_BACKOFF_S
        if (self.download_wanted and self.download is None and self.home is not None
                and now >= self._download_not_before):
            out += self._start_download(now)
        for seq, due in list(self.pending_reached.items()):
            if now >= due:
                self.pending_reached[seq] = now + 0.5
                out.append(mavlink.MAVLink_mission_item_reached_message(seq))
        stale = self.last_state_rx is not None and now - self.last_state_rx > self.state_timeout_s
        if stale and now - self._neutral_sent_at >= 0.1:
            self._neutral_sent_at = now
            out.append(self._actuators(self.last_time_usec, np.full(8, NEUTRAL_US), 0))
        return out

    def _request(self, msg_id: int):
        return mavlink.MAVLink_command_long_message(*self.target, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                                    msg_id, 0, 0, 0, 0, 0, 0)

    def _unsubscribe(self, now: float) -> list:
        """Ask the vehicle to stop the HIL messages this controller does not read (it saves the
        sim building and both sides parsing them every step; if the vehicle refuses or the
        request is lost, the transport drops them unparsed anyway, see ``SkipUnused``). With
        ``hil_state="all"``: ask for them every step (0, the default), whatever an earlier
        controller asked - the setting is the vehicle's, for all its controller links."""
        interval = 0 if self.hil_state == "all" else -1
        self._interval_retry_at = now + INTERVAL_RETRY_S  # until the vehicle answers (UDP, serial)
        return [mavlink.MAVLink_command_long_message(*self.target, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                     msg_id, interval, 0, 0, 0, 0, 0)
                for msg_id in (mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, mavlink.MAVLINK_MSG_ID_HIL_SENSOR)]

    def next_deadline(self) -> float:
        d = min(self._next_heartbeat, self.download.next_deadline() if self.download else math.inf,
                min(self.pending_reached.values(), default=math.inf), self._interval_retry_at)
        if self.connected and not self.lost:
            d = min(d, self._last_heartbeat_rx + VEHICLE_LOST_S)
        if self.last_state_rx is not None:
            d = min(d, self.last_state_rx + self.state_timeout_s)
        return d

    # ------------------------------------------------------------------ params
    @property
    def home(self) -> Home | None:
        """The origin of the vehicle's local frame, exactly as the vehicle has it: the HOME_*
        parameters (float32 on the wire), each replaced by GPS_GLOBAL_ORIGIN's value (degE7, mm)
        where that is not the parameter's own rounding - the vehicle then holds a value the
        float32 cannot carry (SET_GPS_GLOBAL_ORIGIN, or a default such as 43.768)."""
        if not all(k in self.home_values for k in HOME_IDS):
            return None
        values = [self.home_values[k] for k in HOME_IDS]
        if self.origin is not None:
            for i, (exact, scale) in enumerate(zip(self.origin, (1e7, 1e7, 1e3))):
                if round(values[i] * scale) != round(exact * scale):
                    values[i] = exact
        return Home(*values)

    def _on_origin(self, msg) -> None:
        old = self.home
        lat, lon, alt = msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0
        try:
            Home(lat, lon, alt)
        except ValueError as exc:
            self._note(f"vehicle origin ignored: {exc}")
            return
        self.origin = (lat, lon, alt)
        if old is not None and self.home != old:
            self.download_wanted = True  # global items move with the origin

    def _missing_params(self) -> bool:
        """Home's parameters not all heard yet (asked every poll: no Home built here)."""
        values = self.home_values
        return not all(k in values for k in HOME_IDS)

    def _request_params(self, now: float) -> list:
        self._next_param_request = now + 1.0
        return [mavlink.MAVLink_param_request_list_message(*self.target)]

    def _on_param(self, param_id, value: float) -> None:
        name = param_id.decode() if isinstance(param_id, bytes) else str(param_id)
        name = name.rstrip("\x00")
        if name == "MIS_VERSION":  # +1 at every accepted upload or clear, also of the same count
            version = int(value)
            if self.mission_version is not None and version != self.mission_version:
                self.download_wanted = True
            self.mission_version = version
            return
        if name in ("WP_SPEED", "WP_ACCEPT_RAD"):  # what the path is built with: built anew with it
            attr = "wp_speed" if name == "WP_SPEED" else "wp_accept_rad"
            if not _same_f32(getattr(self, attr), float(value)):
                setattr(self, attr, float(value))
                if self.mission_items is not None:
                    self.download_wanted = True
            return
        if name in HOME_IDS:
            old = self.home
            self.home_values[name] = float(value)
            try:
                self.home
            except ValueError as exc:
                del self.home_values[name]
                self._note(f"vehicle home ignored: {exc}")
                return
            if old is not None and self.home != old:
                self.download_wanted = True  # global items move with home
            elif old is None and self.home is not None:
                self.download_wanted = True
            return
        spec = BY_ID.get(name)
        if spec is None:
            return
        v = spec.to_controller(float(value))
        mine = self.tunables.get(spec.name, self.overrides.get(spec.name, DEFAULT_PARAMS[spec.name]))
        if _same_f32(mine, v):
            return  # the vehicle echoes our value rounded to float32: keep the exact one
        self.tunables[spec.name] = v
        for ctl in (self.mission_ctl, self.hold_ctl):
            if ctl is not None:
                self._set(ctl, spec.name, v)

    def _set(self, ctl: Controller, name: str, value: float) -> None:
        try:
            ctl.set_param(name, value)
        except (KeyError, ValueError) as exc:
            self._note(f"parameter {name} not applied: {exc}")

    def _new_controller(self, path: Path) -> Controller:
        ctl = Controller(path, self.vehicle.tcm, self.pwm_map, params=self.overrides,
                         allocation=self.allocation)
        for name, value in self.tunables.items():
            self._set(ctl, name, value)
        return ctl

    # ------------------------------------------------------------------ mission
    def _on_mission_current(self, msg, now: float) -> list:
        total, state = int(msg.total), int(msg.mission_state)
        new_upload = (self.mission_seq is not None and msg.seq == 0 and self.mission_seq != 0)
        # a start (not a resume from PAUSED): fly what is on the vehicle now
        started = (state == mavlink.MISSION_STATE_ACTIVE and self.mission_state is not None
                   and self.mission_state not in (mavlink.MISSION_STATE_ACTIVE, mavlink.MISSION_STATE_PAUSED))
        if total != self.mission_total or new_upload or started or self.mission_items is None:
            self.download_wanted = True  # also during a download: it may be of the old snapshot
        self.mission_seq, self.mission_total, self.mission_state = int(msg.seq), total, state
        for seq in [s for s in self.pending_reached if s < msg.seq or state == mavlink.MISSION_STATE_COMPLETE]:
            del self.pending_reached[seq]
        return []

    def _start_download(self, now: float) -> list:
        self.download_wanted = False
        self.download = Download(self.target)  # the spec's timeouts and retries
        return self.download.start(now)

    def _finish_download(self) -> None:
        dl, self.download = self.download, None
        if dl.error:
            self._note(f"mission download failed: {dl.error}; keeping the previous mission")
            self.download_wanted = True
            return
        items = dl.items
        unchanged = (self.mission_ctl is not None  # (built from mission_items, with _path_home)
                     and self._path_key(items) == self._path_home and same_mission(items, self.mission_items))
        still_empty = not items and self.mission_items == []  # said once, not at every check
        self.mission_items = items
        if self.mission_total is None:
            self.mission_total = len(items)  # so the first MISSION_CURRENT does not re-download
        elif len(items) != self.mission_total:
            self.download_wanted = True  # the vehicle's mission changed while we downloaded
        if unchanged:  # a check (MIS_VERSION and MISSION_CURRENT both asked): keep flying as we are
            return
        self.mission_ctl = None
        self.mission_path = None
        if not items:
            if not still_empty:
                self._note("vehicle has no mission")
            return
        try:
            self.mission_path = self._rtl_to_home(path_from_mission(items, self.home, default_radius_m=self.wp_accept_rad,
                                                                    cruise_speed_mps=self.wp_speed),
                                                  items)
        except (MissionItemError, ValueError) as exc:
            self._note(f"mission not usable: {exc}")
            return
        self.mission_ctl = self._new_controller(self.mission_path)
        self._path_home = self._path_key(items)
        self._adopted_seq = None
        self._reported.clear()
        self._budget = None
        if self.record is not None:
            self.record.close()
            self.record = self._new_record()  # what is recorded is the flight of this mission
            self.record.flown = (self.mission_path, self.mission_ctl)  # kept if the mission is cleared
        self._note(f"mission of {len(items)} items downloaded")

    def _path_key(self, items) -> tuple:
        """What the path of ``items`` depends on besides them: the origin, and home if it has an RTL."""
        return self.home, (self.home_ned if _has_rtl(items) else None), self.wp_speed, self.wp_accept_rad

    def _rtl_to_home(self, path: Path, items) -> Path:
        """A NAV_RETURN_TO_LAUNCH of the mission goes to the vehicle's home (DO_SET_HOME moves it
        off the frame origin, where the path puts it), at the depth the path gives it."""
        on_path = set(path.seq.tolist())
        rtl = [it.seq for it in items if it.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH and it.seq in on_path]
        if self.home_ned is None or not rtl:
            return path
        ned = path.ned.copy()
        for seq in rtl:  # every one: the mission goes on after an RTL (ArduSub), so there may be several
            ned[path.index_of_seq(seq), 0:2] = self.home_ned
        return Path(path.seq, ned, path.radius_m, path.hold_s, path.speed_max_mps)

    # ------------------------------------------------------------------ control
    @property
    def executing_mission(self) -> bool:
        return (self.armed and self.custom_mode == AUTO_MODE and self.mission_ctl is not None
                and self.mission_state == mavlink.MISSION_STATE_ACTIVE and self.download is None
                and not self.download_wanted)

    def _on_state(self, msg, now: float) -> list:
        self.last_state_rx = now
        # the vehicle's step clock went back: it restarted and forgot what we asked of it
        again = self._unsubscribe(now) if int(msg.time_usec) < self.last_time_usec else []
        key = (int(msg.time_usec), self.armed, self.custom_mode, self.mission_state, self.executing_mission,
               self.vehicle_target)
        if key == self._last_key:
            # the same state again (the sim re-sends a step whose answer it did not get): answer
            # it again, without stepping the PIDs a second time
            return [m for m in self._last_answer if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
        out = self._answer(msg, now)
        self._last_key, self._last_answer = key, out
        return again + out

    def _answer(self, msg, now: float) -> list:
        self.last_time_usec = int(msg.time_usec)
        self.steps += 1
        values = _state_values(msg)
        x = np.array(values, dtype=float)
        t = msg.time_usec * 1e-6
        if not math.isfinite(sum(values)):  # never feed NaN to the PIDs: it would stay in them
            if not self._bad_state_noted:
                self._bad_state_noted = True
                self._note(f"state with non-finite values at time_usec {msg.time_usec}: commanding neutral")
            return [self._actuators(msg.time_usec, np.full(8, NEUTRAL_US), 0)]
        if not self.armed or self.custom_mode == MANUAL_MODE:
            self.hold_ctl = None
            return [self._actuators(msg.time_usec, np.full(8, NEUTRAL_US), 0)]
        if self.finished is not None:
            return [self._actuators(msg.time_usec, np.full(8, NEUTRAL_US), 0)]
        if self.executing_mission:
            self.hold_ctl = None
            ctl = self.mission_ctl
            if self._out_of_time(t, x, ctl):
                return [self._actuators(msg.time_usec, np.full(8, NEUTRAL_US), 0)]
            seq = self._vehicle_seq_change(ctl)
            pwm, diag = ctl.step(t, x, seq)
            out = []
            reached = int(diag[D["reached_seq"]])
            if reached >= 0:  # before the command: a lockstep sim must hear it before stepping
                self.pending_reached[reached] = now + 0.5
                self._reported.add(reached)
                out.append(mavlink.MAVLink_mission_item_reached_message(reached))
                if self.record is not None:
                    self.record.reached.append((reached, t))
            out.append(self._actuators(msg.time_usec, pwm, ARMED_FLAG | AUTO_FLAG))
            if self.record is not None:
                self.record.append(t, x, diag, pwm, now)
            return out
        setpoint = self._setpoint()
        if self.hold_ctl is None or setpoint != self._hold_setpoint:
            if setpoint[0] == "target":  # GUIDED, SURFACE, ALT_HOLD at the surface
                point = setpoint[1]
            elif setpoint[0] == "surface":  # SURFACE before the vehicle's target is heard
                point = (x[0], x[1], 0.0)
            elif setpoint[0] == "mission end":  # AUTO after the last item: ArduSub loiters there
                point = tuple(self.mission_path.ned[-1])
            else:  # POSHOLD, ALT_HOLD, paused, or waiting for the mission: where it is
                point = (x[0], x[1], x[2])
            self.hold_ctl = self._new_controller(self._hold_path(point))
            self._hold_setpoint = setpoint
        pwm, _ = self.hold_ctl.step(t, x)
        return [self._actuators(msg.time_usec, pwm, ARMED_FLAG)]

    def _setpoint(self) -> tuple:
        """What the one-point controller flies to: ("target", point) the vehicle's target,
        ("surface",) up from here, ("mission end",) the last waypoint of a completed mission in
        AUTO, ("here", mode) station keeping where the mode was entered."""
        if self.custom_mode in TARGET_MODES and self.vehicle_target is not None:
            return ("target", self.vehicle_target)
        if self.custom_mode == SURFACE_MODE:
            return ("surface",)
        if self.custom_mode == AUTO_MODE and self.mission_ctl is not None and self.mission_ctl.complete:
            return ("mission end",)
        return ("here", self.custom_mode)

    def _out_of_time(self, t: float, x, ctl: Controller) -> bool:
        """Start the mission's clock at its first step; True (and :attr:`finished`) past the budget."""
        if self.t_max_s is None:
            return False
        if self._budget is None:
            budget = (mission_budget.default_t_max(self.mission_path, x[:3]) if self.t_max_s == "auto"
                      else float(self.t_max_s))
            self._budget = (t, budget)
            if self.t_max_s == "auto" and (note := mission_budget.capped_note(self.mission_path, x[:3], budget)):
                self._note(f"warning: {note}")
        t0, budget = self._budget
        if t - t0 <= budget or ctl.complete:
            return False
        k = self.mission_path.index_of_seq(ctl.current_seq)
        self.finished = mission_budget.out_of_time(self.mission_path, budget, k, x[:3])
        self._note(self.finished)
        return True

    @staticmethod
    def _hold_path(point) -> Path:
        """A one-point path held forever: station keeping at ``point`` (north, east, down)."""
        return Path(np.array([0]), np.array([point], dtype=float), np.array([HOLD_RADIUS_M]),
                    np.array([math.inf]), np.array([math.inf]))

    def _vehicle_seq_change(self, ctl: Controller) -> int | None:
        """The vehicle's current item when it changed by itself (set current, resume), else None."""
        seq = self.mission_seq
        if seq == self._adopted_seq:
            return None
        self._adopted_seq = seq
        if seq is None or seq == ctl.current_seq:
            return None
        if seq - 1 in self._reported and seq < ctl.current_seq:
            return None  # the vehicle moving on after our own report, late: not a jump
        return seq

    def _actuators(self, time_usec: int, pwm, mode_flags: int):
        flags = mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP if self.lockstep else 0
        return mavlink.MAVLink_hil_actuator_controls_message(int(time_usec), controls_from_pwm(pwm),
                                                             mode_flags, flags)

    def _note(self, text: str) -> None:
        self.events.append(text)
        if self.on_event is not None:
            self.on_event(text)
