"""Fixtures of the MAVLink tests: wire round trips for sans-IO tests, an in-process sim on
ephemeral loopback ports or on in-process loop links (``make_sim(transport="loop")``: no
sockets, for tests whose point is a service, not the network), pymavlink ground stations on
either; everything is closed also on failure."""
from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")  # pymavlink clients speak MAVLink 2 from the first frame

import queue  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402

import pytest  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from ruvifist_hil.mavlink.message import Peer, Role  # noqa: E402
from ruvifist_hil.mavlink.transport import LoopTransport  # noqa: E402
from ruvifist_hil.mavlink.url import Loop  # noqa: E402

GCS_SYSID, GCS_COMPID = 255, 190
_ENC = mavlink.MAVLink(None, GCS_SYSID, GCS_COMPID)


def kill_group(proc, timeout_s: float = 10.0) -> None:
    """SIGKILL the process group of ``proc`` (started with ``start_new_session``) and reap it."""
    import signal

    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    proc.wait(timeout_s)


def ended_at_teardown(make, end):
    """The body of a factory fixture: yields ``make``; everything it made is ended with ``end``
    at teardown, also when the test failed (``yield from ended_at_teardown(...)``)."""
    made = []

    def start(*args, **kwargs):
        made.append(make(*args, **kwargs))
        return made[-1]

    try:
        yield start
    finally:
        for thing in made:
            end(thing)


def plant_at(depth_m: float, vehicle=None):
    """A plant (RUVIFIST, or ``vehicle``) floating level with its origin at ``depth_m``."""
    import sim

    vehicle = vehicle or sim.load_vehicle()
    x0 = sim.floating_state(vehicle)
    x0[2] = depth_m
    return sim.Plant(vehicle, x0=x0)


def set_param(conn, name: str, value: float):
    """PARAM_SET ``name`` on vehicle 1/1 and its PARAM_VALUE echo."""
    conn.mav.param_set_send(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)
    return recv(conn, "PARAM_VALUE", condition=lambda m: m.param_id == name)


def wire(msg, sysid: int = GCS_SYSID, compid: int = GCS_COMPID):
    """``msg`` as the vehicle receives it: packed by a GCS and parsed back (header included)."""
    enc = mavlink.MAVLink(None, sysid, compid)
    dec = mavlink.MAVLink(None, 1, 1)
    out = dec.parse_buffer(msg.pack(enc))
    assert out and len(out) == 1, out
    return out[0]


def gcs_peer(n: int = 0, role: Role = Role.GCS, sysid: int = GCS_SYSID, compid: int = GCS_COMPID) -> Peer:
    return Peer(0, ("127.0.0.1", 40000 + n), role, sysid, compid)


def of_type(outs, name: str):
    return [o.msg for o in outs if o.msg.get_type() == name]


def texts(outs) -> list[str]:
    """Full STATUSTEXT texts among ``outs`` (chunks of one id joined)."""
    result, by_id = [], {}
    for o in outs:
        m = o.msg
        if m.get_type() != "STATUSTEXT":
            continue
        t = m.text.decode() if isinstance(m.text, bytes) else m.text
        if m.id == 0:
            result.append(t)
        elif m.id in by_id:
            result[by_id[m.id]] += t
        else:
            by_id[m.id] = len(result)
            result.append(t)
    return result


