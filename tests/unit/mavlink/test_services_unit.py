"""Command, heartbeat, parameter-store and persistence behaviour, sans-IO with injected time."""
import json

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink import persist
from ruvifist_hil.mavlink.message import Role
from ruvifist_hil.mavlink.heartbeat import CustomMode, HeartbeatService, VehicleState
from ruvifist_hil.mavlink.mission import MissionService
from ruvifist_hil.mavlink.param import ParamStore
from ruvifist_hil.mavlink.vehicle import Autopilot
from ruvifist_hil.mission.items import MissionItem

from tests.support.mavlink import gcs_peer, of_type, texts, wire

P = gcs_peer()


def cmd(command, *params, confirmation=0):
    p = list(params) + [0.0] * (7 - len(params))
    return wire(mavlink.MAVLink_command_long_message(1, 1, command, confirmation, *p))


def test_resent_command_is_acked_again_and_idempotent():
    a = Autopilot()
    first = a.handle(cmd(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), P, 0.0)
    again = a.handle(cmd(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, confirmation=1), P, 0.1)
    assert [m.result for m in of_type(first + again, "COMMAND_ACK")] == [mavlink.MAV_RESULT_ACCEPTED] * 2
    assert a.state.armed and len(of_type(again, "HEARTBEAT")) == 0  # no second change


def test_command_int_carries_the_same_commands():
    a = Autopilot()
    m = wire(mavlink.MAVLink_command_int_message(1, 1, 0, mavlink.MAV_CMD_DO_SET_MODE, 0, 0,
                                                 mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                                 CustomMode.MANUAL, 0, 0, 0, 0, 0))
    outs = a.handle(m, P, 0.0)
    assert of_type(outs, "COMMAND_ACK")[0].result == mavlink.MAV_RESULT_ACCEPTED
    assert a.state.mode is CustomMode.MANUAL


def test_mode_change_sends_a_heartbeat_at_once_and_the_next_a_second_later():
    hb = HeartbeatService(VehicleState())
    assert len(hb.poll(0.0)) == 1 and hb.poll(0.5) == []
    outs = hb.set_mode(CustomMode.AUTO, 0.7)
    assert of_type(outs, "HEARTBEAT")[0].custom_mode == CustomMode.AUTO
    assert hb.poll(1.0) == [] and len(hb.poll(1.71)) == 1


def test_disarmed_outputs_are_neutral_whatever_the_controller_says():
    a = Autopilot()
    ctl = gcs_peer(3, role=Role.CONTROLLER, sysid=1, compid=191)
    a.handle(wire(mavlink.MAVLink_hil_actuator_controls_message(0, [1.0] * 16, 0, 0), 1, 191), ctl, 0.0)
    assert a.output_pwm(0.01).tolist() == [1500.0] * 8
    a.state.armed = True
    assert a.output_pwm(0.02).tolist() == [1900.0] * 8
    assert a.output_pwm(5.0).tolist() == [1500.0] * 8  # stale: failsafe
    assert any("Failsafe" in t for t in texts(a.poll(5.0)))


def test_hil_actuator_controls_from_a_ground_station_link_are_ignored():
    a = Autopilot()
    a.state.armed = True
    a.handle(wire(mavlink.MAVLink_hil_actuator_controls_message(0, [1.0] * 16, 0, 0)), P, 0.0)
    assert a.output_pwm(0.01).tolist() == [1500.0] * 8


