"""A faster MAVLink 2 codec for the hot paths: unsigned messages of numeric fields.

pymavlink's generic ``decode`` / ``pack`` spend most of their time in bookkeeping; a mission
transfer is one small message each way per item and a lockstep HIL step four messages. This
module decodes and packs such messages with one precompiled ``struct`` and the same
CRC-16/MCRF4XX (``fastcrc``, which pymavlink itself uses), producing exactly the bytes and
message objects pymavlink produces (tested against it, arrays and extension fields included).
Anything else - signed frames, messages with strings, MAVLink 1 - goes the ordinary pymavlink
way; without ``fastcrc`` the fast path is off.

It is also the one place that reads MAVLink frame headers from bytes (:func:`header`): the link,
the mission express path and the controller's transport use it rather than indexing bytes.

pymavlink's message objects are filled in here the way its own ``decode`` fills them, private
attributes included (``_header``, ``_msgbuf``, ``_payload``, ``_crc``, ``_signed``): pyproject.toml
pins pymavlink to the tested range, and tests/unit/mavlink/test_fastpath.py compares the objects
attribute for attribute, so a pymavlink that changes them fails there first.
"""
from __future__ import annotations

import functools
import operator
import struct
from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink

try:
    from fastcrc.crc16 import mcrf4xx as _crc
except Exception:  # pragma: no cover - pymavlink falls back to its slow CRC too
    _crc = None

#: MAVLink 2 header: magic, payload length, incompat flags, compat flags, seq, system, component,
#: message id (low 16 bits, high 8 bits); MAVLink 1: magic, length, seq, system, component, id
_HDR = struct.Struct("<BBBBBBBHB")
_HDR_V1 = struct.Struct("<BBBBBB")
_CRC = struct.Struct("<H")
V2, V1 = mavlink.PROTOCOL_MARKER_V2, mavlink.PROTOCOL_MARKER_V1
SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_V2_OVERHEAD = mavlink.HEADER_LEN_V2 + 2  # header and CRC: 12 bytes around the payload
_V1_OVERHEAD = mavlink.HEADER_LEN_V1 + 2  # 8
_SIGNED_OVERHEAD = _V2_OVERHEAD + mavlink.MAVLINK_SIGNATURE_BLOCK_LEN  # 25


class Header(NamedTuple):
    """A frame's header as its bytes say (nothing checked beyond the magic byte and the length
    of a header): ``size`` is the whole frame's length, header to CRC or signature."""

    version: int  # 2 or 1
    length: int  # payload bytes
    incompat_flags: int  # (MAVLink 1: 0)
    compat_flags: int
    seq: int
    sysid: int
    compid: int
    msgid: int
    size: int


_tuple = tuple.__new__  # a Header from a tuple: half the cost of Header(...) (once per frame received)


def header(data: bytes, offset: int = 0) -> Header | None:
    """The header of the frame starting at ``data[offset]``; None if none starts there (not a
    MAVLink magic byte, or fewer bytes left than the smallest frame has)."""
    n = len(data) - offset
    if n >= _V2_OVERHEAD and data[offset] == V2:
        _, plen, incompat, compat, seq, sysid, compid, lo, hi = _HDR.unpack_from(data, offset)
        return _tuple(Header, (2, plen, incompat, compat, seq, sysid, compid, lo | hi << 16,
                               plen + (_SIGNED_OVERHEAD if incompat & SIGNED else _V2_OVERHEAD)))
    if n >= _V1_OVERHEAD and data[offset] == V1:
        _, plen, seq, sysid, compid, mid = _HDR_V1.unpack_from(data, offset)
        return _tuple(Header, (1, plen, 0, 0, seq, sysid, compid, mid, plen + _V1_OVERHEAD))
    return None


def plain_frame(data: bytes) -> Header | None:
    """The header of ``data`` if it is exactly one unsigned MAVLink 2 frame without incompat
    flags (what the fast codec and the mission express path take); else None."""
    n = len(data)  # (header()'s V2 case, for the one kind of frame it is asked about most)
    if n < _V2_OVERHEAD or data[0] != V2:
        return None
    _, plen, incompat, compat, seq, sysid, compid, lo, hi = _HDR.unpack_from(data)
    if incompat or n != plen + _V2_OVERHEAD:
        return None
    return _tuple(Header, (2, plen, 0, compat, seq, sysid, compid, lo | hi << 16, n))


