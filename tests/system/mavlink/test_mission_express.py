"""The mission express path (ruvifist_hil/mavlink/mission_express.py) answers exactly as the
general path does: random transfers - uploads with good, bad, duplicate, out-of-order, foreign
and corrupted items, downloads in and out of range, cancels, legacy messages, set-current,
several ground stations on two sockets (and our own ids looped back), frames re-framed with
untrimmed or extra payload bytes and other flags, several datagrams per read, time passing -
go through two sims, express path on and off; every byte sent back, every .tlog frame and the
mission state must be the same after every batch."""
from __future__ import annotations

import math
import random
import socket
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.geo import DEFAULT_HOME
from ruvifist_hil.mavlink.fastpath import _crc, header
from ruvifist_hil.mavlink.transport import wait_readable
from ruvifist_hil.mission.items import item_bits, waypoint_from_local

MARK = b"--mark--"
#: ground stations (two on one socket, one on another), our own ids, a companion of ours
IDS = [(255, 190), (254, 190), (255, 191), (1, 1), (1, 191)]


class Twin:
    """Two sims with two ground-station links each, on one injected clock, fed the same datagrams
    from two sockets; the sim ``express`` has the express path, ``general`` does not."""

    def __init__(self, tmp_path) -> None:
        from ruvifist_hil.simulator.server import SimServer

        self.now = 100.0
        self.servers = [SimServer(gcs=["udpin:127.0.0.1:0"] * 2, state_dir=tmp_path / name, clock=lambda: self.now)
                        for name in ("express", "general")]
        self.express, self.general = self.servers
        self.tlogs = [[], []]
        for s, frames in zip(self.servers, self.tlogs):
            for link in s.links:
                link.recorder = frames.append
        self.hits = {"item": 0, "request": 0}
        self.inner = self.express.links[0].express
        for link in self.general.links:
            link.express = None
        for link in self.express.links:
            link.express = self._counting(link.express)
        self.socks = []
        for _ in range(2):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind(("127.0.0.1", 0))
            sock.setblocking(False)
            self.socks.append(sock)
        self.addrs = [[link.local_address() for link in s.links] for s in self.servers]

    def _counting(self, inner):
        def counting(data, key):
            handled = inner(data, key)
            if handled:
                self.hits["item" if header(data).msgid == mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT else "request"] += 1
            return handled
        return counting

    def close(self) -> None:
        for sock in self.socks:
            sock.close()
        for s in self.servers:
            s.close()

    def _collect(self) -> list[list[tuple[int, int, bytes]]]:
        """What each sim sent since the last call, as (socket, link, datagram): each link sends
        a marker to each socket last (UDP keeps the order between two sockets) - events, not time."""
        where = {a: (n, k) for n, links in enumerate(self.addrs) for k, a in enumerate(links)}
        got = [[], []]
        for i, sock in enumerate(self.socks):
            me = sock.getsockname()
            for s in self.servers:
                for link in s.links:
                    link.transport.write(MARK, me)
            done = set()
            while len(done) < len(where):
                assert wait_readable([sock.fileno()], 10.0), "a sim did not answer"
                data, addr = sock.recvfrom(65535)
                if data == MARK:
                    done.add(addr)
                else:
                    assert addr not in done
                    n, k = where[addr]
                    got[n].append((i, k, data))
        return got

    def datagrams(self, batch: list[tuple[int, int, bytes]]) -> list[list[tuple[int, int, bytes]]]:
        """Send (socket, link, datagram) triples to both sims, let each read until it has taken
        all of them (a single-frame datagram is counted once: received or dropped as bad)."""
        for s, addrs in zip(self.servers, self.addrs):
            count = lambda: sum(link.stats.received + link.stats.dropped_bad for link in s.links)  # noqa: E731
            target = count() + len(batch)
            for i, k, data in batch:
                self.socks[i].sendto(data, addrs[k])
            while count() < target:
                ready = wait_readable([fd for link in s.links for fd in link.filenos()], 10.0)
                assert ready, "datagram lost on loopback"
                s.receive(ready)
        return self._collect()

    def tick(self, dt: float) -> list[list[tuple[int, int, bytes]]]:
        self.now += dt
        for s in self.servers:
            s.send(s.autopilot.mission.poll(self.now))
        return self._collect()

    def state(self, s) -> tuple:
        m = s.autopilot.mission
        up = m.upload
        upload = None if up is None else (up.peer.link, up.peer.key, up.peer.sysid, up.peer.compid, up.count,
                                          [item_bits(i) for i in up.items], up.deadline, up.retries, up.legacy)
        snaps = {k: [item_bits(i) for i in v] for k, v in m._snapshots.items()}  # (NaN != NaN)
        return ([item_bits(i) for i in m.items], m.current, m.version, m.started, m.complete, upload,
                m._last_result, m.last_transfer_s, snaps, [link.stats for link in s.links],
                s.autopilot.params["MIS_VERSION"])


