"""A minimal SLCAN (Lawicel) server over TCP: what a USB adapter such as a CANable speaks,
served on a socket so that python-can's ``slcan`` driver can open ``socket://HOST:PORT``
(pyserial URL; pass ``sleep_after_open=0``).

Server to client: ``tIIILDD..\\r`` (11-bit) and ``TIIIIIIIILDD..\\r`` (29-bit). From the
client: ``t``/``T`` frames are received; ``O``/``L`` (open) make the client ready; other
commands (``S6``, ``C``, ``V``...) are accepted silently. python-can's driver stamps frames
with its own receive time (SLCAN timestamps are not used), so play the emulator in real time
(``--speed 1``) on this transport.
"""
from __future__ import annotations

import time

import can

from ruvifist_hil.bench.socketcand_server import SocketcandServer, _Client


def format_slcan(msg: can.Message) -> bytes:
    data = bytes(msg.data).hex().upper()
    if msg.is_extended_id:
        return f"T{msg.arbitration_id:08X}{len(msg.data)}{data}\r".encode("ascii")
    return f"t{msg.arbitration_id:03X}{len(msg.data)}{data}\r".encode("ascii")


def parse_slcan(line: str) -> can.Message | None:
    """A ``t``/``T`` line from the client, or None if it is a command or malformed."""
    try:
        if line.startswith("t"):
            fid, dlc, ext, start = int(line[1:4], 16), int(line[4]), False, 5
        elif line.startswith("T"):
            fid, dlc, ext, start = int(line[1:9], 16), int(line[9]), True, 10
        else:
            return None
        data = bytes.fromhex(line[start:start + 2 * dlc])
    except (ValueError, IndexError):
        return None
    if len(data) != dlc:
        return None
    return can.Message(arbitration_id=fid, is_extended_id=ext, data=data, timestamp=time.time())


class SlcanServer(SocketcandServer):
    """Same bus-like API as :class:`SocketcandServer`, SLCAN framing."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, channel: str = "slcan0"):
        super().__init__(host, port, channel)
        self.channel_info = f"slcan server {host}"

    def _frame_bytes(self, msg: can.Message) -> bytes:
        return format_slcan(msg)

    def _serve(self, client: _Client) -> None:
        sock, buffer = client.sock, ""
        try:
            while not self._closed.is_set():
                chunk = sock.recv(4096)
                if not chunk:
                    break
                buffer += chunk.decode("ascii", errors="replace")
                while "\r" in buffer:
                    line, buffer = buffer.split("\r", 1)
                    line = line.strip()
                    if line in ("O", "L"):
                        self._mark_ready(client)
                    else:
                        msg = parse_slcan(line)
                        if msg is not None:
                            self._receive(msg)
        except OSError:
            pass
        finally:
            client.alive = False
