"""A faster MAVLink 2 codec for the hot path of unsigned, scalar-only messages.

pymavlink's generic ``decode`` / ``pack`` spend most of their time in bookkeeping; a mission
transfer is one small message each way per item. This module decodes and packs such messages
with one precompiled ``struct`` and the same CRC-16/MCRF4XX (``fastcrc``, which pymavlink itself
uses), producing exactly the bytes and message objects pymavlink produces (tested against it).
Anything else - signed frames, messages with arrays or strings, MAVLink 1 - goes the ordinary
pymavlink way; without ``fastcrc`` the fast path is off.
"""
from __future__ import annotations

import struct

from pymavlink.dialects.v20 import common as mavlink

try:
    from fastcrc.crc16 import mcrf4xx as _crc
except Exception:  # pragma: no cover - pymavlink falls back to its slow CRC too
    _crc = None

_HDR = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")


def _scalar_only(cls) -> bool:
    return sum(cls.lengths) == len(cls.lengths) and not any(t == "char" for t in cls.fieldtypes)


class FastCodec:
    """Decode / pack of a fixed set of message ids; ``None`` means "use pymavlink"."""

    def __init__(self, msg_ids) -> None:
        self.types = {}
        if _crc is None:
            return
        for mid in msg_ids:
            cls = mavlink.mavlink_map.get(mid)
            if cls is None or not _scalar_only(cls):
                continue
            self.types[mid] = (cls, cls.unpacker, cls.unpacker.size, tuple(cls.orders),
                               bytes([cls.crc_extra]), tuple(cls.ordered_fieldnames))

    def decode(self, data: bytes):
        """The message in one unsigned MAVLink 2 frame, None if not handled here.

        Raises
        ------
        mavlink.MAVError
            Bad CRC (the frame is garbage).
        """
        if len(data) < 12 or data[0] != 0xFD or data[2] != 0:
            return None
        mid = data[7] | data[8] << 8 | data[9] << 16
        t = self.types.get(mid)
        plen = data[1]
        if t is None or len(data) != plen + 12:
            return None
        cls, unpacker, size, orders, extra, _ = t
        end = 10 + plen
        crc = data[end] | data[end + 1] << 8
        if _crc(bytes(data[1:end]) + extra, 0xFFFF) != crc:
            raise mavlink.MAVError(f"invalid MAVLink CRC in msgID {mid}")
        payload = bytes(data[10:end])
        if plen < size:
            payload += bytes(size - plen)
        elif plen > size:
            payload = payload[:size]
        vals = unpacker.unpack(payload)
        m = cls(*[vals[i] for i in orders])
        m._signed = False
        m._msgbuf = bytearray(data)
        m._payload = data[10:end]
        m._crc = crc
        m._header = mavlink.MAVLink_header(mid, 0, data[3], plen, data[4], data[5], data[6])
        return m

    def pack(self, msg, mav: mavlink.MAVLink) -> bytes | None:
        """``msg`` packed exactly as ``msg.pack(mav)`` would, or None if not handled here."""
        mid = msg.id
        t = self.types.get(mid)
        if t is None or mav.signing.sign_outgoing:
            return None
        cls, unpacker, _, _, extra, names = t
        payload = unpacker.pack(*[getattr(msg, n) for n in names])
        plen = len(payload)
        while plen > 1 and payload[plen - 1] == 0:
            plen -= 1
        body = _HDR.pack(0xFD, plen, 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                         mid & 0xFFFF, mid >> 16) + payload[:plen]
        crc = _crc(body[1:] + extra, 0xFFFF)
        return body + _CRC.pack(crc)


#: The messages of a mission transfer, and the parameter read a GCS repeats.
HOT_MESSAGES = (
    mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT, mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST, mavlink.MAVLINK_MSG_ID_MISSION_ITEM,
    mavlink.MAVLINK_MSG_ID_MISSION_ACK, mavlink.MAVLINK_MSG_ID_MISSION_COUNT,
)