def test_corrupt_or_foreign_state_files_start_clean_and_say_so(tmp_path):
    (tmp_path / "mission.json").write_text('{"format": 2, "items": [')  # torn write of another tool
    (tmp_path / "params.json").write_text(json.dumps({"format": 1, "params": {
        "WP_SPEED": 99.0, "NOPE": 1, "LOS_LOOKAHEAD": 2.0, "MIS_CAPACITY": "x", "YAW_KP": 10**400}}))
    m = MissionService(VehicleState(), path=tmp_path / "mission.json")
    assert m.items == ()
    assert len(m.problems) == 1 and "Stored mission not loaded" in m.problems[0] and "unreadable" in m.problems[0]
    kept = list(tmp_path.glob("mission.json.bad-*"))  # moved aside, not overwritten by the next upload
    assert len(kept) == 1 and kept[0].read_text() == '{"format": 2, "items": [' and kept[0].name in m.problems[0]
    store = ParamStore(tmp_path / "params.json")
    assert store["WP_SPEED"] == 0.0 and store["LOS_LOOKAHEAD"] == 2.0
    assert store["MIS_CAPACITY"] == 5000
    (problem,) = store.problems
    for name in ("WP_SPEED=99.0 (99 is outside", "NOPE=1 (unknown)", "MIS_CAPACITY='x' (not a number)",
                 "YAW_KP=", "(not a number)"):
        assert name in problem, problem


@pytest.mark.parametrize("content", ['{"format": 1, "params": [1, 2]}', '{"format": 1, "params": null}',
                                     '[]', '{"format": 1, "par', "\x00\xff"])
def test_a_parameter_file_that_is_not_one_is_moved_aside_before_anything_overwrites_it(tmp_path, content):
    path = tmp_path / "params.json"
    path.write_text(content)
    store = ParamStore(path)
    assert store["WP_SPEED"] == 0.0  # defaults
    assert "Stored parameters not loaded" in store.problems[0], store.problems
    (kept,) = tmp_path.glob("params.json.bad-*")
    assert kept.read_text() == content
    assert store.set("YAW_KP", 60.0) is None  # the next write makes a new file; the old is kept
    assert kept.read_text() == content and json.loads(path.read_text())["params"]["YAW_KP"] == 60.0


def test_the_sim_tells_ground_stations_what_was_wrong_with_its_state_files(tmp_path):
    from ruvifist_hil.mavlink.url import Loop
    from ruvifist_hil.simulator.server import SimServer

    (tmp_path / "params.json").write_text('{"format": 1, "par')
    s = SimServer(gcs=[Loop()], state_dir=tmp_path)  # (a loop link: the words are the point)
    gcs = s.links[0].transport.connect()
    try:
        s.start_banner()
        dec, texts = mavlink.MAVLink(None, 255, 0), []
        while (data := gcs.recv()) is not None:
            texts += [m.text for m in dec.parse_buffer(data) or [] if m.get_type() == "STATUSTEXT"]
        assert any("Stored parameters not loaded" in t for t in texts), texts
    finally:
        gcs.close()
        s.close()


def test_mission_file_round_trip_is_bit_exact(tmp_path):
    items = (MissionItem(0, 6, 16, 0.1, 0.35, -0.0, float("nan"), -899999999, 1799999999, -12.3456789),
             MissionItem(1, 2, 178, 1.0, 0.4, -1.0, 0.0, 0, 0, 0.0, 0, 0))
    persist.save_mission(tmp_path / "m.json", items, 1)
    back, current = persist.load_mission(tmp_path / "m.json")
    assert [persist.item_to_json(i) for i in back] == [persist.item_to_json(i) for i in items] and current == 1


def test_home_position_on_request_follows_the_home_parameters():
    a = Autopilot()
    a.params.set("HOME_LAT", 45.5)
    for m in (cmd(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION),
              cmd(mavlink.MAV_CMD_GET_HOME_POSITION)):
        outs = a.handle(m, P, 0.0)
        assert of_type(outs, "COMMAND_ACK")[0].result == mavlink.MAV_RESULT_ACCEPTED
        assert of_type(outs, "HOME_POSITION")[0].latitude == 455000000


def test_leaving_auto_broadcasts_the_paused_mission_state():
    from ruvifist_hil.mission.geo import DEFAULT_HOME
    from ruvifist_hil.mission.items import waypoint_from_local

    a = Autopilot()
    a.mission.items = (waypoint_from_local(0, 1.0, 0.0, 1.0, DEFAULT_HOME),)
    a.handle(cmd(mavlink.MAV_CMD_MISSION_START), P, 0.0)
    assert a.mission.mission_state == mavlink.MISSION_STATE_ACTIVE
    outs = a.handle(cmd(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                        CustomMode.HOLD), P, 0.1)
    cur = of_type(outs, "MISSION_CURRENT")[-1]
    assert cur.mission_state == mavlink.MISSION_STATE_PAUSED and cur.mission_mode == 2


