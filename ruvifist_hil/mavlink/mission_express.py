"""The per-item messages of a mission transfer, from datagram straight to answer.

A 1000-item transfer is 1000 round trips of one small message each way. Through the general
path (transport -> link -> autopilot -> mission service -> link -> transport) one item costs
~20 µs of Python, about half of it in the layers rather than the protocol, and the ground
station waits for every answer. :class:`MissionExpress` is only plumbing around the mission
service's own decisions: a plain MISSION_ITEM_INT or MISSION_REQUEST_INT datagram (one whole
unsigned MAVLink 2 frame, good CRC) addressed to the vehicle the way the autopilot routes
(:func:`~.message.targets_us`, not our own frame) is turned into fields, given to
:meth:`MissionService.next_item_request` / :meth:`MissionService.requested_item` - the very
methods :meth:`MissionService.handle` decides with - and their answer sent back:

* MISSION_ITEM_INT: the next item of the upload in progress, from the uploading endpoint, valid,
  not the last (accepting that one commits the mission) - the next one requested, then the item
  taken (:meth:`MissionService.take`; the ground station waits for the request);
* MISSION_REQUEST_INT: an item of the mission (or download snapshot) the endpoint sees.

When the service says None (anything else: an item out of sequence or invalid, a request out of
range, another mission type), and for any other datagram - another message, a signed or odd
frame, a bad CRC (so that the link counts it) - the express path returns False and the general
path answers. Nothing here changes what the autopilot's generic bookkeeping watches (arming,
mode, the stored mission, the current item). A failure while deciding leaves the datagram to the
general path; one while answering (the datagram is taken by then, and an item stored as the
general path would) loses at most that answer, which the ground station's retry recovers; either
switches the path off, logged.
tests/system/mavlink/test_mission_express.py replays random transfers through both paths and compares
every byte and the state.
"""
from __future__ import annotations

import logging
import operator
from typing import Callable, Hashable

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.items import MissionItem
from ruvifist_hil.mavlink.fastpath import AVAILABLE, WireType, plain_ids
from ruvifist_hil.mavlink.message import COMPONENT_ID, targets_us
from ruvifist_hil.mavlink.mission import MissionService

_ITEM = WireType(mavlink.MAVLink_mission_item_int_message)
_REQUEST = WireType(mavlink.MAVLink_mission_request_int_message)
_ITEM_ID, _REQUEST_ID = _ITEM.cls.id, _REQUEST.cls.id
#: MISSION_ITEM_INT's wire tuple -> MissionItem's fields, and its target ids
_item_fields = operator.itemgetter(*(_ITEM.wire.index(f) for f in MissionItem._fields))
_item_targets = operator.itemgetter(_ITEM.wire.index("target_system"), _ITEM.wire.index("target_component"))
_request_fields = operator.itemgetter(*(_REQUEST.wire.index(f) for f in
                                        ("seq", "target_system", "target_component", "mission_type")))

_make_item = MissionItem._make

log = logging.getLogger(__name__)


class MissionExpress:
    """``express(datagram, peer_key) -> bool``: True if the datagram was one of the transfer's
    per-item messages and has been answered on ``link``.

    Parameters
    ----------
    mission : MissionService
    link : Link
        The link the datagrams come from (unsigned: signed links take the general path).
    system_id : int
        The vehicle's system id (targets 0 and this are ours; components 0 and 1).
    clock : callable
        The clock the services run on, s.
    """

    def __init__(self, mission: MissionService, link, system_id: int, clock: Callable[[], float]) -> None:
        self.mission = mission
        self.link = link
        self.system_id = system_id
        self.clock = clock
        self.enabled = AVAILABLE

    def __call__(self, data: bytes, key: Hashable) -> bool:
        ids = plain_ids(data) if self.enabled else None
        if ids is None:
            return False
        mid, sysid, compid = ids
        if mid != _ITEM_ID and mid != _REQUEST_ID:
            return False
        item = None
        try:  # deciding (nothing changes): after a failure the general path takes the datagram
            if mid == _ITEM_ID:
                answer, item = self._item(data, sysid, compid, key)
            else:
                answer = self._request(data, sysid, compid, key)
        except Exception:
            self._switch_off("deciding on")
            return False
        if answer is None:
            return False
        link = self.link
        try:  # answering: the datagram is taken; after a failure the ground station's retry recovers
            link.count_received(data)
            link.send(answer, key)
        except Exception:
            self._switch_off("answering")
        if item is not None:  # taken whatever the send did, as the general path does
            try:
                self.mission.take(item, self.clock(), False)
            except Exception:
                self._switch_off("taking")
        return True

    def _switch_off(self, doing: str) -> None:
        """A bug here must not take the vehicle down: log it, use the general path from now on."""
        log.exception("mission express path failed %s a datagram on %s; switched off", doing, self.link.name)
        self.enabled = False

    def _item(self, data: bytes, sysid: int, compid: int, key: Hashable):
        """MISSION_ITEM_INT: (the service's answer - the next request -, the item to take once
        it is sent); (None, None) if the service does not take it here."""
        payload = _ITEM.payload(data)
        if payload is None:
            return None, None  # bad CRC: the general path counts it as garbage
        vals = _ITEM.unpacker.unpack(payload)
        ts, tc = _item_targets(vals)
        if not targets_us(ts, tc, self.system_id) or (sysid, compid) == (self.system_id, COMPONENT_ID):
            return None, None  # not routed to the mission service (see Autopilot.handle)
        item = _make_item(_item_fields(vals))
        return self.mission.next_item_request((self.link.index, key, sysid, compid), item, False), item

    def _request(self, data: bytes, sysid: int, compid: int, key: Hashable):
        """MISSION_REQUEST_INT: the service's answer (the item), None if out of range."""
        payload = _REQUEST.payload(data)
        if payload is None:
            return None
        seq, ts, tc, mtype = _request_fields(_REQUEST.unpacker.unpack(payload))
        if not targets_us(ts, tc, self.system_id) or (sysid, compid) == (self.system_id, COMPONENT_ID):
            return None  # not routed to the mission service (see Autopilot.handle)
        return self.mission.requested_item((self.link.index, key, sysid, compid), seq, self.clock(), False, mtype)
