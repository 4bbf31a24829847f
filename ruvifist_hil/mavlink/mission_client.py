"""Ground-station side of the mission protocol, sans-IO (https://mavlink.io/en/services/mission.html).

:class:`Upload` and :class:`Download` are the two transfers of one ``mission_type`` (mission,
fence, rally) with one vehicle, as state machines: :meth:`~Transfer.start`,
:meth:`~Transfer.handle` (a received message and the time) and :meth:`~Transfer.poll` (the time)
return the messages to send; :meth:`~Transfer.next_deadline` says when to poll. When
:attr:`~Transfer.done`, :attr:`~Transfer.result` is the MAV_MISSION_RESULT (None when the vehicle
fell silent) and :attr:`~Transfer.error` says what went wrong in words; a download's
:attr:`Download.items` are the vehicle's items. The blocking pymavlink driver is
:class:`ruvifist_hil.mavlink.client.MissionClient`; the controller process drives a
:class:`Download` beside its HIL loop.

Spec, "Timeouts and Retries": a message that wants an answer is resent after 1500 ms (250 ms for
an item request), at most 5 times, then the transfer gives up (the client returns to idle).
Out-of-sequence items are dropped (the timeout re-requests the expected one); an error ACK ends the
transfer; messages of another mission_type, from another component or to another system belong to
another transfer and are ignored.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.items import MissionItem, MissionItemError, item_from_int

_ACCEPTED = mavlink.MAV_MISSION_ACCEPTED


@dataclass(frozen=True)
class Timeouts:
    """How long a transfer waits for an answer before resending, s, and how often it resends.

    ``list_s``: MISSION_COUNT after REQUEST_LIST, the first request after COUNT (spec default);
    ``item_s``: an item after its request (spec, mission items); ``upload_item_s``: the next
    request (or the ACK) after an uploaded item - the vehicle re-requests a lost item itself
    after its own 250 ms, so the ground station waits for four of those before it resends."""

    list_s: float = 1.5
    item_s: float = 0.25
    upload_item_s: float = 1.0
    retries: int = 5


@dataclass
class Transfer:
    """What an upload and a download share: the target, the deadline and the retries."""

    target: tuple[int, int] = (1, mavlink.MAV_COMP_ID_AUTOPILOT1)
    mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION
    timeouts: Timeouts = Timeouts()
    #: our system id: messages addressed to another system are ignored (None: not checked)
    own_system: int | None = None
    #: legacy float MISSION_ITEM / MISSION_REQUEST instead of the _INT messages
    legacy: bool = False
    result: int | None = None
    error: str | None = None
    _deadline: float = math.inf
    _retries: int = 0
    _last: object = None  # the message a timeout resends

    #: the message types the transfer reads (for a reader that filters, like ``recv_match``)
    WANTS: ClassVar[tuple[str, ...]] = ()

    @property
    def done(self) -> bool:
        return self.result is not None or self.error is not None

    @property
    def active(self) -> bool:
        return not self.done and self._deadline < math.inf

    def next_deadline(self) -> float:
        return self._deadline if self.active else math.inf

    def poll(self, now: float) -> list:
        """Past the deadline: resend (at most ``retries`` times), then give up."""
        if not self.active or now < self._deadline:
            return []
        self._retries += 1
        if self._retries > self.timeouts.retries:
            self._fail(f"no {self._waiting_for()} from the vehicle after {self.timeouts.retries} retries")
            return []
        self._deadline = now + self._timeout()
        return [self._last]

    def _ours(self, msg) -> bool:
        """From the target, to us (or to all), of this mission_type."""
        if (msg.get_srcSystem(), msg.get_srcComponent()) != self.target:
            return False
        if self.own_system is not None and getattr(msg, "target_system", 0) not in (0, self.own_system):
            return False
        return getattr(msg, "mission_type", mavlink.MAV_MISSION_TYPE_MISSION) == self.mission_type

    def _send(self, msg, now: float) -> list:
        """Send ``msg`` (progress: the retries start again) and wait for its answer."""
        self._last, self._retries = msg, 0
        self._deadline = now + self._timeout()
        return [msg]

    def _fail(self, reason: str, result: int | None = None) -> None:
        self.error, self.result = reason, result
        self._deadline = math.inf

    def _finish(self, result: int) -> None:
        self.result = result
        self._deadline = math.inf

    def _timeout(self) -> float:
        raise NotImplementedError

    def _waiting_for(self) -> str:
        raise NotImplementedError


@dataclass
class Upload(Transfer):
    """Upload ``items`` (their ``seq`` 0..n-1): COUNT, then each item the vehicle requests, in
    whatever order it asks, until its ACK. :attr:`result` is the vehicle's ACK (it refuses with an
    error code, e.g. MAV_MISSION_NO_SPACE to the COUNT or an item's MAV_MISSION_INVALID_*)."""

    items: tuple[MissionItem, ...] | list[MissionItem] = ()
    _sent_last: bool = False  # the last item went out (an ACCEPTED before it is not for this upload)

    WANTS = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")

    def start(self, now: float) -> list:
        self.result, self.error, self._sent_last = None, None, not self.items
        return self._send(mavlink.MAVLink_mission_count_message(*self.target, len(self.items), self.mission_type),
                          now)

    def handle(self, msg, now: float) -> list:
        if not self.active or msg.get_type() not in self.WANTS or not self._ours(msg):
            return []
        if msg.get_type() == "MISSION_ACK":
            if msg.type != _ACCEPTED:
                self._fail(f"vehicle refused the upload (MAV_MISSION_RESULT {msg.type})", msg.type)
            elif self._sent_last:  # (an earlier upload's ACK, repeated, is not ours)
                self._finish(_ACCEPTED)
            return []
        if not 0 <= msg.seq < len(self.items):
            return []  # not an item of this mission: the vehicle's own timeout sorts it out
        self._sent_last = self._sent_last or msg.seq == len(self.items) - 1
        return self._send(self._item(self.items[msg.seq]), now)

    def _item(self, it: MissionItem):
        if self.legacy:
            from ruvifist_hil.mavlink.mission import item_message  # (the vehicle's float scaling)
            return item_message(it, *self.target, it.seq if it.current else -1, legacy=True)
        return mavlink.MAVLink_mission_item_int_message(
            *self.target, it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1, it.param2,
            it.param3, it.param4, it.x, it.y, it.z, self.mission_type)

    def _timeout(self) -> float:
        return self.timeouts.upload_item_s if self._last.get_type() != "MISSION_COUNT" else self.timeouts.list_s

    def _waiting_for(self) -> str:
        return "MISSION_REQUEST" if self._last.get_type() == "MISSION_COUNT" else "answer to an item"


