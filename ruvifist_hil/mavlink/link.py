"""A MAVLink link: a transport plus the pymavlink codec, one parser per peer.

Garbage never raises here: pymavlink's parser runs in robust mode (bad CRC, bad prefix,
unknown incompat flags, bad lengths and failed signatures come out as ``BAD_DATA`` and are
counted, not delivered), and each UDP datagram starts with a fresh parser so that a truncated
frame cannot swallow the next one.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Callable, Hashable, Iterator

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.message import COMPONENT_ID, SYSTEM_ID, Peer, Role
from ruvifist_hil.mavlink.fastpath import HIL_MESSAGES, HOT_MESSAGES, SIGNED, FastCodec, Prepacked, header
from ruvifist_hil.mavlink.signing import signing_timestamp
from ruvifist_hil.mavlink.transport import Transport, open_transport
from ruvifist_hil.mavlink.url import LinkUrl

log = logging.getLogger(__name__)

#: mission-transfer and HIL-step messages bypass pymavlink's generic codec (same bytes, same objects)
_FAST = FastCodec(HOT_MESSAGES + HIL_MESSAGES)


@dataclass
class LinkStats:
    received: int = 0
    dropped_bad: int = 0
    sent: int = 0


class _Writer:
    """File-like sink for pymavlink's encoder (we pack ourselves; nothing is written here)."""

    def write(self, data: bytes) -> None:  # pragma: no cover - not used
        pass


def _new_parser(configure: Callable[[mavlink.MAVLink], None] | None, system_id: int = SYSTEM_ID,
                component_id: int = COMPONENT_ID) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(_Writer(), system_id, component_id)
    mav.robust_parsing = True
    if configure:
        configure(mav)
    return mav


def single_frame(data: bytes) -> bool | None:
    """For a datagram: True if it is exactly one frame with known flags, None if it is one frame
    with unknown incompat flags (to be dropped), False if it needs the byte-wise parser."""
    h = header(data)
    if h is None or h.size != len(data):
        return False
    return None if h.incompat_flags & ~SIGNED else True


def _reset(mav: mavlink.MAVLink) -> None:
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2


