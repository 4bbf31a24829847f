"""Parameter and command services against pymavlink clients; persistence across kill -9.

The in-process sims run on loop links (the services are the point, not the socket); the kill -9
test runs a sim process on UDP. The sim's state is read through ``SimHandle.call``."""
import json
import math
import os
import select
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.client import MissionClient
from ruvifist_hil.mavlink.heartbeat import CustomMode
from ruvifist_hil.mavlink.param import PARAMS, ParamService, ParamStore
from ruvifist_hil.mission.geo import DEFAULT_HOME
from ruvifist_hil.mission.items import waypoint_from_local

from tests.support.mavlink import after, command, ended_at_teardown, kill_group, gcs_peer, of_type, recv, texts, wire


@pytest.fixture
def sim(make_sim):
    return make_sim("loop")


def test_param_list_streams_every_parameter_with_index_and_count(sim, connect):
    c = connect(sim.endpoint(0))
    c.mav.param_request_list_send(1, 1)
    seen = {}
    while len(seen) < len(PARAMS):
        m = recv(c, "PARAM_VALUE")
        assert m.param_count == len(PARAMS)
        seen[m.param_index] = (m.param_id, m.param_type)
    assert [seen[i][0] for i in range(len(PARAMS))] == [p.name for p in PARAMS]
    # REAL32 for all, whole numbers too: ground stations disagree on the INT32 encoding
    assert {t for _, t in seen.values()} == {mavlink.MAV_PARAM_TYPE_REAL32}


def test_param_read_by_index_and_by_id(sim, connect):
    c = connect(sim.endpoint(0))
    c.mav.param_request_read_send(1, 1, b"", 4)
    assert recv(c, "PARAM_VALUE").param_id == PARAMS[4].name
    c.mav.param_request_read_send(1, 1, b"LOS_LOOKAHEAD", -1)
    m = recv(c, "PARAM_VALUE", condition=lambda m: m.param_id == "LOS_LOOKAHEAD")
    from ruvifist_hil.control.controller import DEFAULT_PARAMS  # the vehicle lists the controller's tunables

    assert m.param_value == pytest.approx(DEFAULT_PARAMS["los_lookahead_m"])


def test_param_set_is_broadcast_and_out_of_range_is_refused_with_reason(sim, connect):
    c = connect(sim.endpoint(0))
    watcher = connect(sim.endpoint(1), sysid=250)
    c.mav.param_set_send(1, 1, b"WP_SPEED", 0.7, mavlink.MAV_PARAM_TYPE_REAL32)
    m = recv(watcher, "PARAM_VALUE", condition=lambda m: m.param_id == "WP_SPEED")
    assert m.param_value == pytest.approx(0.7)
    c.mav.param_set_send(1, 1, b"WP_SPEED", 99.0, mavlink.MAV_PARAM_TYPE_REAL32)
    m = recv(c, "PARAM_VALUE", condition=lambda m: m.param_id == "WP_SPEED")
    assert m.param_value == pytest.approx(0.7)  # unchanged value sent back
    t = recv(c, "STATUSTEXT", condition=lambda m: "WP_SPEED" in m.text)
    assert "outside" in t.text and t.severity == mavlink.MAV_SEVERITY_WARNING


def test_param_service_refuses_nan_and_fractional_integers_keeps_value():
    store = ParamStore()
    svc = ParamService(store)
    peer = gcs_peer()
    for name, value in [("SIM_VOLTAGE", float("nan")), ("MIS_CAPACITY", 10.5), ("MIS_CAPACITY", 1e9)]:
        outs = svc.handle(wire(mavlink.MAVLink_param_set_message(1, 1, name.encode(), value, 6)), peer, 0.0)
        assert of_type(outs, "PARAM_VALUE")[0].param_value == store[name]
        assert texts(outs) and name in texts(outs)[0]
    outs = svc.handle(wire(mavlink.MAVLink_param_set_message(1, 1, b"NO_SUCH_PARAM", 1, 9)), peer, 0.0)
    assert of_type(outs, "PARAM_VALUE") == [] and "unknown parameter" in texts(outs)[0]