@dataclass
class Download(Transfer):
    """Download: REQUEST_LIST, COUNT, then each item in order, and (``ack``) the ground
    station's MISSION_ACK that ends it on the vehicle's side too. :attr:`result` is ACCEPTED
    once all :attr:`items` are in, or the vehicle's error code."""

    ack: bool = True
    count: int | None = None
    items: list[MissionItem] = field(default_factory=list)

    WANTS = ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK")

    def start(self, now: float) -> list:
        self.result, self.error, self.count, self.items = None, None, None, []
        return self._send(mavlink.MAVLink_mission_request_list_message(*self.target, self.mission_type), now)

    def handle(self, msg, now: float) -> list:
        if not self.active or msg.get_type() not in self.WANTS or not self._ours(msg):
            return []
        mtype = msg.get_type()
        if mtype == "MISSION_ACK":
            if msg.type != _ACCEPTED:
                self._fail(f"vehicle refused the mission download (MAV_MISSION_RESULT {msg.type})", msg.type)
            return []
        if mtype == "MISSION_COUNT":
            if self.count is not None:
                return []  # a repeat (our REQUEST_LIST was resent)
            self.count = int(msg.count)
        elif self.count is None or msg.seq != len(self.items) or (mtype == "MISSION_ITEM") != self.legacy:
            return []  # out of sequence (a duplicate of a resent request): dropped
        else:
            try:
                self.items.append(self._item(msg))
            except MissionItemError as exc:  # a legacy item whose position is not a number
                self._fail(f"vehicle sent a bad item: {exc}", exc.result)
                return [mavlink.MAVLink_mission_ack_message(*self.target, exc.result, self.mission_type)]
        if len(self.items) < self.count:
            req = (mavlink.MAVLink_mission_request_message if self.legacy
                   else mavlink.MAVLink_mission_request_int_message)
            return self._send(req(*self.target, len(self.items), self.mission_type), now)
        self._finish(_ACCEPTED)
        return [mavlink.MAVLink_mission_ack_message(*self.target, _ACCEPTED, self.mission_type)] if self.ack else []

    def _item(self, msg) -> MissionItem:
        if self.legacy:
            from ruvifist_hil.mavlink.mission import item_from_legacy
            return item_from_legacy(msg)
        return item_from_int(msg)

    def _timeout(self) -> float:
        return self.timeouts.list_s if self.count is None else self.timeouts.item_s

    def _waiting_for(self) -> str:
        return "MISSION_COUNT" if self.count is None else f"item {len(self.items)}"
