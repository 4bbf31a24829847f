"""The Python side of firmware_protocol: every frame round-trips, bad values are refused."""
from __future__ import annotations

import doctest
import math

import pytest
from hypothesis import given, settings, strategies as st

import firmware_protocol
from firmware_protocol import codec, e2e, busload
from firmware_protocol.codec import (
    FrameLengthError, ProtocolError, SignalRangeError, UnknownFrameError, decode, encode,
)
from firmware_protocol.database import NODES, data_frame_name, load_database

DB = load_database()
PROTECTION = {"Counter", "Checksum"}


def user_signals(message):
    return [s for s in message.signals if s.name not in PROTECTION]


def is_protected(message):
    return PROTECTION <= {s.name for s in message.signals}


def frame_values(message):
    """Strategy of valid physical values on the signal's resolution grid (built once a frame:
    a strategy is immutable, and one built afresh for each example is validated afresh)."""
    if message.name not in _FRAME_VALUES:
        _FRAME_VALUES[message.name] = _frame_values(message)
    return _FRAME_VALUES[message.name]


_FRAME_VALUES = {}


def _frame_values(message):
    fields = {}
    for s in user_signals(message):
        if s.choices:
            fields[s.name] = st.sampled_from(sorted(int(k) for k in s.choices))
            continue
        lo = math.ceil(round((s.minimum - s.offset) / s.scale, 6))
        hi = math.floor(round((s.maximum - s.offset) / s.scale, 6))
        fields[s.name] = st.integers(lo, hi).map(lambda raw, s=s: raw * s.scale + s.offset)
    return st.fixed_dictionaries(fields)


@pytest.mark.parametrize("message", DB.messages, ids=lambda m: m.name)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_every_frame_round_trips_within_resolution(message, data):
    values = data.draw(frame_values(message))
    counter = data.draw(st.integers(0, 15)) if is_protected(message) else None
    payload = encode(message.name, values, counter=counter)
    assert len(payload) == message.length
    frame = decode(message.frame_id, payload)
    assert frame.name == message.name
    assert frame.node_id == int(message.name.rsplit("_", 1)[1])
    assert frame.out_of_range == ()
    for s in user_signals(message):
        assert frame.signals[s.name] == pytest.approx(values[s.name], abs=s.scale / 2)
    if counter is not None:
        assert frame.counter == counter and frame.checksum_ok is True
    else:
        assert frame.counter is None and frame.checksum_ok is None


@pytest.mark.parametrize("message", [m for m in DB.messages if is_protected(m)], ids=lambda m: m.name)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_any_corrupted_byte_of_a_data_frame_fails_its_checksum(message, data):
    payload = bytearray(encode(message.name, data.draw(frame_values(message)),
                               counter=data.draw(st.integers(0, 15))))
    index = data.draw(st.integers(0, len(payload) - 1))
    payload[index] ^= data.draw(st.integers(1, 255))
    assert decode(message.frame_id, bytes(payload)).checksum_ok is False


@settings(max_examples=150, deadline=None)
@given(frame_id=st.sampled_from([m.frame_id for m in DB.messages if is_protected(m)]),
       payload=st.binary(min_size=2, max_size=8))
def test_table_checksum_equals_cantools_profile2_crc(frame_id, payload):
    assert e2e.checksum(frame_id, payload) == e2e.reference_checksum(frame_id, payload)


def test_a_data_frame_replayed_under_another_node_id_fails_its_checksum():
    payload = encode("EncoderData_1", {"Angle": 1.0, "AngularRate": 0.0, "ZeroSet": 1}, counter=0)
    assert decode(0x181, payload).checksum_ok
    assert decode(0x182, payload).checksum_ok is False


def every_signal_bound():
    for m in DB.messages:
        for s in user_signals(m):
            yield pytest.param(m, s, id=f"{m.name}.{s.name}")


def valid_values(message):
    return {s.name: min(int(k) for k in s.choices) if s.choices else max(s.minimum, min(s.maximum, 0))
            for s in user_signals(message)}


@pytest.mark.parametrize("message,signal", list(every_signal_bound()))
def test_out_of_range_values_are_rejected_naming_signal_range_and_unit(message, signal):
    span = signal.maximum - signal.minimum
    counter = 0 if is_protected(message) else None
    for bad in (signal.maximum + max(signal.scale, span * 1e-3), signal.minimum - max(signal.scale, span * 1e-3),
                float("nan"), float("inf")):
        values = valid_values(message)
        values[signal.name] = bad
        with pytest.raises(SignalRangeError) as err:
            encode(message.name, values, counter=counter)
        text = str(err.value)
        assert f"{message.name}.{signal.name}" in text
        assert "outside the protocol range" in text
        if signal.unit:
            assert signal.unit in text


def test_values_exactly_at_the_range_limits_are_accepted():
    for m in DB.messages:
        counter = 0 if is_protected(m) else None
        for pick in (lambda s: min(map(int, s.choices)) if s.choices else s.minimum,
                     lambda s: max(map(int, s.choices)) if s.choices else s.maximum):
            values = {s.name: pick(s) for s in user_signals(m)}
            frame = decode(m.frame_id, encode(m.name, values, counter=counter))
            for s in user_signals(m):
                assert frame.signals[s.name] == pytest.approx(values[s.name], abs=s.scale / 2)


def test_encoder_resolution_is_a_thousandth_of_a_degree_or_better_and_force_a_hundredth_newton():
    for node in NODES.values():
        m = DB.get_message_by_name(data_frame_name(node.node_id))
        if node.kind.value == "encoder":
            assert m.get_signal_by_name("Angle").scale <= 0.001
            assert m.get_signal_by_name("Angle").unit == "deg"
        else:
            assert m.get_signal_by_name("Force").scale <= 0.01
            assert m.get_signal_by_name("Force").unit == "N"


