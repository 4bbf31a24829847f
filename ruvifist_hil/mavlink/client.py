"""The blocking ground station over a pymavlink ``mavutil`` connection (demo, tests, tools).

:class:`GroundStation` is what QGC or a MAVProxy script does, one call per step: connect to a
connection string, learn the vehicle's system/component from its HEARTBEAT (or take an explicit
one), set the frame origin and parameters, upload and download missions, arm, set the mode, and
wait for a message - every wait bounded, every timeout an error that says in words what did not
happen, every refusal an error with the vehicle's own STATUSTEXT. It sends a HEARTBEAT every
second whatever it waits for (the vehicle streams telemetry only to peers it hears).

:class:`MissionClient` is the thin driver of the sans-IO transfers in
:mod:`ruvifist_hil.mavlink.mission_client` (which hold the protocol, its timeouts and retries):
it sends what they say, reads with ``recv_match`` until their next deadline and hands them what
arrives. The ground station uploads and downloads with it.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.mission_client import Download, Timeouts, Transfer, Upload
from ruvifist_hil.mission.items import MissionItem

#: a ground station's HEARTBEAT period (MAVLink heartbeat microservice: 1 Hz)
HEARTBEAT_S = 1.0
#: HEARTBEATs of these types are not a vehicle's (QGC, MAVProxy, a companion computer)
NOT_A_VEHICLE = frozenset({mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER})


@dataclass(frozen=True)
class Retry:
    """The one retry policy of a request that wants an answer (COMMAND_LONG -> COMMAND_ACK,
    PARAM_SET -> PARAM_VALUE, SET_GPS_GLOBAL_ORIGIN -> GPS_GLOBAL_ORIGIN): ``tries`` sends,
    ``wait_s`` apart. The command protocol resends with ``confirmation`` + 1 each time
    (https://mavlink.io/en/services/command.html); UDP under load loses the odd datagram."""

    tries: int = 5
    wait_s: float = 2.0


class GroundStationError(RuntimeError):
    """Something the ground station asked for did not happen; the message says what."""


class NotHeard(GroundStationError):
    """The vehicle did not answer (or send what was awaited) in time."""


class Refused(GroundStationError):
    """The vehicle answered no: ``result`` is its MAV_RESULT / MAV_MISSION_RESULT."""

    def __init__(self, message: str, result: int | None = None) -> None:
        super().__init__(message)
        self.result = result


class MissionTransferError(GroundStationError):
    """A transfer that failed; ``result`` is the MAV_MISSION_RESULT (or None on timeout)."""

    def __init__(self, message: str, result: int | None = None) -> None:
        super().__init__(message)
        self.result = result


@dataclass
class MissionClient:
    """Mission upload/download against ``target_system``/``target_component``.

    Parameters
    ----------
    conn : pymavlink mavfile
        An open connection (``mavutil.mavlink_connection(...)``).
    timeout_s, item_timeout_s, retries
        The spec's 1.5 s, 0.25 s and 5 retries by default. A blocking reader waits twice
        ``item_timeout_s`` for a downloaded item and four times for the vehicle's next request
        after an uploaded item (the vehicle re-requests a lost one itself).
    """

    conn: object
    target_system: int = 1
    target_component: int = 1
    timeout_s: float = 1.5
    item_timeout_s: float = 0.25
    retries: int = 5
    legacy: bool = False

    def _transfer(self, cls, mission_type: int, **kw) -> Transfer:
        return cls(target=(self.target_system, self.target_component), mission_type=mission_type,
                   timeouts=Timeouts(self.timeout_s, 2 * self.item_timeout_s, 4 * self.item_timeout_s, self.retries),
                   own_system=self.conn.mav.srcSystem, legacy=self.legacy, **kw)

    def _run(self, transfer: Transfer) -> Transfer:
        """Drive ``transfer`` to its end on the connection."""
        send, recv, clock = self.conn.mav.send, self.conn.recv_match, time.monotonic
        wants = list(transfer.WANTS)
        for msg in transfer.start(clock()):
            send(msg)
        while not transfer.done:
            left = transfer.next_deadline() - clock()
            m = recv(type=wants, blocking=True, timeout=left) if left > 0 else None
            for msg in transfer.handle(m, clock()) if m is not None else transfer.poll(clock()):
                send(msg)
        return transfer

    def _item_msg(self, it: MissionItem):
        """The MISSION_ITEM_INT (``legacy``: MISSION_ITEM) this client uploads ``it`` as."""
        return self._transfer(Upload, it.mission_type)._item(it)

    def upload(self, items: list[MissionItem] | tuple[MissionItem, ...],
               mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> int:
        """Upload; returns the vehicle's MAV_MISSION_RESULT (raises only on silence)."""
        up = self._run(self._transfer(Upload, mission_type, items=items))
        if up.result is None:
            raise MissionTransferError(f"mission upload: {up.error}")
        return up.result

    def download(self, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION,
                 send_ack: bool = True) -> list[MissionItem]:
        """Download the vehicle's mission (raises MissionTransferError on NACK or silence)."""
        down = self._run(self._transfer(Download, mission_type, ack=send_ack))
        if down.error is not None:
            raise MissionTransferError(f"mission download: {down.error}", down.result)
        return down.items


def enum_name(enum: str, value: int) -> str:
    """``MAV_RESULT_DENIED`` for ("MAV_RESULT", 2); the number if the dialect has no name."""
    entry = mavlink.enums.get(enum, {}).get(value)
    return entry.name if entry is not None else str(value)


class GroundStation:
    """A blocking ground station on ``url`` (a pymavlink connection string).

    Parameters
    ----------
    url : str
        ``udpout:127.0.0.1:14550``, ``tcp:HOST:PORT``, ``/dev/ttyUSB0,57600``, ...
    target_system, target_component : int, optional
        The vehicle. None: the first autopilot whose HEARTBEAT is heard (``target_system``
        alone: that system's autopilot), as QGC and MAVSDK find a vehicle.
    say : callable, optional
        Receives the vehicle's warnings (``"{name}: text"``) as they arrive.
    retry : Retry
        The retry policy of every request that wants an answer.

    Attributes kept from what the vehicle sends, whichever call reads it: :attr:`target`,
    :attr:`position` and :attr:`t_sim` (LOCAL_POSITION_NED), :attr:`last_warning` (its last
    STATUSTEXT of severity WARNING or worse, chunks joined), :attr:`controller_seen` (the sim
    reported the controller process).
    """

    def __init__(self, url: str, target_system: int | None = None, target_component: int | None = None, *,
                 say: Callable[[str], None] | None = None, name: str = "vehicle", retry: Retry = Retry(),
                 source_system: int = 255, source_component: int = mavlink.MAV_COMP_ID_MISSIONPLANNER) -> None:
        from pymavlink import mavutil

        os.environ["MAVLINK20"] = "1"  # MAVLink 2 from the first frame: one sequence in a .tlog
        self.conn = mavutil.mavlink_connection(url, source_system=source_system, source_component=source_component,
                                               dialect="common")
        self.url = url
        self.say = say or (lambda text: None)
        self.name = name
        self.retry = retry
        self.target_system = target_system
        self.target_component = target_component
        self.target: tuple[int, int] | None = None
        if target_system is not None and target_component is not None:
            self.target = (target_system, target_component)
        #: called while waiting (e.g. to read another link's socket before it overflows)
        self.idle: Callable[[], None] | None = None
        self.controller_seen = False
        self.position: tuple[float, float, float] | None = None
        self.t_sim = 0.0
        self.last_warning = ""
        self._chunks: dict[int, str] = {}  # STATUSTEXT id -> its chunks so far
        self._next_beat = 0.0
        self.conn.message_hooks.append(self._hook)  # whichever recv_match reads the message
        self.beat()

    # ---------------------------------------------------------------- what arrives
    def beat(self) -> None:
        """Our HEARTBEAT, if a period has gone by since the last one."""
        now = time.monotonic()
        if now >= self._next_beat:
            self._next_beat = now + HEARTBEAT_S
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                         mavlink.MAV_STATE_ACTIVE)

    def _hook(self, _, m) -> None:
        self.beat()
        kind = m.get_type()
        if kind == "HEARTBEAT":
            if self.target is None and self._is_vehicle(m):
                self.target = (m.get_srcSystem(), m.get_srcComponent())
            return
        if not self._from_vehicle(m):
            return
        if kind == "LOCAL_POSITION_NED":
            self.position, self.t_sim = (m.x, m.y, m.z), m.time_boot_ms / 1000.0
        elif kind == "STATUSTEXT":
            head = self._chunks.get(m.id, "") + m.text if getattr(m, "id", 0) else m.text
            if head.startswith("Controller ") and " connected" in head:  # (the first chunk says it)
                self.controller_seen = True
            text = self._whole_text(m)
            if text is None:
                return  # more chunks to come
            if not text.startswith("Controller ") and m.severity <= mavlink.MAV_SEVERITY_WARNING:
                self.last_warning = text
                self.say(f"{self.name}: {text}")

    def _is_vehicle(self, m) -> bool:
        """An autopilot's HEARTBEAT (target_system's, if given)."""
        if m.type in NOT_A_VEHICLE or m.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            return False
        if self.target_system is not None and m.get_srcSystem() != self.target_system:
            return False
        return self.target_component is None or m.get_srcComponent() == self.target_component

    def _from_vehicle(self, m) -> bool:
        """From the vehicle's system (its components included), or anyone before it is known."""
        return self.target is None or m.get_srcSystem() == self.target[0]

    def _whole_text(self, m) -> str | None:
        """A STATUSTEXT's whole text: MAVLink 2 splits a long one into 50-character chunks of one
        ``id`` (``chunk_seq`` 0, 1, ...); the last is shorter than 50. None until it is complete."""
        if not getattr(m, "id", 0):
            return m.text
        text = self._chunks.pop(m.id, "") + m.text
        if len(m.text) >= 50:
            self._chunks[m.id] = text
            return None
        return text

    def vehicle(self) -> str:
        """The vehicle in words, for messages: ``vehicle 7/1`` or ``the vehicle``."""
        if self.target is not None:
            return f"vehicle {self.target[0]}/{self.target[1]}"
        return "the vehicle" if self.target_system is None else f"vehicle {self.target_system}"

    # ---------------------------------------------------------------- waiting
    def recv(self, types=None, timeout_s: float = 0.5):
        """The next message of ``types`` (any source), or None after at most ``timeout_s``
        (a heartbeat period at most, so that our HEARTBEAT goes out; 50 ms with :attr:`idle`)."""
        self.beat()
        if self.idle is not None:
            self.idle()
        cap = HEARTBEAT_S if self.idle is None else 0.05
        return self.conn.recv_match(type=types, blocking=True, timeout=max(0.0, min(timeout_s, cap)))

    def find(self, types, timeout_s: float, condition: Callable | None = None):
        """The next message of ``types`` from the vehicle meeting ``condition``, or None after
        ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            m = self.recv(types, left)
            if m is not None and self._from_vehicle(m) and (condition is None or condition(m)):
                return m
        return None

    def wait(self, types, timeout_s: float, condition: Callable | None = None, what: str | None = None):
        """As :meth:`find`, but a timeout raises :class:`NotHeard` saying ``what`` did not come."""
        m = self.find(types, timeout_s, condition)
        if m is None:
            what = what or (types if isinstance(types, str) else " or ".join(types))
            raise NotHeard(f"no {what} from {self.vehicle()} on {self.url} within {timeout_s:g} s")
        return m

    def wait_heartbeat(self, timeout_s: float, notice=None):
        """The vehicle's HEARTBEAT (the first autopilot's, or target_system's): :attr:`target`
        is known from then on. ``notice``: a :class:`~ruvifist_hil.waiting.WaitNotice` told what
        is awaited, so that a long wait is said."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = self.recv("HEARTBEAT")
            if m is not None and self.target is not None and (m.get_srcSystem(), m.get_srcComponent()) == self.target:
                return m
            if notice is not None:
                notice.check(time.monotonic(), f"waiting for {self.vehicle()}'s HEARTBEAT on {self.url}")
        raise NotHeard(f"no HEARTBEAT from {self.vehicle()} on {self.url} within {timeout_s:g} s")

    def _target(self) -> tuple[int, int]:
        if self.target is None:
            raise GroundStationError(f"no vehicle known on {self.url} yet: wait for its HEARTBEAT first")
        return self.target

    def _request(self, send: Callable[[int], None], types, condition: Callable, what: str):
        """``send(attempt)`` until an answer meeting ``condition`` comes (the retry policy)."""
        self.last_warning = ""  # the words of a refusal come before its answer
        for attempt in range(self.retry.tries):
            send(attempt)
            m = self.find(types, self.retry.wait_s, condition)
            if m is not None:
                return m
        raise NotHeard(f"no {what} from {self.vehicle()} on {self.url} after {self.retry.tries} tries, "
                       f"{self.retry.wait_s:g} s apart")

    def refused(self, what: str, result: int, enum: str) -> Refused:
        """The error for a refusal: the result's name and what the vehicle said."""
        words = f": {self.last_warning}" if self.last_warning else ""
        return Refused(f"{what} refused by the vehicle ({enum_name(enum, result)}){words}", result)

    # ---------------------------------------------------------------- commands, parameters, origin
    def command(self, command: int, *params: float) -> int:
        """COMMAND_LONG until its COMMAND_ACK; returns the MAV_RESULT."""
        target = self._target()
        p = list(params) + [0.0] * (7 - len(params))
        ack = self._request(lambda attempt: self.conn.mav.command_long_send(*target, command, attempt, *p),
                            "COMMAND_ACK", lambda m: m.command == command,
                            f"COMMAND_ACK for {enum_name('MAV_CMD', command)}")
        return ack.result

    def require(self, what: str, command: int, *params: float) -> None:
        """:meth:`command`, raising :class:`Refused` (with the vehicle's words) unless accepted."""
        result = self.command(command, *params)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise self.refused(what, result, "MAV_RESULT")

    def arm(self) -> None:
        self.require("arming", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def disarm(self) -> None:
        self.require("disarming", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)

    def set_mode(self, custom_mode: int) -> None:
        """MAV_CMD_DO_SET_MODE with a custom mode (ArduSub's numbers, e.g. 3 AUTO)."""
        self.require(f"mode {custom_mode}", mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                     custom_mode)

    def start_mission(self) -> None:
        """MAV_CMD_MISSION_START from the first item (the vehicle goes to AUTO)."""
        self.require("MISSION_START", mavlink.MAV_CMD_MISSION_START, 0, 0)

    def set_param(self, name: str, value: float, param_type: int = mavlink.MAV_PARAM_TYPE_REAL32) -> float:
        """PARAM_SET until the PARAM_VALUE of ``name``; returns the value the vehicle holds (its
        old one when it refuses, with a STATUSTEXT saying why: :attr:`last_warning`)."""
        target = self._target()
        m = self._request(lambda _: self.conn.mav.param_set_send(*target, name.encode(), value, param_type),
                          "PARAM_VALUE", lambda m: m.param_id == name, f"PARAM_VALUE for {name}")
        return m.param_value

    def set_origin(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        """SET_GPS_GLOBAL_ORIGIN (degE7, mm: a float32 HOME_LAT PARAM_SET would move it by up to
        0.2 m), then GPS_GLOBAL_ORIGIN asked for until it shows the new origin."""
        target = self._target()
        origin = (round(lat_deg * 1e7), round(lon_deg * 1e7), round(alt_m * 1000))

        def send(_) -> None:
            self.conn.mav.set_gps_global_origin_send(target[0], *origin, 0)
            self.conn.mav.command_long_send(*target, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                            mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 0, 0, 0, 0, 0, 0)

        try:
            self._request(send, "GPS_GLOBAL_ORIGIN", lambda m: (m.latitude, m.longitude, m.altitude) == origin,
                          f"GPS_GLOBAL_ORIGIN at {lat_deg:.7f}, {lon_deg:.7f}, {alt_m:g} m (SET_GPS_GLOBAL_ORIGIN)")
        except NotHeard as exc:
            if self.last_warning:
                raise Refused(f"frame origin refused by the vehicle: {self.last_warning}") from None
            raise exc from None

    # ---------------------------------------------------------------- missions
    def mission_client(self, **kw) -> MissionClient:
        return MissionClient(self.conn, *self._target(), **kw)

    def upload(self, items, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION, what: str = "mission upload") -> None:
        """Upload ``items`` (the spec's timeouts and retries); :class:`Refused` with the vehicle's
        words unless it accepts, :class:`MissionTransferError` when it falls silent."""
        self.last_warning = ""
        result = self.mission_client().upload(items, mission_type)
        if result != mavlink.MAV_MISSION_ACCEPTED:
            raise self.refused(what, result, "MAV_MISSION_RESULT")

    def download(self, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> list[MissionItem]:
        return self.mission_client().download(mission_type)

    def close(self) -> None:
        self.conn.close()
