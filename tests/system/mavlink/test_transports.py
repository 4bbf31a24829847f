"""Every network transport against a pymavlink peer: udpout (the default, like PX4 SITL), tcpin,
tcp client."""
import socket

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.client import MissionClient
from ruvifist_hil.mission.geo import DEFAULT_HOME
from ruvifist_hil.mission.items import waypoint_from_local

from tests.support.mavlink import recv


def _free_tcp_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.fixture
def closing():
    items = []
    try:
        yield items.append
    finally:
        for c in items:
            c.close()


def _exercise(c):
    c.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    hb = recv(c, "HEARTBEAT")
    assert hb.type == mavlink.MAV_TYPE_SUBMARINE
    c.mav.param_request_read_send(1, 1, b"FS_TIMEOUT", -1)
    assert recv(c, "PARAM_VALUE", condition=lambda m: m.param_id == "FS_TIMEOUT").param_value == pytest.approx(0.5)
    items = [waypoint_from_local(i, float(i), 0, 1, DEFAULT_HOME) for i in range(5)]
    assert MissionClient(c).upload(items) == mavlink.MAV_MISSION_ACCEPTED


def test_udpout_sends_to_a_listening_ground_station(make_sim, closing):
    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190,
                                     dialect="common")
    closing(gcs)
    port = gcs.port.getsockname()[1]
    make_sim(gcs=[f"udpout:127.0.0.1:{port}"], controller=[])
    _exercise(gcs)


def test_tcpin_serves_a_tcp_client(make_sim, closing):
    sim = make_sim(gcs=["tcpin:127.0.0.1:0"], controller=[])
    c = mavutil.mavlink_connection(f"tcp:127.0.0.1:{sim.port(0)}", source_system=255,
                                   source_component=190, dialect="common")
    closing(c)
    _exercise(c)


def test_tcp_client_link_connects_to_a_listening_ground_station(make_sim, closing):
    port = _free_tcp_port()
    gcs = mavutil.mavlink_connection(f"tcpin:127.0.0.1:{port}", source_system=255,
                                     source_component=190, dialect="common")
    closing(gcs)
    make_sim(gcs=[f"tcp:127.0.0.1:{port}"], controller=[])
    _exercise(gcs)


def test_garbage_on_a_tcp_stream_does_not_desynchronise_the_next_frames(make_sim):
    import random

    sim = make_sim(gcs=["tcpin:127.0.0.1:0"], controller=[])
    s = socket.create_connection(("127.0.0.1", sim.port(0)), timeout=10)
    try:
        rng = random.Random(3)
        enc = mavlink.MAVLink(None, 255, 190)
        good = mavlink.MAVLink_param_request_read_message(1, 1, b"WP_SPEED", -1).pack(enc)
        bad = bytearray(mavlink.MAVLink_param_set_message(1, 1, b"WP_SPEED", 2.0, 9).pack(enc))
        bad[-2] ^= 0x55  # bad CRC
        s.sendall(bytes(rng.randrange(256) for _ in range(2000)) + bytes(bad) + good[:5])
        s.sendall(good[5:] + good)
        dec = mavlink.MAVLink(None, 255, 190)
        dec.robust_parsing = True
        answers = 0
        while answers < 1:
            for m in dec.parse_buffer(s.recv(4096)) or []:
                if m.get_type() == "PARAM_VALUE" and m.param_id == "WP_SPEED":
                    assert m.param_value == 0.0  # the default
                    answers += 1
    finally:
        s.close()


def test_serial_link_over_a_pseudo_terminal(make_sim):
    import os
    import select
    import time
    import tty

    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        sim = make_sim(gcs=[f"{os.ttyname(slave)},57600"], controller=[])
        enc = mavlink.MAVLink(None, 255, 190)
        request = mavlink.MAVLink_param_request_read_message(1, 1, b"SIM_VOLTAGE", -1)
        # line noise with a false start marker may eat the next frame (as in any MAVLink
        # parser); a ground station repeats its request, and the parser is back in step
        os.write(master, b"\x00garbage\xfd\x01")
        dec = mavlink.MAVLink(None, 255, 190)
        dec.robust_parsing = True
        deadline = time.monotonic() + 10
        value = None
        while value is None and time.monotonic() < deadline:
            os.write(master, request.pack(enc))
            r, _, _ = select.select([master], [], [], 0.5)
            if r:
                for m in dec.parse_buffer(os.read(master, 4096)) or []:
                    if m.get_type() == "PARAM_VALUE" and m.param_id == "SIM_VOLTAGE":
                        value = m.param_value
        assert value == 16.0
        sim.server.stop()
        sim.thread.join(10)
    finally:
        os.close(master)
        os.close(slave)


def test_tcp_client_link_to_an_absent_server_does_not_stall_the_vehicle(make_sim, connect):
    port = _free_tcp_port()  # nobody listens there
    sim = make_sim(gcs=["udpin:127.0.0.1:0", f"tcp:127.0.0.1:{port}", "tcp:192.0.2.1:5760"], controller=[])
    c = connect(sim.port(0))  # answered at once although both TCP links are down
    beats = [recv(c, "HEARTBEAT") for _ in range(2)]
    assert len(beats) == 2


def test_wait_readable_finds_a_datagram_while_polling_and_after_sleeping():
    from ruvifist_hil.mavlink.transport import wait_readable

    rx, tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        rx.bind(("127.0.0.1", 0))
        assert wait_readable([rx.fileno()], 0.0, spin_s=0.0) == []  # nothing yet, no wait
        assert wait_readable([rx.fileno()], 0.01, spin_s=0.005) == []  # spin, then sleep: still nothing
        tx.sendto(b"x", rx.getsockname())
        assert wait_readable([rx.fileno()], 5.0, spin_s=5.0) == [rx.fileno()]  # found while polling
        rx.recv(10)
        tx.sendto(b"y", rx.getsockname())
        assert wait_readable([rx.fileno()], 5.0, spin_s=0.0) == [rx.fileno()]  # plain select
    finally:
        rx.close()
        tx.close()


def test_udp_read_drains_the_queue_and_keeps_an_empty_datagram_for_the_next_read():
    """A read stops when the queue is empty (FIONREAD, no failing recvfrom); a zero-length
    datagram - FIONREAD reports 0 for it - is not lost, the next read returns it and the rest."""
    from ruvifist_hil.mavlink.transport import UdpInTransport, wait_readable
    from ruvifist_hil.mavlink.url import parse_url

    t = UdpInTransport(parse_url("udpin:127.0.0.1:0"))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for d in (b"a", b"bb", b"", b"ccc"):
            tx.sendto(d, t.local_address())
        got = []
        while len(got) < 4:
            assert wait_readable(t.filenos(), 5.0), f"datagrams lost, got {got}"
            got += [c.data for c in t.read()]
        assert got == [b"a", b"bb", b"", b"ccc"]
        assert list(t.read()) == []
    finally:
        t.close()
        tx.close()
