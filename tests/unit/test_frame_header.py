"""One reader of MAVLink frame headers (ruvifist_hil/mavlink/fastpath.py ``header``): it says
what pymavlink's parser reads from the same bytes, and the link, the fast codec, the mission
express path and the controller's transport, which all use it now, decide as their own byte
indexing did before (kept here as the reference)."""
from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.fastpath import SIGNED, header, plain_frame
from ruvifist_hil.mavlink.link import single_frame

ids = st.integers(0, 255)


def _encoder(signed: bool, sysid: int, compid: int, seq: int):
    mav = mavlink.MAVLink(None, sysid, compid, use_native=False)
    mav.seq = seq
    if signed:
        mav.signing.secret_key, mav.signing.link_id, mav.signing.sign_outgoing = bytes(range(32)), 3, True
        mav.signing.timestamp = 1000
    return mav


MESSAGES = [
    lambda: mavlink.MAVLink_heartbeat_message(12, 8, 0, 0, 3, 3),
    lambda: mavlink.MAVLink_mission_request_int_message(0, 0, 0, 0),  # payload trimmed to 1 byte
    lambda: mavlink.MAVLink_mission_item_int_message(1, 1, 7, 6, 16, 0, 1, 0, 2, 0, 0, 437500000, 112500000, 3, 0),
    lambda: mavlink.MAVLink_odometry_message(10_000, 1, 12, 1, 2, 3, [1, 0, 0, 0], 0.5, 0, 0, 0, 0, 0.1,
                                             [0.0] * 21, [0.0] * 21, 0, 0, 100),  # id 331: three id bytes
    lambda: mavlink.MAVLink_statustext_message(6, b"hello", 0, 0),
]


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(range(len(MESSAGES))), st.booleans(), st.booleans(), ids, ids, ids)
def test_the_header_says_what_pymavlink_reads(which, v1, signed, sysid, compid, seq):
    msg = MESSAGES[which]()
    if v1 and msg.id > 255:
        return  # MAVLink 1 has one id byte
    frame = bytes(msg.pack(_encoder(signed and not v1, sysid, compid, seq), force_mavlink1=v1))
    rx = mavlink.MAVLink(None, 255, 0)
    if signed and not v1:
        rx.signing.secret_key = bytes(range(32))
    (m,) = rx.parse_buffer(frame)
    h = header(frame)
    assert (h.version, h.sysid, h.compid, h.seq, h.msgid) == (1 if v1 else 2, sysid, compid, seq, m.get_msgId())
    assert h.size == len(frame) and h.length == m._header.mlen
    assert bool(h.incompat_flags & SIGNED) == (signed and not v1)
    assert header(b"junk" + frame, 4) == h  # at an offset: frames one after another
    assert header(frame[:-2] + b"\0" * 2, 0) == h  # (the CRC is not its business)
    assert (plain_frame(frame) is not None) == (not v1 and not signed)
    assert single_frame(frame) is True and single_frame(frame + frame) is False


def _single_frame_before(data: bytes):
    """link.single_frame as it read the bytes itself."""
    n = len(data)
    if n >= 12 and data[0] == 0xFD:
        flags = data[2]
        if flags & ~1:
            return None if n == data[1] + 12 + (13 if flags & 1 else 0) else False
        return n == data[1] + 12 + (13 if flags & 1 else 0)
    if n >= 8 and data[0] == 0xFE:
        return n == data[1] + 8
    return False


def _plain_before(data: bytes):
    """The fast codec's and the express path's own test: (msgid, sysid, compid) or None."""
    n = len(data)
    if n < 12 or data[0] != 0xFD or data[2] != 0 or n != data[1] + 12:
        return None
    return data[7] | data[8] << 8 | data[9] << 16, data[5], data[6]


def _strip_before(d: bytes, skip) -> bytes:
    """SkipUnused._strip as it read the bytes itself."""
    kept, i, n, dropped = [], 0, len(d), False
    while i < n:
        if d[i] != 0xFD or i + 12 > n or d[i + 2] & 0x01:
            return d if not dropped else b"".join(kept) + d[i:]
        end = i + 12 + d[i + 1]
        if end > n:
            return d if not dropped else b"".join(kept) + d[i:]
        if (d[i + 7] | d[i + 8] << 8 | d[i + 9] << 16) in skip:
            dropped = True
        else:
            kept.append(d[i:end])
        i = end
    return b"".join(kept) if dropped else d


#: byte strings that look like frames often: a magic byte, a plausible length and id
def _framelike(draw_len, magic, flags, rest):
    return bytes([magic, draw_len, flags]) + rest


framelike = st.builds(_framelike, st.integers(0, 40), st.sampled_from([0xFD, 0xFE, 0x00]),
                      st.sampled_from([0, 1, 2, 0x81]), st.binary(max_size=60))


@st.composite
def real_frames(draw):
    """Frames pymavlink packs (MAVLink 1 or 2, signed or not), their flags byte perhaps changed,
    perhaps cut short or with bytes after them."""
    msg = MESSAGES[draw(st.integers(0, len(MESSAGES) - 1))]()
    v1 = draw(st.booleans()) and msg.id <= 255
    frame = bytearray(msg.pack(_encoder(draw(st.booleans()) and not v1, 1, 1, 0), force_mavlink1=v1))
    if draw(st.booleans()):
        frame[2] = draw(st.sampled_from([0, 1, 2, 3, 0x80]))
    cut = draw(st.integers(-3, 2))
    return bytes(frame[:cut] if cut < 0 else frame + bytes(cut))


datagrams = st.lists(st.one_of(real_frames(), framelike, st.binary(max_size=20)), max_size=4).map(b"".join)


@settings(max_examples=600, deadline=None)
@given(datagrams)
def test_every_reader_decides_as_its_own_byte_indexing_did(data):
    assert single_frame(data) == _single_frame_before(data)
    h = plain_frame(data)
    assert (None if h is None else (h.msgid, h.sysid, h.compid)) == _plain_before(data)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from(range(len(MESSAGES))), min_size=1, max_size=5), st.binary(max_size=6),
       st.booleans())
def test_the_controller_transport_strips_as_before(which, tail, signed):
    from ruvifist_hil.companion.process import SkipUnused

    skip = {mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_ODOMETRY}
    mav = _encoder(signed, 1, 1, 0)
    data = b"".join(bytes(MESSAGES[i]().pack(mav)) for i in which) + tail
    assert SkipUnused(None, skip)._strip(data) == _strip_before(data, skip)
