"""Every network transport against a pymavlink peer: udpout (the default, like PX4 SITL), tcpin,
tcp client."""
import socket

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.client import MissionClient
from ruvifist_hil.geo import DEFAULT_HOME
from ruvifist_hil.mission_items import waypoint_from_local

from .conftest import recv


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