def plain_ids(data: bytes) -> tuple[int, int, int] | None:
    """(message id, system id, component id) of ``data`` if it is what :func:`plain_frame`
    takes; else None. (The mission express path's question, for every datagram of a transfer.)"""
    n = len(data)
    if n < _V2_OVERHEAD or data[0] != V2 or data[2] or n != data[1] + _V2_OVERHEAD:
        return None
    return data[7] | data[8] << 8 | data[9] << 16, data[5], data[6]


def _supported(cls) -> bool:
    return not any(t == "char" for t in cls.fieldtypes)


@functools.lru_cache(maxsize=None)
def _decode_plan(cls):
    """Per declared field, (start, length or 0 for a scalar) in the unpacked wire tuple."""
    starts, pos = [], 0
    for n in cls.lengths:  # wire order
        starts.append(pos)
        pos += n
    return tuple((starts[w], cls.array_lengths[w]) for w in cls.orders)


def _message(cls, vals):
    """A ``cls`` message from its unpacked wire tuple (arrays regrouped, declared order)."""
    return cls(*[vals[s] if n == 0 else list(vals[s:s + n]) for s, n in _decode_plan(cls)])


def _getter(make, keys):
    """``make(*keys)`` returning a tuple for one key too (attrgetter / itemgetter do not)."""
    if len(keys) == 1:
        one = make(keys[0])
        return lambda obj: (one(obj),)
    return make(*keys)


#: False without ``fastcrc``: then every message goes the pymavlink way
AVAILABLE = _crc is not None


class WireType:
    """What packing and unpacking one message type needs, precomputed. For messages without
    arrays, ``fields`` (attributes in wire order) and ``declared`` (wire tuple -> constructor
    order) are single C calls."""

    __slots__ = ("cls", "unpacker", "size", "scalar", "extra", "wire", "arrays", "fields", "declared")

    def __init__(self, cls) -> None:
        self.cls = cls
        self.unpacker = cls.unpacker
        self.size = cls.unpacker.size
        self.scalar = not any(cls.array_lengths)
        self.extra = bytes([cls.crc_extra])
        self.wire = tuple(cls.ordered_fieldnames)
        self.arrays = frozenset(n for n, a in zip(cls.ordered_fieldnames, cls.array_lengths) if a)
        self.fields = _getter(operator.attrgetter, self.wire)
        self.declared = _getter(operator.itemgetter, tuple(cls.orders))

    def payload(self, data: bytes) -> bytes | None:
        """The full-length payload of ``data``, one whole unsigned MAVLink 2 frame of this type
        (trailing zeros put back, extension bytes of a newer dialect cut); None if its CRC is wrong."""
        end = len(data) - 2
        if _crc(bytes(data[1:end]) + self.extra, 0xFFFF) != data[end] | data[end + 1] << 8:
            return None
        plen, size = end - 10, self.size
        if plen < size:  # MAVLink 2 trims trailing zeros
            return bytes(data[10:end]) + bytes(size - plen)
        return bytes(data[10:10 + size])


