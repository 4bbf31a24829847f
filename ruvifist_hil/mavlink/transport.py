"""Byte transports for MAVLink links: UDP in/out, TCP server/client, serial, and an in-process
loop (tests).

Each transport is non-blocking and reports the peers it talks to, so that one link can serve
several ground stations at once (two MAVProxy instances sending to the same ``udpin`` port get
their own replies). A *peer key* is an opaque hashable value (a UDP address, a TCP socket id).

Datagram transports return one chunk per datagram (``datagram=True``): the link resets its
parser at each datagram so that a truncated frame cannot swallow the next one.
"""
from __future__ import annotations

import errno
import logging
import math
import os
import select
import socket
import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from typing import Callable, Hashable, Iterable, Iterator, NamedTuple

from ruvifist_hil.mavlink.url import LinkUrl, Loop, Serial, TcpIn, TcpOut, UdpIn, UdpOut

try:  # bytes waiting on a socket (Linux, macOS); without it a read ends at EAGAIN
    import fcntl
    import termios
    _FIONREAD = getattr(termios, "FIONREAD", None)
except ImportError:  # pragma: no cover - Windows
    _FIONREAD = None
_INT0 = bytes(4)
log = logging.getLogger(__name__)

#: A UDP peer silent for this long no longer receives broadcasts, unless it is the last one, s.
UDP_PEER_TIMEOUT_S = 30.0
#: How long a lockstep loop polls for its peer's answer before it sleeps in ``select``, s.
LOCKSTEP_SPIN_S = 0.002


def wait_readable(fds: list[int], timeout_s: float, spin_s: float = 0.0) -> list[int]:
    """The descriptors of ``fds`` readable within ``timeout_s``, polling without sleeping for the
    first ``spin_s``.

    A lockstep peer answers within a few hundred µs. Waking a process that slept in ``select``
    costs about as much again on a shared 2-core VM (a context switch, then cold caches make the
    next step's Python ~2x slower: measured in tools/bench/bench_hil.py), so a lockstep loop that
    has just sent a step polls for the answer first. Raises what ``select`` raises.
    """
    if spin_s > 0.0:
        start = time.perf_counter()
        end = start + min(spin_s, timeout_s)
        while True:
            ready = select.select(fds, [], [], 0.0)[0]
            now = time.perf_counter()
            if ready or now >= end:
                break
            os.sched_yield()  # a peer that shares this core runs now, not at the end of the spin
        if ready:
            return ready
        timeout_s -= now - start
    return select.select(fds, [], [], max(0.0, timeout_s))[0]


class Chunk(NamedTuple):
    """Bytes read from one peer; ``datagram``: exactly one UDP datagram (a whole unit)."""

    peer: Hashable
    data: bytes
    datagram: bool


class Transport(ABC):
    """Non-blocking byte transport with peers."""

    @abstractmethod
    def filenos(self) -> list[int]:
        """File descriptors to wait on with ``select``."""

    @abstractmethod
    def read(self) -> Iterable[Chunk]:
        """Everything that can be read now without blocking (UDP transports read each datagram
        as the caller takes it, so that the first is answered before the next is read)."""

    @abstractmethod
    def write(self, data: bytes, peer: Hashable | None = None) -> None:
        """Send to one peer, or to every peer when ``peer`` is None. Never raises on I/O errors."""

    @abstractmethod
    def peers(self) -> list[Hashable]:
        """Peers currently reachable."""

    @abstractmethod
    def close(self) -> None:
        """Release sockets / devices."""

    def local_address(self) -> tuple[str, int] | None:
        """Bound address (host, port) for socket transports, e.g. to learn an ephemeral port."""
        return None

    def unreachable(self) -> str | None:
        """Why nothing can be sent now (a TCP server that does not accept), else None."""
        return None


