"""Mission microservice, vehicle side (https://mavlink.io/en/services/mission.html).

Sans-IO: :meth:`MissionService.handle` takes a received message, :meth:`MissionService.poll`
the time, and both return the messages to send. Time is injected, so the spec's timeouts and
retries are tested without sleeping. The per-item steps of a transfer are decided by
:meth:`MissionService.next_item_request` and :meth:`MissionService.requested_item`, for
:meth:`~MissionService.handle` and for the datagram-to-answer path of :mod:`.mission_express` alike.

Behaviour (spec, and where it differs from ArduPilot / PX4 / MAVSDK):

* Upload ``MISSION_COUNT -> MISSION_REQUEST_INT -> MISSION_ITEM_INT ... -> MISSION_ACK``.
  The item timeout is 250 ms; the request is resent up to 5 times, then the upload is dropped
  with ``MAV_MISSION_OPERATION_CANCELLED`` and a STATUSTEXT.
* **Atomic**: the new mission replaces the stored one only when the last item is accepted.
  Rejected (bad item), cancelled (GCS ``MISSION_ACK``), abandoned (timeouts) and denied uploads
  leave the previous mission exactly as it was (ArduPilot mixes old and new; MAVSDK keeps a
  partial mission on cancel).
* Out-of-sequence items are dropped and the expected one re-requested; a duplicate of the item
  just accepted is ignored (its successor is already requested, so no request storm).
  A lost final ACK is repeated when the GCS resends the last item.
* One upload at a time: a second ground station's ``MISSION_COUNT`` during an upload gets
  ``MAV_MISSION_DENIED`` and a STATUSTEXT naming who is uploading; nothing is mixed.
  The same ground station may restart its upload with a new COUNT at any time.
* Download is served from a snapshot taken at ``MISSION_REQUEST_LIST`` (so an upload finishing
  meanwhile cannot mix missions) and needs no closing ACK (MAVProxy never sends it); a new
  REQUEST_LIST is accepted at any time.
* Legacy ``MISSION_ITEM`` / ``MISSION_REQUEST`` (float lat/lon) are accepted and answered in
  kind, as the spec requires.
* Item 0 is a normal item (not home, unlike ArduPilot).
* ``mission_type`` fence and rally (MAVLink 2) go through the same protocol, each a store of
  its own, atomic and persisted like the mission (``fence.json``, ``rally.json`` next to
  ``mission.json``): fence items are checked one by one (:func:`~ruvifist_hil.mission.items.check_fence_item`)
  and as a whole at the last one (:func:`~ruvifist_hil.mission.fence.check_fence`: polygons
  complete); rally points are ``NAV_RALLY_POINT``.
* Sanity (:mod:`ruvifist_hil.mission.sanity`, with the vehicle's home and ``MIS_MAX_DIST_M``):
  a waypoint or rally point above the surface or too far from home is refused at that item.
* ``MISSION_COUNT(0)`` and ``MISSION_CLEAR_ALL`` clear; ``MISSION_SET_CURRENT`` and
  ``MAV_CMD_DO_SET_MISSION_CURRENT`` set the current item; MISSION_CURRENT is broadcast on
  every change; MISSION_ITEM_REACHED is broadcast when the controller reports an item reached.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.fence import check_fence
from ruvifist_hil.mission.items import (FENCE, RALLY, TYPE_NAMES, MissionItem, MissionItemError, coordinate_scale,
                                        check_item, item_from_int)
from ruvifist_hil.mission.sanity import Area
from ruvifist_hil.mavlink import persist
from ruvifist_hil.mavlink.fastpath import Prepacked
from ruvifist_hil.mavlink.heartbeat import CustomMode, VehicleState
from ruvifist_hil.mavlink.message import Out, Peer, Role, Scope, statustext

log = logging.getLogger(__name__)

HANDLES = frozenset({
    mavlink.MAVLINK_MSG_ID_MISSION_COUNT,
    mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT,
    mavlink.MAVLINK_MSG_ID_MISSION_ITEM,
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST,
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST,
    mavlink.MAVLINK_MSG_ID_MISSION_ACK,
    mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL,
    mavlink.MAVLINK_MSG_ID_MISSION_SET_CURRENT,
    mavlink.MAVLINK_MSG_ID_MISSION_ITEM_REACHED,
})

_MISSION = mavlink.MAV_MISSION_TYPE_MISSION
#: The stores, and the file each persists to (next to the mission's).
_TYPES = (_MISSION, FENCE, RALLY)
_FILES = {_MISSION: None, FENCE: "fence.json", RALLY: "rally.json"}
_INT32 = (-(2**31), 2**31 - 1)


@dataclass(frozen=True)
class MissionTimeouts:
    """Spec defaults: 250 ms per item, 5 retries."""

    item_s: float = 0.25
    max_retries: int = 5


@dataclass
class _Upload:
    peer: Peer
    count: int
    items: list
    deadline: float
    retries: int = 0
    legacy: bool = False
    mission_type: int = _MISSION
    endpoint: tuple = field(init=False, repr=False)  # of peer: compared once per item

    def __post_init__(self) -> None:
        self.endpoint = _endpoint(self.peer)

    @property
    def expected(self) -> int:
        return len(self.items)


def _endpoint(peer: Peer) -> tuple:
    return (peer.link, peer.key, peer.sysid, peer.compid)


def _snapshot_key(endpoint: tuple, mission_type: int):
    """Download snapshots: the mission's by endpoint (as the express path looks it up), the
    others' by (endpoint, type)."""
    return endpoint if mission_type == _MISSION else (endpoint, mission_type)


