"""MAVLink FTP (FILE_TRANSFER_PROTOCOL), vehicle side: not offered, said at once.

This vehicle has no file system to serve (AUTOPILOT_VERSION does not declare
MAV_PROTOCOL_CAPABILITY_FTP). Clients that try anyway - MAVProxy fetches parameters over FTP
first - get a NAK for every request (https://mavlink.io/en/services/ftp.html: opcode 129, the
request's opcode in ``req_opcode``, ``seq`` = request seq + 1, payload = one error byte), so they
fall back to the parameter protocol at once instead of waiting for a timeout ("FTP: request
timed out"). The error is ``UnknownCommand``: no operation is implemented.
"""
from __future__ import annotations

import struct

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.message import Out, Peer

HANDLES = frozenset({mavlink.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL})

OP_ACK, OP_NAK = 128, 129
ERR_UNKNOWN_COMMAND = 7
#: seq_number u16, session u8, opcode u8, size u8, req_opcode u8, burst_complete u8, padding u8, offset u32
_HEADER = struct.Struct("<HBBBBBBI")
PAYLOAD_LEN = 251


def nak_payload(request: bytes, error: int = ERR_UNKNOWN_COMMAND) -> bytes | None:
    """The NAK answering an FTP request payload, or None for a reply (ACK/NAK) or a short payload."""
    if len(request) < _HEADER.size:
        return None
    seq, session, opcode, *_ = _HEADER.unpack_from(bytes(request))
    if opcode in (OP_ACK, OP_NAK):
        return None
    head = _HEADER.pack((seq + 1) & 0xFFFF, session, OP_NAK, 1, opcode, 0, 0, 0)
    return (head + bytes([error])).ljust(PAYLOAD_LEN, b"\0")


class FtpService:
    """Answers every FILE_TRANSFER_PROTOCOL request with a NAK (UnknownCommand)."""

    handles = HANDLES

    def handle(self, msg, peer: Peer, now: float) -> list[Out]:
        payload = nak_payload(bytes(msg.payload))
        if payload is None:
            return []
        return [Out(mavlink.MAVLink_file_transfer_protocol_message(0, peer.sysid, peer.compid, payload), peer)]
