"""Every mission run is bounded: the time budget (its default derived from the mission and the
transit to it), the node that stops at it with a reason, and the record that streams to disk."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission import budget as mission_budget
from ruvifist_hil.companion.node import NEUTRAL_US
from ruvifist_hil.companion.record import ROW, Record, StreamRecord, write_record
from ruvifist_hil.control.guidance.path import path_from_points
from ruvifist_hil.mavlink.heartbeat import CustomMode

from tests.support.companion import (  # the node's sans-IO harness
    MISSION, command, connected, feed, from_vehicle, heartbeat, item_int, mission_current, odometry,
)


@pytest.fixture(scope="module")
def vehicle():
    import sim

    return sim.load_vehicle()


def line_path(*points):
    return path_from_points([(n, e, 1.0) for n, e in points])


def test_the_default_budget_counts_the_transit_to_the_first_waypoint():
    path = line_path((0, 0), (10, 0))  # 10 m of path
    assert mission_budget.estimate_s(path) == pytest.approx(60 + 6 * 10)
    far = (-3000.0, -4000.0, 1.0)  # 5 km from the first waypoint
    assert mission_budget.estimate_s(path, far) == pytest.approx(60 + 6 * (5000 + 10))
    assert mission_budget.default_t_max(path, far) == mission_budget.DEFAULT_CAP_S  # capped
    note = mission_budget.capped_note(path, far, mission_budget.DEFAULT_CAP_S)
    assert "5.0 km to the first waypoint" in note and "--t-max" in note
    assert mission_budget.capped_note(path, None, mission_budget.default_t_max(path)) is None


def test_the_reason_says_which_waypoint_and_how_far_is_left():
    path = line_path((0, 0), (0, 100), (100, 100))
    reason = mission_budget.out_of_time(path, 50.0, 1, (0.0, 40.0, 1.0))
    assert "--t-max 50 s" in reason and "waypoint 2 of 3" in reason
    assert "160.0 m left" in reason  # 60 m to waypoint 2, then 100 m to the last


def _flying(vehicle, **kw):
    node = connected(vehicle, **kw)
    feed(node, [heartbeat(True, CustomMode.AUTO), mission_current(0, state=mavlink.MISSION_STATE_ACTIVE)])
    node.poll(0.0)
    feed(node, [from_vehicle(mavlink.MAVLink_mission_count_message(255, 0, len(MISSION), 0))])
    for it in MISSION:
        feed(node, [item_int(it)])
    assert node.executing_mission
    return node


def _rest():
    x = np.zeros(13)
    x[3] = 1.0
    x[2] = 1.0
    return x


def test_the_node_stops_flying_at_its_budget_and_says_why(vehicle):
    node = _flying(vehicle, t_max_s=0.5, record=True)
    x = _rest()
    for k in range(50):  # 0.49 s: within the budget
        assert command(feed(node, [odometry(k, x)])).mode & mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    assert node.finished is None
    for k in range(50, 60):
        cmd = command(feed(node, [odometry(k, x)]))
    assert node.finished is not None and "--t-max 0.5 s" in node.finished
    assert "waypoint 2 of 3" in node.finished and "m left" in node.finished
    assert np.allclose(np.array(cmd.controls[:8]) * 400 + 1500, NEUTRAL_US) and cmd.mode == 0
    assert node.events[-1] == node.finished
    assert len(node.record) == 51  # the steps flown within the budget (t = 0 ... 0.50 s)


def test_without_a_budget_the_node_flies_on(vehicle):
    node = _flying(vehicle)
    for k in range(0, 100_000, 10_000):  # 1000 s of states
        feed(node, [odometry(k, _rest())])
    assert node.finished is None and node.executing_mission


def test_a_streamed_record_holds_what_the_memory_record_holds(tmp_path):
    rng = np.random.default_rng(1)
    mem, disk = Record(), StreamRecord(tmp_path / "r.f64")
    for k in range(2000):  # > the file's buffer: some rows are on disk, some in the buffer
        t, x, diag, pwm = k * 0.01, rng.normal(size=13), rng.normal(size=ROW - 22), rng.normal(size=8)
        mem.append(t, x, diag, pwm, now=5.0 + k * 1e-3)
        disk.append(t, x, diag, pwm, now=5.0 + k * 1e-3)
    assert len(disk) == len(mem) == 2000
    assert np.array_equal(disk.rows(), mem.rows())
    assert disk.wall_s == mem.wall_s == pytest.approx(1.999)
    disk.close()
    assert (tmp_path / "r.f64").stat().st_size == 2000 * ROW * 8


def test_the_stream_file_is_replaced_by_the_outputs(vehicle, tmp_path):
    node = _flying(vehicle, record=lambda: StreamRecord(tmp_path / "record.f64"))
    for k in range(30):
        feed(node, [odometry(k, _rest())], now=k * 0.01)
    assert write_record(node, tmp_path) == tmp_path
    assert not (tmp_path / "record.f64").exists()
    rows = np.loadtxt(tmp_path / "run.csv", delimiter=",", skiprows=1)
    assert len(rows) == 30 and np.allclose(rows[:, 0], np.arange(30) * 0.01)
    import json

    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["wall_s"] == pytest.approx(0.29) and math.isfinite(metrics["real_time_factor"])


def test_control_record_stops_at_its_budget_with_the_reason_and_exit_1(rig, tmp_path):
    import json
    import subprocess

    from tests.support.hil import MISSIONS

    r = rig()
    r.kill_controller()
    ctl = r.start_controller(tmp_path / "rec", "--t-max", "5", stderr=subprocess.PIPE)
    r.controller = ctl
    r.fly(MISSIONS / "l_shape.plan")  # 47 s of flight
    assert ctl.wait(120) == 1
    err = ctl.stderr.read()
    assert "mission not completed within --t-max 5 s: flying to waypoint 2 of 3" in err
    metrics = json.loads((tmp_path / "rec" / "metrics.json").read_text())
    assert metrics["completed"] is False and "m left" in metrics["stop_reason"]
    assert 4.9 <= metrics["duration_s"] <= 5.1  # what was flown, up to the budget
    assert not (tmp_path / "rec" / "record.f64").exists()


def test_an_empty_mission_is_said_once_however_often_it_isdownloaded(vehicle):
    from ruvifist_hil.companion.node import CompanionNode
    from tests.support.companion import param

    node = CompanionNode(vehicle)
    feed(node, [heartbeat()])
    feed(node, [param("HOME_LAT", 43.75), param("HOME_LON", 11.25), param("HOME_ALT", 0.0)])
    for now in (1.0, 2.0, 3.0):  # three downloads of an empty mission (connect, MIS_VERSION, a check)
        node.download_wanted = True
        node.poll(now)
        feed(node, [from_vehicle(mavlink.MAVLink_mission_count_message(255, 0, 0, 0))], now)
    assert node.events.count("vehicle has no mission") == 1


def test_a_stop_before_the_loop_starts_is_not_lost(vehicle):
    """A SIGTERM between on_stop(proc.stop) and proc.run() (the process was starting) ends it."""
    from ruvifist_hil.companion.node import CompanionNode
    from ruvifist_hil.companion.process import CompanionProcess

    proc = CompanionProcess("udpout:127.0.0.1:9", CompanionNode(vehicle))
    iterations = []
    proc.run_once = lambda *a: iterations.append(1)
    proc.stop()
    proc.run(should_stop=lambda: len(iterations) > 100)  # (a safety net: the bug looped)
    assert iterations == []


def test_a_stream_record_that_flew_nothing_leaves_no_file(tmp_path):
    rec = StreamRecord(tmp_path / "record.f64")
    assert len(rec) == 0 and rec.rows().shape == (0, ROW)
    rec.close()
    assert not (tmp_path / "record.f64").exists()


def test_a_mission_cleared_after_the_flight_keeps_what_was_flown(vehicle, tmp_path):
    """The ground station clears the mission after flying it: the record is still written, with
    the path it was flown on (it used to be dropped: no mission, no outputs)."""
    node = _flying(vehicle, record=lambda: StreamRecord(tmp_path / "record.f64"))
    for k in range(30):
        feed(node, [odometry(k, _rest())], now=k * 0.01)
    flown_path = node.mission_path
    node.download_wanted = True  # (MIS_VERSION changed: the vehicle's mission was cleared)
    node.poll(1.0)
    feed(node, [from_vehicle(mavlink.MAVLink_mission_count_message(255, 0, 0, 0))], now=1.0)
    assert node.mission_path is None  # the node knows the mission is gone
    assert write_record(node, tmp_path) == tmp_path
    rows = np.loadtxt(tmp_path / "run.csv", delimiter=",", skiprows=1)
    assert len(rows) == 30
    import json

    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["waypoints"] == len(flown_path) and metrics["path_length_m"] > 0