class SimHandle:
    """An in-process SimServer running in a thread.

    Its internals belong to that thread: a test reads or changes them only through
    :meth:`call`, or does what a ground station does (over MAVLink)."""

    def __init__(self, server) -> None:
        self.server = server
        self._calls: queue.SimpleQueue = queue.SimpleQueue()
        self.thread = threading.Thread(target=server.run, kwargs={"should_stop": self._between},
                                       name="sim", daemon=True)

    def port(self, link: int = 0) -> int:
        addr = self.server.links[link].local_address()
        if addr is None:
            raise TypeError(f"link {link} ({self.server.links[link].name}) has no port: use endpoint({link})")
        return addr[1]

    def endpoint(self, link: int = 0):
        """What a client attaches to: the UDP port, or the loop link's :class:`LoopTransport`."""
        transport = self.server.links[link].transport  # (set at construction, never replaced)
        return transport if isinstance(transport, LoopTransport) else self.port(link)

    def wake(self) -> None:
        """Bring the sim's loop round now rather than at the end of its wait (loop links only:
        a UDP sim's loop comes round within its 50 ms wait)."""
        for link in self.server.links:
            if isinstance(link.transport, LoopTransport):
                link.transport.wake()
                return

    def _between(self) -> bool:
        """Run on the sim's thread between two loop iterations (``SimServer.run``'s
        ``should_stop`` hook): the calls queued by :meth:`call`."""
        while True:
            try:
                fn, box, done = self._calls.get_nowait()
            except queue.Empty:
                return False
            try:
                box.append((True, fn()))
            except BaseException as exc:  # raised again in the caller's thread
                box.append((False, exc))
            done.set()

    def call(self, fn, timeout: float = 10.0):
        """``fn()`` run on the sim's thread between two loop iterations; its result (or its
        exception, raised here). The loop comes round within its 50 ms wait (at once on loop
        links, which are woken)."""
        done, box = threading.Event(), []
        self._calls.put((fn, box, done))
        self.wake()
        deadline = time.monotonic() + timeout
        while not done.wait(0.05):
            if not self.thread.is_alive():
                self._between()  # stopped: nothing races any more, run it here
            elif time.monotonic() > deadline:
                raise AssertionError(f"the sim thread did not run {fn} within {timeout} s")
        ok, value = box[0]
        if ok:
            return value
        raise value


@pytest.fixture
def make_sim(tmp_path):
    """Factory: ``make_sim(transport="udp" | "loop", **SimServer kwargs)`` -> SimHandle; stopped
    at teardown. The default links are two ground-station links and one controller link, on
    ephemeral UDP ports or (``loop``) in-process loop links."""
    from ruvifist_hil.simulator.server import SimServer

    handles = []

    def factory(transport: str = "udp", **kw):
        if transport == "loop":
            kw.setdefault("gcs", [Loop("gcs0"), Loop("gcs1")])
            kw.setdefault("controller", [Loop("controller")])
        elif transport != "udp":
            raise ValueError(f"transport {transport!r}: udp or loop")
        kw.setdefault("gcs", ["udpin:127.0.0.1:0", "udpin:127.0.0.1:0"])
        kw.setdefault("controller", ["udpin:127.0.0.1:0"])
        kw.setdefault("state_dir", tmp_path / "state")
        h = SimHandle(SimServer(**kw))
        handles.append(h)
        h.thread.start()
        return h

    try:
        yield factory
    finally:
        for h in handles:
            h.server.stop()
            h.wake()
        for h in handles:
            h.thread.join(10)


@pytest.fixture
def loop_sim(make_sim):
    """A sim whose links are in-process loops (no sockets): ``connect(loop_sim.endpoint(0))``."""
    return make_sim(transport="loop")


@pytest.fixture
def sim(make_sim):
    return make_sim()


@pytest.fixture
def mavsdk_vehicle(sim):
    """(sim, MAVSDK System of the sim's first ground-station link); MAVSDK destroyed after."""
    from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk

    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert m.add_any_connection(f"udpout://127.0.0.1:{sim.port()}") == ConnectionResult.SUCCESS
        system = m.first_autopilot(timeout_s=30.0)
        assert system is not None, "MAVSDK did not discover the sim's autopilot"
        yield sim, system
    finally:
        m.destroy()


