"""PROTOCOL_VERSION (id 300), packed from the spec: pymavlink 2.4.50's dialects lack it.

QGroundControl asks for it with REQUEST_MESSAGE(300) at connect (its InitialConnectStateMachine)
and caps the link at MAVLink 1 (no signing) when it does not come. Fields
(https://mavlink.io/en/messages/common.html#PROTOCOL_VERSION): version, min_version,
max_version (uint16), spec_version_hash, library_version_hash (uint8[8]); CRC extra 217.
Being id 300 it exists in MAVLink 2 only, which is the point of it.

:func:`register` adds it to a pymavlink dialect module so that its parser decodes it too (tests
and tools playing the ground station).
"""
from __future__ import annotations

import struct

from pymavlink.dialects.v20 import common as mavlink

MSG_ID = 300
CRC_EXTRA = 217
#: this vehicle speaks MAVLink 2 (200) and understands MAVLink 1 (100)
VERSION, MIN_VERSION, MAX_VERSION = 200, 100, 200


class MAVLink_protocol_version_message(mavlink.MAVLink_message):
    """PROTOCOL_VERSION, laid out as pymavlink's generated classes are (fields sorted by size)."""

    id = MSG_ID
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash", "library_version_hash"]
    ordered_fieldnames = fieldnames
    fieldtypes = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
    fielddisplays_by_name: dict = {}
    fieldenums_by_name: dict = {}
    fieldunits_by_name: dict = {}
    native_format = bytearray(b"<HHHBB")
    orders = [0, 1, 2, 3, 4]
    lengths = [1, 1, 1, 8, 8]
    array_lengths = [0, 0, 0, 8, 8]
    crc_extra = CRC_EXTRA
    unpacker = struct.Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(self, version: int = VERSION, min_version: int = MIN_VERSION,
                 max_version: int = MAX_VERSION, spec_version_hash=bytes(8),
                 library_version_hash=bytes(8)) -> None:
        mavlink.MAVLink_message.__init__(self, MSG_ID, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = None
        self._instance_offset = -1
        self.version, self.min_version, self.max_version = version, min_version, max_version
        self.spec_version_hash = list(bytes(spec_version_hash))
        self.library_version_hash = list(bytes(library_version_hash))

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        payload = self.unpacker.pack(self.version, self.min_version, self.max_version,
                                     *bytes(self.spec_version_hash).ljust(8, b"\0")[:8],
                                     *bytes(self.library_version_hash).ljust(8, b"\0")[:8])
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)


def register(dialect=mavlink) -> None:
    """Let ``dialect`` (a pymavlink dialect module, e.g. ``pymavlink.dialects.v20.ardupilotmega``)
    decode PROTOCOL_VERSION."""
    dialect.mavlink_map.setdefault(MSG_ID, MAVLink_protocol_version_message)
    if not hasattr(dialect, "MAVLINK_MSG_ID_PROTOCOL_VERSION"):
        dialect.MAVLINK_MSG_ID_PROTOCOL_VERSION = MSG_ID


def protocol_version_message() -> MAVLink_protocol_version_message:
    return MAVLink_protocol_version_message()
