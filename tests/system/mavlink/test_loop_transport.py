"""The in-process loop transport (tests' links without sockets): datagram boundaries, peer
keys, the wake-up pipe ``select`` waits on, close; and a MAVLink link over it."""
import os
import select
import threading

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.link import Link
from ruvifist_hil.mavlink.message import Role
from ruvifist_hil.mavlink.transport import LoopTransport, open_transport
from ruvifist_hil.mavlink.url import Loop


def readable(t, timeout: float = 0.0) -> bool:
    return bool(select.select(t.filenos(), [], [], timeout)[0])


@pytest.fixture
def hub():
    t = open_transport(Loop("test"))
    ends = []
    connect = t.connect
    t.connect = lambda: ends.append(connect()) or ends[-1]  # (to close every end: no pipe left open)
    yield t
    for end in ends:
        end.close()
    t.close()


def test_each_write_is_one_datagram_in_order_with_its_senders_key(hub):
    a, b = hub.connect(), hub.connect()
    assert isinstance(hub, LoopTransport) and a.key != b.key and sorted(hub.peers()) == sorted([a.key, b.key])
    a.send(b"one")
    a.send(b"")  # an empty datagram is still one
    b.send(b"two" * 1000)
    a.send(b"three")
    chunks = list(hub.read())
    assert [(c.peer, c.data, c.datagram) for c in chunks] == [
        (a.key, b"one", True), (a.key, b"", True), (b.key, b"two" * 1000, True), (a.key, b"three", True)]
    assert list(hub.read()) == []


def test_a_write_to_one_peer_reaches_only_it_and_none_reaches_all(hub):
    a, b = hub.connect(), hub.connect()
    hub.write(b"for b", b.key)
    hub.write(b"for all")
    assert (a.recv(), a.recv()) == (b"for all", None)
    assert (b.recv(), b.recv(), b.recv()) == (b"for b", b"for all", None)
    assert [(c.peer, c.data) for c in a.read()] == []
    hub.write(b"x", "no such peer")  # a peer that went away: nothing, as UDP


def test_the_wake_up_pipe_is_readable_exactly_while_datagrams_wait(hub):
    a = hub.connect()
    assert not readable(hub) and not readable(a)
    a.send(b"1")
    a.send(b"2")
    assert readable(hub)
    reader = hub.read()
    assert next(reader).data == b"1"
    assert readable(hub)  # level-triggered: one datagram still waits
    assert next(reader).data == b"2"
    assert not readable(hub)
    hub.wake()  # a wake-up without a datagram: select returns, the read finds nothing
    assert readable(hub) and list(hub.read()) == [] and not readable(hub)


def test_a_thread_waiting_in_select_wakes_when_another_thread_sends(hub):
    a = hub.connect()
    woke = threading.Event()

    def wait():
        if select.select(hub.filenos(), [], [], 30.0)[0]:
            woke.set()

    t = threading.Thread(target=wait)
    t.start()
    try:
        a.send(b"hello")
        assert woke.wait(30.0)
    finally:
        t.join(30.0)
    assert [c.data for c in hub.read()] == [b"hello"]


def test_close_ends_the_peer_and_releases_the_pipes(hub):
    a, b = hub.connect(), hub.connect()
    fds = a.filenos()
    a.close()
    assert hub.peers() == [b.key] and a.filenos() == [] and a.recv() is None
    with pytest.raises(OSError):
        os.fstat(fds[0])
    hub.write(b"after a left")  # reaches b only, a's closed end is never written
    assert b.recv() == b"after a left"
    hub_fds = hub.filenos()
    hub.close()
    assert not b.send(b"too late") and b.peers() == [] and hub.filenos() == []
    with pytest.raises(OSError):
        os.fstat(hub_fds[0])
    with pytest.raises(OSError, match="closed"):
        hub.connect()
    b.close()


def test_a_reader_that_does_not_read_loses_the_newest_datagrams_not_memory(hub):
    a = hub.connect()
    for i in range(hub.CAPACITY + 10):
        hub.write(i.to_bytes(4, "big"))
    assert a.inbox.dropped == 10
    got = list(a.read())
    assert len(got) == hub.CAPACITY and got[-1].data == (hub.CAPACITY - 1).to_bytes(4, "big")


def test_mavlink_links_on_both_ends_exchange_messages_with_peers(hub):
    """A vehicle Link on the loop and a controller Link on a client end: frames sent in one
    batch (one datagram) come out as separate messages, and the vehicle sees who sent them."""
    vehicle = Link(hub, 0, Role.CONTROLLER, "loop:test")
    companion = Link(hub.connect(), 0, Role.GCS, "companion", system_id=1, component_id=191)
    companion.send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
    ((peer, hb),) = list(vehicle.receive())
    assert hb.get_type() == "HEARTBEAT" and (peer.sysid, peer.compid) == (1, 191)
    assert peer.key == companion.transport.key and peer.role is Role.CONTROLLER
    vehicle.send_batch([mavlink.MAVLink_system_time_message(1, 2), mavlink.MAVLink_timesync_message(3, 4)])
    assert [m.get_type() for _, m in companion.receive()] == ["SYSTEM_TIME", "TIMESYNC"]
    vehicle.send(mavlink.MAVLink_system_time_message(5, 6), peer.key)
    assert [m.time_unix_usec for _, m in companion.receive()] == [5]
    assert vehicle.local_address() is None
    companion.close()
    vehicle.close()


def test_a_sim_on_loop_links_answers_and_its_state_is_read_on_its_own_thread(loop_sim, connect):
    """``make_sim("loop")``: a pymavlink ground station on a loop link gets its answers; a test
    reads the sim's state through ``SimHandle.call``, which runs on the sim's thread."""
    from tests.support.mavlink import command

    c = connect(loop_sim.endpoint(0))
    assert command(c, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
    assert loop_sim.call(threading.current_thread) is loop_sim.thread
    assert loop_sim.call(lambda: loop_sim.server.autopilot.state.armed)
    with pytest.raises(KeyError):
        loop_sim.call(lambda: loop_sim.server.autopilot.params["NO_SUCH_PARAM"])
    with pytest.raises(TypeError, match="no port"):
        loop_sim.port(0)
    assert [link["address"] for link in loop_sim.server.describe_links()] == [None, None, None]
