"""The mission express path (ruvifist_hil/mavlink/mission_express.py) answers exactly as the
general path does: random transfers - uploads with good, bad, duplicate, out-of-order, foreign
and corrupted items, downloads in and out of range, cancels, legacy messages, two ground
stations, time passing - go through two sims, express path on and off; every byte sent back
and the mission state must be the same after every datagram."""
from __future__ import annotations

import math
import random
import socket

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.geo import DEFAULT_HOME
from ruvifist_hil.mavlink.transport import wait_readable
from ruvifist_hil.mission_items import item_bits, waypoint_from_local

MARK = b"--mark--"


class Twin:
    """Two sims on one injected clock, fed the same datagrams from one ground-station socket."""

    def __init__(self, tmp_path, **kw) -> None:
        from sim.server import SimServer

        self.now = 100.0
        self.servers = []
        for name in ("express", "general"):
            self.servers.append(SimServer(gcs=["udpin:127.0.0.1:0"], state_dir=tmp_path / name,
                                          clock=lambda: self.now, **kw))
        self.general = self.servers[1]
        for link in self.general.links:
            link.express = None
        self.express = self.servers[0]
        inner = self.express.links[0].express
        self.hits = {"item": 0, "request": 0}

        def counting(data, key):
            handled = inner(data, key)
            if handled:
                self.hits["item" if data[7] == mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT else "request"] += 1
            return handled

        self.inner = inner
        self.express.links[0].express = counting
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.addrs = [s.links[0].local_address() for s in self.servers]

    def close(self) -> None:
        self.sock.close()
        for s in self.servers:
            s.close()

    def _collect(self) -> list[list[bytes]]:
        """What each sim sent since the last call: each sim sends a marker last (UDP keeps the
        order between two sockets), so this waits on events, not on time."""
        me = self.sock.getsockname()
        for s in self.servers:
            s.links[0].transport.write(MARK, me)
        got = {a: [] for a in self.addrs}
        done = set()
        while len(done) < len(self.addrs):
            assert wait_readable([self.sock.fileno()], 10.0), "a sim did not answer"
            data, addr = self.sock.recvfrom(65535)
            if data == MARK:
                done.add(addr)
            else:
                assert addr not in done
                got[addr].append(data)
        return [got[a] for a in self.addrs]

    def datagram(self, data: bytes) -> list[list[bytes]]:
        for s, addr in zip(self.servers, self.addrs):
            self.sock.sendto(data, addr)
            assert wait_readable(s.links[0].filenos(), 10.0)
            s.receive()
        return self._collect()

    def tick(self, dt: float) -> list[list[bytes]]:
        self.now += dt
        for s in self.servers:
            s.send(s.autopilot.mission.poll(self.now))
        return self._collect()

    def state(self, s) -> tuple:
        m = s.autopilot.mission
        up = m.upload
        upload = None if up is None else (up.peer.sysid, up.peer.compid, up.count, [item_bits(i) for i in up.items],
                                          up.deadline, up.retries, up.legacy)
        link = s.links[0]
        snaps = {k: [item_bits(i) for i in v] for k, v in m._snapshots.items()}  # (NaN != NaN)
        return ([item_bits(i) for i in m.items], m.current, m.version, m.started, m.complete, upload, m._last_result and
                m._last_result[1:], m.last_transfer_s, snaps, link.stats.received, link.stats.dropped_bad,
                link.stats.sent, s.autopilot.params["MIS_VERSION"])


@pytest.fixture
def twin(tmp_path):
    t = Twin(tmp_path)
    try:
        yield t
    finally:
        t.close()


GCS = [(255, 190), (254, 190)]


def _item(rng: random.Random, seq: int, sysid_target: int = 1, mission_type: int = 0):
    kind = rng.random()
    it = waypoint_from_local(seq, rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(0.5, 20), DEFAULT_HOME)
    z, command = it.z, it.command
    if kind < 0.05:
        z = math.nan  # rejected: INVALID_PARAM7
    elif kind < 0.08:
        command = 31000  # rejected: UNSUPPORTED
    return mavlink.MAVLink_mission_item_int_message(
        sysid_target, 1, seq, it.frame, command, 0, 1, it.param1, it.param2, it.param3,
        math.nan if rng.random() < 0.3 else it.param4, it.x, it.y, z, mission_type)


