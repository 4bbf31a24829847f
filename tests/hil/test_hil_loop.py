"""End to end on loopback: sim and controller processes, a pymavlink ground station."""
import json
import signal
import struct

import numpy as np
import pytest
from pymavlink import mavutil

import sim
from ruvifist_hil.geo import Home
from ruvifist_hil.hil_demo import run_demo
from ruvifist_hil.mission_files import load_mission_with_home
from ruvifist_hil.offline import run_offline

MISSIONS = __import__("pathlib").Path(__file__).resolve().parents[2] / "tools" / "missions"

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
    out = []
    for k in range(2):
        d = tmp_path_factory.mktemp(f"demo{k}")
        result = run_demo(MISSIONS / "straight.plan", d)
        assert result.completed, result.metrics
        out.append((result, np.loadtxt(d / "run.csv", delimiter=",", skiprows=1)))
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
    home32 = Home(f32(home.lat_deg), f32(home.lon_deg), f32(home.alt_m))  # HOME_* are float32 params
    offline = run_offline(items, home32, x0=sim.rest_state())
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
    r.fly(MISSIONS / "straight.plan")
    fast = r.wait("VFR_HUD", 120.0, lambda m: m.groundspeed > 0.3)
    assert fast is not None
    assert r.set_param("SURGE_MAX", 5.0) == 5.0  # N: steady speed root of 130.76 u² + 13.1 u = 5
    slow = r.wait("VFR_HUD", 120.0, lambda m: m.groundspeed < 0.18)
    assert slow is not None
