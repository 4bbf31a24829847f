"""A minimal socketcand server, so a separate process can use python-can's real ``socketcand``
driver against the emulator (what a Raspberry Pi running socketcand next to the rig gives).

Only what python-can's client uses is implemented: the ``< hi >`` / ``< open CH >`` /
``< rawmode >`` handshake, ``< frame ID SECS.USECS DATA >`` from server to client and
``< send ID LEN B0 B1 ... >`` from client to server. Classic CAN, 11- and 29-bit ids.
The object looks like a bus to the emulator: ``send(msg)`` broadcasts, ``recv(timeout)``
returns what clients sent.
"""
from __future__ import annotations

import queue
import socket
import threading
import time

import can

#: pause between the last handshake reply and the first frame: python-can's client checks the
#: reply with one exact-match recv(256), so the two must not share a TCP segment
HANDSHAKE_SETTLE_S = 0.2


def format_frame(msg: can.Message) -> bytes:
    """``< frame ID SECS.USECS DATA >`` as socketcand sends it."""
    fid = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
    secs = int(msg.timestamp)
    usecs = int(round((msg.timestamp - secs) * 1e6))
    if usecs >= 1_000_000:
        secs, usecs = secs + 1, usecs - 1_000_000
    return f"< frame {fid} {secs}.{usecs:06d} {bytes(msg.data).hex().upper()} >".encode("ascii")


def parse_send(command: str) -> can.Message | None:
    """``< send ID LEN B0 B1 ... >`` (bytes in hex) to a message, or None if malformed."""
    parts = command.strip("<> ").split()
    if len(parts) < 3 or parts[0] != "send":
        return None
    try:
        fid, length = int(parts[1], 16), int(parts[2], 16)
        data = bytes(int(b, 16) for b in parts[3:3 + length])
    except ValueError:
        return None
    if len(data) != length or length > 8:
        return None
    return can.Message(arbitration_id=fid, is_extended_id=len(parts[1]) > 3, data=data, timestamp=time.time())


class _Client:
    def __init__(self, sock: socket.socket, address):
        self.sock = sock
        self.address = address
        self.ready = threading.Event()
        self.alive = True


class SocketcandServer:
    """Serve one CAN channel over the socketcand protocol on ``host:port`` (port 0 = any)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, channel: str = "can0"):
        self.channel = channel
        self.channel_info = f"socketcand server {host}"
        self._listener = socket.create_server((host, port))
        self.host, self.port = self._listener.getsockname()[:2]
        self._clients: list[_Client] = []
        self._lock = threading.Lock()
        self._inbound: queue.Queue[can.Message] = queue.Queue(maxsize=10_000)
        self._closed = threading.Event()
        self._client_ready = threading.Condition()
        self.frames_sent = 0
        self._accept_thread = threading.Thread(target=self._accept_loop, name="socketcand-accept", daemon=True)
        self._accept_thread.start()

    # -- bus-like API used by the emulator -------------------------------------------------
    def _frame_bytes(self, msg: can.Message) -> bytes:
        return format_frame(msg)

    def _mark_ready(self, client: _Client) -> None:
        if not self._closed.wait(HANDSHAKE_SETTLE_S):
            client.ready.set()
            with self._client_ready:
                self._client_ready.notify_all()

    def _receive(self, msg: can.Message) -> None:
        try:
            self._inbound.put_nowait(msg)
        except queue.Full:
            pass

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        line = self._frame_bytes(msg)
        with self._lock:
            clients = [c for c in self._clients if c.ready.is_set() and c.alive]
        for c in clients:
            try:
                c.sock.sendall(line)
            except OSError:
                c.alive = False   # the client went away (e.g. killed): drop it
        self.frames_sent += 1

    def recv(self, timeout: float | None = None) -> can.Message | None:
        try:
            return self._inbound.get(timeout=timeout) if timeout else self._inbound.get_nowait()
        except queue.Empty:
            return None

    def wait_for_clients(self, n: int, timeout_s: float) -> bool:
        """Block until ``n`` clients finished the handshake (True) or the timeout passed."""
        with self._client_ready:
            return self._client_ready.wait_for(
                lambda: sum(c.ready.is_set() and c.alive for c in self._clients) >= n, timeout_s)

    def shutdown(self) -> None:
        """Close the listening socket and every client connection."""
        self._closed.set()
        try:
            self._listener.shutdown(socket.SHUT_RDWR)   # wakes the accept thread (close alone does not)
        except OSError:
            pass
        self._listener.close()
        with self._lock:
            clients, self._clients = self._clients, []
        for c in clients:
            try:
                c.sock.shutdown(socket.SHUT_WR)   # frames already sent still reach the client
            except OSError:
                pass
            c.sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.shutdown()

    # -- connection handling ---------------------------------------------------------------
    def _accept_loop(self) -> None:
        while not self._closed.is_set():
            try:
                sock, address = self._listener.accept()
            except OSError:
                return
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            client = _Client(sock, address)
            with self._lock:
                self._clients.append(client)
            threading.Thread(target=self._serve, args=(client,), name=f"socketcand-{address[1]}", daemon=True).start()

    def _serve(self, client: _Client) -> None:
        sock, buffer = client.sock, ""
        try:
            sock.sendall(b"< hi >")
            while not self._closed.is_set():
                chunk = sock.recv(4096)
                if not chunk:
                    break
                buffer += chunk.decode("ascii", errors="replace")
                while ">" in buffer:
                    end = buffer.index(">") + 1
                    start = buffer.find("<")
                    command, buffer = buffer[start:end] if 0 <= start < end else "", buffer[end:]
                    self._handle(client, command)
        except OSError:
            pass
        finally:
            client.alive = False

    def _handle(self, client: _Client, command: str) -> None:
        words = command.strip("<> ").split()
        if not words:
            return
        if words[0] == "open":
            client.sock.sendall(b"< ok >" if len(words) > 1 and words[1] == self.channel
                                else b"< error unknown channel >")
        elif words[0] == "rawmode":
            client.sock.sendall(b"< ok >")
            self._mark_ready(client)
        elif words[0] == "send":
            msg = parse_send(command)
            if msg is not None:
                self._receive(msg)
