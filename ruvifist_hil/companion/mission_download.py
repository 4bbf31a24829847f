"""Mission download, ground-station side, sans-IO (https://mavlink.io/en/services/mission.html).

The controller downloads the vehicle's mission the way a ground station does:
``MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT(i) -> MISSION_ITEM_INT(i) ... ->
MISSION_ACK``. It runs beside the HIL loop (which must keep answering every state), so it is a
state machine: :meth:`start`, :meth:`handle` and :meth:`poll` return the messages to send.
Spec timeouts: 1.5 s for the list, 250 ms per item, 5 retries, then it gives up.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.items import MissionItem, item_from_int

_MISSION = mavlink.MAV_MISSION_TYPE_MISSION


@dataclass
class MissionDownload:
    """One download from ``target`` (system, component)."""

    target: tuple[int, int] = (1, mavlink.MAV_COMP_ID_AUTOPILOT1)
    list_timeout_s: float = 1.5
    item_timeout_s: float = 0.25
    max_retries: int = 5
    count: int | None = None
    items: list[MissionItem] = field(default_factory=list)
    done: bool = False
    error: str | None = None
    _deadline: float = math.inf
    _retries: int = 0

    def start(self, now: float) -> list:
        self.count, self.items, self.done, self.error = None, [], False, None
        self._retries = 0
        self._deadline = now + self.list_timeout_s
        return [self._request_list()]

    @property
    def active(self) -> bool:
        return not self.done and self.error is None and self._deadline < math.inf

    def handle(self, msg, now: float) -> list:
        """Feed a received message (anything not for the transfer is ignored)."""
        if not self.active or (msg.get_srcSystem(), msg.get_srcComponent()) != self.target:
            return []
        mtype = msg.get_type()
        if getattr(msg, "mission_type", _MISSION) != _MISSION:
            return []
        if mtype == "MISSION_COUNT" and self.count is None:
            self.count = int(msg.count)
            return self._next(now)
        if mtype == "MISSION_ITEM_INT" and self.count is not None and msg.seq == len(self.items):
            self.items.append(item_from_int(msg))
            return self._next(now)
        if mtype == "MISSION_ACK" and msg.type != mavlink.MAV_MISSION_ACCEPTED:
            self._fail(f"vehicle refused the mission download (MAV_MISSION_RESULT {msg.type})")
        return []

    def poll(self, now: float) -> list:
        if not self.active or now < self._deadline:
            return []
        self._retries += 1
        if self._retries > self.max_retries:
            what = "MISSION_COUNT" if self.count is None else f"item {len(self.items)}"
            self._fail(f"no {what} from the vehicle after {self.max_retries} retries")
            return []
        if self.count is None:
            self._deadline = now + self.list_timeout_s
            return [self._request_list()]
        self._deadline = now + self.item_timeout_s
        return [self._request_item()]

    def next_deadline(self) -> float:
        return self._deadline if self.active else math.inf

    # ------------------------------------------------------------------
    def _next(self, now: float) -> list:
        self._retries = 0
        if len(self.items) < self.count:
            self._deadline = now + self.item_timeout_s
            return [self._request_item()]
        self.done = True
        self._deadline = math.inf
        return [mavlink.MAVLink_mission_ack_message(*self.target, mavlink.MAV_MISSION_ACCEPTED, _MISSION)]

    def _fail(self, reason: str) -> None:
        self.error = reason
        self._deadline = math.inf

    def _request_list(self):
        return mavlink.MAVLink_mission_request_list_message(*self.target, _MISSION)

    def _request_item(self):
        return mavlink.MAVLink_mission_request_int_message(*self.target, len(self.items), _MISSION)