def test_sixteen_character_ids_work_without_nul():
    from ruvifist_hil.mavlink.param import REAL32, ParamDef

    name = "ABCDEFGHIJKLMNOP"  # exactly 16: no terminating NUL on the wire
    store = ParamStore(defs=PARAMS + (ParamDef(name, REAL32, 1.0, 0, 10, "", "test"),))
    svc = ParamService(store)
    outs = svc.handle(wire(mavlink.MAVLink_param_set_message(1, 1, name.encode(), 2.5, REAL32)), gcs_peer(), 0.0)
    assert of_type(outs, "PARAM_VALUE")[0].param_id == name and store[name] == 2.5
    for n in (name, "SIM_ACC_BIAS_X"):
        outs = svc.handle(wire(mavlink.MAVLink_param_request_read_message(1, 1, n.encode(), -1)), gcs_peer(), 0.0)
        assert of_type(outs, "PARAM_VALUE")[0].param_id == n


def test_setting_supply_voltage_and_current_reaches_the_plant(sim, connect):
    c = connect(sim.endpoint(0))
    c.mav.param_set_send(1, 1, b"SIM_VOLTAGE", 12.0, mavlink.MAV_PARAM_TYPE_REAL32)
    c.mav.param_set_send(1, 1, b"SIM_CUR_N", 0.25, mavlink.MAV_PARAM_TYPE_REAL32)
    recv(c, "PARAM_VALUE", condition=lambda m: m.param_id == "SIM_CUR_N")
    voltage_v, current_ned = sim.call(lambda: (sim.server.plant.voltage_v, sim.server.plant.current_ned))
    assert voltage_v == 12.0
    assert current_ned[0] == pytest.approx(0.25)


def test_every_command_gets_an_ack_unknown_is_unsupported(sim, connect):
    c = connect(sim.endpoint(0))
    assert command(c, mavlink.MAV_CMD_NAV_TAKEOFF).result == mavlink.MAV_RESULT_UNSUPPORTED
    c.mav.command_int_send(1, 1, 0, 31000, 0, 0, 0, 0, 0, 0, 0, 0, 0)  # unknown, as COMMAND_INT
    assert recv(c, "COMMAND_ACK", condition=lambda m: m.command == 31000).result == mavlink.MAV_RESULT_UNSUPPORTED


