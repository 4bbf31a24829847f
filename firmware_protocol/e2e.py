"""Rolling counter and checksum of the data frames.

Every data frame carries, AUTOSAR E2E profile 2 style, a CRC-8/AUTOSAR (polynomial 0x2F) in
byte 0 computed over bytes 1..7 followed by one data-id byte, and a 4-bit rolling counter in the
low nibble of byte 1. The data id is the low byte of the frame id, so a frame copied to another
id fails its check.

:func:`checksum` is a 256-entry table CRC (the logger's hot path: ~10x faster than cantools'
``compute_profile2_crc``, which goes through crccheck); :func:`reference_checksum` is the
cantools function itself, and the tests hold the two equal for every frame. The firmware side is
``firmware/bench_e2e.h``.
"""
from __future__ import annotations

from cantools.autosar.end_to_end import compute_profile2_crc

COUNTER_MODULO = 16


def data_id(frame_id: int) -> int:
    """The E2E data id of a frame: its low byte."""
    return frame_id & 0xFF


def _table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8_AUTOSAR = CRC8_TABLE = _table()


def checksum(frame_id: int, payload: bytes) -> int:
    """CRC-8/AUTOSAR (poly 0x2F, init and xor-out 0xFF) of ``payload[1:]`` plus the data id."""
    if len(payload) < 2:
        raise ValueError(f"a protected frame needs at least 2 data bytes, got {len(payload)}")
    table = _CRC8_AUTOSAR
    crc = 0xFF
    for byte in payload[1:]:
        crc = table[crc ^ byte]
    return table[crc ^ (frame_id & 0xFF)] ^ 0xFF


def reference_checksum(frame_id: int, payload: bytes) -> int:
    """The same CRC computed by cantools (``autosar.end_to_end.compute_profile2_crc``)."""
    crc = compute_profile2_crc(bytes(payload), data_id(frame_id))
    if crc is None:  # profile 2 needs two bytes; our data frames have eight
        raise ValueError(f"a protected frame needs at least 2 data bytes, got {len(payload)}")
    return crc


def counter_gap(previous: int, current: int) -> int:
    """Number of frames missing between two counter values (0 if consecutive).

    >>> counter_gap(14, 1)
    2
    """
    return (current - previous - 1) % COUNTER_MODULO
