"""The controller process's loop: one MAVLink link (a connection string), the sans-IO node.

The same code runs against the simulator on loopback (``udpout:127.0.0.1:PORT``) and against
the vehicle over a serial port or TCP: only the connection string changes.
"""
from __future__ import annotations

import time
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.fastpath import SIGNED, header
from ruvifist_hil.mavlink.link import Link
from ruvifist_hil.mavlink.message import Role
from ruvifist_hil.mavlink.transport import LOCKSTEP_SPIN_S, Chunk, Transport, open_transport, wait_readable
from ruvifist_hil.mavlink.url import Serial, TcpIn, TcpOut, UdpIn, UdpOut, parse_url
from ruvifist_hil.signals import StoppableLoop
from ruvifist_hil.waiting import WaitNotice
from ruvifist_hil.companion.node import CompanionNode

COMPONENT_ID = 191  # MAV_COMP_ID_ONBOARD_COMPUTER; the system id is the vehicle's (CompanionNode.system_id)
#: Sent by the sim every step unless turned off, not used by this controller (it reads ODOMETRY): decoding them
#: would cost ~50 µs per step in pymavlink, a third of the lockstep budget.
UNUSED_IDS = frozenset({mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, mavlink.MAVLINK_MSG_ID_HIL_SENSOR})


class SkipUnused(Transport):
    """A transport that drops unsigned MAVLink 2 frames of unused message ids from datagrams
    before they reach the parser (the sim sends a step's state messages in one datagram);
    anything it does not recognise as whole frames passes untouched.

    The node turns these messages off at the vehicle (SET_MESSAGE_INTERVAL), so against our sim
    this drops one datagram or so per run; it stays for when they come all the same: with
    ``--hil-state all`` (this controller asks for them, for another reader, and still does not
    read them), and from a vehicle that does not honour the request (refused, lost until the
    retry, restarted). A datagram of both messages costs the link's pymavlink parser ~65 µs
    per step, this ~2.5 µs. Streams (serial, TCP) pass untouched: there the parser gets them.
    """

    def __init__(self, inner: Transport, skip_ids=UNUSED_IDS) -> None:
        self.inner = inner
        self.skip_ids = skip_ids

    def read(self):
        out = []
        for chunk in self.inner.read():
            if chunk.datagram:
                data = self._strip(chunk.data)
                if not data:
                    continue
                if data is not chunk.data:
                    chunk = Chunk(chunk.peer, data, True)
            out.append(chunk)
        return out

    def _strip(self, d: bytes) -> bytes:
        kept, i, n, dropped = [], 0, len(d), False
        while i < n:
            h = header(d, i)
            if h is None or h.version != 2 or h.incompat_flags & SIGNED or i + h.size > n:
                # not a whole unsigned MAVLink 2 frame: leave the rest to the parser
                return d if not dropped else b"".join(kept) + d[i:]
            end = i + h.size
            if h.msgid in self.skip_ids:
                dropped = True
            else:
                kept.append(d[i:end])
            i = end
        return b"".join(kept) if dropped else d

    def filenos(self):
        return self.inner.filenos()

    def write(self, data, peer=None):
        self.inner.write(data, peer)

    def peers(self):
        return self.inner.peers()

    def close(self):
        self.inner.close()

    def local_address(self):
        return self.inner.local_address()

    def unreachable(self):
        return self.inner.unreachable()


class CompanionProcess(StoppableLoop):
    """A :class:`CompanionNode` on a link.

    Parameters
    ----------
    url : str
        pymavlink-style connection string of the vehicle (``udpout:``, ``udpin:``, ``tcp:``,
        ``tcpin:``, serial ``/dev/ttyUSB0,57600``).
    node : CompanionNode
    clock : callable
        Monotonic clock, s.
    """

    def __init__(self, url: str, node: CompanionNode, clock: Callable[[], float] = time.monotonic) -> None:
        self.node = node
        self.clock = clock
        self.url = parse_url(url)
        transport = SkipUnused(open_transport(self.url))
        self.link = Link(transport, 0, Role.CONTROLLER, url, system_id=node.system_id, component_id=COMPONENT_ID)
        self._state_gap = float("inf")  # between the last two states received, s
        self._wait = WaitNotice(node.on_event or (lambda text: None))
        self._next_wait_check = 0.0

    def waiting_for(self) -> str | None:
        """What the process waits for before it can fly (None once the vehicle's HEARTBEAT came)."""
        if self.node.connected:
            return None
        url = self.url
        why = self.link.transport.unreachable()
        if why is not None:  # tcp: the vehicle's server does not accept
            return f"{why} - is `ruvifist-hil sim --controller tcpin:{url.host}:{url.port}` running?"
        if isinstance(url, UdpOut):
            hint = f"is `ruvifist-hil sim --controller udpin:{url.host}:{url.port}` running?"
        elif isinstance(url, UdpIn):
            hint = f"is a vehicle sending to port {url.port} (`ruvifist-hil sim --controller udpout:HOST:{url.port}`)?"
        elif isinstance(url, TcpOut):
            hint = "connected, but nothing that speaks MAVLink answers"
        elif isinstance(url, TcpIn):
            hint = f"is the vehicle connecting (`ruvifist-hil sim --controller tcp:HOST:{url.port}`)?"
        elif isinstance(url, Serial):
            hint = f"is the vehicle powered, on {url.device}, at {url.baud} baud?"
        else:  # pragma: no cover
            hint = "is the vehicle running?"
        which = "" if self.node.target_system is None else f" of system {self.node.target_system}"
        return f"waiting for a HEARTBEAT{which} on {url} - {hint}"

    def send(self, msgs) -> None:
        if msgs and self.node.system_id != self.link.system_id:  # the vehicle was found: its id
            self.link.set_source(self.node.system_id, COMPONENT_ID)
        for m in msgs:
            self.link.send(m)

    def run_once(self, max_wait_s: float = 0.05) -> None:
        now = self.clock()
        if self.node.lost_due(now):  # after a stall the vehicle's HEARTBEAT may be unread: read first
            self._receive()
        self.send(self.node.poll(now))
        if now >= self._next_wait_check:  # (cheap, but not at every lockstep step)
            self._next_wait_check = now + 0.5
            self._wait.check(now, self.waiting_for())
        wait = max(0.0, min(max_wait_s, self.node.next_deadline() - self.clock()))
        fds = self.link.filenos()
        if fds:
            # lockstep: poll for the next state right after answering one, while the sim steps
            # on our answers (states < 2 ms apart); not when it runs in real time (10 ms apart)
            answered = self.node.last_state_rx
            spin = (max(0.0, answered + LOCKSTEP_SPIN_S - now)
                    if self.node.lockstep and answered is not None and self._state_gap < LOCKSTEP_SPIN_S
                    else 0.0)
            ready = wait_readable(fds, wait, spin)
        else:  # a TCP link that is reconnecting
            time.sleep(wait)
            ready = []
        if ready:
            self._receive()

    def _receive(self) -> None:
        """Handle everything readable now, each message answered before the next."""
        node, send = self.node, self.send
        last = node.last_state_rx
        for _, msg in self.link.receive():
            send(node.handle(msg, self.clock()))
        if node.last_state_rx != last and last is not None:
            self._state_gap = node.last_state_rx - last

    def close(self) -> None:
        self.link.close()