def _upload(a, items, now=0.0):
    outs = a.handle(wire(mavlink.MAVLink_mission_count_message(1, 1, len(items), 0)), P, now)
    for it in items:
        outs += a.handle(wire(mavlink.MAVLink_mission_item_int_message(
            1, 1, it.seq, it.frame, it.command, 0, 1, it.param1, it.param2, it.param3, it.param4,
            it.x, it.y, it.z, 0)), P, now)
    return outs


def _mis_version_broadcasts(outs):
    return [(o.msg.param_value, o.scope) for o in outs
            if o.msg.get_type() == "PARAM_VALUE" and o.msg.param_id == "MIS_VERSION"]


def test_every_accepted_upload_or_clear_bumps_mis_version_and_broadcasts_it(tmp_path):
    from ruvifist_hil.mission.geo import DEFAULT_HOME
    from ruvifist_hil.mavlink.message import Scope
    from ruvifist_hil.mission.items import waypoint_from_local

    a = Autopilot(tmp_path)
    items = [waypoint_from_local(i, float(i), 0.0, 1.0, DEFAULT_HOME) for i in range(3)]
    assert _mis_version_broadcasts(_upload(a, items)) == [(1.0, Scope.ALL)]
    same_count = [waypoint_from_local(i, 0.0, float(i), 1.0, DEFAULT_HOME) for i in range(3)]
    assert _mis_version_broadcasts(_upload(a, same_count)) == [(2.0, Scope.ALL)]
    bad = items[:1] + [MissionItem(1, items[1].frame, 12345)]  # unsupported command: rejected
    assert _mis_version_broadcasts(_upload(a, bad)) == [] and a.params["MIS_VERSION"] == 2
    cleared = a.handle(wire(mavlink.MAVLink_mission_clear_all_message(1, 1, 0)), P, 0.0)
    assert _mis_version_broadcasts(cleared) == [(3.0, Scope.ALL)]
    assert Autopilot(tmp_path).params["MIS_VERSION"] == 3  # persisted with the parameters


def test_mis_version_is_read_only_for_ground_stations():
    a = Autopilot()
    outs = a.handle(wire(mavlink.MAVLink_param_set_message(1, 1, b"MIS_VERSION", 7.0,
                                                           mavlink.MAV_PARAM_TYPE_INT32)), P, 0.0)
    assert [m.param_value for m in of_type(outs, "PARAM_VALUE")] == [0.0]
    assert any("read-only" in t for t in texts(outs)) and a.params["MIS_VERSION"] == 0


def test_a_new_peer_gets_a_heartbeat_at_once_a_known_one_at_the_1_hz_beat():
    hb = HeartbeatService(VehicleState())
    hb.poll(0.0)
    gcs_hb = wire(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, 8, 0, 0, 0, 3))
    first = hb.handle(gcs_hb, P, 0.2)
    assert [(o.msg.get_type(), o.peer) for o in first] == [("HEARTBEAT", P)]  # to that peer only
    assert hb.handle(gcs_hb, P, 0.4) == []  # known now: no answer storm at its 1 Hz
    other = gcs_peer(1)
    assert [o.peer for o in hb.handle(gcs_hb, other, 0.5)] == [other]


