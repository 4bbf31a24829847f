"""The RUVIFIST pulley-bench CAN protocol: one DBC, a small Python API, generated C.

``bench.dbc`` is the single source of truth. Python encodes and decodes through cantools
(:mod:`firmware_protocol.codec`); the firmware compiles ``generated/bench.{c,h}``, produced from
the same DBC by ``cantools generate_c_source --use-round`` (:mod:`firmware_protocol.generate_c`),
plus the hand-written CRC in ``firmware/bench_e2e.h``.

>>> from firmware_protocol import encode, decode
>>> data = encode("EncoderData_2", {"Angle": 7.751, "AngularRate": 0.0, "ZeroSet": 1}, counter=3)
>>> data.hex()
'd213c62e01000000'
>>> frame = decode(0x182, data)
>>> frame.name, frame.node_id, frame.counter, frame.checksum_ok, frame.signals["Angle"]
('EncoderData_2', 2, 3, True, 7.751)
"""
from firmware_protocol.codec import (
    DecodedFrame,
    FrameLengthError,
    ProtocolError,
    SignalRangeError,
    UnknownFrameError,
    decode,
    encode,
)
from firmware_protocol.database import (
    DBC_PATH,
    NODES,
    Node,
    NodeKind,
    data_frame_name,
    heartbeat_frame_name,
    command_frame_name,
    ack_frame_name,
    load_database,
)

__all__ = [
    "DBC_PATH", "NODES", "Node", "NodeKind", "DecodedFrame", "FrameLengthError", "ProtocolError",
    "SignalRangeError", "UnknownFrameError", "ack_frame_name", "command_frame_name",
    "data_frame_name", "decode", "encode", "heartbeat_frame_name", "load_database",
]
