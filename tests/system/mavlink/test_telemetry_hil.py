"""Telemetry streams to ground stations; the HIL controller link; failsafe; lockstep; .tlog.

The sims here run on in-process loop links (``make_sim("loop")``): these tests are about the
services, not the socket (tests/system/mavlink/test_transports.py and the MAVProxy, MAVSDK, QGC and
tests/hil tests use real sockets). The sim's state belongs to its thread: a test changes it as a
ground station does (arming, PARAM_SET, a mission upload) and reads it through ``SimHandle.call``.
"""
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.geo import DEFAULT_HOME
from ruvifist_hil.mavlink.client import MissionClient
from ruvifist_hil.mavlink.hil import pwm_from_controls, specific_force_body, time_usec_of_step
from ruvifist_hil.mavlink.telemetry import PlantSnapshot
from ruvifist_hil.mission.items import waypoint_from_local

from tests.support.mavlink import client, command, recv

STREAMS = ["SYS_STATUS", "EXTENDED_SYS_STATE", "ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
           "SCALED_PRESSURE", "VFR_HUD", "SERVO_OUTPUT_RAW", "RC_CHANNELS", "MISSION_CURRENT", "HEARTBEAT"]
CTL_SYSID, CTL_COMPID = 1, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
CTL = 2  # the controller link's index (after the two ground-station links)


@pytest.fixture
def sim(make_sim):
    return make_sim("loop")


def set_param(conn, name: str, value: float) -> None:
    conn.mav.param_set_send(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)
    m = recv(conn, "PARAM_VALUE", condition=lambda m: m.param_id == name)
    assert m.param_value == pytest.approx(value)


def arm(conn) -> None:
    assert command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED


def controls_send(conn, value, time_usec, flags=0):
    conn.mav.hil_actuator_controls_send(time_usec, [value] * 8 + [0.0] * 8, 0, flags)


