"""The fast codec of the mission hot path produces exactly what pymavlink produces."""
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.fastpath import HOT_MESSAGES, FastCodec

pytest.importorskip("fastcrc")  # a pymavlink dependency; without it the fast path is off

FAST = FastCodec(HOT_MESSAGES)
f32 = st.floats(width=32, allow_nan=True, allow_infinity=True)
u8, u16 = st.integers(0, 255), st.integers(0, 65535)
i32 = st.integers(-(2**31), 2**31 - 1)


def _same(a, b):
    assert a.get_type() == b.get_type()
    for name in a.fieldnames:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, float):
            assert struct.pack("<f", x) == struct.pack("<f", y), name
        else:
            assert x == y, name
    assert (a.get_srcSystem(), a.get_srcComponent(), a.get_seq()) == (b.get_srcSystem(), b.get_srcComponent(), b.get_seq())
    assert bytes(a.get_msgbuf()) == bytes(b.get_msgbuf())


@settings(max_examples=200, deadline=None)
@given(u8, u8, u16, u8, u16, u8, u8, f32, f32, f32, f32, i32, i32, f32, st.integers(0, 2), u8)
def test_mission_item_int_matches_pymavlink(ts, tc, seq, frame, cmd, cur, auto, p1, p2, p3, p4, x, y, z, mt, s):
    msg = mavlink.MAVLink_mission_item_int_message(ts, tc, seq, frame, cmd, cur, auto, p1, p2, p3, p4, x, y, z, mt)
    ref_enc, enc = mavlink.MAVLink(None, 255, 190), mavlink.MAVLink(None, 255, 190)
    ref_enc.seq = enc.seq = s
    ref = msg.pack(ref_enc)
    assert FAST.pack(msg, enc) == ref
    _same(FAST.decode(ref), mavlink.MAVLink(None, 1, 1).decode(bytearray(ref)))


@given(u8, u8, u16, st.integers(0, 2))
def test_mission_request_int_with_trimmed_zero_payload_matches_pymavlink(ts, tc, seq, mt):
    msg = mavlink.MAVLink_mission_request_int_message(ts, tc, seq, mt)
    ref = msg.pack(mavlink.MAVLink(None, 1, 1))
    assert FAST.pack(msg, mavlink.MAVLink(None, 1, 1)) == ref
    _same(FAST.decode(ref), mavlink.MAVLink(None, 255, 190).decode(bytearray(ref)))


def test_bad_crc_raises_and_other_messages_are_left_to_pymavlink():
    ref = bytearray(mavlink.MAVLink_mission_count_message(1, 1, 3, 0).pack(mavlink.MAVLink(None, 255, 190)))
    ref[-1] ^= 1
    try:
        FAST.decode(bytes(ref))
    except mavlink.MAVError:
        pass
    else:
        raise AssertionError("bad CRC accepted")
    hb = mavlink.MAVLink_heartbeat_message(12, 0, 0, 0, 0, 3).pack(mavlink.MAVLink(None, 1, 1))
    assert FAST.decode(hb) is None  # not a hot message
    signed = mavlink.MAVLink(None, 1, 1)
    signed.signing.secret_key, signed.signing.sign_outgoing = bytes(32), True
    assert FAST.pack(mavlink.MAVLink_mission_count_message(1, 1, 3, 0), signed) is None