def test_px4_auto_mission_and_loiter_from_mavsdk_start_and_hold_the_mission():
    from ruvifist_hil.mission.geo import DEFAULT_HOME
    from ruvifist_hil.mission.items import waypoint_from_local

    a = Autopilot()
    _upload(a, [waypoint_from_local(i, float(i), 0.0, 1.0, DEFAULT_HOME) for i in range(3)])
    custom = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    start = a.handle(cmd(mavlink.MAV_CMD_DO_SET_MODE, custom, 4, 4), P, 0.0)  # PX4 AUTO.MISSION
    assert of_type(start, "COMMAND_ACK")[0].result == mavlink.MAV_RESULT_ACCEPTED
    assert a.state.mode is CustomMode.AUTO and a.mission.mission_state == mavlink.MISSION_STATE_ACTIVE
    hold = a.handle(cmd(mavlink.MAV_CMD_DO_SET_MODE, custom, 4, 3), P, 0.1)  # PX4 AUTO.LOITER
    assert of_type(hold, "COMMAND_ACK")[0].result == mavlink.MAV_RESULT_ACCEPTED
    assert a.state.mode is CustomMode.HOLD and a.mission.mission_state == mavlink.MISSION_STATE_PAUSED
    other = a.handle(cmd(mavlink.MAV_CMD_DO_SET_MODE, custom, 4, 2), P, 0.2)  # PX4 AUTO.TAKEOFF: not here
    assert of_type(other, "COMMAND_ACK")[0].result == mavlink.MAV_RESULT_DENIED
    assert a.state.mode is CustomMode.HOLD


def test_hil_state_intervals_round_to_whole_steps_and_refuse_what_they_cannot_do():
    """SET_MESSAGE_INTERVAL on HIL_STATE_QUATERNION / HIL_SENSOR: periods round to whole 10 ms
    steps (half up; faster than the physics is every step), -1 off, 0 back to every step;
    negative or not-a-number intervals, and ODOMETRY, are refused."""
    import math

    from ruvifist_hil.mavlink.telemetry import PlantSnapshot

    ap = Autopilot(dt_s=0.01)
    hsq, sensor = mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, mavlink.MAVLINK_MSG_ID_HIL_SENSOR
    ok, denied = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED
    for us, steps in ((25_000, 3), (24_999, 2), (1_000, 1), (10_000, 1), (1e6, 100)):
        assert ap._set_interval(hsq, us) == ok
        assert ap.hil.every_steps[hsq] == steps and ap._get_interval(hsq) == steps * 10_000
    for bad in (-2, -0.5, math.nan, math.inf):
        assert ap._set_interval(sensor, bad) == denied
    assert ap._set_interval(mavlink.MAVLINK_MSG_ID_ODOMETRY, -1) == denied
    assert ap._set_interval(sensor, -1) == ok and ap._get_interval(sensor) == -1
    assert ap._set_interval(hsq, 30_000) == ok  # every 3rd step
    sent = {k: [p.get_type() for p in ap.hil.truth_and_sensors(PlantSnapshot(step=k))
                if p.get_type() != "HIL_GPS"] for k in range(7)}  # (HIL_GPS: 5 Hz, its own schedule)
    assert sent == {0: ["HIL_STATE_QUATERNION"], 1: [], 2: [], 3: ["HIL_STATE_QUATERNION"], 4: [], 5: [],
                    6: ["HIL_STATE_QUATERNION"]}
    assert ap._set_interval(sensor, 0) == ok and ap._set_interval(hsq, 0) == ok
    assert [p.get_type() for p in ap.hil.truth_and_sensors(PlantSnapshot(step=1))] == [
        "HIL_STATE_QUATERNION", "HIL_SENSOR"]


def test_bad_state_files_set_aside_within_one_second_are_all_kept(tmp_path):
    path = tmp_path / "params.json"
    for content in ('{"format": 1, "par', '{"format": 1, "params": null}'):
        path.write_text(content)
        ParamStore(path)
    assert sorted(f.read_text() for f in tmp_path.glob("params.json.bad-*")) == sorted(
        ['{"format": 1, "par', '{"format": 1, "params": null}'])


def test_a_file_with_skipped_parameters_is_copied_before_a_write_drops_them(tmp_path):
    path = tmp_path / "params.json"
    original = json.dumps({"format": 1, "params": {"YAW_KP": 60.0, "FROM_A_NEWER_VERSION": 3.0}})
    path.write_text(original)
    store = ParamStore(path)
    assert store["YAW_KP"] == 60.0 and "file kept as params.json.bad-" in store.problems[0]
    assert store.set("SURGE_KP", 1.0) is None  # rewrites params.json without the unknown one
    (kept,) = tmp_path.glob("params.json.bad-*")
    assert kept.read_text() == original