def test_ground_station_receives_every_stream(sim, connect):
    c = connect(sim.endpoint(0))
    missing = set(STREAMS)
    deadline = time.monotonic() + 10
    while missing and time.monotonic() < deadline:
        m = c.recv_match(type=list(missing), blocking=True, timeout=1)
        if m is not None and m.get_srcSystem() == 1:
            missing.discard(m.get_type())
    assert not missing
    p = recv(c, "SCALED_PRESSURE")
    depth = sim.call(lambda: float(sim.server.plant.x[2]))
    assert p.press_abs == pytest.approx((101325 + 1000 * 9.80665 * max(depth, 0)) / 100, abs=0.5)
    s = recv(c, "SYS_STATUS")
    assert s.voltage_battery == 16000
    assert recv(c, "EXTENDED_SYS_STATE").landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND  # disarmed
    assert command(c, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
    assert recv(c, "EXTENDED_SYS_STATE", condition=lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR)


def test_hil_state_and_sensors_reach_the_controller_at_the_physics_rate(sim, connect):
    ctl = connect(sim.endpoint(CTL), sysid=CTL_SYSID, compid=CTL_COMPID, hello=False)
    got = {"HIL_STATE_QUATERNION": [], "HIL_SENSOR": [], "ODOMETRY": []}
    while min(len(v) for v in got.values()) < 20:
        m = recv(ctl, list(got))
        got[m.get_type()].append(m)
    for name, msgs in got.items():
        steps = [m.time_usec / 10_000 for m in msgs]
        assert all(s == int(s) for s in steps), name  # time_usec carries the 10 ms step
        assert all(b > a for a, b in zip(steps, steps[1:])), name
    sensor = got["HIL_SENSOR"][-1]
    assert sensor.zacc == pytest.approx(-9.80665, abs=0.2)  # at rest, level: specific force up
    assert sensor.abs_pressure >= 1013.0
    q = got["HIL_STATE_QUATERNION"][-1].attitude_quaternion
    assert math.isclose(sum(v * v for v in q), 1.0, rel_tol=1e-5)
    # a ground station does not get the 100 Hz HIL traffic
    gcs = connect(sim.endpoint(0))
    assert gcs.recv_match(type=list(got), blocking=True, timeout=0.3) is None


def test_a_controller_turns_hil_messages_off_or_down_with_set_message_interval(sim, connect):
    ctl = connect(sim.endpoint(CTL), sysid=CTL_SYSID, compid=CTL_COMPID, hello=False)
    recv(ctl, "ODOMETRY")
    hsq, sensor = mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, mavlink.MAVLINK_MSG_ID_HIL_SENSOR
    assert command(ctl, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, sensor, -1).result == mavlink.MAV_RESULT_ACCEPTED
    assert command(ctl, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, hsq, 50_000).result == mavlink.MAV_RESULT_ACCEPTED
    # everything from here on was published after both answers (one socket keeps the order)
    got = {"HIL_STATE_QUATERNION": [], "HIL_SENSOR": [], "ODOMETRY": []}
    while len(got["ODOMETRY"]) < 30:
        m = recv(ctl, list(got))
        got[m.get_type()].append(round(m.time_usec / 10_000))
    assert got["HIL_SENSOR"] == []
    assert got["HIL_STATE_QUATERNION"] and all(k % 5 == 0 for k in got["HIL_STATE_QUATERNION"])  # 20 Hz
    assert 5 <= len(got["HIL_STATE_QUATERNION"]) <= 7, got["HIL_STATE_QUATERNION"]
    ack = command(ctl, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, sensor)
    assert [m.interval_us for m in ack.before if m.get_type() == "MESSAGE_INTERVAL"] == [-1]
    # ODOMETRY is the lockstep step's own message: it cannot be turned off
    assert command(ctl, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ODOMETRY, -1).result == \
        mavlink.MAV_RESULT_DENIED
    assert command(ctl, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, sensor, 0).result == mavlink.MAV_RESULT_ACCEPTED
    assert recv(ctl, "HIL_SENSOR")  # back at the physics rate


def test_actuator_controls_drive_the_escs_only_when_armed_and_failsafe_on_silence(sim, connect):
    gcs = connect(sim.endpoint(0))
    ctl = connect(sim.endpoint(CTL), sysid=CTL_SYSID, compid=CTL_COMPID, hello=False)
    set_param(gcs, "FS_TIMEOUT", 0.3)
    controls_send(ctl, 0.5, 0)
    recv(ctl, "STATUSTEXT", condition=lambda m: "Controller" in m.text)  # first contact is reported
    assert command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
    for k in range(1, 200):  # keep commanding until the plant applies it
        controls_send(ctl, 0.5, k * 10_000)
        m = recv(gcs, "SERVO_OUTPUT_RAW")
        if m.servo1_raw == 1700:
            break
    assert [getattr(m, f"servo{i}_raw") for i in range(1, 9)] == [1700] * 8
    assert sim.call(lambda: np.all(sim.server.plant.pwm_us == 1700))
    # the controller dies: after FS_TIMEOUT every ESC goes to 1500 and it is reported
    t = recv(gcs, "STATUSTEXT", timeout=10, condition=lambda m: "Failsafe" in m.text)
    assert t.severity == mavlink.MAV_SEVERITY_CRITICAL
    s = recv(gcs, "SYS_STATUS", condition=lambda m: not m.onboard_control_sensors_health
             & mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
    assert s is not None
    recv(gcs, "SERVO_OUTPUT_RAW", condition=lambda m: m.servo1_raw == 1500)
    assert recv(gcs, "HEARTBEAT", condition=lambda m: m.system_status == mavlink.MAV_STATE_CRITICAL)


def test_mission_item_reached_from_controller_is_broadcast_to_ground_stations(sim, connect):
    gcs = connect(sim.endpoint(0))
    ctl = connect(sim.endpoint(CTL), sysid=CTL_SYSID, compid=CTL_COMPID)
    items = [waypoint_from_local(i, 2.0 * i, 0, 1, DEFAULT_HOME) for i in range(3)]
    assert MissionClient(gcs).upload(items) == mavlink.MAV_MISSION_ACCEPTED
    assert [i.x for i in MissionClient(ctl).download()] == [i.x for i in items]  # controller reads it
    command(gcs, mavlink.MAV_CMD_MISSION_START)
    ctl.mav.mission_item_reached_send(0)
    assert recv(gcs, "MISSION_ITEM_REACHED").seq == 0
    assert recv(gcs, "MISSION_CURRENT", condition=lambda m: m.seq == 1).mission_state == mavlink.MISSION_STATE_ACTIVE
    ctl.mav.mission_item_reached_send(2)
    recv(gcs, "STATUSTEXT", condition=lambda m: "Mission complete" in m.text)
    gcs.mav.mission_item_reached_send(1)  # a ground station cannot fake progress
    assert sim.call(lambda: sim.server.autopilot.mission.current) == 2


def _lockstep_run(make_sim, connect, tmp, n_steps):
    h = make_sim("loop", lockstep=True, state_dir=tmp)
    arm(connect(h.endpoint(0)))  # disarmed, lockstep holds step 0
    ctl = client(h.endpoint(CTL), CTL_SYSID, CTL_COMPID)
    try:
        xs = []
        ctl.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        step = 0
        while step < n_steps:
            m = recv(ctl, "ODOMETRY", condition=lambda m: m.time_usec == time_usec_of_step(step, 0.01))
            xs.append((m.x, m.y, m.z, m.vx))
            c = 0.5 if step < n_steps // 2 else -0.2  # thrusters 3, 4 face backwards
            # mode: the state the command was computed for (armed, not executing a mission)
            ctl.mav.hil_actuator_controls_send(m.time_usec, [c, c, -c, -c] + [0.0] * 12,
                                               mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                                               mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP)
            step += 1
        recv(ctl, "ODOMETRY", condition=lambda m: m.time_usec == time_usec_of_step(n_steps, 0.01))
        assert h.call(lambda: h.server.step_index) == n_steps  # exactly one step per command: it waits for us
        return xs
    finally:
        ctl.close()


def test_lockstep_steps_once_per_command_and_is_deterministic(make_sim, connect, tmp_path):
    a = _lockstep_run(make_sim, connect, tmp_path / "a", 60)
    b = _lockstep_run(make_sim, connect, tmp_path / "b", 60)
    assert a == b
    assert a[-1][3] != 0.0  # it moved


def test_lockstep_falls_back_to_real_time_when_controller_stops(make_sim, connect):
    h, ctl = _lockstep_controller(make_sim, connect, fs_timeout=0.2)
    try:
        m = recv(ctl, "ODOMETRY")
        ctl.mav.hil_actuator_controls_send(m.time_usec, [0.0] * 16, mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                                           mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP)
        recv(ctl, "STATUSTEXT", timeout=10, condition=lambda m: "real time" in m.text)
        k = h.call(lambda: h.server.step_index)
        recv(ctl, "ODOMETRY", condition=lambda m: m.time_usec > time_usec_of_step(k + 5, 0.01))
    finally:
        ctl.close()


def test_tlog_records_both_directions_readable_by_pymavlink(make_sim, connect, tmp_path):
    path = tmp_path / "run.tlog"
    h = make_sim("loop", tlog=path)
    c = connect(h.endpoint(0))
    command(c, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    h.server.stop()
    h.thread.join(10)
    log = mavutil.mavlink_connection(str(path), dialect="common")
    types = set()
    while (m := log.recv_match()) is not None:
        types.add(m.get_type())
    log.close()
    assert {"HEARTBEAT", "COMMAND_LONG", "COMMAND_ACK", "AUTOPILOT_VERSION", "PARAM_REQUEST_READ"} <= types
    dump = Path(sys.executable).with_name("mavlogdump.py")
    if dump.exists():  # the tool lab engineers use
        out = subprocess.run([sys.executable, str(dump), "--types", "AUTOPILOT_VERSION", str(path)],
                             capture_output=True, text=True, timeout=60)
        assert "AUTOPILOT_VERSION" in out.stdout, out.stderr


class _FullDisk:
    """A file whose writes fail as on a full disk."""

    closed = False

    def write(self, data):
        raise OSError(28, "No space left on device")

    def flush(self):
        raise OSError(28, "No space left on device")

    def close(self):
        self.closed = True


def test_a_tlog_that_cannot_be_written_stops_recording_not_the_vehicle(make_sim, connect, tmp_path):
    """Disk full under the .tlog: the sim says so (STATUSTEXT, in words) and keeps serving; what
    was recorded before stays readable."""
    path = tmp_path / "run.tlog"
    h = make_sim("loop", tlog=path)
    c = connect(h.endpoint(0))

    def fill_the_disk():
        h.server.tlog.flush()
        h.server.tlog._f = _FullDisk()  # the next frame's write fails
        return path.stat().st_size

    before = h.call(fill_the_disk)
    text = recv(c, "STATUSTEXT", timeout=10, condition=lambda m: "Telemetry log stopped" in m.text)
    assert "No space left on device" in text.text
    assert command(c, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == \
        mavlink.MAV_RESULT_ACCEPTED
    assert h.thread.is_alive() and h.call(lambda: h.server.tlog.error) is not None
    log = mavutil.mavlink_connection(str(path), dialect="common")
    n = 0
    while log.recv_match() is not None:
        n += 1
    log.close()
    assert before > 0 and n > 0


def test_controls_map_to_pwm_and_nan_or_inf_is_neutral():
    pwm = pwm_from_controls([1.0, -1.0, 0.25, 2.0, math.nan, math.inf, -0.5, 0.1])
    assert pwm.tolist() == [1900, 1100, 1600, 1900, 1500, 1500, 1300, 1540]


def test_snapshot_currents_are_those_of_the_instant_it_was_taken():
    import sim

    plant = sim.Plant()
    plant.set_pwm([1700.0] * 8)
    plant.step(100)  # past the ESC dead time and lag: thrust (and current) well above zero
    snap, expected = PlantSnapshot.of(plant, 100), plant.current_a.copy()
    plant.set_pwm([1500.0] * 8)
    plant.step(100)  # the plant moves on before the snapshot's current is first read
    assert expected.min() > 1.0
    assert snap.current_a == pytest.approx(expected, rel=1e-12)
    assert plant.current_a.max() < expected.min()


def test_specific_force_of_a_vehicle_pitched_up_90_degrees_points_along_body_x():
    s = PlantSnapshot()
    half = math.radians(90) / 2
    s.x[3:7] = [math.cos(half), 0.0, math.sin(half), 0.0]  # pitch +90 deg: nose up
    f = specific_force_body(s)
    assert f == pytest.approx([9.80665, 0.0, 0.0], abs=1e-9)


def test_hil_sensor_and_state_of_a_moving_vehicle_follow_the_reference_formulas():
    from ruvifist_hil.mission.geo import DEFAULT_HOME
    from ruvifist_hil.mavlink.hil import EARTH_FIELD_NED_G, HilService
    from ruvifist_hil.mavlink.param import ParamStore
    from ruvifist_hil.mavlink.telemetry import rotation

    rng = np.random.default_rng(3)
    svc = HilService(ParamStore(), lambda: DEFAULT_HOME, 0.01)
    for _ in range(20):
        s = PlantSnapshot()
        q = rng.normal(size=4)
        s.x[:] = [*rng.uniform(-20, 20, 3), *(q / np.linalg.norm(q)), *rng.uniform(-1, 1, 6)]
        s.nu_dot[:] = rng.uniform(-2, 2, 6)
        s.step = 42
        odo, hsq, sensor = svc.state_messages(s)  # decoded, as the controller receives them: float32
        assert odo.get_type() == "ODOMETRY" and odo.time_usec == hsq.time_usec == sensor.time_usec == 420_000
        R = rotation(s.x[3:7])
        f32 = dict(rel=2e-7, abs=1e-7)
        assert [sensor.xacc, sensor.yacc, sensor.zacc] == pytest.approx(specific_force_body(s), **f32)
        assert [sensor.xgyro, sensor.ygyro, sensor.zgyro] == pytest.approx(s.x[10:13], **f32)
        assert [sensor.xmag, sensor.ymag, sensor.zmag] == pytest.approx(R.T @ EARTH_FIELD_NED_G, **f32)
        v_ned = R @ s.x[7:10]
        assert [hsq.vx, hsq.vy, hsq.vz] == [int(round(c * 100)) for c in v_ned]
        assert [odo.x, odo.y, odo.z, *odo.q] == pytest.approx(s.x[:7], **f32)
        assert [odo.vx, odo.vy, odo.vz, odo.rollspeed, odo.pitchspeed, odo.yawspeed] == pytest.approx(s.x[7:], **f32)
        assert (odo.frame_id, odo.child_frame_id, odo.quality) == (mavlink.MAV_FRAME_LOCAL_NED,
                                                                   mavlink.MAV_FRAME_BODY_FRD, 100)
        assert math.isnan(odo.pose_covariance[0]) and odo.velocity_covariance[1:] == [0.0] * 20


ARMED_FLAG = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
LOCK = mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP


def _lockstep_controller(make_sim, connect, fs_timeout=0.3, gcs_list=None):
    """A lockstep sim armed (with FS_TIMEOUT set) by a ground station, and a controller that has
    said HEARTBEAT; ``gcs_list`` gets the ground station."""
    h = make_sim("loop", lockstep=True)
    gcs = connect(h.endpoint(0))
    set_param(gcs, "FS_TIMEOUT", fs_timeout)
    arm(gcs)
    if gcs_list is not None:
        gcs_list.append(gcs)
    ctl = client(h.endpoint(CTL), CTL_SYSID, CTL_COMPID)
    ctl.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    return h, ctl


def test_lockstep_says_a_lost_step_again_instead_of_waiting_for_the_failsafe(make_sim, connect):
    h, ctl = _lockstep_controller(make_sim, connect, fs_timeout=5.0)
    try:
        first = recv(ctl, "ODOMETRY")
        ctl.mav.hil_actuator_controls_send(first.time_usec, [0.0] * 16, ARMED_FLAG, LOCK)
        m = recv(ctl, "ODOMETRY", condition=lambda m: m.time_usec > first.time_usec)
        # we "lose" the answer to this state: the sim publishes the same step again, long
        # before the 5 s failsafe, and does not step on by itself
        again = recv(ctl, "ODOMETRY", timeout=2.0, condition=lambda o: o.time_usec == m.time_usec)
        assert again is not None and h.call(lambda: h.server.step_index) == 1
    finally:
        ctl.close()


def test_lockstep_steps_once_per_command_even_for_a_far_future_time(make_sim, connect):
    h, ctl = _lockstep_controller(make_sim, connect, fs_timeout=5.0)
    try:
        recv(ctl, "ODOMETRY")
        ctl.mav.hil_actuator_controls_send(2**63, [0.0] * 16, ARMED_FLAG, LOCK)
        recv(ctl, "ODOMETRY", condition=lambda m: m.time_usec == time_usec_of_step(1, 0.01))
        ctl.mav.param_request_read_send(1, 1, b"FS_TIMEOUT", -1)  # a round trip: the sim is idle
        recv(ctl, "PARAM_VALUE")
        assert h.call(lambda: h.server.step_index) == 1
    finally:
        ctl.close()


def test_lockstep_falls_back_to_real_time_when_commands_never_match_the_vehicle(make_sim, connect):
    # the vehicle executes the mission, the controller keeps answering "not executing" (it cannot
    # use the mission, say): no silent freeze, the sim says why and runs on in real time
    gcs_list = []
    h, ctl = _lockstep_controller(make_sim, connect, fs_timeout=0.3, gcs_list=gcs_list)
    gcs = gcs_list[0]
    assert MissionClient(gcs).upload([waypoint_from_local(0, 5.0, 0.0, 1.0, DEFAULT_HOME)]) == \
        mavlink.MAV_MISSION_ACCEPTED
    assert command(gcs, mavlink.MAV_CMD_MISSION_START).result == mavlink.MAV_RESULT_ACCEPTED  # AUTO
    try:
        text = None
        deadline = time.monotonic() + 10
        while text is None and time.monotonic() < deadline:
            m = recv(ctl, ["ODOMETRY", "STATUSTEXT"])
            if m.get_type() == "ODOMETRY":
                ctl.mav.hil_actuator_controls_send(m.time_usec, [0.0] * 16, ARMED_FLAG, LOCK)  # no AUTO flag
            elif "do not match" in m.text:
                text = m.text
        assert text is not None
        k = h.call(lambda: h.server.step_index)
        recv(ctl, "ODOMETRY", condition=lambda m: m.time_usec > time_usec_of_step(k + 5, 0.01))
    finally:
        ctl.close()


def test_a_held_lockstep_step_does_not_starve_the_other_links():
    """Disarmed, the sim holds the step the controller already answered; a busy first ground
    station must not keep the second one (or the controller) from being read. (No thread: the
    test runs the sim's loop itself, on loop links.)"""
    from ruvifist_hil.mavlink.url import Loop
    from ruvifist_hil.simulator.server import SimServer

    s = SimServer(gcs=[Loop("g0"), Loop("g1")], controller=[Loop("c")], lockstep=True)
    g0, g1, c = (link.transport.connect() for link in s.links)
    try:
        gcs, ctl = mavlink.MAVLink(None, 255, 190), mavlink.MAVLink(None, 1, 191)
        s._publish_state()
        c.send(mavlink.MAVLink_hil_actuator_controls_message(0, [0.0] * 16, 0, 1).pack(ctl))
        s.run_once(0.01)  # step 0 answered, held: the vehicle is disarmed
        assert s.autopilot.hil.has_command_for(s.step_index) and s.step_index == 0
        hb = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
        g1.send(mavlink.MAVLink_param_request_read_message(1, 1, b"WP_SPEED", -1).pack(gcs))
        answers, dec = [], mavlink.MAVLink(None, 255, 190)
        for _ in range(20):  # the first ground station sends something before every loop
            g0.send(hb.pack(gcs))
            s.run_once(0.002)
            while (data := g1.recv()) is not None:
                answers += dec.parse_buffer(data) or []
        assert "PARAM_VALUE" in [m.get_type() for m in answers]
    finally:
        for end in (g0, g1, c):
            end.close()
        s.close()


def test_accelerometer_and_barometer_use_the_plants_own_gravity_and_water():
    """The plant weighs W = m g with its YAML's g (9.81), so a vehicle at rest feels 9.81, not
    standard gravity: a controller fusing the accelerometer sees no bias."""
    import sim
    from ruvifist_hil.mission.geo import DEFAULT_HOME
    from ruvifist_hil.mavlink.hil import HilService
    from ruvifist_hil.mavlink.param import ParamStore

    vehicle = sim.load_vehicle().with_changes(B=sim.load_vehicle().W)  # neutral: at rest stays at rest
    plant = sim.Plant(vehicle, x0=np.r_[0, 0, 4.0, 1, 0, 0, 0, np.zeros(6)])
    s = PlantSnapshot.of(plant, 0)
    out = HilService(ParamStore(), lambda: DEFAULT_HOME, 0.01).state_messages(s)
    assert [m.get_type() for m in out] == ["ODOMETRY", "HIL_STATE_QUATERNION", "HIL_GPS", "HIL_SENSOR"]
    sensor = out[-1]
    assert sensor.zacc == pytest.approx(-vehicle.W / vehicle.m, rel=1e-7)
    assert sensor.abs_pressure == pytest.approx((101325 + vehicle.rho_kg_m3 * vehicle.g * 4.0) / 100, rel=1e-7)