def udp_client(port: int, sysid: int = GCS_SYSID, compid: int = GCS_COMPID, **kw):
    """pymavlink ``udpout`` connection that only hears the vehicle at ``port``.

    The socket is connected, so datagrams from other processes on this shared machine (another
    sim that still remembers a recycled ephemeral port as its peer) never reach the test.
    """
    c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid,
                                   source_component=compid, dialect="common", **kw)
    c.port.connect(("127.0.0.1", port))
    return c


class LoopConnection(mavutil.mavfile):
    """A pymavlink ground station on a loop link: mavutil's own connection API (``mav``,
    ``recv_match``, ``setup_signing``, ...) over a :class:`~ruvifist_hil.mavlink.transport.LoopEnd`
    instead of a socket. Each write is one datagram; ``select`` waits on the end's wake-up pipe."""

    def __init__(self, hub: LoopTransport, source_system: int = GCS_SYSID,
                 source_component: int = GCS_COMPID) -> None:
        if mavutil.current_dialect != "common":
            mavutil.set_dialect("common")
        self.end = hub.connect()
        super().__init__(self.end.fileno(), str(self.end), source_system=source_system,
                         source_component=source_component, input=False)

    def recv(self, n=None) -> bytes:
        return self.end.recv() or b""

    def write(self, buf) -> None:
        self.end.send(bytes(buf))

    def close(self) -> None:
        self.end.close()


def client(target, sysid: int = GCS_SYSID, compid: int = GCS_COMPID, **kw):
    """A pymavlink connection to ``target``, a :meth:`SimHandle.endpoint`: a UDP port
    (:func:`udp_client`) or a loop link (:class:`LoopConnection`). Close it."""
    if isinstance(target, LoopTransport):
        return LoopConnection(target, sysid, compid)
    return udp_client(target, sysid, compid, **kw)


@pytest.fixture
def connect():
    """Factory: ``connect(endpoint, sysid=255)`` -> pymavlink connection that has said hello
    (``endpoint``: a UDP port or a loop link, :meth:`SimHandle.endpoint`)."""
    conns = []

    def factory(target, sysid: int = GCS_SYSID, compid: int = GCS_COMPID, hello: bool = True, **kw):
        c = client(target, sysid, compid, **kw)
        conns.append(c)
        c.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        if hello:  # a round trip, so the vehicle knows this peer before the test starts
            c.mav.param_request_read_send(1, 1, b"", 0)
            recv(c, "PARAM_VALUE", condition=lambda m: m.param_index == 0)
        return c

    try:
        yield factory
    finally:
        for c in conns:
            c.close()


def recv(conn, type, timeout: float = 10.0, condition=None):
    """Next message of ``type`` (str or list) from the vehicle satisfying ``condition``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = conn.recv_match(type=type, blocking=True, timeout=max(0.01, deadline - time.monotonic()))
        if m is None:
            break
        if m.get_srcSystem() != 1:
            continue
        if condition is None or condition(m):
            return m
    raise AssertionError(f"no {type} from the vehicle within {timeout} s")


def command(conn, cmd: int, *params, timeout: float = 10.0):
    """COMMAND_LONG -> the matching COMMAND_ACK; ``ack.before`` lists the messages received
    before it (a REQUEST_MESSAGE answer comes just before its ACK)."""
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(1, 1, cmd, 0, *p)
    before = []

    def match(m):
        if m.get_type() == "COMMAND_ACK" and m.command == cmd:
            return True
        before.append(m)
        return False

    ack = recv(conn, ["COMMAND_ACK", "AUTOPILOT_VERSION", "MESSAGE_INTERVAL", "STATUSTEXT",
                      "HEARTBEAT", "MISSION_CURRENT"], timeout, match)
    ack.before = before
    return ack


def after(conn, ack, type, condition=lambda m: True, timeout: float = 10.0):
    """A ``type`` message seen before ``ack`` (from :func:`command`) or received next."""
    for m in ack.before:
        if m.get_type() == type and condition(m):
            return m
    return recv(conn, type, timeout, condition)
