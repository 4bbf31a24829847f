"""python-can's socketcand driver, told when the server closes the connection, framing in bulk.

The driver reads the end of the TCP stream as "no data" and spins: a server that ended its
session looks like a silent bus. :class:`SocketcandBus` raises :class:`ConnectionClosed` once at
the end of the stream, which the logger takes as a normal end. A reset connection still raises
a ``CanError``, a failure.

Receiving: the driver reads 1 KiB per ``select`` and cuts it into messages in Python (about a
third of the logger's receive thread at 27 000 frames/s, py-spy). :class:`SocketcandBus` reads
up to 64 KiB at once and finds the ``< frame ID SECS.USECS DATA >`` messages of a read with one
regular expression (:func:`parse_frames`); each becomes a ``can.Message`` with exactly the
fields python-can's ``convert_ascii_message_to_can_message`` gives it. A read holding anything
else (``< error ... >``, garbage) is handed to that python-can function message by message.
Without the driver's private socket (another python-can) the driver's own receive is used.
"""
from __future__ import annotations

import re
import select
import socket
import time
from collections import deque

import can
from can.interfaces.socketcand.socketcand import SocketCanDaemonBus, convert_ascii_message_to_can_message

READ_BYTES = 1 << 16
#: socketcand's rawmode frame: 3 hex digits for a standard id, 8 for an extended one
FRAME = re.compile(r"< frame ([0-9A-Fa-f]{3}|[0-9A-Fa-f]{8}) ([0-9]+\.[0-9]+) ((?:[0-9A-Fa-f]{2})*) >")


class ConnectionClosed(can.CanOperationError):
    """The socketcand server closed the connection in order (TCP FIN)."""


def parse_frames(text: str, channel) -> tuple[list[can.Message], str]:
    """The messages of ``text`` (socketcand's stream) and the incomplete rest after the last ``>``.

    The same messages, field for field, as python-can's driver makes of the same text.
    """
    end = text.rfind(">")
    if end < 0:
        return [], text
    whole, rest = text[:end + 1], text[end + 1:]
    found = FRAME.findall(whole)
    if len(found) != whole.count(">"):   # something else than frames: python-can's parser
        return _slow(whole, channel), rest
    Message, fromhex = can.Message, bytearray.fromhex
    out = []
    for fid, stamp, data in found:
        payload = fromhex(data)
        out.append(Message(timestamp=float(stamp), arbitration_id=int(fid, 16), data=payload, dlc=len(payload),
                           is_extended_id=len(fid) != 3, is_rx=True, channel=channel))
    return out, rest


def _slow(whole: str, channel) -> list[can.Message]:
    """Message by message through python-can's own parser (error frames, anything unusual)."""
    out = []
    for piece in whole.split(">")[:-1]:
        start = piece.find("<")
        if start < 0:
            continue   # the driver discards bytes before a "<" too
        msg = convert_ascii_message_to_can_message(piece[start:] + ">")
        if msg is not None:
            msg.channel = channel
            out.append(msg)
    return out


class SocketcandBus(SocketCanDaemonBus):
    """:class:`SocketCanDaemonBus` that frames in bulk and raises :class:`ConnectionClosed` at
    the end of the stream."""

    closed = False

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._frames: deque = deque()
        self._pending = ""
        # the driver's socket is private; without it, the driver's own receive
        self._sock = getattr(self, "_SocketCanDaemonBus__socket", None)

    def _recv_internal(self, timeout):
        if self._frames:
            return self._frames.popleft(), False
        if self.closed:  # said once; from then on a bus with nothing to say
            time.sleep(timeout or 0.0)
            return None, False
        if self._sock is None:
            return super()._recv_internal(timeout)
        try:
            readable, _, _ = select.select([self._sock], [], [], timeout)
            if not readable:
                return None, False
            data = self._sock.recv(READ_BYTES)
        except OSError as exc:   # reset, or the interface went down
            raise can.CanOperationError(f"Failed to receive: {exc}") from exc
        if not data:
            self.closed = True
            raise ConnectionClosed("socketcand server closed the connection")
        if getattr(self, "_SocketCanDaemonBus__tcp_tune", False):
            self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_QUICKACK, 1)
        messages, self._pending = parse_frames(self._pending + data.decode("ascii", "replace"), self.channel)
        if len(self._pending) > READ_BYTES:   # no ">" in 64 KiB: not socketcand; the driver discards too
            self._pending = ""
        self._frames.extend(messages)
        return (self._frames.popleft() if self._frames else None), False
