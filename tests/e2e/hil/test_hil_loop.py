"""End to end on loopback: sim and controller processes, a pymavlink ground station."""
import signal
import struct

import numpy as np
import pytest
from pymavlink import mavutil

import sim
from ruvifist_hil.mission.geo import Home
from ruvifist_hil.hil_demo import run_demo
from ruvifist_hil.mission.files import load_mission_with_home
from ruvifist_hil.offline import run_offline

MISSIONS = __import__("pathlib").Path(__file__).resolve().parents[3] / "ruvifist_hil" / "mission" / "plans"

COMPLETE = mavutil.mavlink.MISSION_STATE_COMPLETE


def f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


def position_seqs(items):
    return [i.seq for i in items if i.has_position]


def reached_until_last(r, items, timeout_s=240.0):
    last = items[-1].seq
    seen = []
    while not seen or seen[-1] != last:
        m = r.wait("MISSION_ITEM_REACHED", timeout_s)
        assert m is not None, f"no MISSION_ITEM_REACHED after {seen}"
        if m.seq not in seen:
            seen.append(m.seq)
    return seen


def test_ground_station_flies_the_l_shape_and_sees_every_waypoint(rig):
    r = rig()
    items = r.fly(MISSIONS / "l_shape.plan")
    assert reached_until_last(r, items) == position_seqs(items)
    done = r.wait("MISSION_CURRENT", 10.0, lambda m: m.mission_state == COMPLETE)
    assert done is not None and done.seq == items[-1].seq


@pytest.fixture(scope="module")
def two_lockstep_runs(tmp_path_factory):
    import socket

    watcher = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # a ground station of --gcs
    watcher.bind(("127.0.0.1", 0))
    watcher.settimeout(0.0)
    out = []
    try:
        for k in range(2):
            d = tmp_path_factory.mktemp(f"demo{k}")
            extra = (f"udpout:127.0.0.1:{watcher.getsockname()[1]}",) if k == 1 else ()
            result = run_demo(MISSIONS / "straight.plan", d, gcs_urls=extra)
            assert result.completed, result.metrics
            out.append((result, np.loadtxt(d / "run.csv", delimiter=",", skiprows=1)))
        heard = watcher.recv(65535)
    finally:
        watcher.close()
    assert heard[:1] in (b"\xfd", b"\xfe")  # the extra --gcs link got MAVLink traffic
    return out


def test_two_lockstep_runs_are_identical(two_lockstep_runs):
    (a, rows_a), (b, rows_b) = two_lockstep_runs
    assert rows_a.shape == rows_b.shape and len(rows_a) > 500
    assert np.array_equal(rows_a, rows_b)
    assert a.metrics["max_cross_track_m"] == b.metrics["max_cross_track_m"]
    assert a.metrics["mode"] == "lockstep" and a.metrics["steps_per_s"] > 0


def test_lockstep_hil_flies_the_offline_trajectory(two_lockstep_runs):
    (result, rows), _ = two_lockstep_runs
    items, home = load_mission_with_home(MISSIONS / "straight.plan")
    # the demo sets the plan's home with SET_GPS_GLOBAL_ORIGIN: degE7 and mm
    home_e7 = Home(round(home.lat_deg * 1e7) / 1e7, round(home.lon_deg * 1e7) / 1e7, round(home.alt_m * 1000) / 1000)
    offline = run_offline(items, home_e7, x0=sim.floating_state(sim.load_vehicle()))  # the sim starts afloat
    assert len(rows) == len(offline.record)  # same number of control steps to completion
    # equal to rounding: the state crosses the link as float32 (measured: 6e-6 m)
    assert np.max(np.abs(rows[:, 1:14] - offline.x)) < 1e-4
    assert result.metrics["max_cross_track_m"] == pytest.approx(offline.metrics["max_cross_track_m"], abs=0.005)
    assert result.metrics["duration_s"] == pytest.approx(offline.metrics["duration_s"], abs=0.03)