def _message(rng: random.Random, expected: int):
    r = rng.random()
    target = 1 if rng.random() < 0.93 else rng.choice([0, 7])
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
    if r < 0.66:
        return mavlink.MAVLink_mission_request_list_message(1, 1, mtype)
    if r < 0.90:
        return mavlink.MAVLink_mission_request_int_message(target, rng.choice([1, 1, 1, 0, 5]),
                                                           rng.randrange(-1, 7) % 65536, mtype)
    if r < 0.93:
        return mavlink.MAVLink_mission_request_message(1, 1, rng.randrange(0, 6), 0)
    return mavlink.MAVLink_mission_ack_message(1, 1, rng.choice([0, 0, mavlink.MAV_MISSION_OPERATION_CANCELLED]), mtype)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_random_transfers_get_the_same_answers_and_state_with_and_without_the_express_path(twin, seed):
    rng = random.Random(seed)
    encoders = [mavlink.MAVLink(None, s, c) for s, c in GCS]
    for step in range(1500):
        if rng.random() < 0.06:
            got = twin.tick(rng.choice([0.1, 0.3, 2.0]))
            what = "time passing"
        else:
            g = rng.randrange(2)
            up = twin.general.autopilot.mission.upload
            msg = _message(rng, up.expected if up is not None else rng.randrange(0, 4))
            data = bytearray(msg.pack(encoders[g]))
            if rng.random() < 0.03:
                data[-1] ^= 0x5A  # bad CRC
            got = twin.datagram(bytes(data))
            what = f"{msg} from {GCS[g]}"
        assert got[0] == got[1], f"step {step} ({what}): express sent {got[0]}, general path {got[1]}"
        assert twin.state(twin.express) == twin.state(twin.general), f"step {step} ({what})"
    # the comparison means something only if both kinds of message went the express way
    assert twin.hits["item"] > 40 and twin.hits["request"] > 40, twin.hits
    assert twin.general.autopilot.mission.version > 10  # missions were accepted (or cleared) too
    assert twin.inner.enabled


def test_a_whole_mission_goes_the_express_way_and_reads_back_bit_exact(twin):
    """1 + 30 items: all but the committing last one (and the COUNT) taken by the express path."""
    enc = mavlink.MAVLink(None, 255, 190)
    sent = [_item(random.Random(i), i) for i in range(31)]
    sent = [m for m in sent if math.isfinite(m.z) and m.command != 31000]
    got = twin.datagram(mavlink.MAVLink_mission_count_message(1, 1, len(sent), 0).pack(enc))
    for m in sent:
        got = twin.datagram(m.pack(enc))
        assert got[0] == got[1]
    assert twin.hits["item"] == len(sent) - 1
    dec = mavlink.MAVLink(None, 1, 1)
    acks = [dec.decode(bytearray(d)) for d in got[0]]
    assert acks[0].get_type() == "MISSION_ACK" and acks[0].type == mavlink.MAV_MISSION_ACCEPTED
    twin.datagram(mavlink.MAVLink_mission_request_list_message(1, 1, 0).pack(enc))
    for m in sent:
        got = twin.datagram(mavlink.MAVLink_mission_request_int_message(1, 1, m.seq, 0).pack(enc))
        back = dec.decode(bytearray(got[0][0]))
        wire = dec.decode(bytearray(m.pack(mavlink.MAVLink(None, 255, 190))))  # float32 as sent
        fields = ("seq", "frame", "command", "param1", "param2", "param3", "param4", "x", "y", "z")
        assert [repr(getattr(back, f)) for f in fields] == [repr(getattr(wire, f)) for f in fields]
    assert twin.hits["request"] == len(sent)


def test_a_failure_inside_the_express_path_falls_back_to_the_general_path(twin, monkeypatch, caplog):
    """A bug in the express path must not lose the transfer: it switches itself off, logs, and
    the general path handles the datagram (and everything after it)."""
    import ruvifist_hil.mavlink.mission_express as express

    def broken(item):
        raise RuntimeError("simulated bug")

    monkeypatch.setattr(express, "check_item", broken)
    enc = mavlink.MAVLink(None, 255, 190)
    items = [_item(random.Random(100 + i), i) for i in range(3)]
    for m in items:
        m.z, m.command = 2.0, mavlink.MAV_CMD_NAV_WAYPOINT
    twin.datagram(mavlink.MAVLink_mission_count_message(1, 1, 3, 0).pack(enc))
    for m in items:
        got = twin.datagram(m.pack(enc))
        assert got[0] == got[1]
    assert len(twin.express.autopilot.mission.items) == 3
    assert not twin.inner.enabled
    assert "mission express path failed" in caplog.text


def test_signed_sims_take_every_message_the_general_way(tmp_path):
    from sim.server import SimServer

    s = SimServer(gcs=["udpin:127.0.0.1:0"], state_dir=tmp_path, signing_key=bytes(range(32)))
    try:
        assert all(link.express is None for link in s.links)
    finally:
        s.close()