class UdpPeers:
    """The addresses a UDP link sends its broadcasts (telemetry) to.

    UDP has no connection: a peer is an address that sent a datagram. One that has been silent
    for ``timeout_s`` (a ground station sends HEARTBEAT at 1 Hz; the timeout is 30 s by default,
    ``sim --udp-peer-timeout``) is dropped, so that a closed ground station's port does not
    receive telemetry forever - but never the one heard last: a script that sent one HEARTBEAT
    and only listens since keeps receiving, as it does from ArduPilot. Each drop and each return
    is logged (warning) with the address and what to do about it. ``fixed`` (udpout's target)
    is always a peer.
    """

    CHECK_S = 1.0  # silent peers are looked for this often (peers() is called at every send)

    def __init__(self, name: str, timeout_s: float = 30.0, clock: Callable[[], float] = time.monotonic,
                 fixed: Hashable | None = None) -> None:
        self.name = name
        self.timeout_s = float(timeout_s)
        self.clock = clock
        self.fixed = fixed
        self.heard: dict[Hashable, float] = {}  # address -> when it last sent
        self.last: Hashable | None = None  # the address heard last (of one read's batch, the last)
        self.active: list[Hashable] = [fixed] if fixed is not None else []
        self._dropped: set[Hashable] = set()
        self._next_check = -math.inf

    def heard_from(self, addr: Hashable, now: float) -> None:
        self.heard[addr] = now
        self.last = addr
        if addr not in self.active:
            self.active.append(addr)
            if addr in self._dropped:
                self._dropped.discard(addr)
                log.warning("%s: %s is sending again; telemetry to it resumed", self.name, _addr(addr))

    def current(self) -> list[Hashable]:
        now = self.clock()
        if now >= self._next_check:
            self._next_check = now + self.CHECK_S
            self._expire(now)
        return self.active

    def _expire(self, now: float) -> None:
        movable = [a for a in self.active if a != self.fixed]
        silent = [a for a in movable if now - self.heard[a] >= self.timeout_s]
        if not silent:
            return
        if len(silent) == len(movable) and self.fixed is None:  # keep the one heard last
            silent.remove(self.last if self.last in silent else max(silent, key=self.heard.__getitem__))
        for addr in silent:
            self.active.remove(addr)
            self._dropped.add(addr)
            log.warning("%s: %s silent for %.0f s, no more telemetry sent to it (a ground station "
                        "sends HEARTBEAT at 1 Hz to stay; --udp-peer-timeout sets the limit)",
                        self.name, _addr(addr), now - self.heard[addr])
        if len(self._dropped) > 1024:  # many short-lived ports: forget the oldest
            self._dropped.clear()
            for a in [a for a in self.heard if a not in self.active]:
                del self.heard[a]  # (in place: a read in progress holds this dict)


def _addr(addr) -> str:
    return f"{addr[0]}:{addr[1]}" if isinstance(addr, tuple) and len(addr) >= 2 else str(addr)


def _bind_error(exc: OSError, url) -> OSError:
    """An OSError naming the link, and for a busy port what to do (the OS only says 'in use')."""
    why = exc.strerror or str(exc)
    if exc.errno == errno.EADDRINUSE:
        why += (" - another program (a second sim, MAVProxy, QGroundControl?) holds this port: "
                "stop it or choose another port")
    return OSError(exc.errno, f"{url}: {why}")