def item_from_legacy(msg) -> MissionItem:
    """A MissionItem from a legacy float MISSION_ITEM (lat/lon degrees -> degE7, local m -> 1e-4 m).

    Raises
    ------
    MissionItemError
        x or y not a finite number.
    """
    scale = coordinate_scale(msg.frame)
    coords = []
    for value, code, name in ((msg.x, mavlink.MAV_MISSION_INVALID_PARAM5_X, "x (latitude)"),
                              (msg.y, mavlink.MAV_MISSION_INVALID_PARAM6_Y, "y (longitude)")):
        if not math.isfinite(value):
            raise MissionItemError(msg.seq, code, f"{name} {value!r} is not a number")
        coords.append(min(max(round(value * scale), _INT32[0]), _INT32[1]))
    return MissionItem(msg.seq, msg.frame, msg.command, msg.param1, msg.param2, msg.param3,
                       msg.param4, coords[0], coords[1], msg.z, msg.current, msg.autocontinue,
                       msg.mission_type)


# one of each per item of a transfer: packed straight into their payloads (see Prepacked)
_item_int = Prepacked.factory(mavlink.MAVLink_mission_item_int_message)
_request_int = Prepacked.factory(mavlink.MAVLink_mission_request_int_message)


def item_message(item: MissionItem, sysid: int, compid: int, current: int, legacy: bool):
    """MISSION_ITEM_INT (or legacy MISSION_ITEM) for a download by ground station sysid/compid."""
    cur = 1 if item.seq == current else 0
    if not legacy:
        return _item_int(sysid, compid, item.seq, item.frame, item.command, cur,
                         item.autocontinue, item.param1, item.param2, item.param3, item.param4,
                         item.x, item.y, item.z, item.mission_type)
    scale = coordinate_scale(item.frame)
    return mavlink.MAVLink_mission_item_message(
        sysid, compid, item.seq, item.frame, item.command, cur, item.autocontinue,
        item.param1, item.param2, item.param3, item.param4, item.x / scale, item.y / scale,
        item.z, item.mission_type)


def request_message(seq: int, sysid: int, compid: int, legacy: bool, mission_type: int = _MISSION):
    """MISSION_REQUEST_INT (legacy uploads: MISSION_REQUEST) for item ``seq``, to sysid/compid."""
    make = mavlink.MAVLink_mission_request_message if legacy else _request_int
    return make(sysid, compid, seq, mission_type)


def _title(mission_type: int) -> str:
    return TYPE_NAMES[mission_type].capitalize()


