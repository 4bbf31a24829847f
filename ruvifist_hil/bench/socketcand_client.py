"""python-can's socketcand driver, told when the server closes the connection.

The driver reads the end of the TCP stream as "no data" and spins: a server that ended its
session looks like a silent bus. :class:`SocketcandBus` checks for the end of the stream when
the driver returns nothing and raises :class:`ConnectionClosed` once, which the logger takes as
a normal end. A reset connection still raises the driver's own ``CanError``, a failure.
"""
from __future__ import annotations

import select
import socket
import time

import can
from can.interfaces.socketcand.socketcand import SocketCanDaemonBus


class ConnectionClosed(can.CanOperationError):
    """The socketcand server closed the connection in order (TCP FIN)."""


class SocketcandBus(SocketCanDaemonBus):
    """:class:`SocketCanDaemonBus` that raises :class:`ConnectionClosed` at the end of the stream."""

    closed = False

    def _recv_internal(self, timeout):
        if self.closed:  # said once; from then on a bus with nothing to say
            time.sleep(timeout or 0.0)
            return None, False
        msg, filtered = super()._recv_internal(timeout)
        if msg is None and self._at_end_of_stream():
            self.closed = True
            raise ConnectionClosed("socketcand server closed the connection")
        return msg, filtered

    def _at_end_of_stream(self) -> bool:
        # The driver's socket is private; without it (another python-can) the logger's silence
        # watchdog ends the session as before. The driver returned nothing, so it holds no
        # parsed frame: an empty peek means every frame sent has been delivered.
        sock = getattr(self, "_SocketCanDaemonBus__socket", None)
        if sock is None:
            return False
        try:
            readable, _, _ = select.select([sock], [], [], 0)
            return bool(readable) and sock.recv(1, socket.MSG_PEEK) == b""
        except OSError:   # reset or closed: the driver's next receive reports it
            return False