@pytest.fixture
def twin(tmp_path):
    t = Twin(tmp_path)
    try:
        yield t
    finally:
        t.close()


def reframe(data: bytes, rng: random.Random) -> bytes:
    """The same message framed as other senders may: payload untrimmed or with bytes a newer
    dialect would add, compat flags set, or an unknown incompat flag (to be dropped)."""
    cls = mavlink.mavlink_map[header(data).msgid]
    hdr, payload = bytearray(data[:10]), bytes(data[10:-2])
    r = rng.random()
    if r < 0.3:
        payload += bytes(cls.unpacker.size - len(payload))
    elif r < 0.6:
        payload += bytes(cls.unpacker.size - len(payload)) + bytes(rng.randrange(0, 4)) + b"\x07"
    elif r < 0.8:
        hdr[3] = rng.choice([1, 0x80])
    else:
        hdr[2] = rng.choice([2, 4, 0x80])
    hdr[1] = len(payload)
    body = bytes(hdr) + payload
    return body + struct.pack("<H", _crc(body[1:] + bytes((cls.crc_extra,)), 0xFFFF))


def _item(rng: random.Random, seq: int, target=(1, 1), mission_type: int = 0):
    kind = rng.random()
    it = waypoint_from_local(seq, rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(0.5, 20), DEFAULT_HOME)
    z, command = it.z, it.command
    if kind < 0.05:
        z = math.nan  # rejected: INVALID_PARAM7
    elif kind < 0.08:
        command = 31000  # rejected: UNSUPPORTED
    return mavlink.MAVLink_mission_item_int_message(
        target[0], target[1], seq, it.frame, command, 0, 1, it.param1, it.param2, it.param3,
        math.nan if rng.random() < 0.3 else it.param4, it.x, it.y, z, mission_type)


