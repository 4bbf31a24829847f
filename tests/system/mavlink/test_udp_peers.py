"""Which UDP peers receive the vehicle's broadcasts: a silent peer is dropped after the timeout,
with a log line, but never the last one heard (a listener that sent one HEARTBEAT keeps
receiving); real sockets, a fake clock."""
from __future__ import annotations

import logging
import socket

import pytest

from ruvifist_hil.mavlink.transport import UdpInTransport, UdpOutTransport, UdpPeers
from ruvifist_hil.mavlink.url import UdpIn, UdpOut


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def sockets():
    made = []

    def make() -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.settimeout(5.0)
        made.append(s)
        return s

    yield make
    for s in made:
        s.close()


def read_all(transport) -> list:
    """Whatever is queued (the datagrams were sent before: loopback delivers at once)."""
    import select

    select.select(transport.filenos(), [], [], 5.0)
    return list(transport.read())


def test_a_listener_that_sent_one_heartbeat_still_receives_after_ten_minutes(sockets):
    clock = Clock()
    vehicle = UdpInTransport(UdpIn("127.0.0.1", 0), peer_timeout_s=30.0, clock=clock)
    try:
        gcs = sockets()
        gcs.sendto(b"heartbeat", vehicle.local_address())
        assert [c.data for c in read_all(vehicle)] == [b"heartbeat"]
        clock.t += 600.0  # ten minutes of silence
        vehicle.write(b"telemetry")
        assert gcs.recv(100) == b"telemetry"
        assert vehicle.peers() == [gcs.getsockname()]
    finally:
        vehicle.close()


def test_a_silent_peer_is_dropped_with_a_log_line_and_comes_back_when_it_sends(sockets, caplog):
    clock = Clock()
    vehicle = UdpInTransport(UdpIn("127.0.0.1", 0), peer_timeout_s=30.0, clock=clock)
    try:
        talker, quiet = sockets(), sockets()
        quiet.sendto(b"hb", vehicle.local_address())
        talker.sendto(b"hb", vehicle.local_address())
        read_all(vehicle)
        assert set(vehicle.peers()) == {talker.getsockname(), quiet.getsockname()}
        for _ in range(4):  # the talker keeps beating at 1 Hz... (well, every 10 s here)
            clock.t += 10.0
            talker.sendto(b"hb", vehicle.local_address())
            read_all(vehicle)
        with caplog.at_level(logging.WARNING, logger="ruvifist_hil.mavlink.transport"):
            assert vehicle.peers() == [talker.getsockname()]  # ...the quiet one is dropped
        assert any(f"127.0.0.1:{quiet.getsockname()[1]} silent for 40 s" in r.getMessage()
                   and "--udp-peer-timeout" in r.getMessage() for r in caplog.records)
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="ruvifist_hil.mavlink.transport"):
            quiet.sendto(b"hb", vehicle.local_address())
            read_all(vehicle)
        assert set(vehicle.peers()) == {talker.getsockname(), quiet.getsockname()}
        assert any("sending again" in r.getMessage() for r in caplog.records)
    finally:
        vehicle.close()


def test_of_two_silent_peers_the_one_heard_last_stays():
    clock = Clock()
    peers = UdpPeers("udpin:test", timeout_s=5.0, clock=clock)
    peers.heard_from(("10.0.0.1", 1), clock.t)
    peers.heard_from(("10.0.0.2", 2), clock.t + 1.0)
    clock.t += 100.0
    assert peers.current() == [("10.0.0.2", 2)]
    clock.t += 1e6
    assert peers.current() == [("10.0.0.2", 2)]


def test_udpout_always_sends_to_its_target_and_drops_silent_repliers():
    clock = Clock()
    out = UdpOutTransport(UdpOut("127.0.0.1", 9), peer_timeout_s=5.0, clock=clock)
    try:
        out.udp_peers.heard_from(("127.0.0.1", 5555), clock.t)
        assert out.peers() == [("127.0.0.1", 9), ("127.0.0.1", 5555)]
        clock.t += 60.0
        assert out.peers() == [("127.0.0.1", 9)]  # the target is never dropped, a replier is
    finally:
        out.close()


@pytest.mark.parametrize("kind", ["udpin", "tcpin"])
def test_a_port_another_process_holds_is_refused_in_words(kind):
    from ruvifist_hil.mavlink.transport import open_transport
    from ruvifist_hil.mavlink.url import parse_url

    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM if kind == "udpin" else socket.SOCK_STREAM)
    holder.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as pymavlink's udpin and MAVProxy do
    holder.bind(("127.0.0.1", 0))
    if kind == "tcpin":
        holder.listen(1)
    port = holder.getsockname()[1]
    try:
        with pytest.raises(OSError) as err:
            open_transport(parse_url(f"{kind}:127.0.0.1:{port}"))
        assert f"{kind}:127.0.0.1:{port}" in str(err.value) and "another program" in str(err.value)
    finally:
        holder.close()


def test_of_two_peers_heard_in_one_read_the_later_stays():
    """Datagrams of one read share a timestamp: arrival order decides (a regression: the first
    of the two stayed and the listener that spoke last lost its telemetry)."""
    clock = Clock()
    peers = UdpPeers("udpin:test", timeout_s=5.0, clock=clock)
    peers.heard_from(("10.0.0.1", 1), clock.t)
    peers.heard_from(("10.0.0.2", 2), clock.t)
    clock.t += 100.0
    assert peers.current() == [("10.0.0.2", 2)]