def test_arm_disarm_gates_thrusters_and_heartbeat_reports_it(sim, connect):
    c = connect(sim.endpoint(0))
    ack = command(c, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    hb = after(c, ack, "HEARTBEAT", lambda m: m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.system_status == mavlink.MAV_STATE_ACTIVE
    ack = command(c, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    after(c, ack, "HEARTBEAT", lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    srv = recv(c, "SERVO_OUTPUT_RAW")
    assert [getattr(srv, f"servo{i}_raw") for i in range(1, 9)] == [1500] * 8
    assert command(c, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 3).result == mavlink.MAV_RESULT_DENIED


def test_modes_by_do_set_mode_and_legacy_set_mode(sim, connect):
    c = connect(sim.endpoint(0))
    flag = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    ack = command(c, mavlink.MAV_CMD_DO_SET_MODE, flag, CustomMode.MANUAL)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    after(c, ack, "HEARTBEAT", lambda m: m.custom_mode == CustomMode.MANUAL)
    assert command(c, mavlink.MAV_CMD_DO_SET_MODE, flag, 42).result == mavlink.MAV_RESULT_DENIED
    c.mav.set_mode_send(1, flag, CustomMode.HOLD)
    recv(c, "HEARTBEAT", condition=lambda m: m.custom_mode == CustomMode.HOLD)  # sent before the ACK
    assert recv(c, "COMMAND_ACK", condition=lambda m: m.command == 11).result == mavlink.MAV_RESULT_ACCEPTED


def test_mission_start_needs_a_mission_then_enters_auto(sim, connect):
    c = connect(sim.endpoint(0))
    assert command(c, mavlink.MAV_CMD_MISSION_START).result == mavlink.MAV_RESULT_DENIED
    items = [waypoint_from_local(i, 1.0 * i, 0, 1, DEFAULT_HOME) for i in range(3)]
    assert MissionClient(c).upload(items) == mavlink.MAV_MISSION_ACCEPTED
    ack = command(c, mavlink.MAV_CMD_MISSION_START)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    after(c, ack, "HEARTBEAT", lambda m: m.custom_mode == CustomMode.AUTO)
    m = after(c, ack, "MISSION_CURRENT", lambda m: m.mission_state == mavlink.MISSION_STATE_ACTIVE)
    assert m.total == 3


def test_autopilot_version_on_request_declares_capabilities(sim, connect):
    c = connect(sim.endpoint(0))
    for cmd, params in [(mavlink.MAV_CMD_REQUEST_MESSAGE, (mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,)),
                        (mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, (1,))]:
        ack = command(c, cmd, *params)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        [v] = [m for m in ack.before if m.get_type() == "AUTOPILOT_VERSION"]
        caps = v.capabilities
        for bit in (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2, mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
                    mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT, mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST):
            assert caps & bit
        assert not caps & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert command(c, mavlink.MAV_CMD_REQUEST_MESSAGE, 9999).result == mavlink.MAV_RESULT_DENIED


def test_set_message_interval_changes_a_stream_rate(sim, connect):
    c = connect(sim.endpoint(0))
    vfr = mavlink.MAVLINK_MSG_ID_VFR_HUD
    assert command(c, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, vfr, 20000).result == mavlink.MAV_RESULT_ACCEPTED
    ack = command(c, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, vfr)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert [m.interval_us for m in ack.before if m.get_type() == "MESSAGE_INTERVAL"] == [20000]
    assert command(c, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, vfr, -1).result == mavlink.MAV_RESULT_ACCEPTED
    assert sim.call(lambda: sim.server.autopilot.telemetry.interval_s(vfr)) is None
    assert command(c, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, vfr, 0).result == mavlink.MAV_RESULT_ACCEPTED
    assert sim.call(lambda: sim.server.autopilot.telemetry.interval_s(vfr)) == pytest.approx(0.25)
    assert command(c, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_HIL_OPTICAL_FLOW, 1e5).result == \
        mavlink.MAV_RESULT_DENIED


def test_commands_for_another_system_are_not_answered(sim, connect):
    c = connect(sim.endpoint(0))
    c.mav.command_long_send(7, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert command(c, mavlink.MAV_CMD_NAV_LAND).result == mavlink.MAV_RESULT_UNSUPPORTED  # later command
    assert not sim.call(lambda: sim.server.autopilot.state.armed)


# ---------------------------------------------------------------------- kill -9 and restart
class SimProcess:
    def __init__(self, state_dir, extra=()):
        cmd = [sys.executable, "-m", "ruvifist_hil.cli", "sim", "--gcs", "udpin:127.0.0.1:0",
               "--state-dir", str(state_dir), *extra]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     start_new_session=True)
        line = b""
        deadline = time.monotonic() + 60
        while not line.endswith(b"\n") and time.monotonic() < deadline:
            r, _, _ = select.select([self.proc.stdout], [], [], 1.0)
            if r:
                ch = os.read(self.proc.stdout.fileno(), 4096)
                if not ch:
                    break
                line += ch
        if not line:
            self.kill()
            raise AssertionError(f"sim did not start: {self.proc.stderr.read().decode()[-2000:]}")
        self.ready = json.loads(line.decode().splitlines()[0])
        self.port = self.ready["links"][0]["address"][1]

    def kill(self):
        kill_group(self.proc)
        for s in (self.proc.stdout, self.proc.stderr):
            s.close()


@pytest.fixture
def sim_process(tmp_path):
    yield from ended_at_teardown(lambda **kw: SimProcess(tmp_path / "state", **kw), SimProcess.kill)


def test_mission_and_params_survive_kill_9_and_restart(sim_process, connect):
    p = sim_process()
    c = connect(p.port)
    items = [waypoint_from_local(i, 3.0 * i, 1.0, 2.0, DEFAULT_HOME) for i in range(25)]
    assert MissionClient(c).upload(items) == mavlink.MAV_MISSION_ACCEPTED
    c.mav.param_set_send(1, 1, b"LOS_LOOKAHEAD", 1.25, mavlink.MAV_PARAM_TYPE_REAL32)
    recv(c, "PARAM_VALUE", condition=lambda m: m.param_id == "LOS_LOOKAHEAD")
    p.kill()  # SIGKILL: no chance to flush anything
    p2 = sim_process()
    c2 = connect(p2.port, sysid=200)
    got = MissionClient(c2).download()
    assert [(g.x, g.y, g.z) for g in got] == [(i.x, i.y, i.z) for i in items]
    c2.mav.param_request_read_send(1, 1, b"LOS_LOOKAHEAD", -1)
    assert recv(c2, "PARAM_VALUE", condition=lambda m: m.param_id == "LOS_LOOKAHEAD").param_value == 1.25


def test_system_id_parameter_applies_at_the_next_start(make_sim, tmp_path, connect):
    from ruvifist_hil.mavlink.param import ParamStore

    state = tmp_path / "sysid"
    assert ParamStore(state / "params.json").set("MAV_SYS_ID", 7) is None
    sim = make_sim("loop", state_dir=state)
    c = connect(sim.endpoint(0), hello=False)
    c.mav.command_long_send(7, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    deadline = time.monotonic() + 10
    ack = None
    while ack is None and time.monotonic() < deadline:
        m = c.recv_match(type="COMMAND_ACK", blocking=True, timeout=1)
        if m is not None and m.get_srcSystem() == 7:
            ack = m
    assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert sim.call(lambda: sim.server.autopilot.state.armed)


@pytest.mark.parametrize("cmd, params", [
    (mavlink.MAV_CMD_MISSION_START, [math.nan]), (mavlink.MAV_CMD_MISSION_START, [math.inf]),
    (mavlink.MAV_CMD_MISSION_START, [70000]), (mavlink.MAV_CMD_DO_SET_MODE, [math.nan, 16]),
    (mavlink.MAV_CMD_DO_SET_MODE, [1, math.inf]), (mavlink.MAV_CMD_REQUEST_MESSAGE, [math.nan]),
    (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [math.nan, 1e6]), (mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, [math.nan]),
    (mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, [70000]), (mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, [-1]),
    (mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, [math.nan]), (mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, [2.5]),
    (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [mavlink.MAVLINK_MSG_ID_ATTITUDE, 3e9]),
    (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [mavlink.MAVLINK_MSG_ID_HIL_SENSOR, 3e9]),
])
def test_commands_with_impossible_numbers_are_denied_in_words_and_the_vehicle_goes_on(sim, connect, cmd, params):
    """NaN, infinite, fractional or out-of-range numbers where a whole number belongs (MAVLink
    lets senders put NaN in unused params): one COMMAND_ACK DENIED, a STATUSTEXT saying which
    number, and the vehicle keeps serving (GET_MESSAGE_INTERVAL 70000 used to end the sim)."""
    c = connect(sim.endpoint(0))
    ack = command(c, cmd, *params)
    assert ack.result == mavlink.MAV_RESULT_DENIED
    bad = next(f"{v:g}" for v in params if not math.isfinite(v) or v != int(v) or v in (70000, -1, 3e9))
    assert [m for m in ack.before if m.get_type() == "STATUSTEXT" and f" {bad} " in m.text], (bad, ack.before)
    assert command(c, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == \
        mavlink.MAV_RESULT_ACCEPTED
    assert sim.thread.is_alive()


def test_a_message_that_cannot_be_packed_is_logged_and_the_loop_goes_on(tmp_path, caplog):
    from ruvifist_hil.mavlink.message import Out
    from ruvifist_hil.mavlink.url import Loop
    from ruvifist_hil.simulator.server import SimServer

    s = SimServer(gcs=[Loop()], state_dir=tmp_path)
    try:
        s.send([Out(mavlink.MAVLink_message_interval_message(70000, 0))])  # uint16 field out of range
        s.run_once(0.0)
        assert "cannot send MESSAGE_INTERVAL" in caplog.text
    finally:
        s.close()


def test_a_command_whose_handler_fails_still_gets_its_ack(monkeypatch, caplog):
    from ruvifist_hil.mavlink.vehicle import Autopilot

    from tests.support.mavlink import gcs_peer, texts, wire

    ap = Autopilot()

    def broken(cmd, peer, now):
        raise RuntimeError("simulated bug")

    monkeypatch.setitem(ap.command._table, mavlink.MAV_CMD_MISSION_START, broken)
    outs = ap.handle(wire(mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_MISSION_START, 0,
                                                               0, 0, 0, 0, 0, 0, 0)), gcs_peer(), 0.0)
    (ack,) = [o.msg for o in outs if o.msg.get_type() == "COMMAND_ACK"]
    assert ack.result == mavlink.MAV_RESULT_FAILED and ack.command == mavlink.MAV_CMD_MISSION_START
    assert any("failed inside the vehicle" in t for t in texts(outs)) and "simulated bug" in caplog.text


def test_do_set_mission_current_minus_one_keeps_the_current_item(sim, connect):
    c = connect(sim.endpoint(0))
    ack = command(c, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, -1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert [m.seq for m in ack.before if m.get_type() == "MISSION_CURRENT"][-1:] == [0]