class _UdpBase(Transport):
    MAX_READS = 256

    def __init__(self, name: str, peer_timeout_s: float, clock: Callable[[], float],
                 fixed: Hashable | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.setblocking(False)
        self.udp_peers = UdpPeers(name, peer_timeout_s, clock, fixed)

    def filenos(self) -> list[int]:
        return [self.sock.fileno()]

    def read(self) -> Iterator[Chunk]:
        peers = self.udp_peers
        recvfrom, now = self.sock.recvfrom, peers.clock()
        heard, active, heard_from = peers.heard, peers.active, peers.heard_from
        for _ in range(self.MAX_READS):
            try:
                data, addr = recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue  # e.g. ICMP errors reported on the socket
            if addr in heard and addr in active:
                heard[addr] = now
                peers.last = addr
            else:
                heard_from(addr, now)
            yield Chunk(addr, data, True)
            if not self._pending():
                return  # queue empty: no failing recvfrom (its exception costs 4x this check)

    def _pending(self) -> bool:
        """True unless the receive queue is known to be empty (FIONREAD: the next datagram's
        size; a zero-length datagram left behind is read at the next call)."""
        if _FIONREAD is None:
            return True
        try:
            return fcntl.ioctl(self.sock.fileno(), _FIONREAD, _INT0) != _INT0
        except OSError:
            return True

    def _sendto(self, data: bytes, addr) -> None:
        try:
            self.sock.sendto(data, addr)
        except OSError:
            pass  # nobody listening, buffer full: UDP is lossy by contract

    def peers(self) -> list[Hashable]:
        return list(self.udp_peers.current())

    def write(self, data: bytes, peer: Hashable | None = None) -> None:
        for addr in ([peer] if peer is not None else self.udp_peers.current()):
            self._sendto(data, addr)

    def close(self) -> None:
        self.sock.close()

    def local_address(self) -> tuple[str, int]:
        return self.sock.getsockname()[:2]


class UdpInTransport(_UdpBase):
    """Bind to a port and answer whoever sends to it.

    No SO_REUSEADDR: a port another process holds (a second sim, MAVProxy) is refused at
    start, instead of the two silently splitting the traffic."""

    def __init__(self, url: UdpIn, peer_timeout_s: float = UDP_PEER_TIMEOUT_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__(str(url), peer_timeout_s, clock)
        try:
            self.sock.bind((url.host, url.port))
        except OSError as exc:
            self.sock.close()
            raise _bind_error(exc, url) from None


class UdpOutTransport(_UdpBase):
    """Send to a fixed address (replies from any address are accepted as their own peers)."""

    def __init__(self, url: UdpOut, peer_timeout_s: float = UDP_PEER_TIMEOUT_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        target = (socket.gethostbyname(url.host), url.port)
        super().__init__(str(url), peer_timeout_s, clock, fixed=target)
        try:
            self.sock.bind(("0.0.0.0" if url.host not in ("127.0.0.1", "localhost") else "127.0.0.1", 0))
        except OSError as exc:
            self.sock.close()
            raise _bind_error(exc, url) from None
        self.target = target


class _Stream:
    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        sock.setblocking(False)
        try:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        except OSError:
            pass

    def recv(self) -> bytes | None:
        """Bytes available now; b'' if none; None if the connection closed."""
        chunks = []
        while True:
            try:
                data = self.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                return None
            if not data:
                return None if not chunks else b"".join(chunks)
            chunks.append(data)
        return b"".join(chunks)

    def send(self, data: bytes) -> bool:
        try:
            self.sock.sendall(data)  # non-blocking: may raise when the peer is not reading
            return True
        except (BlockingIOError, InterruptedError):
            return True  # drop: a peer that does not read loses telemetry, like a radio
        except OSError:
            return False


class TcpInTransport(Transport):
    """Accept TCP clients; each connection is a peer."""

    def __init__(self, url: TcpIn) -> None:
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        # SO_REUSEADDR: a restarted sim may bind while old connections are in TIME_WAIT; a port
        # another process listens on is still refused (Linux), see test_busy_ports
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.server.bind((url.host, url.port))
        except OSError as exc:
            self.server.close()
            raise _bind_error(exc, url) from None
        self.server.listen(8)
        self.server.setblocking(False)
        self.clients: dict[int, _Stream] = {}
        self._next = 0

    def filenos(self) -> list[int]:
        return [self.server.fileno()] + [c.sock.fileno() for c in self.clients.values()]

    def read(self) -> list[Chunk]:
        while True:
            try:
                sock, _ = self.server.accept()
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            self._next += 1
            self.clients[self._next] = _Stream(sock)
        out = []
        for key, c in list(self.clients.items()):
            data = c.recv()
            if data is None:
                c.sock.close()
                del self.clients[key]
            elif data:
                out.append(Chunk(key, data, False))
        return out

    def write(self, data: bytes, peer: Hashable | None = None) -> None:
        for key in ([peer] if peer is not None else list(self.clients)):
            c = self.clients.get(key)
            if c is not None and not c.send(data):
                c.sock.close()
                del self.clients[key]

    def peers(self) -> list[Hashable]:
        return list(self.clients)

    def close(self) -> None:
        for c in self.clients.values():
            c.sock.close()
        self.server.close()

    def local_address(self) -> tuple[str, int]:
        return self.server.getsockname()[:2]


class TcpOutTransport(Transport):
    """Connect to a TCP server; reconnect once a second while it is away.

    The connect is non-blocking: an unreachable server never stalls the sim's loop."""

    PEER = "tcp"
    RETRY_S = 1.0

    def __init__(self, url: TcpOut) -> None:
        self.url = url
        self.stream: _Stream | None = None
        self._pending: socket.socket | None = None
        self._last_try = -1e9
        self._connect()

    def _connect(self) -> None:
        if self.stream is not None:
            return
        if self._pending is not None:  # connection in progress: done yet?
            _, writable, _ = select.select([], [self._pending], [], 0)
            if not writable:
                return
            err = self._pending.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
            sock, self._pending = self._pending, None
            if err == 0:
                self.stream = _Stream(sock)
            else:
                sock.close()
            return
        now = time.monotonic()
        if now - self._last_try < self.RETRY_S:
            return
        self._last_try = now
        try:
            host = socket.gethostbyname(self.url.host)
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setblocking(False)
            err = sock.connect_ex((host, self.url.port))
        except OSError:
            return
        if err in (0, errno.EINPROGRESS, errno.EWOULDBLOCK, errno.EALREADY):
            self._pending = sock  # becomes the stream once writable (next call)
        else:
            sock.close()

    def filenos(self) -> list[int]:
        self._connect()
        return [self.stream.sock.fileno()] if self.stream else []

    def read(self) -> list[Chunk]:
        if self.stream is None:
            return []
        data = self.stream.recv()
        if data is None:
            self.stream.sock.close()
            self.stream = None
            return []
        return [Chunk(self.PEER, data, False)] if data else []

    def write(self, data: bytes, peer: Hashable | None = None) -> None:
        self._connect()
        if self.stream is not None and not self.stream.send(data):
            self.stream.sock.close()
            self.stream = None

    def peers(self) -> list[Hashable]:
        return [self.PEER] if self.stream else []

    def unreachable(self) -> str | None:
        return None if self.stream else f"no TCP server accepts at {self.url.host}:{self.url.port}"

    def close(self) -> None:
        if self.stream:
            self.stream.sock.close()
        if self._pending is not None:
            self._pending.close()


class SerialTransport(Transport):
    """A serial port (pyserial, which pymavlink already depends on for serial links)."""

    PEER = "serial"

    def __init__(self, url: Serial) -> None:
        import serial  # pyserial; imported here so that network-only use does not need it

        self.port = serial.Serial(url.device, url.baud, timeout=0, write_timeout=0)

    def filenos(self) -> list[int]:
        try:
            return [self.port.fileno()]
        except Exception:
            return []

    def read(self) -> list[Chunk]:
        try:
            n = self.port.in_waiting
            data = self.port.read(n) if n else b""
        except Exception:
            return []
        return [Chunk(self.PEER, data, False)] if data else []

    def write(self, data: bytes, peer: Hashable | None = None) -> None:
        try:
            self.port.write(data)
        except Exception:
            pass

    def peers(self) -> list[Hashable]:
        return [self.PEER]

    def close(self) -> None:
        self.port.close()


class _Inbox:
    """One loop end's receive queue: whole datagrams in a deque (thread-safe), and a pipe that
    carries no data, only wake-ups, so that ``select`` waits on the queue like on a socket.

    A sender appends, then writes a wake-up byte; the reader empties the pipe when it has emptied
    the queue, and looks at the queue once more after (a datagram put in between gets its byte
    back), so the pipe is readable whenever a datagram waits. The lock orders both against
    ``close``: no byte is ever written to or read from a closed (perhaps reused) descriptor.
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.dropped = 0  # datagrams refused because the queue was full (as a full UDP buffer)
        self._queue: deque[tuple[Hashable, bytes]] = deque()
        self._lock = threading.Lock()
        self._r, self._w = os.pipe()
        os.set_blocking(self._r, False)
        os.set_blocking(self._w, False)
        self.closed = False

    def put(self, sender: Hashable, data: bytes) -> bool:
        """Queue one datagram; False if this end is closed."""
        with self._lock:
            if self.closed:
                return False
            if len(self._queue) >= self.capacity:
                self.dropped += 1  # the reader is not reading: lossy, like UDP
                return True
            self._queue.append((sender, bytes(data)))
            try:
                os.write(self._w, b"\x01")
            except BlockingIOError:
                pass  # the pipe is full of wake-ups: it is readable already
        return True

    def wake(self) -> None:
        with self._lock:
            if not self.closed:
                try:
                    os.write(self._w, b"\x01")
                except BlockingIOError:
                    pass

    def take(self) -> tuple[Hashable, bytes] | None:
        """The oldest datagram (sender, bytes), or None. The pipe stays readable while the queue
        holds datagrams: it is emptied only with the queue (level-triggered, as a socket)."""
        try:
            item = self._queue.popleft()
        except IndexError:
            item = None
        if not self._queue:
            with self._lock:
                if self.closed:
                    return item
                try:
                    while os.read(self._r, 65536):
                        pass
                except BlockingIOError:
                    pass
                if self._queue:  # put after the check above: its byte may have been read
                    try:
                        os.write(self._w, b"\x01")
                    except BlockingIOError:
                        pass
        return item

    def fileno(self) -> int:
        return self._r

    def close(self) -> None:
        with self._lock:
            if self.closed:
                return
            self.closed = True
            self._queue.clear()
            os.close(self._r)
            os.close(self._w)


class LoopTransport(Transport):
    """The vehicle's end of an in-process loop link (:class:`~ruvifist_hil.mavlink.url.Loop`):
    ground stations and controllers in the same process, without sockets (tests whose point is
    a service, not the network).

    Datagram semantics as UDP (each write is one datagram, a :class:`Chunk` with
    ``datagram=True``); each :meth:`connect` makes a client :class:`LoopEnd`, a peer from then
    until it closes (like a TCP client: no first datagram needed). Non-blocking; :meth:`filenos`
    is a wake-up pipe, so the sim's ``select`` waits on it as on a socket. Safe across threads:
    the clients run in the test's thread, this end in the sim's.
    """

    CAPACITY = 4096  # datagrams queued per end before new ones are dropped (a full UDP buffer)

    def __init__(self, url: Loop | str = Loop("loop")) -> None:
        self.name = str(url)
        self.inbox = _Inbox(self.CAPACITY)
        self._clients: dict[str, LoopEnd] = {}
        self._lock = threading.Lock()
        self._count = 0

    def connect(self) -> "LoopEnd":
        """A new client end, with its own peer key (``loop:NAME#1``, ``#2``, ...)."""
        with self._lock:
            if self.inbox.closed:
                raise OSError(errno.ECONNREFUSED, f"{self.name}: closed")
            self._count += 1
            end = LoopEnd(self, f"{self.name}#{self._count}")
            self._clients[end.key] = end
        return end

    def wake(self) -> None:
        """Make :meth:`filenos` readable once without a datagram (a ``select`` returns, the
        read finds nothing): another thread wants the loop to come round now."""
        self.inbox.wake()

    def _gone(self, key: str) -> None:
        with self._lock:
            self._clients.pop(key, None)

    def filenos(self) -> list[int]:
        return [] if self.inbox.closed else [self.inbox.fileno()]

    def read(self) -> Iterator[Chunk]:
        inbox = self.inbox
        while (item := inbox.take()) is not None:
            yield Chunk(item[0], item[1], True)

    def write(self, data: bytes, peer: Hashable | None = None) -> None:
        with self._lock:
            ends = list(self._clients.values()) if peer is None else [self._clients.get(peer)]
        for end in ends:
            if end is not None and not end.inbox.put(self.name, data):
                self._gone(end.key)

    def peers(self) -> list[Hashable]:
        with self._lock:
            return list(self._clients)

    def close(self) -> None:
        self.inbox.close()


class LoopEnd(Transport):
    """A client's end of a :class:`LoopTransport` (a ground station, a controller): a
    :class:`Transport` itself, whose one peer is the vehicle's end."""

    def __init__(self, hub: LoopTransport, key: str) -> None:
        self.hub, self.key = hub, key
        self.inbox = _Inbox(hub.CAPACITY)

    def __str__(self) -> str:
        return self.key

    def send(self, data: bytes) -> bool:
        """One datagram to the vehicle's end; False once that end is closed."""
        return self.hub.inbox.put(self.key, data)

    def recv(self) -> bytes | None:
        """The next datagram, or None if none is waiting (never blocks)."""
        item = self.inbox.take()
        return None if item is None else item[1]

    def fileno(self) -> int:
        return self.inbox.fileno()

    def filenos(self) -> list[int]:
        return [] if self.inbox.closed else [self.inbox.fileno()]

    def read(self) -> Iterator[Chunk]:
        while (data := self.recv()) is not None:
            yield Chunk(self.hub.name, data, True)

    def write(self, data: bytes, peer: Hashable | None = None) -> None:
        self.send(data)

    def peers(self) -> list[Hashable]:
        return [] if self.hub.inbox.closed else [self.hub.name]

    def close(self) -> None:
        self.hub._gone(self.key)
        self.inbox.close()


def open_transport(url: LinkUrl, udp_peer_timeout_s: float = UDP_PEER_TIMEOUT_S) -> Transport:
    """Open the transport a parsed URL names (``udp_peer_timeout_s``: see :class:`UdpPeers`)."""
    if isinstance(url, UdpIn):
        return UdpInTransport(url, udp_peer_timeout_s)
    if isinstance(url, UdpOut):
        return UdpOutTransport(url, udp_peer_timeout_s)
    if isinstance(url, TcpIn):
        return TcpInTransport(url)
    if isinstance(url, TcpOut):
        return TcpOutTransport(url)
    if isinstance(url, Serial):
        return SerialTransport(url)
    if isinstance(url, Loop):
        return LoopTransport(url)
    raise TypeError(f"not a link URL: {url!r}")


__all__ = ["Chunk", "LoopEnd", "LoopTransport", "Transport", "UdpPeers", "UDP_PEER_TIMEOUT_S", "open_transport"]
