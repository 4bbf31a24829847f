"""Mission service over real loopback sockets against pymavlink ground stations."""
import math
import random
import socket
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.geo import DEFAULT_HOME
from ruvifist_hil.mavlink import persist
from ruvifist_hil.mavlink.client import MissionClient
from ruvifist_hil.mavlink.mission import MissionTimeouts
from ruvifist_hil.mission.items import MissionItem, waypoint_from_local

from tests.support.mavlink import recv


def mission(n, offset=0.0):
    items = [waypoint_from_local(i, offset + 2.0 * i, (-1) ** i * 3.0, 1.0 + 0.01 * i, DEFAULT_HOME)
             for i in range(n)]
    items.insert(1, MissionItem(1, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 0.4, -1, 0))
    items.insert(2, MissionItem(2, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_CMD_NAV_LOITER_TIME, 5.0, 0, 0,
                                math.nan, 12345, -6789, 2.0))
    return [it._replace(seq=i) for i, it in enumerate(items)]


def bits(items):
    return [persist.item_to_json(i) for i in items]


def test_upload_then_download_round_trips_bit_exact(sim, connect):
    c = connect(sim.port(0))
    items = mission(20)
    client = MissionClient(c)
    assert client.upload(items) == mavlink.MAV_MISSION_ACCEPTED
    assert bits(sim.server.autopilot.mission.items) == bits(items)
    got = client.download()
    assert bits([g._replace(current=0) for g in got]) == bits(items)
    assert got[0].current == 1  # the current item is flagged on download


def test_legacy_client_uploads_and_downloads_with_mission_item(sim, connect):
    c = connect(sim.port(0))
    items = [waypoint_from_local(i, 1.0 * i, 0.5, 1.5, DEFAULT_HOME) for i in range(4)]
    legacy = MissionClient(c, legacy=True)
    assert legacy.upload(items) == mavlink.MAV_MISSION_ACCEPTED
    got = legacy.download()
    assert [abs(g.x - i.x) <= 40 and abs(g.y - i.y) <= 40 for g, i in zip(got, items)] == [True] * 4