def test_data_frames_need_a_counter_and_other_frames_refuse_one():
    with pytest.raises(ProtocolError, match="rolling counter"):
        encode("EncoderData_1", {"Angle": 0, "AngularRate": 0, "ZeroSet": 0})
    with pytest.raises(ProtocolError, match="0..15"):
        encode("EncoderData_1", {"Angle": 0, "AngularRate": 0, "ZeroSet": 0}, counter=16)
    with pytest.raises(ProtocolError, match="no rolling counter"):
        encode("Command_1", {"CommandCode": 1, "Sequence": 0, "PublishRate": 0}, counter=1)


def test_missing_unknown_and_non_numeric_signals_are_named():
    with pytest.raises(ProtocolError, match="missing AngularRate") as err:
        encode("EncoderData_1", {"Angle": 0, "ZeroSet": 0, "Speed": 1}, counter=0)
    assert "unknown Speed" in str(err.value)
    with pytest.raises(ProtocolError, match="must be a number"):
        encode("Command_1", {"CommandCode": "tare", "Sequence": 0, "PublishRate": 0})


def test_unknown_frames_and_wrong_lengths_raise_clear_errors():
    with pytest.raises(UnknownFrameError, match="known frames: .*EncoderData_1"):
        encode("EncoderData_9", {})
    with pytest.raises(UnknownFrameError, match="0x123"):
        decode(0x123, bytes(8))
    with pytest.raises(FrameLengthError, match="must carry 8 data bytes, got 6"):
        decode(0x181, bytes(6))


def test_rolling_counter_gaps_count_missing_frames_across_the_wrap():
    assert e2e.counter_gap(3, 4) == 0
    assert e2e.counter_gap(15, 0) == 0
    assert e2e.counter_gap(14, 1) == 2
    assert e2e.counter_gap(5, 5) == 15


def test_checksum_is_crc8_autosar_of_bytes_1_to_7_plus_the_data_id():
    # CRC-8/AUTOSAR check value: "123456789" -> 0xDF. With our framing byte 0 is skipped and
    # the data id appended, so checksum(id 0x39, b"?12345678") covers "12345678" + "9".
    assert e2e.checksum(0x139, b"?12345678") == 0xDF


def test_bus_load_at_default_rates_stays_under_a_fifth_of_500_kbit_s():
    load = busload.bus_load(500_000)
    assert load.frames_per_s == pytest.approx(4 * 100 + 4 * 10)
    assert busload.frame_bits(8) == 135 and busload.frame_bits(8, worst_case_stuffing=False) == 111
    assert load.worst_case_fraction == pytest.approx(440 * 135 / 500_000)
    assert load.worst_case_fraction < 0.20


@pytest.mark.parametrize("module", [firmware_protocol, codec, e2e, busload], ids=lambda m: m.__name__)
def test_documented_examples_hold(module):
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


def test_enumerated_signals_accept_only_their_defined_codes():
    with pytest.raises(SignalRangeError, match=r"CommandCode = 1.5 is not one of the defined codes \(1 TARE, 2 ZERO_ENCODER, 3 SET_PUBLISH_RATE\)"):
        encode("Command_3", {"CommandCode": 1.5, "Sequence": 0, "PublishRate": 0})
    with pytest.raises(SignalRangeError, match="TareState = 4"):
        encode("LoadCellData_3", {"Force": 0, "RawAdc": 0, "TareState": 4, "Overload": 0}, counter=0)
    assert decode(0x603, encode("Command_3", {"CommandCode": 2, "Sequence": 0, "PublishRate": 0})).signals["CommandCode"] == 2


@pytest.mark.parametrize("message", DB.messages, ids=lambda m: m.name)
@settings(max_examples=60, deadline=None)
@given(payload=st.binary(min_size=8, max_size=8))
def test_the_dbc_compiled_unpacker_equals_cantools_decode_bit_for_bit(message, payload):
    """The logger's fast decoding (firmware_protocol.unpack) gives cantools' values and types
    for any payload, in range or not, for every frame of the protocol."""
    from firmware_protocol.unpack import compile_unpacker

    payload = payload[:message.length]
    unpack = compile_unpacker(message)
    got = dict(zip((s.name for s in message.signals), unpack(payload)))
    want = message.decode(payload, decode_choices=False, scaling=True)
    assert got == want
    assert {k: type(v) for k, v in got.items()} == {k: type(v) for k, v in want.items()}
    for names in LOGGER_SUBSETS.get(message.name[:-2], ()):   # what the logger unpacks
        assert compile_unpacker(message, list(names))(payload) == tuple(want[n] for n in names)


#: the signal subsets the logger's recorder unpacks (struct for the encoder, shifts for the cells)
LOGGER_SUBSETS = {"EncoderData": [("Angle", "AngularRate")], "LoadCellData": [("Force", "RawAdc", "TareState")],
                  "Heartbeat": [("NodeState", "FaultBits")]}


def test_only_signals_whose_bit_width_exceeds_their_range_need_a_range_check():
    from firmware_protocol.unpack import can_leave_range

    needs = {m.name: [s.name for s in m.signals if can_leave_range(s)] for m in DB.messages[:4]}
    assert needs == {"EncoderData_1": ["Angle", "AngularRate"], "EncoderData_2": ["Angle", "AngularRate"],
                     "LoadCellData_3": ["Force"], "LoadCellData_4": ["Force"]}