def _message(rng: random.Random, expected: int):
    r = rng.random()
    target = (1 if rng.random() < 0.93 else rng.choice([0, 7]), 1 if rng.random() < 0.9 else rng.choice([0, 5]))
    mtype = 0 if rng.random() < 0.95 else 1
    if r < 0.08:
        return mavlink.MAVLink_mission_count_message(1, 1, rng.choice([0, 1, 2, 3, 4, 5, 6, 6, 6, 5000]), mtype)
    if r < 0.55:
        seq = rng.choice([expected] * 6 + [expected - 1, expected + 1, rng.randrange(0, 7)])
        return _item(rng, max(seq, 0), target, mtype)
    if r < 0.60:
        it = waypoint_from_local(expected, 1.0, 2.0, 3.0, DEFAULT_HOME)
        return mavlink.MAVLink_mission_item_message(1, 1, max(expected, 0), it.frame, it.command, 0, 1, 0, 2.0,
                                                    0, 0, it.x / 1e7, it.y / 1e7, it.z, 0)
    if r < 0.65:
        return mavlink.MAVLink_mission_request_list_message(1, 1, mtype)
    if r < 0.87:
        return mavlink.MAVLink_mission_request_int_message(target[0], target[1], rng.randrange(-1, 7) % 65536, mtype)
    if r < 0.90:
        return mavlink.MAVLink_mission_request_message(1, 1, rng.randrange(0, 6), 0)
    if r < 0.94:
        return mavlink.MAVLink_mission_set_current_message(1, 1, rng.randrange(0, 6))
    return mavlink.MAVLink_mission_ack_message(1, 1, rng.choice([0, 0, mavlink.MAV_MISSION_OPERATION_CANCELLED]), mtype)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_random_transfers_get_the_same_answers_and_state_with_and_without_the_express_path(twin, seed):
    rng = random.Random(seed)
    encoders = {i: mavlink.MAVLink(None, *i) for i in IDS}
    senders = IDS[:3] * 6 + IDS[3:]  # mostly ground stations
    for step in range(2500):
        if rng.random() < 0.06:
            got = twin.tick(rng.choice([0.1, 0.3, 2.0]))
            what = "time passing"
        else:
            batch, what = [], []
            for _ in range(rng.choice([1, 1, 1, 2, 3])):
                who = rng.choice(senders)
                up = twin.general.autopilot.mission.upload
                msg = _message(rng, up.expected if up is not None else rng.randrange(0, 4))
                data = bytes(msg.pack(encoders[who]))
                if rng.random() < 0.1:
                    data = reframe(data, rng)
                if rng.random() < 0.03:
                    data = data[:-1] + bytes((data[-1] ^ 0x5A,))  # bad CRC
                sock, link = int(rng.random() < 0.2), int(rng.random() < 0.15)
                batch.append((sock, link, data))
                what.append(f"{msg} from {who} on socket {sock} to link {link}, {len(data)} bytes")
            got = twin.datagrams(batch)
        assert got[0] == got[1], f"step {step} ({what}): express sent {got[0]}, general path {got[1]}"
        assert twin.state(twin.express) == twin.state(twin.general), f"step {step} ({what})"
        assert twin.tlogs[0] == twin.tlogs[1], f"step {step} ({what}): .tlog differs"
    # the comparison means something only if both kinds of message went the express way
    assert twin.hits["item"] > 30 and twin.hits["request"] > 30, twin.hits
    assert twin.general.autopilot.mission.version > 5  # missions were accepted (or cleared) too
    assert twin.inner.enabled


def test_a_whole_mission_goes_the_express_way_and_reads_back_bit_exact(twin):
    """1 + 30 items: all but the committing last one (and the COUNT) taken by the express path."""
    enc = mavlink.MAVLink(None, 255, 190)
    sent = [_item(random.Random(i), i) for i in range(31)]
    sent = [m for m in sent if math.isfinite(m.z) and m.command != 31000]
    for i, m in enumerate(sent):
        m.seq = i
    got = twin.datagrams([(0, 0, mavlink.MAVLink_mission_count_message(1, 1, len(sent), 0).pack(enc))])
    for m in sent:
        got = twin.datagrams([(0, 0, m.pack(enc))])
        assert got[0] == got[1]
    assert twin.hits["item"] == len(sent) - 1
    dec = mavlink.MAVLink(None, 1, 1)
    answers = [dec.decode(bytearray(d)) for _, _, d in got[0]]
    assert answers[0].get_type() == "MISSION_ACK" and answers[0].type == mavlink.MAV_MISSION_ACCEPTED
    twin.datagrams([(0, 0, mavlink.MAVLink_mission_request_list_message(1, 1, 0).pack(enc))])
    fields = ("seq", "frame", "command", "param1", "param2", "param3", "param4", "x", "y", "z")
    for m in sent:
        got = twin.datagrams([(0, 0, mavlink.MAVLink_mission_request_int_message(1, 1, m.seq, 0).pack(enc))])
        back = dec.decode(bytearray(got[0][0][2]))
        wire = dec.decode(bytearray(m.pack(mavlink.MAVLink(None, 255, 190))))  # float32 as sent
        assert [repr(getattr(back, f)) for f in fields] == [repr(getattr(wire, f)) for f in fields]
    assert twin.hits["request"] == len(sent)


def _three_items():
    items = [_item(random.Random(100 + i), i) for i in range(3)]
    for m in items:
        m.z, m.command = -2.0, mavlink.MAV_CMD_NAV_WAYPOINT  # 2 m deep
    return items