def test_clear_set_current_and_mission_current_broadcast(sim, connect):
    c = connect(sim.port(0))
    watcher = connect(sim.port(1), sysid=250)
    assert MissionClient(c).upload(mission(3)) == mavlink.MAV_MISSION_ACCEPTED
    c.mav.mission_set_current_send(1, 1, 2)
    assert recv(watcher, "MISSION_CURRENT", condition=lambda m: m.seq == 2).total == 5
    ack = None
    c.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 0, 1, 0, 0, 0, 0, 0, 0)
    ack = recv(c, "COMMAND_ACK", condition=lambda m: m.command == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert recv(watcher, "MISSION_CURRENT", condition=lambda m: m.seq == 1)
    c.mav.mission_clear_all_send(1, 1, 0)
    assert recv(c, "MISSION_ACK").type == mavlink.MAV_MISSION_ACCEPTED
    assert recv(watcher, "MISSION_CURRENT", condition=lambda m: m.total == 0).mission_state == \
        mavlink.MISSION_STATE_NO_MISSION


def test_rejected_nan_item_and_huge_count_keep_the_old_mission(sim, connect):
    c = connect(sim.port(0))
    client = MissionClient(c)
    old = mission(2)
    assert client.upload(old) == mavlink.MAV_MISSION_ACCEPTED
    bad = list(old)
    bad[3] = bad[3]._replace(z=math.nan)
    assert client.upload(bad) == mavlink.MAV_MISSION_INVALID_PARAM7
    text = recv(c, "STATUSTEXT", condition=lambda m: "rejected" in m.text)
    assert text.severity == mavlink.MAV_SEVERITY_ERROR
    c.mav.mission_count_send(1, 1, 65535, 0)
    assert recv(c, "MISSION_ACK").type == mavlink.MAV_MISSION_NO_SPACE
    assert bits(sim.server.autopilot.mission.items) == bits(old)


def test_interrupted_upload_times_out_and_old_mission_stays(sim, connect):
    c = connect(sim.port(0))
    old = mission(1)
    assert MissionClient(c).upload(old) == mavlink.MAV_MISSION_ACCEPTED
    new = mission(5, offset=50.0)
    c.mav.mission_count_send(1, 1, len(new), 0)
    for seq in range(2):
        assert recv(c, "MISSION_REQUEST_INT", condition=lambda m: m.seq == seq)
        c.mav.send(MissionClient(c)._item_msg(new[seq]))
    # the GCS goes silent: the vehicle re-requests item 2 five times, then cancels
    ack = recv(c, "MISSION_ACK", timeout=15)
    assert ack.type == mavlink.MAV_MISSION_OPERATION_CANCELLED
    assert bits(sim.server.autopilot.mission.items) == bits(old)


def test_two_ground_stations_uploading_at_once_one_is_denied_nothing_mixed(sim, connect):
    a = connect(sim.port(0), sysid=255)
    b = connect(sim.port(0), sysid=254)  # same udpin port, a different peer
    a_items, b_items = mission(300), mission(10, offset=500.0)
    result = {}
    thread = threading.Thread(target=lambda: result.setdefault("a", MissionClient(a).upload(a_items)))
    thread.start()
    try:
        svc = sim.server.autopilot.mission
        deadline = time.monotonic() + 30.0
        while not sim.call(lambda: svc.upload is not None):  # read on the sim's thread
            assert time.monotonic() < deadline, "ground station a's upload never started"
        assert MissionClient(b).upload(b_items) == mavlink.MAV_MISSION_DENIED
    finally:
        thread.join(30)
    assert result["a"] == mavlink.MAV_MISSION_ACCEPTED
    assert bits(sim.server.autopilot.mission.items) == bits(a_items)
    assert MissionClient(b).upload(b_items) == mavlink.MAV_MISSION_ACCEPTED  # later: fine


MISSION_IDS = {37, 38, 39, 40, 41, 43, 44, 45, 46, 47, 51, 73}


class LossyProxy:
    """UDP proxy that drops ``loss`` of the MISSION_* datagrams in both directions."""

    def __init__(self, server_port: int, loss: float, seed: int = 7) -> None:
        self.rng = random.Random(seed)
        self.loss = loss
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.server = ("127.0.0.1", server_port)
        self.back.connect(self.server)  # hear only the sim (the machine is shared)
        self.client = None
        self.dropped = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    @property
    def port(self):
        return self.front.getsockname()[1]

    def _drop(self, data: bytes) -> bool:
        if len(data) < 10 or data[0] != 0xFD:
            return False
        mid = data[7] | data[8] << 8 | data[9] << 16
        if mid in MISSION_IDS and self.rng.random() < self.loss:
            self.dropped += 1
            return True
        return False

    def _run(self):
        import select
        while not self.stop.is_set():
            r, _, _ = select.select([self.front, self.back], [], [], 0.05)
            for s in r:
                data, addr = s.recvfrom(65535)
                if s is self.front:
                    self.client = addr
                    if not self._drop(data):
                        self.back.send(data)
                elif self.client and not self._drop(data):
                    self.front.sendto(data, self.client)

    def close(self):
        self.stop.set()
        self.thread.join(5)
        self.front.close()
        self.back.close()


@pytest.fixture
def lossy():
    proxies = []

    def make(port, loss):
        p = LossyProxy(port, loss)
        proxies.append(p)
        return p

    try:
        yield make
    finally:
        for p in proxies:
            p.close()


def test_lossy_link_dropping_10_percent_of_mission_frames_still_completes(make_sim, connect, lossy):
    # shorter (not spec) vehicle timeouts with more retries keep the test quick and tolerant
    sim = make_sim(mission_timeouts=MissionTimeouts(item_s=0.1, max_retries=10))
    proxy = lossy(sim.port(0), 0.10)
    c = connect(proxy.port)
    items = mission(40)
    client = MissionClient(c, timeout_s=0.3, item_timeout_s=0.1, retries=10)
    assert client.upload(items) == mavlink.MAV_MISSION_ACCEPTED
    assert bits(sim.server.autopilot.mission.items) == bits(items)
    got = client.download()
    assert [g.x for g in got] == [i.x for i in items] and len(got) == len(items)
    assert proxy.dropped > 0


def _frame(msg, sysid=255, compid=190) -> bytearray:
    return bytearray(msg.pack(mavlink.MAVLink(None, sysid, compid)))


def test_garbage_bad_crc_truncated_unknown_flags_and_foreign_targets_change_nothing(sim, connect):
    port = sim.port(0)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        set_speed = mavlink.MAVLink_param_set_message(1, 1, b"WP_SPEED", 2.5, mavlink.MAV_PARAM_TYPE_REAL32)
        bad_crc = _frame(set_speed)
        bad_crc[-1] ^= 0xFF
        flags = _frame(set_speed)
        flags[2] = 0x02  # unknown incompat flag
        other = _frame(mavlink.MAVLink_param_set_message(2, 1, b"WP_SPEED", 2.5, mavlink.MAV_PARAM_TYPE_REAL32))
        other_comp = _frame(mavlink.MAVLink_param_set_message(1, 50, b"WP_SPEED", 2.5, mavlink.MAV_PARAM_TYPE_REAL32))
        rng = random.Random(1)
        junk = [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))) for _ in range(200)]
        junk += [b"\xfd" * 50, b"\xfe\xff", bytes(_frame(set_speed)[:9]), bytes(_frame(set_speed)[:-3]),
                 bytes(bad_crc), bytes(flags), bytes(other), bytes(other_comp)]
        for j in junk:
            raw.sendto(j, ("127.0.0.1", port))
        c = connect(port)
        c.mav.param_request_read_send(1, 1, b"WP_SPEED", -1)
        m = recv(c, "PARAM_VALUE", condition=lambda m: m.param_id == "WP_SPEED")
        assert m.param_value == 0.0  # the default (junk set nothing)
        assert sim.server.links[0].stats.dropped_bad > 0
        assert sim.thread.is_alive()
    finally:
        raw.close()