def test_failsafe_then_a_restarted_controller_resumes_the_mission(rig):
    r = rig()
    items = r.fly(MISSIONS / "l_shape.plan")
    first = r.wait("MISSION_ITEM_REACHED", 240.0, lambda m: m.seq >= 1)
    assert first is not None
    r.kill_controller(signal.SIGKILL)
    # thrusters neutral, a STATUSTEXT says why, and the sim keeps running in real time
    fs = r.wait("STATUSTEXT", 10.0, lambda m: "Failsafe" in m.text)
    assert fs is not None
    neutral = r.wait("SERVO_OUTPUT_RAW", 5.0, lambda m: all(
        getattr(m, f"servo{i}_raw") == 1500 for i in range(1, 9)))
    assert neutral is not None
    t0 = r.wait("LOCAL_POSITION_NED", 5.0).time_boot_ms
    t1 = r.wait("LOCAL_POSITION_NED", 5.0, lambda m: m.time_boot_ms > t0 + 500)
    assert t1 is not None  # time goes on: no lockstep stall
    r.gcs.mav.param_request_read_send(1, 1, b"FS_TIMEOUT", -1)
    assert r.wait("PARAM_VALUE", 5.0, lambda m: m.param_id == "FS_TIMEOUT") is not None
    # a new controller process picks the mission up where the vehicle is
    r.controller = r.start_controller()
    rest = reached_until_last(r, items)
    assert rest[0] >= first.seq and rest[-1] == items[-1].seq  # resumed, not restarted from 0


def test_a_gain_changed_mid_mission_takes_effect(rig):
    r = rig()
    r.set_param("SR_VFR_HUD", 20.0)  # lockstep runs ~50x real time: sample the speed densely
    r.set_param("SR_MISSION", 20.0)
    r.fly(MISSIONS / "straight.plan")
    seen = []

    def cruising(lo, hi, n=1):
        """n VFR_HUD in a row with lo < speed < hi while the mission is still being flown."""
        run, active = 0, False  # until a MISSION_CURRENT says ACTIVE
        while True:
            m = r.wait(["VFR_HUD", "MISSION_CURRENT"], 120.0)
            assert m is not None, f"telemetry stopped; speeds so far {seen[-30:]}"
            if m.get_type() == "MISSION_CURRENT":
                active = m.mission_state == mavutil.mavlink.MISSION_STATE_ACTIVE
                assert m.mission_state != COMPLETE, f"mission over before {lo} < u < {hi}: speeds {seen[-30:]}"
                continue
            seen.append(round(m.groundspeed, 3))
            run = run + 1 if active and lo < m.groundspeed < hi else 0
            if run >= n:
                return

    cruising(0.3, 10.0)  # SURGE_MAX at its default: above 0.3 m/s
    assert r.set_param("SURGE_MAX", 5.0) == 5.0  # N: steady speed root of 130.76 u² + 13.1 u = 5
    cruising(0.1, 0.18, n=3)  # settles near 0.15 m/s, still flying the mission


SHORT_WPL = """QGC WPL 110
0\t0\t3\t16\t0\t0.3\t0\t0\t43.75\t11.25\t-1\t1
1\t0\t3\t16\t0\t0.3\t0\t0\t43.75002\t11.25\t-1\t1
"""


def test_real_time_mode_flies_a_short_mission_on_the_wall_clock(rig, tmp_path):
    mission = tmp_path / "short.waypoints"
    mission.write_text(SHORT_WPL)  # 2.2 m north at 1 m depth
    r = rig(lockstep=False)
    r.set_param("HOME_LAT", 43.75)  # a WPL file has no home: put the vehicle's where the items are
    r.set_param("HOME_LON", 11.25)
    items = r.fly(mission)
    seen, times = [], []
    while position_seqs(items)[-1] not in seen:  # one loop: a filtered wait would drop the other type
        m = r.wait(["MISSION_ITEM_REACHED", "LOCAL_POSITION_NED"], 120.0)
        assert m is not None, f"no MISSION_ITEM_REACHED after {seen}"
        if m.get_type() == "LOCAL_POSITION_NED":
            times.append(m.time_boot_ms)
        elif m.seq not in seen:
            seen.append(m.seq)
    assert seen == position_seqs(items)
    assert times[-1] - times[0] > 3000  # a few seconds of simulated time went by (on the wall clock)


def test_ctrl_c_on_the_demo_leaves_no_process_behind(tmp_path):
    import os
    import select
    import subprocess
    import sys
    import time

    out = tmp_path / "demo"
    demo = subprocess.Popen([sys.executable, "-m", "ruvifist_hil.cli", "demo", "--realtime", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        seen = ""
        while "waypoint" not in seen:  # the mission is under way: sim and controller are running
            assert time.monotonic() < deadline and demo.poll() is None, seen
            if select.select([demo.stdout], [], [], 0.5)[0]:
                seen += demo.stdout.readline()
        demo.send_signal(signal.SIGINT)
        assert demo.wait(30) == 130
    finally:
        if demo.poll() is None:
            os.killpg(demo.pid, signal.SIGKILL)
            demo.wait()
    left = []
    for pid in os.listdir("/proc"):
        try:
            cmd = open(f"/proc/{pid}/cmdline", "rb").read().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if str(out) in cmd:
            left.append(cmd)
    assert left == []
