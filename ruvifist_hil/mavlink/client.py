"""Ground-station side of the mission protocol over a pymavlink ``mavutil`` connection.

Used by the tests, the benchmark and the controller process (which downloads the mission like a
ground station). Blocking, with the spec's timeouts and retries: COUNT / REQUEST_LIST resent
after ``timeout_s``, an item request resent after ``item_timeout_s``, up to ``retries`` times;
the last item is resent when the final ACK is lost (the vehicle repeats its ACK).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.items import MissionItem, item_from_int


class MissionTransferError(RuntimeError):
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
    """

    conn: object
    target_system: int = 1
    target_component: int = 1
    timeout_s: float = 1.5
    item_timeout_s: float = 0.25
    retries: int = 5
    legacy: bool = False

    def _send(self, msg) -> None:
        self.conn.mav.send(msg)

    def _recv(self, types, timeout_s: float):
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            m = self.conn.recv_match(type=types, blocking=True, timeout=left)
            if m is None:
                return None
            if m.get_srcSystem() == self.target_system and m.get_srcComponent() == self.target_component:
                tgt = getattr(m, "target_system", None)
                if tgt in (None, 0, self.conn.mav.srcSystem):
                    return m

    def _item_msg(self, it: MissionItem):
        if not self.legacy:
            return mavlink.MAVLink_mission_item_int_message(
                self.target_system, self.target_component, it.seq, it.frame, it.command, it.current,
                it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
                it.mission_type)
        from ruvifist_hil.mission.items import LOCAL_FRAMES
        scale = 1e4 if it.frame in LOCAL_FRAMES else (1.0 if it.frame == mavlink.MAV_FRAME_MISSION else 1e7)
        return mavlink.MAVLink_mission_item_message(
            self.target_system, self.target_component, it.seq, it.frame, it.command, it.current,
            it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x / scale, it.y / scale,
            it.z, it.mission_type)

    def upload(self, items: list[MissionItem] | tuple[MissionItem, ...],
               mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> int:
        """Upload; returns the vehicle's MAV_MISSION_RESULT (raises only on silence)."""
        count = mavlink.MAVLink_mission_count_message(self.target_system, self.target_component,
                                                      len(items), mission_type)
        self._send(count)
        last_sent = count
        misses = 0
        types = ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"]
        while True:
            m = self._recv(types, self.timeout_s if last_sent is count else self.item_timeout_s * 4)
            if m is None:
                misses += 1
                if misses > self.retries:
                    raise MissionTransferError("mission upload: vehicle silent")
                self._send(last_sent)
                continue
            misses = 0
            if m.get_type() == "MISSION_ACK":
                if m.mission_type == mission_type:
                    return m.type
                continue
            if not 0 <= m.seq < len(items):
                continue
            last_sent = self._item_msg(items[m.seq])
            self._send(last_sent)

    def download(self, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION,
                 send_ack: bool = True) -> list[MissionItem]:
        """Download the vehicle's mission (raises MissionTransferError on NACK or silence)."""
        req_list = mavlink.MAVLink_mission_request_list_message(self.target_system, self.target_component, mission_type)
        count = None
        for _ in range(self.retries + 1):
            self._send(req_list)
            m = self._recv(["MISSION_COUNT", "MISSION_ACK"], self.timeout_s)
            if m is None:
                continue
            if m.get_type() == "MISSION_ACK":
                raise MissionTransferError(f"mission download refused: result {m.type}", m.type)
            count = m.count
            break
        if count is None:
            raise MissionTransferError("mission download: no MISSION_COUNT")
        items: list[MissionItem] = []
        req_cls = mavlink.MAVLink_mission_request_message if self.legacy else mavlink.MAVLink_mission_request_int_message
        want = "MISSION_ITEM" if self.legacy else "MISSION_ITEM_INT"
        while len(items) < count:
            seq = len(items)
            for _ in range(self.retries + 1):
                self._send(req_cls(self.target_system, self.target_component, seq, mission_type))
                m = self._recv([want, "MISSION_ACK"], self.item_timeout_s * 2)
                while m is not None and m.get_type() == want and m.seq != seq:
                    m = self._recv([want, "MISSION_ACK"], self.item_timeout_s * 2)
                if m is not None:
                    break
            else:
                raise MissionTransferError(f"mission download: no item {seq}")
            if m.get_type() == "MISSION_ACK":
                raise MissionTransferError(f"mission download failed at item {seq}: result {m.type}", m.type)
            if self.legacy:
                from ruvifist_hil.mavlink.mission import item_from_legacy
                items.append(item_from_legacy(m))
            else:
                items.append(item_from_int(m))
        if send_ack:
            self._send(mavlink.MAVLink_mission_ack_message(self.target_system, self.target_component,
                                                           mavlink.MAV_MISSION_ACCEPTED, mission_type))
        return items