def test_a_failure_while_deciding_leaves_the_datagram_to_the_general_path(twin, monkeypatch, caplog):
    """A bug in the express path must not lose the transfer: it switches itself off, logs, and
    the general path handles the datagram (and everything after it) - same answers as without it."""
    import ruvifist_hil.mavlink.mission_express as express

    def broken(vals):
        raise RuntimeError("simulated bug")

    monkeypatch.setattr(express, "_item_fields", broken)  # (the express path's own plumbing)
    enc = mavlink.MAVLink(None, 255, 190)
    twin.datagrams([(0, 0, mavlink.MAVLink_mission_count_message(1, 1, 3, 0).pack(enc))])
    for m in _three_items():
        got = twin.datagrams([(0, 0, m.pack(enc))])
        assert got[0] == got[1]
        assert twin.state(twin.express) == twin.state(twin.general)
    assert len(twin.express.autopilot.mission.items) == 3
    assert not twin.inner.enabled
    assert "mission express path failed deciding on" in caplog.text


def test_a_failure_while_answering_sends_no_second_answer_and_the_retry_recovers(twin, caplog):
    """Once the express path has taken a datagram, a failure (here: in the link, after the answer
    went out) must not hand it to the general path too - that would answer twice and count it
    twice. The ground station's next messages and the vehicle's retry complete the upload."""
    enc = mavlink.MAVLink(None, 255, 190)
    dec = mavlink.MAVLink(None, 1, 1)
    srv = twin.express
    items = _three_items()
    link = srv.links[0]
    send = link.send

    def failing(msg, peer=None):
        link.send = send
        send(msg, peer)
        raise RuntimeError("simulated bug")

    twin.datagrams([(0, 0, mavlink.MAVLink_mission_count_message(1, 1, 3, 0).pack(enc))])
    link.send = failing
    got = twin.datagrams([(0, 0, items[0].pack(enc))])
    assert [dec.decode(bytearray(d)).get_type() for _, _, d in got[0]] == ["MISSION_REQUEST_INT"]
    assert srv.links[0].stats == twin.general.links[0].stats and srv.links[0].stats.received == 2
    assert not twin.inner.enabled and "mission express path failed answering" in caplog.text
    # a ground station answers each request with the item asked for; the vehicle re-requests
    # what it did not take, on the spot or after its item timeout
    def mission_answer(sent):
        return next((m for m in (dec.decode(bytearray(d)) for _, _, d in sent)
                     if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK")), None)

    m = mission_answer(got[0])
    for _ in range(20):
        if m.get_type() == "MISSION_ACK":
            break
        m = mission_answer(twin.datagrams([(0, 0, items[m.seq].pack(enc))])[0]) or mission_answer(twin.tick(0.3)[0])
    assert m.get_type() == "MISSION_ACK" and m.type == mavlink.MAV_MISSION_ACCEPTED
    assert [item_bits(i) for i in srv.autopilot.mission.items] == [
        item_bits(i) for i in twin.general.autopilot.mission.items]


def test_an_answer_that_cannot_be_sent_leaves_both_paths_in_the_same_state(twin, caplog):
    """A send that fails before anything goes out (here: the link raises at once) costs the
    answer on both paths alike: the general path has taken the item (the server logs the send
    error), and so does the express path, which sends first and stores after."""
    enc = mavlink.MAVLink(None, 255, 190)
    twin.datagrams([(0, 0, mavlink.MAVLink_mission_count_message(1, 1, 3, 0).pack(enc))])
    sends = [(s.links[0], s.links[0].send) for s in twin.servers]

    def broken(msg, peer=None):
        raise RuntimeError("simulated packing bug")

    for link, _ in sends:
        link.send = broken
    got = twin.datagrams([(0, 0, _three_items()[0].pack(enc))])
    for link, send in sends:
        link.send = send
    assert got == [[], []]  # no answer from either
    assert twin.state(twin.express) == twin.state(twin.general)
    assert len(twin.express.autopilot.mission.upload.items) == 1  # the item is taken
    assert "mission express path failed answering" in caplog.text and "cannot send" in caplog.text


def test_signed_sims_take_every_message_the_general_way(tmp_path):
    from ruvifist_hil.simulator.server import SimServer

    s = SimServer(gcs=["udpin:127.0.0.1:0"], state_dir=tmp_path, signing_key=bytes(range(32)))
    try:
        assert all(link.express is None for link in s.links)
    finally:
        s.close()
