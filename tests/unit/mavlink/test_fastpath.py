"""The fast codec of the mission and HIL hot paths produces exactly what pymavlink produces."""
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.fastpath import HIL_MESSAGES, HOT_MESSAGES, FastCodec

pytest.importorskip("fastcrc")  # a pymavlink dependency; without it the fast path is off

FAST = FastCodec(HOT_MESSAGES + HIL_MESSAGES)
f32 = st.floats(width=32, allow_nan=True, allow_infinity=True)
u8, u16 = st.integers(0, 255), st.integers(0, 65535)
i32 = st.integers(-(2**31), 2**31 - 1)
i16 = st.integers(-32768, 32767)
u64 = st.integers(0, 2**64 - 1)


def _bits(v):
    if isinstance(v, list):
        return [_bits(e) for e in v]
    return struct.pack("<f", v) if isinstance(v, float) else v


def _same(a, b):
    assert a.get_type() == b.get_type()
    for name in a.fieldnames:
        x, y = getattr(a, name), getattr(b, name)
        assert type(x) is type(y), name
        assert _bits(x) == _bits(y), name
    assert (a.get_srcSystem(), a.get_srcComponent(), a.get_seq()) == (b.get_srcSystem(), b.get_srcComponent(), b.get_seq())
    assert bytes(a.get_msgbuf()) == bytes(b.get_msgbuf())
    # fastpath fills in pymavlink's private attributes itself (hence the pin in pyproject.toml):
    # the same ones, with the same values, as pymavlink's own decode
    assert sorted(vars(a)) == sorted(vars(b))
    assert (a._signed, a._payload, a._crc, a._link_id) == (b._signed, b._payload, b._crc, b._link_id)
    assert type(a._payload) is type(b._payload)
    assert vars(a._header) == vars(b._header)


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


def _roundtrip(msg, seq=0):
    """Pack with both codecs (same bytes) and decode the bytes with both (same message)."""
    ref_enc, enc = mavlink.MAVLink(None, 1, 1), mavlink.MAVLink(None, 1, 1)
    ref_enc.seq = enc.seq = seq
    ref = msg.pack(ref_enc)
    assert FAST.pack(msg, enc) == ref
    _same(FAST.decode(ref), mavlink.MAVLink(None, 255, 190).decode(bytearray(ref)))


@settings(max_examples=150, deadline=None)
@given(u64, st.lists(f32, min_size=4, max_size=4), st.lists(f32, min_size=9, max_size=9),
       st.lists(f32, min_size=21, max_size=21), st.lists(f32, min_size=21, max_size=21),
       u8, u8, u8, st.integers(0, 4), st.integers(-1, 100), u8)
def test_odometry_with_arrays_and_extensions_matches_pymavlink(tu, q, f, pc, vc, fid, cid, reset, est, qual, s):
    _roundtrip(mavlink.MAVLink_odometry_message(tu, fid, cid, f[0], f[1], f[2], q, *f[3:9], pc, vc,
                                                reset, est, qual), s)


@settings(max_examples=150, deadline=None)
@given(u64, st.lists(f32, min_size=4, max_size=4), st.lists(f32, min_size=3, max_size=3), i32, i32, i32,
       st.lists(i16, min_size=3, max_size=3), u16, u16, st.lists(i16, min_size=3, max_size=3), u8)
def test_hil_state_quaternion_matches_pymavlink(tu, q, rates, lat, lon, alt, v, ias, tas, acc, s):
    _roundtrip(mavlink.MAVLink_hil_state_quaternion_message(tu, q, *rates, lat, lon, alt, *v, ias, tas, *acc), s)


@settings(max_examples=150, deadline=None)
@given(u64, st.lists(f32, min_size=13, max_size=13), st.integers(0, 2**32 - 1), u8, u8)
def test_hil_sensor_matches_pymavlink(tu, f, fields, sid, s):
    _roundtrip(mavlink.MAVLink_hil_sensor_message(tu, *f, fields, sid), s)


@settings(max_examples=150, deadline=None)
@given(u64, st.lists(f32, min_size=16, max_size=16), u8, u64, u8)
def test_hil_actuator_controls_with_trailing_zeros_matches_pymavlink(tu, c, mode, flags, s):
    c[8:] = [0.0] * 8  # the usual case: 8 ESCs, the upper slots zero (trimmed on the wire)
    _roundtrip(mavlink.MAVLink_hil_actuator_controls_message(tu, c, mode, flags), s)


def test_prepacked_state_messages_frame_like_pymavlink_and_sign_where_the_link_signs():
    import numpy as np

    from ruvifist_hil.mission.geo import DEFAULT_HOME
    from ruvifist_hil.mavlink.hil import HilService
    from ruvifist_hil.mavlink.param import ParamStore
    from ruvifist_hil.mavlink.telemetry import PlantSnapshot

    s = PlantSnapshot(step=7)
    s.x[:] = [1.5, -2.0, 3.25, 0.9, 0.1, -0.3, 0.2, 0.4, 0.0, -0.1, 0.01, 0.02, -0.03]
    s.x[3:7] /= np.linalg.norm(s.x[3:7])
    svc = HilService(ParamStore(), lambda: DEFAULT_HOME, 0.01)
    for p in (svc.odometry(s), *svc.truth_and_sensors(s)):
        a, b = mavlink.MAVLink(None, 1, 1), mavlink.MAVLink(None, 1, 1)
        a.seq = b.seq = 200
        assert p.frame(a) == p.message().pack(b)  # the bytes pymavlink would send
        signed = mavlink.MAVLink(None, 1, 1)
        signed.signing.secret_key, signed.signing.sign_outgoing = bytes(range(32)), True
        rx = mavlink.MAVLink(None, 255, 0)
        rx.signing.secret_key = bytes(range(32))
        (m,) = rx.parse_buffer(p.frame(signed))
        assert m.get_type() == p.get_type() and m.get_signed()  # signed, verified by pymavlink


@settings(max_examples=150, deadline=None)
@given(u8, u8, u16, u8, u16, u8, u8, f32, f32, f32, f32, i32, i32, f32, st.integers(0, 2), u8)
def test_prepacked_mission_item_is_the_message_pymavlink_would_send(ts, tc, seq, frame, cmd, cur, auto, p1, p2, p3,
                                                                    p4, x, y, z, mt, s):
    from ruvifist_hil.mavlink.fastpath import Prepacked

    args = (ts, tc, seq, frame, cmd, cur, auto, p1, p2, p3, p4, x, y, z, mt)
    p = Prepacked.factory(mavlink.MAVLink_mission_item_int_message)(*args)
    ref = mavlink.MAVLink_mission_item_int_message(*args)
    a, b = mavlink.MAVLink(None, 1, 1), mavlink.MAVLink(None, 1, 1)
    a.seq = b.seq = s
    assert p.frame(a) == ref.pack(b)  # bit-exact, NaN payloads included
    # read like the message itself: fields, type, and pymavlink's own methods
    assert (p.get_type(), p.seq, p.command, p.x, _bits(p.param4)) == (ref.get_type(), seq, cmd, x, _bits(ref.param4))
    assert p.to_dict()["target_system"] == ts


def test_prepacked_factory_refuses_messages_with_arrays():
    from ruvifist_hil.mavlink.fastpath import Prepacked

    with pytest.raises(ValueError, match="arrays"):
        Prepacked.factory(mavlink.MAVLink_odometry_message)
    with pytest.raises(AttributeError):
        Prepacked.factory(mavlink.MAVLink_mission_request_int_message)(1, 1, 3, 0).no_such_field