class FastCodec:
    """Decode / pack of a fixed set of message ids; ``None`` means "use pymavlink"."""

    def __init__(self, msg_ids) -> None:
        self.types: dict[int, WireType] = {}
        if not AVAILABLE:
            return
        for mid in msg_ids:
            cls = mavlink.mavlink_map.get(mid)
            if cls is not None and _supported(cls):
                self.types[mid] = WireType(cls)

    def decode(self, data: bytes):
        """The message in one unsigned MAVLink 2 frame, None if not handled here.

        Raises
        ------
        mavlink.MAVError
            Bad CRC (the frame is garbage).
        """
        h = plain_frame(data)
        t = self.types.get(h.msgid) if h is not None else None
        if t is None:
            return None
        payload = t.payload(data)
        if payload is None:
            raise mavlink.MAVError(f"invalid MAVLink CRC in msgID {h.msgid}")
        end = len(data) - 2
        vals = t.unpacker.unpack(payload)
        m = t.cls(*t.declared(vals)) if t.scalar else _message(t.cls, vals)
        m._signed = False
        m._msgbuf = buf = bytearray(data)
        m._payload = buf[6:end]  # as pymavlink's decode has it (from byte 6, MAVLink 1's header length)
        m._crc = data[end] | data[end + 1] << 8
        mh = m._header  # the constructor's MAVLink_header(mid): fill in the frame's fields
        mh.mlen, mh.seq, mh.srcSystem, mh.srcComponent, mh.compat_flags = h.length, h.seq, h.sysid, h.compid, h.compat_flags
        return m

    def pack(self, msg, mav: mavlink.MAVLink) -> bytes | None:
        """``msg`` packed exactly as ``msg.pack(mav)`` would, or None if not handled here."""
        mid = type(msg).id  # not msg.id: HIL_SENSOR has a field named id
        t = self.types.get(mid)
        if t is None or mav.signing.sign_outgoing:
            return None
        if t.scalar:
            payload = t.unpacker.pack(*t.fields(msg))
        else:
            flat = []
            arrays = t.arrays
            for n in t.wire:
                v = getattr(msg, n)
                if n in arrays:
                    flat.extend(v)
                else:
                    flat.append(v)
            payload = t.unpacker.pack(*flat)
        return self.frame(mid, payload, mav.seq, mav.srcSystem, mav.srcComponent, t.extra)

    @staticmethod
    def frame(mid: int, payload: bytes, seq: int, sysid: int, compid: int, extra: bytes) -> bytes:
        """An unsigned MAVLink 2 frame around a full-length ``payload`` (trailing zeros trimmed)."""
        payload = payload.rstrip(b"\0") or payload[:1]
        body = _HDR.pack(V2, len(payload), 0, 0, seq, sysid, compid, mid & 0xFFFF, mid >> 16) + payload
        return body + _CRC.pack(_crc(body[1:] + extra, 0xFFFF))


class Prepacked:
    """A message given as its full-length payload in wire order, built without a pymavlink
    object (the sim's state messages every physics step, mission requests and items during a
    transfer): a link frames it directly, or through :meth:`message` where it signs.

    Anything else - a field (``p.seq``), ``pack()``, ``to_dict()`` - is read from the equivalent
    pymavlink message, decoded again at each access (cheap, and rare off the hot path), so code
    and tests treat it as that message. It does not compare equal to one: compare fields, or
    ``p.message()``."""

    __slots__ = ("cls", "payload")

    def __init__(self, cls, payload: bytes) -> None:
        self.cls = cls
        self.payload = payload

    @staticmethod
    def factory(cls):
        """``make(*fields)``: a Prepacked ``cls`` from its fields in the order pymavlink's
        constructor takes them (messages without arrays)."""
        if any(cls.array_lengths):
            raise ValueError(f"{cls.msgname} has arrays: pack its payload directly")
        to_wire = _getter(operator.itemgetter, tuple(cls.fieldnames.index(n) for n in cls.ordered_fieldnames))
        pack = cls.unpacker.pack
        return lambda *fields: Prepacked(cls, pack(*to_wire(fields)))

    def get_type(self) -> str:
        return self.cls.msgname

    def get_msgId(self) -> int:
        return self.cls.id

    def message(self):
        """The pymavlink message with these fields."""
        return _message(self.cls, self.cls.unpacker.unpack(self.payload))

    def __getattr__(self, name: str):
        if name in Prepacked.__slots__ or name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.message(), name)

    def __repr__(self) -> str:
        return f"Prepacked({self.message()})"

    def frame(self, mav: mavlink.MAVLink) -> bytes:
        """Packed as ``self.message().pack(mav)`` would be."""
        if _crc is None or mav.signing.sign_outgoing:
            return self.message().pack(mav)
        return FastCodec.frame(self.cls.id, self.payload, mav.seq, mav.srcSystem, mav.srcComponent,
                               bytes((self.cls.crc_extra,)))


#: The messages of a mission transfer, and the parameter read a GCS repeats.
HOT_MESSAGES = (
    mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT, mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST, mavlink.MAVLINK_MSG_ID_MISSION_ITEM,
    mavlink.MAVLINK_MSG_ID_MISSION_ACK, mavlink.MAVLINK_MSG_ID_MISSION_COUNT,
)
#: The messages of a lockstep HIL step (sim -> controller state, controller -> ESCs).
HIL_MESSAGES = (
    mavlink.MAVLINK_MSG_ID_ODOMETRY, mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
    mavlink.MAVLINK_MSG_ID_HIL_SENSOR, mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS,
)