@dataclass
class Link:
    """One MAVLink link of the vehicle.

    Parameters
    ----------
    transport : Transport
        Where bytes go.
    index : int
        Position among the vehicle's links (part of every :class:`Peer`).
    role : Role
        Ground-station link or controller link.
    name : str
        The connection string, for messages.
    configure_codec : callable, optional
        Called with every new pymavlink ``MAVLink`` object (sender and per-peer parsers);
        signing uses it to install the key.
    recorder : callable, optional
        ``recorder(raw_frame_bytes)`` for every frame sent or received (the .tlog).
    system_id, component_id : int
        Source ids of the frames sent (``configure_codec`` may still change them).
    express : callable, optional
        ``express(datagram, peer_key) -> bool``, offered every datagram of an unsigned link
        first; True means it handled (and counted) it. The sim's
        :class:`~.mission_express.MissionExpress`.
    """

    transport: Transport
    index: int
    role: Role = Role.GCS
    name: str = ""
    configure_codec: Callable[[mavlink.MAVLink], None] | None = None
    recorder: Callable[[bytes], None] | None = None
    stats: LinkStats = field(default_factory=LinkStats)
    system_id: int = SYSTEM_ID
    component_id: int = COMPONENT_ID
    express: Callable[[bytes, Hashable], bool] | None = None

    def __post_init__(self) -> None:
        self._sender = _new_parser(self.configure_codec, self.system_id, self.component_id)
        #: unsigned links decode their hot messages without pymavlink (signed ones must verify)
        self._fast_rx = self._sender.signing.secret_key is None
        self._parsers: dict[Hashable, mavlink.MAVLink] = {}
        self._peers: dict[tuple, Peer] = {}

    @classmethod
    def open(cls, url: LinkUrl, index: int, role: Role = Role.GCS, udp_peer_timeout_s: float | None = None,
             **kw) -> "Link":
        transport = open_transport(url) if udp_peer_timeout_s is None else open_transport(url, udp_peer_timeout_s)
        return cls(transport, index, role, str(url), **kw)

    def filenos(self) -> list[int]:
        return self.transport.filenos()

    def receive(self) -> Iterator[tuple[Peer, mavlink.MAVLink_message]]:
        """Decode everything readable now, one message at a time as the caller takes them (it
        answers each before the next datagram is read); bad frames are counted and dropped."""
        for chunk in self.transport.read():
            if chunk.datagram and self._fast_rx:  # the usual UDP case: one whole frame per datagram
                if self.express is not None and self.express(chunk.data, chunk.peer):
                    continue
                try:
                    m = _FAST.decode(chunk.data)
                except mavlink.MAVError:  # bad CRC
                    self.stats.dropped_bad += 1
                    continue
                if m is not None:
                    yield self._peer(chunk.peer, m), m
                    continue
            mav = self._parsers.get(chunk.peer)
            if mav is None:
                mav = self._parsers[chunk.peer] = _new_parser(self.configure_codec, self.system_id,
                                                              self.component_id)
            try:
                if chunk.datagram:
                    one = single_frame(chunk.data)
                    if one is None:  # unknown incompat flags: drop, as the spec requires
                        self.stats.dropped_bad += 1
                        continue
                    if one:  # decode directly (same checks as the parser, less overhead)
                        try:
                            msgs = [mav.decode(bytearray(chunk.data))]
                        except mavlink.MAVError:
                            self.stats.dropped_bad += 1
                            continue
                    else:
                        _reset(mav)
                        msgs = mav.parse_buffer(chunk.data) or []
                else:
                    msgs = mav.parse_buffer(chunk.data) or []
            except Exception as exc:  # robust mode should not raise; never let garbage kill us
                log.debug("parser error on %s: %s", self.name, exc)
                _reset(mav)
                self.stats.dropped_bad += 1
                continue
            for m in msgs:
                mtype = m.get_type()
                if mtype == "BAD_DATA" or mtype.startswith("UNKNOWN"):
                    self.stats.dropped_bad += 1
                    continue
                yield self._peer(chunk.peer, m), m

    def count_received(self, frame: bytes) -> None:
        """Count and record one good frame received."""
        self.stats.received += 1
        if self.recorder is not None:
            self.recorder(bytes(frame))

    def _peer(self, key: Hashable, m) -> Peer:
        """Count and record one good message; the :class:`Peer` it came from."""
        self.count_received(m.get_msgbuf())
        h = m._header
        pkey = (key, h.srcSystem, h.srcComponent)
        peer = self._peers.get(pkey)
        if peer is None:
            if len(self._peers) > 1024:  # many short-lived UDP ports: forget old ones
                self._peers.clear()
            peer = self._peers[pkey] = Peer(self.index, key, self.role, pkey[1], pkey[2])
        return peer

    def set_source(self, system_id: int, component_id: int) -> None:
        """Send as ``system_id`` / ``component_id`` from now on (a companion computer takes its
        vehicle's system id once it has found it)."""
        self.system_id, self.component_id = system_id, component_id
        self._sender.srcSystem, self._sender.srcComponent = system_id, component_id

    def pack(self, msg: mavlink.MAVLink_message) -> bytes:
        """Encode (and sign, if configured) with this link's sequence numbers."""
        signing = self._sender.signing
        if signing.sign_outgoing:  # keep signing timestamps on the wall clock (pymavlink adds 1 per frame)
            signing.timestamp = max(signing.timestamp, signing_timestamp())
        if type(msg) is Prepacked:
            buf = msg.frame(self._sender)
        else:
            buf = _FAST.pack(msg, self._sender) or msg.pack(self._sender)
        self._sender.seq = (self._sender.seq + 1) % 256
        return buf

    def send(self, msg: mavlink.MAVLink_message, peer: Hashable | None = None) -> None:
        """Send to one peer key of this link, or to all its peers."""
        buf = self.pack(msg)
        self.send_bytes(buf, peer)

    def send_batch(self, msgs, peer: Hashable | None = None) -> None:
        """Several messages in one write (one UDP datagram): the HIL state of a physics step.

        Each frame is recorded on its own, so the .tlog stays one frame per entry.
        """
        bufs = [self.pack(m) for m in msgs]
        self.transport.write(b"".join(bufs), peer)
        self.stats.sent += len(bufs)
        if self.recorder is not None:
            for buf in bufs:
                self.recorder(buf)

    def send_bytes(self, buf: bytes, peer: Hashable | None = None) -> None:
        self.transport.write(buf, peer)
        self.stats.sent += 1
        if self.recorder is not None:
            self.recorder(buf)

    def local_address(self):
        return self.transport.local_address()

    def close(self) -> None:
        self.transport.close()
