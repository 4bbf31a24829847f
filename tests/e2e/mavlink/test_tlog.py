""".tlog files as one ground station would have recorded them (``--tlog``, ``--tlog-links``,
``--tlog-clock``): the sim and the controller as real processes in lockstep flying a mission, two
pymavlink ground stations on two links; the files read back with pymavlink and mavlogdump.py.

``packet_loss()`` is read with :class:`mavutil.mavlogfile` (the file in order):
``mavutil.mavlink_connection(FILE)`` returns a ``mavmmaplog``, whose index scan posts the first
message of each type out of order before the first ``recv_match`` and so adds ~250 "lost" per
source to any file, however it was written.
"""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.launch import START_TIMEOUT_S as START_S
from ruvifist_hil.launch import HilLaunch, stop
from ruvifist_hil.mavlink.client import GroundStation
from ruvifist_hil.mavlink.message import Role
from ruvifist_hil.mavlink.tlog import TLOG_CLOCKS, TLOG_LINKS, TlogWriter, tlog_paths
from ruvifist_hil.mission.files import load_plan

from tests.support.mavlink import GCS_COMPID, GCS_SYSID, command, recv, udp_client

ROOT = Path(__file__).resolve().parents[3]
MISSION = ROOT / "ruvifist_hil" / "mission" / "plans" / "straight.plan"
FLIGHT_S = 240.0  # lockstep on 2 shared cores: seconds, with headroom
OTHER_SYSID = 254  # the second ground station
VEHICLE = (1, 1)
CONTROLLER = (1, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER)
STREAMS = {"SYS_STATUS", "EXTENDED_SYS_STATE", "ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED",
           "GLOBAL_POSITION_INT", "SCALED_PRESSURE", "VFR_HUD", "SERVO_OUTPUT_RAW", "RC_CHANNELS"}
HIL = {"HIL_STATE_QUATERNION", "HIL_SENSOR", "ODOMETRY", "HIL_ACTUATOR_CONTROLS"}


# ---------------------------------------------------------------------- reading a .tlog
class Tlog:
    """A .tlog read in file order with pymavlink: messages, timestamps, packet loss."""

    def __init__(self, path: Path) -> None:
        log = mavutil.mavlogfile(str(path))  # in order; see the module docstring
        self.msgs = []
        while (m := log.recv_match()) is not None:
            assert m.get_type() != "BAD_DATA", f"{path}: undecodable bytes at frame {len(self.msgs)}"
            self.msgs.append(m)
        self.loss_pct = log.packet_loss()
        log.close()
        self.stamps = [m._timestamp for m in self.msgs]

    def sources(self) -> set:
        return {(m.get_srcSystem(), m.get_srcComponent()) for m in self.msgs}

    def types(self) -> Counter:
        return Counter(m.get_type() for m in self.msgs)

    def frames_from(self, src) -> list[bytes]:
        return [bytes(m.get_msgbuf()) for m in self.msgs
                if (m.get_srcSystem(), m.get_srcComponent()) == src]


def assert_consecutive(seqs: list[int], what: str) -> None:
    """Sequence numbers of one source: each the previous + 1 (mod 256), no repeats, no gaps."""
    bad = [(i, a, b) for i, (a, b) in enumerate(zip(seqs, seqs[1:])) if b != (a + 1) % 256]
    assert not bad, f"{what}: sequence breaks (index, seq, next) {bad[:5]} of {len(seqs)}"


