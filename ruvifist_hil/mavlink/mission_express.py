"""The per-item messages of a mission transfer, from datagram straight to answer.

A 1000-item transfer is 1000 round trips of one small message each way. Through the general
path (transport -> link -> autopilot -> mission service -> link -> transport) one item costs
~20 µs of Python, about half of it in the layers rather than the protocol, and the ground
station waits for every answer. :class:`MissionExpress` takes exactly the messages whose
handling the transfer in progress has already decided:

* MISSION_ITEM_INT with the next sequence number of the upload in progress, from the
  uploading endpoint, valid - except the last item (accepting it commits the mission);
* MISSION_REQUEST_INT for an item of the mission (or download snapshot) the endpoint sees,

and answers them through the mission service's own state (:meth:`MissionService.take_item`,
:func:`~.mission.item_message`: same checks, same state change, the same bytes sent). Anything
else - another message, a signed or odd frame, an item out of sequence or invalid, a request
out of range - it leaves alone (returns False), and the general path answers it; a bad CRC too,
so that the link counts it. Nothing here changes what the autopilot's generic bookkeeping
watches (arming, mode, the stored mission, the current item). A failure while deciding leaves
the datagram to the general path; one while answering (the datagram is taken by then) loses at
most that answer, which the ground station's retry recovers; either switches the path off,
logged. tests/mavlink/test_mission_express.py replays random transfers through both paths and
compares every byte and the state.
"""
from __future__ import annotations

import logging
import operator
from typing import Callable, Hashable

from pymavlink.dialects.v20 import common as mavlink

from ..mission_items import MissionItem, MissionItemError, check_item
from .fastpath import AVAILABLE, WireType
from .message import COMPONENT_ID, targets_us
from .mission import MissionService, item_message, request_message

_ITEM = WireType(mavlink.MAVLink_mission_item_int_message)
_REQUEST = WireType(mavlink.MAVLink_mission_request_int_message)
#: MISSION_ITEM_INT's wire tuple -> MissionItem's fields, and its target ids / mission_type
_as_item = operator.itemgetter(*(_ITEM.wire.index(f) for f in MissionItem._fields))
_item_targets = operator.itemgetter(_ITEM.wire.index("target_system"), _ITEM.wire.index("target_component"))
_ITEM_TYPE = _ITEM.wire.index("mission_type")
_request_fields = operator.itemgetter(*(_REQUEST.wire.index(f) for f in
                                        ("seq", "target_system", "target_component", "mission_type")))
_MISSION = mavlink.MAV_MISSION_TYPE_MISSION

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
        n = len(data)
        if not self.enabled or n < 12 or data[0] != 0xFD or data[2] != 0 or n != data[1] + 12:
            return False  # not one whole unsigned MAVLink 2 frame
        mid = data[7] | data[8] << 8 | data[9] << 16
        try:  # deciding: nothing has been done yet, so after a failure the general path takes it
            if mid == mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT:
                decided = self._next_item(data, key)
            elif mid == mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT:
                decided = self._requested_item(data, key)
            else:
                return False
        except Exception:
            self._switch_off("deciding on")
            return False
        if decided is None:
            return False
        answer, up, item = decided
        link = self.link
        try:  # doing: the datagram is taken; after a failure the ground station's retry recovers
            link.count_received(data)
            link.send(answer, key)  # first: the ground station waits for it
            if up is not None:
                self.mission.take_item(up, item, self.clock(), legacy=False)
            else:
                self.mission.last_transfer_s = self.clock()
        except Exception:
            self._switch_off("answering")
        return True

    def _switch_off(self, doing: str) -> None:
        """A bug here must not take the vehicle down: log it, use the general path from now on."""
        log.exception("mission express path failed %s a datagram on %s; switched off", doing, self.link.name)
        self.enabled = False


    def _next_item(self, data: bytes, key: Hashable):
        """(request for the item after it, upload, item) if this is the upload's next item and
        valid, not the last; else None."""
        up = self.mission.upload
        p = up.peer if up is not None else None
        if (p is None or p.link != self.link.index or p.key != key or p.sysid != data[5]
                or p.compid != data[6] or up.expected >= up.count - 1):
            return None  # no upload from this endpoint, or the item that commits
        payload = _ITEM.payload(data)
        if payload is None:
            return None  # bad CRC: the general path counts it as garbage
        vals = _ITEM.unpacker.unpack(payload)
        if not targets_us(*_item_targets(vals), self.system_id) or vals[_ITEM_TYPE] != _MISSION:
            return None
        item = MissionItem._make(_as_item(vals))
        if item.seq != up.expected:
            return None
        try:
            check_item(item)
        except MissionItemError:
            return None  # the general path rejects it, with its reasons
        return request_message(item.seq + 1, p.sysid, p.compid, False), up, item

    def _requested_item(self, data: bytes, key: Hashable):
        """(the item message, None, None) for an in-range MISSION_REQUEST_INT; else None."""
        sysid, compid = data[5], data[6]
        if (sysid, compid) == (self.system_id, COMPONENT_ID):
            return None  # our own frame looped back
        payload = _REQUEST.payload(data)
        if payload is None:
            return None
        seq, ts, tc, mtype = _request_fields(_REQUEST.unpacker.unpack(payload))
        if not targets_us(ts, tc, self.system_id) or mtype != _MISSION:
            return None
        mission = self.mission
        items = mission.download_items((self.link.index, key, sysid, compid))
        if not 0 <= seq < len(items):
            return None  # the general path explains
        return item_message(items[seq], sysid, compid, mission.current, False), None, None
