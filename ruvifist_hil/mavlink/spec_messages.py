"""Messages newer than pymavlink 2.4.50's dialects, packed from the spec (common.xml).

* PROTOCOL_VERSION (id 300, CRC extra 217): QGroundControl asks for it with REQUEST_MESSAGE(300)
  at connect (its InitialConnectStateMachine) and caps the link at MAVLink 1 (no signing) when it
  does not come. Fields: version, min_version, max_version (uint16), spec_version_hash,
  library_version_hash (uint8[8]).
* AVAILABLE_MODES (id 435, CRC extra 134; the standard modes protocol,
  https://mavlink.io/en/services/standard_modes.html): one message per flight mode - number_modes,
  mode_index (from 1), standard_mode (MAV_STANDARD_MODE), custom_mode, properties
  (MAV_MODE_PROPERTY), mode_name (char[35]). QGC's daily builds request them one index at a time
  and then list the vehicle's modes by these names, whatever the autopilot.

Being ids above 255 they exist in MAVLink 2 only. Each class is laid out as pymavlink's
generated ones (fields sorted by size on the wire), so that :func:`register` can add them to a
pymavlink dialect and its parser decodes them too (tests and tools playing the ground station).
"""
from __future__ import annotations

import struct

from pymavlink.dialects.v20 import common as mavlink

PROTOCOL_VERSION_ID = 300
AVAILABLE_MODES_ID = 435
#: this vehicle speaks MAVLink 2 (200) and understands MAVLink 1 (100)
VERSION, MIN_VERSION, MAX_VERSION = 200, 100, 200
MODE_NAME_LEN = 35


class MAVLink_protocol_version_message(mavlink.MAVLink_message):
    """PROTOCOL_VERSION."""

    id = PROTOCOL_VERSION_ID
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
    crc_extra = 217
    unpacker = struct.Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(self, version: int = VERSION, min_version: int = MIN_VERSION,
                 max_version: int = MAX_VERSION, spec_version_hash=bytes(8),
                 library_version_hash=bytes(8)) -> None:
        mavlink.MAVLink_message.__init__(self, self.id, self.msgname)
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


class MAVLink_available_modes_message(mavlink.MAVLink_message):
    """AVAILABLE_MODES."""

    id = AVAILABLE_MODES_ID
    msgname = "AVAILABLE_MODES"
    fieldnames = ["number_modes", "mode_index", "standard_mode", "custom_mode", "properties", "mode_name"]
    ordered_fieldnames = ["custom_mode", "properties", "number_modes", "mode_index", "standard_mode", "mode_name"]
    fieldtypes = ["uint8_t", "uint8_t", "uint8_t", "uint32_t", "uint32_t", "char"]
    fielddisplays_by_name: dict = {}
    fieldenums_by_name: dict = {}
    fieldunits_by_name: dict = {}
    native_format = bytearray(b"<IIBBBc")
    orders = [2, 3, 4, 0, 1, 5]
    lengths = [1, 1, 1, 1, 1, 1]
    array_lengths = [0, 0, 0, 0, 0, MODE_NAME_LEN]
    crc_extra = 134
    unpacker = struct.Struct(f"<IIBBB{MODE_NAME_LEN}s")
    instance_field = None
    instance_offset = -1

    def __init__(self, number_modes: int, mode_index: int, standard_mode: int, custom_mode: int,
                 properties: int, mode_name) -> None:
        mavlink.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = None
        self._instance_offset = -1
        self.number_modes, self.mode_index, self.standard_mode = number_modes, mode_index, standard_mode
        self.custom_mode, self.properties = custom_mode, properties
        self.mode_name = mode_name.decode("ascii") if isinstance(mode_name, (bytes, bytearray)) else mode_name

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        name = self.mode_name.encode("ascii")[:MODE_NAME_LEN - 1]
        payload = self.unpacker.pack(self.custom_mode, self.properties, self.number_modes,
                                     self.mode_index, self.standard_mode, name)
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)


def register(dialect=mavlink) -> None:
    """Let ``dialect`` (a pymavlink dialect module, e.g. ``pymavlink.dialects.v20.ardupilotmega``)
    decode PROTOCOL_VERSION and AVAILABLE_MODES."""
    for cls in (MAVLink_protocol_version_message, MAVLink_available_modes_message):
        dialect.mavlink_map.setdefault(cls.id, cls)
        name = f"MAVLINK_MSG_ID_{cls.msgname}"
        if not hasattr(dialect, name):
            setattr(dialect, name, cls.id)


def protocol_version_message() -> MAVLink_protocol_version_message:
    return MAVLink_protocol_version_message()