# ---------------------------------------------------------------------- the flight
class Station:
    """The ground station (:class:`~ruvifist_hil.mavlink.client.GroundStation`) on one link,
    keeping every frame it receives (in order) from its first on."""

    def __init__(self, port: int, sysid: int) -> None:
        self.gs = GroundStation(f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=GCS_COMPID)
        self.conn = self.gs.conn
        self.got: list = []
        self.conn.message_hooks.append(lambda _, m: self.got.append(m) if m.get_type() != "BAD_DATA" else None)
        self.gs.wait_heartbeat(START_S)

    def frames(self) -> list[bytes]:
        return [bytes(m.get_msgbuf()) for m in self.got]

    def poll(self) -> None:
        """Read what is queued now (a socket left unread overflows: ~260 datagrams)."""
        while self.conn.recv_match(blocking=False) is not None:
            pass

    def drain(self) -> None:
        """Read what is still queued (the sim has exited, nothing more comes)."""
        while self.conn.recv_match(blocking=True, timeout=0.2) is not None:
            pass


class Flight:
    """The HIL launch sequence (:class:`ruvifist_hil.launch.HilLaunch`) with links 0 and 1 for
    ground stations and link 2 for ``ruvifist-hil control``; station A (sysid 255, link 0) flies
    ``straight.plan``, station B (sysid 254, link 1) only watches and asks once for
    AUTOPILOT_VERSION. Each station's queue is read while the other waits, so that it loses nothing."""

    def __init__(self, tmp: Path, *tlog_args: str) -> None:
        self.tmp = tmp
        self.tlog = tmp / "run.tlog"
        self.launch = HilLaunch(tmp / "state", gcs_links=2, pin=False, sim_args=("--tlog", str(self.tlog), *tlog_args))
        self.stations: list[Station] = []

    def run(self) -> "Flight":
        launch = self.launch
        self.t_start = time.time()
        launch.start_sim()
        self.t_ready = time.time()
        assert [link["role"] for link in launch.links] == ["gcs", "gcs", "controller"]
        launch.start_controller()
        self.a = a = Station(launch.port("gcs", 0), GCS_SYSID)
        self.stations.append(a)
        self.b = b = Station(launch.port("gcs", 1), OTHER_SYSID)
        self.stations.append(b)
        a.gs.idle, b.gs.idle = b.poll, a.poll
        assert b.gs.command(mavlink.MAV_CMD_REQUEST_MESSAGE,
                            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == mavlink.MAV_RESULT_ACCEPTED
        # the controller reports itself (its first command) before the mission starts: the
        # recordings then include a whole lockstep flight, not a wait for the controller
        launch.gcs = a.gs
        plan = load_plan(MISSION)
        launch.fly(plan)
        a.gs.wait("MISSION_ITEM_REACHED", FLIGHT_S, lambda m: m.seq == plan.mission[-1].seq)
        a.gs.disarm()
        for s in (a, b):  # a last message on each link, then stop: the files are closed at exit
            s.gs.wait("HEARTBEAT", 10.0)
        self.t_last = time.time()
        stop(launch.sim)
        self.t_stop = time.time()
        assert launch.sim.returncode in (0, -signal.SIGTERM, 128 + signal.SIGTERM), launch.sim.returncode
        for s in (a, b):
            s.drain()
        return self

    def close(self) -> None:
        self.launch.close()
        for s in self.stations:
            s.conn.close()


def _flight(tmp_path_factory, name: str, *tlog_args: str) -> Flight:
    f = Flight(tmp_path_factory.mktemp(name), *tlog_args)
    try:
        return f.run()
    finally:
        f.close()


@pytest.fixture(scope="module")
def default_flight(tmp_path_factory):
    """``--tlog run.tlog --tlog-clock sim`` (the default links: the first ground-station link)."""
    return _flight(tmp_path_factory, "default", "--tlog-clock", "sim")


@pytest.fixture(scope="module")
def each_flight(tmp_path_factory):
    """``--tlog run.tlog --tlog-links each`` (the default clock: wall)."""
    return _flight(tmp_path_factory, "each", "--tlog-links", "each")


# ---------------------------------------------------------------------- the default file
def test_default_tlog_is_what_the_first_ground_station_exchanged(default_flight):
    f = default_flight
    log = Tlog(f.tlog)
    assert log.sources() == {VEHICLE, (GCS_SYSID, GCS_COMPID)}  # no second station, no controller
    assert not HIL & set(log.types())
    assert "AUTOPILOT_VERSION" not in log.types()  # asked for by the station on link 1
    # both directions, each frame once, in the order it crossed the link
    assert_consecutive([m.get_seq() for m in log.msgs if m.get_srcSystem() == 1], "vehicle")
    assert_consecutive([m.get_seq() for m in log.msgs if m.get_srcSystem() == GCS_SYSID], "station")
    assert log.loss_pct < 1.0, log.loss_pct
    # what station A received is the file's vehicle side, frame for frame, from A's first frame
    # on (the file starts at the sim's start, before A said hello)
    sent, got = log.frames_from(VEHICLE), f.a.frames()
    assert len(got) > 100 and sent[len(sent) - len(got):] == got
    counts = log.types()
    assert STREAMS <= set(counts) and counts["MISSION_ITEM_REACHED"] >= 1
    # the upload (its first item answered by the express path) in order, both directions
    upload = [m.get_type() for m in log.msgs if m.get_type().startswith("MISSION_")
              and m.get_type() not in ("MISSION_CURRENT", "MISSION_ITEM_REACHED")]
    upload = [t for i, t in enumerate(upload) if i == 0 or t != upload[i - 1]]  # (a retry on a slow host)
    assert upload == ["MISSION_COUNT", "MISSION_REQUEST_INT", "MISSION_ITEM_INT",
                      "MISSION_REQUEST_INT", "MISSION_ITEM_INT", "MISSION_ACK"]


def test_sim_clock_stamps_are_the_simulated_time(default_flight):
    """``--tlog-clock sim``: the epoch of the sim's start + simulated time - every telemetry
    frame's stamp is its own time_boot_ms after the first one, and the file spans the simulated
    flight, not the wall time the run took (setup, the wait for the controller, lockstep speed)."""
    f = default_flight
    log = Tlog(f.tlog)
    assert all(b >= a for a, b in zip(log.stamps, log.stamps[1:]))
    t0 = log.stamps[0]
    assert f.t_start - 0.01 <= t0 <= f.t_ready + 0.01  # the sim's start
    timed = [m for m in log.msgs if m.get_type() in STREAMS and hasattr(m, "time_boot_ms")]
    assert len(timed) > 50
    off = [(m.get_type(), m._timestamp - t0, m.time_boot_ms / 1000) for m in timed
           if abs(m._timestamp - t0 - m.time_boot_ms / 1000) > 0.0015]
    assert not off, off[:5]
    sim_s = max(m.time_boot_ms for m in timed) / 1000
    span = log.stamps[-1] - t0
    assert sim_s > 10.0 and span == pytest.approx(sim_s, abs=0.011), (span, sim_s, f.t_stop - f.t_start)


def test_mavlogdump_reads_the_default_tlog(default_flight):
    dump = Path(sys.executable).with_name("mavlogdump.py")
    assert dump.exists(), dump
    out = subprocess.run([sys.executable, str(dump), str(default_flight.tlog)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    lines = [line for line in out.stdout.splitlines() if line.strip()]
    assert len(lines) == len(Tlog(default_flight.tlog).msgs)
    assert any("MISSION_ITEM_REACHED" in line for line in lines)
    assert not any(t in line for line in lines for t in HIL)


# ---------------------------------------------------------------------- one file per link
def test_each_link_has_its_own_file(each_flight):
    f = each_flight
    assert not f.tlog.exists()
    files = {i: f.tmp / f"run.{i}-{role}.tlog" for i, role in enumerate(("gcs", "gcs", "controller"))}
    logs = {i: Tlog(p) for i, p in files.items()}
    assert logs[0].sources() == {VEHICLE, (GCS_SYSID, GCS_COMPID)}
    assert logs[1].sources() == {VEHICLE, (OTHER_SYSID, GCS_COMPID)}
    assert logs[2].sources() == {VEHICLE, CONTROLLER}
    assert "MISSION_ITEM_INT" in logs[0].types() and "MISSION_ITEM_INT" not in logs[1].types()
    assert "AUTOPILOT_VERSION" in logs[1].types() and "AUTOPILOT_VERSION" not in logs[0].types()
    assert not HIL & set(logs[0].types()) and not HIL & set(logs[1].types())
    assert {"ODOMETRY", "HIL_ACTUATOR_CONTROLS"} <= set(logs[2].types())
    assert not STREAMS & set(logs[2].types())  # ground-station streams are not sent to the controller
    for station, i in ((f.a, 0), (f.b, 1)):
        sent, got = logs[i].frames_from(VEHICLE), station.frames()
        assert len(got) > 100 and sent[len(sent) - len(got):] == got, i
    for i, log in logs.items():
        for src in log.sources():
            assert_consecutive([m.get_seq() for m in log.msgs if (m.get_srcSystem(), m.get_srcComponent()) == src],
                               f"file {i}, source {src}")
        assert log.loss_pct < 1.0, (i, log.loss_pct)
        assert all(b >= a for a, b in zip(log.stamps, log.stamps[1:])), i


def test_wall_clock_stamps_follow_the_run(each_flight):
    """The default clock: the wall clock, from the sim's start to its stop."""
    f = each_flight
    log = Tlog(f.tmp / "run.0-gcs.tlog")
    assert all(b >= a for a, b in zip(log.stamps, log.stamps[1:]))
    assert f.t_start - 0.01 <= log.stamps[0] <= f.t_ready + 0.01
    assert f.t_last - 0.5 <= log.stamps[-1] <= f.t_stop + 0.01
    # while physics was held for the setup (upload, waiting for the controller) the simulated
    # time stood at 0 and the wall clock went on
    held = [m._timestamp for m in log.msgs if m.get_type() == "ATTITUDE" and m.time_boot_ms == 0]
    assert held[-1] - held[0] > 0.1


# ---------------------------------------------------------------------- in-process sims
def test_hil_file_has_the_controller_link_only(make_sim, connect, tmp_path):
    path = tmp_path / "hil.tlog"
    h = make_sim(tlog=path, tlog_links="hil")
    gcs = connect(h.port(0))
    ctl = udp_client(h.port(2), *CONTROLLER)
    try:
        ctl.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        for _ in range(3):
            m = recv(ctl, "ODOMETRY")
            ctl.mav.hil_actuator_controls_send(m.time_usec, [0.0] * 16, 0, 0)
        command(gcs, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        recv(ctl, "ODOMETRY")
    finally:
        ctl.close()
        h.server.stop()
        h.thread.join(10)
    log = Tlog(path)
    assert log.sources() == {VEHICLE, CONTROLLER}
    assert {"ODOMETRY", "HIL_ACTUATOR_CONTROLS", "HIL_STATE_QUATERNION", "HIL_SENSOR"} <= set(log.types())
    assert not {"AUTOPILOT_VERSION", "COMMAND_ACK", "PARAM_VALUE"} & set(log.types())
    assert log.loss_pct < 1.0


def test_a_failed_file_of_each_stops_that_recording_only(make_sim, connect, tmp_path):
    """Disk full under one of the files: the STATUSTEXT names that file; the others go on."""
    from tests.system.mavlink.test_telemetry_hil import _FullDisk

    h = make_sim(tlog=tmp_path / "run.tlog", tlog_links="each")
    c = connect(h.port(0))
    assert sorted(p.name for p in tmp_path.glob("run.*.tlog")) == \
        ["run.0-gcs.tlog", "run.1-gcs.tlog", "run.2-controller.tlog"]
    w0, w1 = h.call(lambda: (h.server.tlogs[0], h.server.tlogs[1]))

    def disk_full():  # on the sim's thread: the next frame on link 1 (a heartbeat at the latest) fails
        w1._f = _FullDisk()

    h.call(disk_full)
    first = recv(c, "STATUSTEXT", timeout=10, condition=lambda m: m.text.startswith("Telemetry log stopped"))
    assert first.id != 0  # (two chunks)
    text = first.text + recv(c, "STATUSTEXT", condition=lambda m: m.id == first.id and m.chunk_seq == 1).text
    assert "No space left on device" in text and "run.1-gcs.tlog" in text
    before = h.call(lambda: w0.frames)
    assert command(c, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == \
        mavlink.MAV_RESULT_ACCEPTED
    assert h.call(lambda: w0.error is None and w0.frames > before and w1.error is not None)
    h.server.stop()
    h.thread.join(10)
    assert "AUTOPILOT_VERSION" in Tlog(tmp_path / "run.0-gcs.tlog").types()


# ---------------------------------------------------------------------- units
G, C = Role.GCS, Role.CONTROLLER


def test_which_links_go_to_which_file(tmp_path):
    p = tmp_path / "out" / "sim.tlog"
    assert tlog_paths(p, "gcs", [G, G, C]) == {0: p}
    assert tlog_paths(p, "gcs", [C, G]) == {1: p}
    assert tlog_paths(p, "hil", [G, G, C, C]) == {2: p}
    assert tlog_paths(p, "each", [G, G, C]) == {0: p.with_name("sim.0-gcs.tlog"), 1: p.with_name("sim.1-gcs.tlog"),
                                                2: p.with_name("sim.2-controller.tlog")}
    assert tlog_paths(tmp_path / "run", "each", [G]) == {0: tmp_path / "run.0-gcs.tlog"}
    with pytest.raises(ValueError, match="first controller link, and there is none"):
        tlog_paths(p, "hil", [G])
    with pytest.raises(ValueError, match="unknown"):
        tlog_paths(p, "all", [G])


def test_files_are_flushed_on_time_also_while_the_simulated_clock_stands_still(tmp_path):
    """Lockstep holds the simulated time while disarmed: the flush runs on its own clock."""
    mono = [0.0]
    w = TlogWriter(tmp_path / "x.tlog", clock=lambda: 1000.0, flush_clock=lambda: mono[0])
    w(b"\xfd" + bytes(11))
    assert (tmp_path / "x.tlog").stat().st_size == 0  # buffered
    mono[0] = 1.5
    w(b"\xfd" + bytes(11))
    assert (tmp_path / "x.tlog").stat().st_size == 2 * 20
    w.close()


@pytest.mark.parametrize("argv, says", [
    (["--controller", "udpin:127.0.0.1:0", "--tlog-links", "each"], "--tlog-links: needs --tlog FILE"),
    (["--tlog-clock", "sim"], "--tlog-clock: needs --tlog FILE"),
    (["--tlog", "{tmp}/x.tlog", "--tlog-links", "hil"], "--tlog-links: 'hil' records the first controller link"),
])
def test_tlog_options_that_cannot_work_are_refused(capsys, tmp_path, argv, says):
    from ruvifist_hil.cli import main

    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(["sim", "--gcs", "udpin:127.0.0.1:0", "--state-dir", str(tmp_path / "s"), *argv]) == 2
    assert says in capsys.readouterr().err
    assert not list(tmp_path.glob("*.tlog"))


def test_the_sim_offers_every_recording_choice():
    """(The CLI spells the choices out, so that registering it does not import pymavlink.)"""
    import argparse

    from ruvifist_hil.commands import sim as sim_command

    sub = argparse.ArgumentParser().add_subparsers()
    sim_command.register(sub)
    choices = {a.dest: a.choices for a in sub.choices["sim"]._actions}
    assert tuple(choices["tlog_links"]) == TLOG_LINKS and tuple(choices["tlog_clock"]) == TLOG_CLOCKS