class MissionService:
    """The vehicle's mission: storage, transfers, current item, progress.

    Parameters
    ----------
    state : VehicleState
        Mode, for MISSION_CURRENT.mission_state / mission_mode.
    capacity : callable
        Returns the largest accepted item count (parameter MIS_CAPACITY).
    path : Path, optional
        Where the mission persists (atomic JSON); loaded at start.
    timeouts : MissionTimeouts
    on_change : callable, optional
        Called with the new item tuple after every accepted upload or clear of the mission.
    area : callable, optional
        Returns the :class:`~ruvifist_hil.mission.sanity.Area` items must lie in (home,
        ``MIS_MAX_DIST_M``); None: no such check.
    on_fence_change : callable, optional
        Called with the new fence items after every accepted fence upload or clear.
    """

    handles = HANDLES

    def __init__(self, state: VehicleState, capacity: Callable[[], int] = lambda: 1000,
                 path: Path | None = None, timeouts: MissionTimeouts = MissionTimeouts(),
                 on_change: Callable[[tuple], None] | None = None,
                 area: Callable[[], Area] | None = None,
                 on_fence_change: Callable[[tuple], None] | None = None) -> None:
        self.state = state
        self.capacity = capacity
        self.path = Path(path) if path is not None else None
        self.timeouts = timeouts
        self.on_change = on_change
        self.area = area
        self.on_fence_change = on_fence_change
        self.items: tuple[MissionItem, ...] = ()
        self.fence_items: tuple[MissionItem, ...] = ()
        self.rally_items: tuple[MissionItem, ...] = ()
        self.current = 0
        self.started = False
        self.complete = False
        self.version = 0
        self.upload: _Upload | None = None
        self._snapshots: dict[tuple, tuple[MissionItem, ...]] = {}
        self._last_result: tuple | None = None  # (endpoint, seq, result, mission_type) of the last finished upload
        self.last_transfer_s = -math.inf  # when an upload or download message was last handled
        #: what was wrong with the stored mission at start, for the operator (empty: nothing)
        self.problems: list[str] = []
        if self.path is not None:
            for mtype in _TYPES:
                loaded = self._load(mtype)
                if loaded is None:
                    continue
                if mtype == _MISSION:
                    self.items, self.current = loaded
                else:
                    self._set_stored(mtype, loaded[0])

    # ------------------------------------------------------------------ stores
    def _load(self, mtype: int) -> tuple | None:
        """A stored set as an upload would have accepted it (each item well formed, a fence's
        polygons complete: a file edited or written by another version could stall the fence
        geometry), else None with the file set aside and the reason in :attr:`problems`."""
        where = self._path(mtype)
        try:
            loaded = persist.load_mission(where)
            if loaded is not None:
                for item in loaded[0]:
                    if item.mission_type != mtype:
                        raise persist.StateFileError(f"{where.name} item {item.seq} has mission_type "
                                                     f"{item.mission_type}, not {mtype}")
                    check_item(item)
                if mtype == FENCE:
                    check_fence(loaded[0])
        except (persist.StateFileError, MissionItemError) as exc:
            why = f"{where.name} item {exc.seq}: {exc.reason}" if isinstance(exc, MissionItemError) else exc
            self.problems.append(persist.set_aside(where, f"Stored {TYPE_NAMES[mtype]} not loaded: {why}"))
            log.warning("%s", self.problems[-1])
            return None
        return loaded

    def stored(self, mission_type: int = _MISSION) -> tuple[MissionItem, ...]:
        """The accepted items of ``mission_type`` (mission, fence or rally)."""
        if mission_type == FENCE:
            return self.fence_items
        if mission_type == RALLY:
            return self.rally_items
        return self.items

    def _set_stored(self, mission_type: int, items: tuple) -> None:
        if mission_type == FENCE:
            self.fence_items = items
        elif mission_type == RALLY:
            self.rally_items = items
        else:
            self.items = items

    def _path(self, mission_type: int) -> Path | None:
        if self.path is None or _FILES[mission_type] is None:
            return self.path
        return self.path.with_name(_FILES[mission_type])

    # ------------------------------------------------------------------ dispatch
    def handle(self, msg, peer: Peer, now: float) -> list[Out]:
        mid = msg.get_msgId()
        if mid == mavlink.MAVLINK_MSG_ID_MISSION_ITEM_REACHED:
            return self.item_reached(msg.seq, peer) if peer.role is Role.CONTROLLER else []
        if mid == mavlink.MAVLINK_MSG_ID_MISSION_SET_CURRENT:
            return self.set_current(msg.seq, peer)[1]
        mtype = getattr(msg, "mission_type", _MISSION)
        if mid == mavlink.MAVLINK_MSG_ID_MISSION_ACK:
            return self._on_ack(msg, peer)
        if mid == mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL and mtype == mavlink.MAV_MISSION_TYPE_ALL:
            return self._clear_all(peer)
        if mtype not in _TYPES:
            if mid in (mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT, mavlink.MAVLINK_MSG_ID_MISSION_ITEM):
                return []
            return [self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, mtype)] + statustext(
                f"Mission type {mtype} is not supported (0 mission, 1 fence, 2 rally)",
                mavlink.MAV_SEVERITY_WARNING, peer)
        if mid != mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL:
            self.last_transfer_s = now  # the next message of the transfer follows within ~0.1 ms
        if mid == mavlink.MAVLINK_MSG_ID_MISSION_COUNT:
            return self._on_count(msg.count, peer, now, mtype)
        if mid == mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT:
            return self._on_item(msg, peer, now, legacy=False)
        if mid == mavlink.MAVLINK_MSG_ID_MISSION_ITEM:
            return self._on_item(msg, peer, now, legacy=True)
        if mid == mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST:
            snap = self._snapshots[_snapshot_key(_endpoint(peer), mtype)] = self.stored(mtype)
            return [Out(mavlink.MAVLink_mission_count_message(peer.sysid, peer.compid, len(snap), mtype), peer)]
        if mid == mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT:
            return self._on_request(msg.seq, peer, now, legacy=False, mission_type=mtype)
        if mid == mavlink.MAVLINK_MSG_ID_MISSION_REQUEST:
            return self._on_request(msg.seq, peer, now, legacy=True, mission_type=mtype)
        if mid == mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL:
            return self._commit((), peer, f"{_title(mtype)} cleared", mtype)
        return []

    def _clear_all(self, peer: Peer) -> list[Out]:
        """MISSION_CLEAR_ALL of MAV_MISSION_TYPE_ALL: mission, fence and rally; the ACK names ALL."""
        outs = []
        for mtype in (FENCE, RALLY, _MISSION):
            if mtype != _MISSION and not self.stored(mtype):
                continue
            part = self._commit((), peer, None if mtype != _MISSION else "Mission, fence and rally cleared", mtype)
            acks = [o for o in part if o.msg.get_msgId() == mavlink.MAVLINK_MSG_ID_MISSION_ACK]
            if acks and acks[0].msg.type != mavlink.MAV_MISSION_ACCEPTED:
                return [self._ack(peer, acks[0].msg.type, mavlink.MAV_MISSION_TYPE_ALL)] + [
                    o for o in part if o not in acks]
            outs += [o for o in part if o not in acks and (  # one STATUSTEXT says what was cleared
                mtype == _MISSION or o.msg.get_msgId() != mavlink.MAVLINK_MSG_ID_STATUSTEXT)]
        return [self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mavlink.MAV_MISSION_TYPE_ALL)] + outs

    def poll(self, now: float) -> list[Out]:
        up = self.upload
        if up is None or now < up.deadline:
            return []
        up.retries += 1
        if up.retries > self.timeouts.max_retries:
            self.upload = None
            self._last_result = None
            name = TYPE_NAMES[up.mission_type]
            return [self._ack(up.peer, mavlink.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)] + statustext(
                f"{_title(up.mission_type)} upload stopped: no item {up.expected} after {self.timeouts.max_retries} "
                f"retries; previous {name} kept", mavlink.MAV_SEVERITY_WARNING, up.peer)
        up.deadline = now + self.timeouts.item_s
        return [self._request(up)]

    def next_deadline(self) -> float:
        return self.upload.deadline if self.upload is not None else math.inf

    # ------------------------------------------------------------------ upload
    def _on_count(self, count: int, peer: Peer, now: float, mtype: int = _MISSION) -> list[Out]:
        up = self.upload
        if up is not None and not up.peer.same_endpoint(peer):
            return [self._ack(peer, mavlink.MAV_MISSION_DENIED, mtype)] + statustext(
                f"{_title(mtype)} upload refused: {up.peer.where} is uploading now, retry later",
                mavlink.MAV_SEVERITY_WARNING, peer)
        self.upload = None
        if count == 0:
            return self._commit((), peer, f"{_title(mtype)} cleared", mtype)
        cap = int(self.capacity())
        if count > cap:
            return [self._ack(peer, mavlink.MAV_MISSION_NO_SPACE, mtype)] + statustext(
                f"{_title(mtype)} of {count} items refused: capacity is {cap} (MIS_CAPACITY)",
                mavlink.MAV_SEVERITY_WARNING, peer)
        self.upload = _Upload(peer, count, [], now + self.timeouts.item_s, mission_type=mtype)
        self._last_result = None
        return [self._request(self.upload)]

    def _on_item(self, msg, peer: Peer, now: float, legacy: bool) -> list[Out]:
        up = self.upload
        if up is None or not up.peer.same_endpoint(peer):
            last = self._last_result
            if (up is None and last is not None and last[0] == _endpoint(peer) and msg.seq == last[1]
                    and getattr(msg, "mission_type", _MISSION) == last[3]):
                return [self._ack(peer, last[2], last[3])]  # our final ACK was lost; say it again
            return []
        up.legacy = legacy
        if getattr(msg, "mission_type", _MISSION) != up.mission_type:
            return []  # an item of another type than the upload's: not part of it
        if msg.seq != up.expected:
            if msg.seq == up.expected - 1:
                return []  # duplicate of the item just taken; its successor is already requested
            up.deadline = now + self.timeouts.item_s
            return [self._request(up)]
        try:
            item = item_from_legacy(msg) if legacy else item_from_int(msg)
        except MissionItemError as err:
            return self._reject(peer, msg.seq, err, up.mission_type)
        request = self.next_item_request(up.endpoint, item, legacy)
        if request is not None:  # the usual case, decided as for the express path
            self.take(item, now, legacy)
            return [Out(request, peer)]
        try:  # not taken: invalid, the last item, or not a mission item
            self.check(item)
            if up.mission_type == FENCE and item.seq == up.count - 1:
                check_fence(up.items + [item])
        except MissionItemError as err:
            return self._reject(peer, msg.seq, err, up.mission_type)
        self.take(item, now, legacy)
        if up.expected < up.count:  # a fence or rally item (next_item_request decides mission items only)
            return [self._request(up)]
        self.upload = None
        self._last_result = (_endpoint(peer), msg.seq, mavlink.MAV_MISSION_ACCEPTED, up.mission_type)
        return self._commit(tuple(up.items), peer, None, up.mission_type)

    def check(self, item: MissionItem) -> None:
        """The decision on one item of an upload: well formed (:func:`check_item`, by its type)
        and, with ``area``, where the vehicle can go (:meth:`Area.check`)."""
        check_item(item)
        if self.area is not None and item.mission_type != FENCE:
            self.area().check(item)

    def _reject(self, peer: Peer, seq: int, err: MissionItemError, mtype: int = _MISSION) -> list[Out]:
        self.upload = None
        self._last_result = (_endpoint(peer), seq, err.result, mtype)
        return [self._ack(peer, err.result, mtype)] + statustext(
            f"{_title(mtype)} rejected, item {err.seq}: {err.reason}; previous {TYPE_NAMES[mtype]} kept",
            mavlink.MAV_SEVERITY_ERROR, peer)

    def next_item_request(self, endpoint: tuple, item: MissionItem, legacy: bool):
        """The per-item decision of an upload, made here for both paths (:meth:`handle` and
        :mod:`.mission_express`): if ``item`` from ``endpoint`` (link, key, sysid, compid) is the
        next item of the upload in progress from there, valid, and not its last, the request for
        the item after it; the caller sends it and then :meth:`take` s the item (the ground
        station waits for the request, not for the bookkeeping).

        Anything else - no upload from ``endpoint``, another sequence number, an invalid item,
        the last item (accepting it commits the mission), another mission type - returns None:
        :meth:`handle` answers it. Nothing changes here.
        """
        up = self.upload
        if (up is None or up.endpoint != endpoint or item.seq != up.expected
                or item.seq >= up.count - 1 or item.mission_type != _MISSION
                or up.mission_type != _MISSION):
            return None
        try:
            self.check(item)
        except MissionItemError:
            return None
        return request_message(item.seq + 1, endpoint[2], endpoint[3], legacy)

    def take(self, item: MissionItem, now: float, legacy: bool) -> None:
        """Add the next item (checked) to the upload in progress."""
        up = self.upload
        up.legacy = legacy
        up.items.append(item)
        up.retries = 0
        self.last_transfer_s = now
        if up.expected < up.count:
            up.deadline = now + self.timeouts.item_s

    def _on_ack(self, msg, peer: Peer) -> list[Out]:
        mtype = getattr(msg, "mission_type", _MISSION)
        up = self.upload
        if up is not None and up.peer.same_endpoint(peer) and up.mission_type == mtype:
            self.upload = None
            return statustext(f"{_title(mtype)} upload cancelled by {peer.where}; previous {TYPE_NAMES[mtype]} kept",
                              mavlink.MAV_SEVERITY_INFO, peer)
        self._snapshots.pop(_snapshot_key(_endpoint(peer), mtype), None)  # end of a download
        return []

    def _commit(self, items: tuple, peer: Peer, text: str | None, mtype: int = _MISSION) -> list[Out]:
        """Replace the stored items of ``mtype`` (persist first, then ACK)."""
        path = self._path(mtype)
        name = TYPE_NAMES[mtype]
        if path is not None:
            try:
                persist.save_mission(path, items, 0)
            except OSError as exc:
                return [self._ack(peer, mavlink.MAV_MISSION_ERROR, mtype)] + statustext(
                    f"{_title(mtype)} not stored ({exc.strerror}); previous {name} kept",
                    mavlink.MAV_SEVERITY_ERROR, peer)
        if mtype != _MISSION:
            self._set_stored(mtype, items)
            if mtype == FENCE and self.on_fence_change is not None:
                self.on_fence_change(items)
            return [self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mtype)] + statustext(
                text or f"{_title(mtype)} of {len(items)} items accepted", peer=None)
        self.items = items
        self.current = 0
        self.complete = False
        if not items:
            self.started = False
        self.version += 1
        if self.on_change is not None:
            self.on_change(items)
        outs = [self._ack(peer, mavlink.MAV_MISSION_ACCEPTED), self.current_out()]
        outs += statustext(text or f"Mission of {len(items)} items accepted", peer=None)
        return outs

    # ------------------------------------------------------------------ download
    def download_items(self, endpoint: tuple, mission_type: int = _MISSION) -> tuple[MissionItem, ...]:
        """What a download by ``endpoint`` (link, key, sysid, compid) serves: the snapshot its
        REQUEST_LIST took, else the stored items of ``mission_type``."""
        return self._snapshots.get(_snapshot_key(endpoint, mission_type), self.stored(mission_type))

    def requested_item(self, endpoint: tuple, seq: int, now: float, legacy: bool,
                       mission_type: int = _MISSION):
        """A download's request for item ``seq``, decided here for both paths (:meth:`handle`
        and :mod:`.mission_express`): the item message for ``endpoint`` (link, key, sysid,
        compid), from its snapshot; None, nothing done, if ``seq`` is out of range or it is not
        about the mission (:meth:`handle` answers it)."""
        if mission_type != _MISSION:
            return None  # fence and rally: the general path (few items, no hot path)
        items = self._snapshots.get(endpoint, self.items)  # (download_items of the mission, inlined)
        if not 0 <= seq < len(items):
            return None
        self.last_transfer_s = now
        return item_message(items[seq], endpoint[2], endpoint[3], self.current, legacy)

    def _on_request(self, seq: int, peer: Peer, now: float, legacy: bool, mission_type: int = _MISSION) -> list[Out]:
        if mission_type == _MISSION:
            answer = self.requested_item(_endpoint(peer), seq, now, legacy)
        else:
            items = self.download_items(_endpoint(peer), mission_type)
            answer = item_message(items[seq], peer.sysid, peer.compid, 0, legacy) if 0 <= seq < len(items) else None
        if answer is None:
            n = len(self.download_items(_endpoint(peer), mission_type))
            return [self._ack(peer, mavlink.MAV_MISSION_INVALID_SEQUENCE, mission_type)] + statustext(
                f"{_title(mission_type)} item {seq} requested, the {TYPE_NAMES[mission_type]} has {n}",
                mavlink.MAV_SEVERITY_WARNING, peer)
        return [Out(answer, peer)]

    # ------------------------------------------------------------------ progress
    def set_current(self, seq: int, peer: Peer | None = None) -> tuple[int, list[Out]]:
        """Make ``seq`` the current item. Returns (MAV_RESULT, messages)."""
        if not 0 <= seq < len(self.items):
            return mavlink.MAV_RESULT_DENIED, [self.current_out(peer)] + statustext(
                f"Cannot set current item {seq}: the mission has {len(self.items)} items",
                mavlink.MAV_SEVERITY_WARNING, peer)
        self.current = int(seq)
        self.complete = False
        return mavlink.MAV_RESULT_ACCEPTED, [self.current_out()]

    def start(self, first: int = 0) -> tuple[int, list[Out]]:
        """MAV_CMD_MISSION_START: begin at ``first`` (0 = from the current item)."""
        if not self.items:
            return mavlink.MAV_RESULT_DENIED, statustext(
                "Cannot start: no mission uploaded", mavlink.MAV_SEVERITY_WARNING)
        if not any(it.is_nav for it in self.items[first:]):
            return mavlink.MAV_RESULT_DENIED, statustext(
                f"Cannot start at item {first}: no waypoint or loiter item from there on, nothing to fly to",
                mavlink.MAV_SEVERITY_WARNING)
        if first and not 0 <= first < len(self.items):
            return mavlink.MAV_RESULT_DENIED, statustext(
                f"Cannot start at item {first}: the mission has {len(self.items)} items",
                mavlink.MAV_SEVERITY_WARNING)
        if first or self.complete:
            self.current = int(first)
        self.started = True
        self.complete = False
        return mavlink.MAV_RESULT_ACCEPTED, [self.current_out()]

    def item_reached(self, seq: int, peer: Peer | None = None) -> list[Out]:
        """The controller reached item ``seq``: broadcast it and advance the current item."""
        if not 0 <= seq < len(self.items):
            return []
        outs = [Out(mavlink.MAVLink_mission_item_reached_message(seq), None, Scope.ALL)]
        if not any(it.is_nav for it in self.items[seq + 1:]):  # nothing left to fly to (an RTL
            # reached goes on to the items after it, as ArduSub's verify_RTL() does)
            self.complete = True
            self.current = seq
            outs += [self.current_out()] + statustext(f"Mission complete ({len(self.items)} items)")
        elif seq >= self.current:
            self.current = seq + 1
            outs.append(self.current_out())
        return outs

    @property
    def mission_state(self) -> int:
        if not self.items:
            return mavlink.MISSION_STATE_NO_MISSION
        if self.complete:
            return mavlink.MISSION_STATE_COMPLETE
        if not self.started:
            return mavlink.MISSION_STATE_NOT_STARTED
        return mavlink.MISSION_STATE_ACTIVE if self.state.mode is CustomMode.AUTO else mavlink.MISSION_STATE_PAUSED

    def current_message(self):
        mode = 1 if self.state.mode is CustomMode.AUTO else 2
        return mavlink.MAVLink_mission_current_message(self.current, len(self.items),
                                                       self.mission_state, mode)

    def current_out(self, peer: Peer | None = None) -> Out:
        return Out(self.current_message(), peer, Scope.ALL)

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _request(up: _Upload) -> Out:
        return Out(request_message(up.expected, up.peer.sysid, up.peer.compid, up.legacy, up.mission_type), up.peer)

    @staticmethod
    def _ack(peer: Peer, result: int, mission_type: int = _MISSION) -> Out:
        return Out(mavlink.MAVLink_mission_ack_message(peer.sysid, peer.compid, result, mission_type), peer)


__all__ = ["MissionService", "MissionTimeouts", "item_from_legacy", "item_message",
           "request_message"]
