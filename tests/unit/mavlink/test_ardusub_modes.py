"""ArduSub's modes and the commands operators click, sans-IO (the vehicle's :class:`Autopilot`
with injected time and plant pose): what each mode and command does, what is refused and why."""
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.ftp import OP_NAK, ERR_UNKNOWN_COMMAND
from ruvifist_hil.mavlink.heartbeat import CustomMode
from ruvifist_hil.mavlink.modes import NO_TARGET, SURFACE_DEPTH_M
from ruvifist_hil.mavlink.spec_messages import register
from ruvifist_hil.mavlink.telemetry import PlantSnapshot
from ruvifist_hil.mavlink.vehicle import Autopilot
from ruvifist_hil.mission.geo import DEFAULT_HOME
from ruvifist_hil.mission.items import waypoint_from_local

from tests.support.mavlink import gcs_peer, of_type, texts, wire

P = gcs_peer()
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def cmd(command, *params):
    p = list(params) + [0.0] * (7 - len(params))
    return wire(mavlink.MAVLink_command_long_message(1, 1, command, 0, *p))


def cmd_int(command, frame, p1=0.0, p2=0.0, x=0, y=0, z=0.0):
    return wire(mavlink.MAVLink_command_int_message(1, 1, frame, command, 0, 0, p1, p2, 0, 0, x, y, z))


def ack_of(outs):
    acks = of_type(outs, "COMMAND_ACK")
    assert len(acks) == 1, outs
    return acks[0].result


def at(a: Autopilot, north=0.0, east=0.0, down=0.0, yaw=0.0):
    """Put the plant (as the vehicle sees it) at a pose."""
    x = np.zeros(13)
    x[0:3] = north, east, down
    x[3], x[6] = math.cos(yaw / 2), math.sin(yaw / 2)
    a.snapshot = PlantSnapshot(x=x)


def set_mode(a, mode, now=0.0):
    return a.handle(cmd(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, mode), P, now)


def with_mission(n=3, tmp_path=None):
    a = Autopilot(tmp_path)
    a.mission.items = tuple(waypoint_from_local(i, 2.0 * i, 0.0, 1.0, DEFAULT_HOME) for i in range(n))
    return a


def current(outs):
    return of_type(outs, "MISSION_CURRENT")[-1]


# ---------------------------------------------------------------------- AUTO
def test_entering_auto_starts_the_mission_by_set_mode_and_do_set_mode():
    a = with_mission()
    outs = a.handle(wire(mavlink.MAVLink_set_mode_message(1, CUSTOM, CustomMode.AUTO)), P, 0.0)
    assert ack_of(outs) == mavlink.MAV_RESULT_ACCEPTED  # (ArduPilot ACKs SET_MODE as command 11)
    assert current(outs).mission_state == mavlink.MISSION_STATE_ACTIVE and a.state.mode is CustomMode.AUTO
    b = with_mission()
    outs = set_mode(b, CustomMode.AUTO)
    assert ack_of(outs) == mavlink.MAV_RESULT_ACCEPTED
    assert current(outs).mission_state == mavlink.MISSION_STATE_ACTIVE


def test_auto_without_a_mission_is_refused_and_the_mode_kept():
    a = Autopilot()
    outs = set_mode(a, CustomMode.AUTO)
    assert ack_of(outs) == mavlink.MAV_RESULT_DENIED
    assert any("no mission" in t for t in texts(outs)) and a.state.mode is CustomMode.POSHOLD


def test_auto_resumes_from_mission_current_and_restarts_a_completed_mission():
    a = with_mission(4)
    set_mode(a, CustomMode.AUTO)
    a.mission.item_reached(0)
    a.mission.item_reached(1)
    set_mode(a, CustomMode.POSHOLD, 1.0)
    assert a.mission.mission_state == mavlink.MISSION_STATE_PAUSED and a.mission.current == 2
    outs = set_mode(a, CustomMode.AUTO, 2.0)
    assert (current(outs).seq, current(outs).mission_state) == (2, mavlink.MISSION_STATE_ACTIVE)
    a.mission.item_reached(2)
    a.mission.item_reached(3)
    # ArduSub at the end: stays in AUTO, holding at the last waypoint (exit_mission -> loiter)
    assert a.state.mode is CustomMode.AUTO and a.mission.mission_state == mavlink.MISSION_STATE_COMPLETE
    set_mode(a, CustomMode.POSHOLD, 3.0)
    outs = set_mode(a, CustomMode.AUTO, 4.0)
    assert (current(outs).seq, current(outs).mission_state) == (0, mavlink.MISSION_STATE_ACTIVE)


def test_pause_and_continue_hold_and_resume_the_mission_in_auto():
    a = with_mission()
    assert ack_of(a.handle(cmd(mavlink.MAV_CMD_DO_PAUSE_CONTINUE, 0), P, 0.0)) == mavlink.MAV_RESULT_DENIED
    set_mode(a, CustomMode.AUTO)
    outs = a.handle(cmd(mavlink.MAV_CMD_DO_PAUSE_CONTINUE, 0), P, 1.0)
    assert ack_of(outs) == mavlink.MAV_RESULT_ACCEPTED
    assert current(outs).mission_state == mavlink.MISSION_STATE_PAUSED and a.state.mode is CustomMode.AUTO
    outs = a.handle(cmd(mavlink.MAV_CMD_DO_PAUSE_CONTINUE, 1), P, 2.0)
    assert current(outs).mission_state == mavlink.MISSION_STATE_ACTIVE
    assert ack_of(a.handle(cmd(mavlink.MAV_CMD_DO_PAUSE_CONTINUE, 7), P, 3.0)) == mavlink.MAV_RESULT_DENIED


# ---------------------------------------------------------------------- refused modes
@pytest.mark.parametrize("mode, name", [(0, "STABILIZE"), (1, "ACRO"), (7, "CIRCLE"), (42, None)])
def test_other_modes_are_denied_with_the_list_of_modes(mode, name):
    a = Autopilot()
    for msg in (cmd(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, mode),
                wire(mavlink.MAVLink_set_mode_message(1, CUSTOM, mode))):
        outs = a.handle(msg, P, 0.0)
        assert ack_of(outs) == mavlink.MAV_RESULT_DENIED and a.state.mode is CustomMode.POSHOLD
        text = " ".join(texts(outs))
        assert all(f"{m.value} {m.name}" in text for m in CustomMode)
        assert (name in text) if name else "does not exist" in text


# ---------------------------------------------------------------------- GUIDED
def targets(outs):
    return [(m.x, m.y, m.z) if m.type_mask != NO_TARGET else None
            for m in of_type(outs, "POSITION_TARGET_LOCAL_NED")]


def test_guided_holds_where_entered_then_flies_local_and_global_targets():
    a = Autopilot()
    at(a, 3.0, -1.0, 2.0)
    outs = set_mode(a, CustomMode.GUIDED)
    assert ack_of(outs) == mavlink.MAV_RESULT_ACCEPTED and targets(outs) == [(3.0, -1.0, 2.0)]
    hb = of_type(outs, "HEARTBEAT")[0]
    assert hb.custom_mode == 4 and hb.base_mode & mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    # x only (MAVProxy's "guided forward" style mask): y and z stay the target's
    mask = 0x0FFF & ~mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE
    outs = a.handle(wire(mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, mask, 10.0, 99.0, 99.0, 0, 0, 0, 0, 0, 0, 0, 0)), P, 1.0)
    assert targets(outs) == [(10.0, -1.0, 2.0)]
    n, e, _ = DEFAULT_HOME.to_ned(43.7681, 11.2532, 0.0)
    outs = a.handle(wire(mavlink.MAVLink_set_position_target_global_int_message(
        0, 1, 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0x0DF8, 437681000, 112532000, -4.0,
        0, 0, 0, 0, 0, 0, 0, 0)), P, 2.0)
    assert targets(outs) == [pytest.approx((n, e, 4.0), abs=1e-6)]


def test_body_frame_offsets_turn_with_the_heading():
    a = Autopilot()
    at(a, 1.0, 1.0, 1.0, yaw=math.pi / 2)  # facing east
    set_mode(a, CustomMode.GUIDED)
    outs = a.handle(wire(mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink.MAV_FRAME_BODY_NED, 0x0DF8, 5.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0, 0, 0)), P, 1.0)
    assert targets(outs) == [pytest.approx((1.0, 6.0, 1.0), abs=1e-9)]


def test_targets_outside_guided_are_ignored_with_a_reason():
    a = Autopilot()
    outs = a.handle(wire(mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x0DF8, 5.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0, 0, 0)), P, 0.0)
    assert targets(outs) == [] and a.modes.target is None
    assert any("GUIDED only" in t for t in texts(outs))
    set_mode(a, CustomMode.GUIDED)
    velocity_only = a.handle(wire(mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x0DC7, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0)), P, 1.0)
    assert targets(velocity_only) == [] and any("only position" in t for t in texts(velocity_only))


def test_do_reposition_enters_guided_with_its_flag_and_is_denied_without():
    a = Autopilot()
    at(a, 0.0, 0.0, 1.5)
    lat, lon = 437681000, 112532000
    outs = a.handle(cmd_int(mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                            -1, 0, lat, lon, -2.0), P, 0.0)
    assert ack_of(outs) == mavlink.MAV_RESULT_DENIED and a.state.mode is CustomMode.POSHOLD
    outs = a.handle(cmd_int(mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, -1,
                            mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, lat, lon, -2.0), P, 1.0)
    assert ack_of(outs) == mavlink.MAV_RESULT_ACCEPTED and a.state.mode is CustomMode.GUIDED
    n, e, _ = DEFAULT_HOME.to_ned(43.7681, 11.2532, 0.0)
    assert a.modes.target == pytest.approx((n, e, 2.0), abs=1e-6)
    outs = a.handle(cmd_int(mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
                            -1, 1, lat, lon, 3.0), P, 2.0)
    assert ack_of(outs) == mavlink.MAV_RESULT_DENIED and a.modes.target == pytest.approx((n, e, 2.0), abs=1e-6)


def test_guided_mission_item_is_a_target_not_a_mission_change():
    a = with_mission()
    item = wire(mavlink.MAVLink_mission_item_int_message(
        1, 1, 0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT, 2, 0,
        0, 0, 0, 0, 437681000, 112532000, -1.0, 0))
    outs = a.handle(item, P, 0.0)
    assert of_type(outs, "MISSION_ACK")[0].type == mavlink.MAV_MISSION_ERROR  # not in GUIDED
    set_mode(a, CustomMode.GUIDED)
    outs = a.handle(item, P, 1.0)
    assert of_type(outs, "MISSION_ACK")[0].type == mavlink.MAV_MISSION_ACCEPTED
    assert a.modes.target[2] == 1.0 and len(a.mission.items) == 3


# ---------------------------------------------------------------------- SURFACE, RTL
def test_surface_targets_depth_zero_and_becomes_alt_hold_at_the_surface():
    a = Autopilot()
    a.state.armed = True
    at(a, 4.0, 5.0, 3.0)
    outs = set_mode(a, CustomMode.SURFACE)
    assert targets(outs) == [(4.0, 5.0, 0.0)]
    a.poll(1.0)
    assert a.state.mode is CustomMode.SURFACE  # still deep
    at(a, 4.2, 5.1, SURFACE_DEPTH_M - 0.05)
    outs = a.poll(2.0)
    assert a.state.mode is CustomMode.ALT_HOLD and targets(outs) == [(4.2, 5.1, 0.0)]
    assert any("Surfaced" in t for t in texts(outs)) and of_type(outs, "HEARTBEAT")[-1].custom_mode == 2


def test_the_surface_is_where_the_surface_depth_parameter_says():
    """SURFACE_DEPTH is one parameter for the mode and the controller's depth loop."""
    a = Autopilot()
    a.state.armed = True
    assert a.params["SURFACE_DEPTH"] == pytest.approx(SURFACE_DEPTH_M)
    a.params.set("SURFACE_DEPTH", 0.5)
    at(a, 0.0, 0.0, 3.0)
    set_mode(a, CustomMode.SURFACE)
    at(a, 0.0, 0.0, 0.45)  # deeper than the default, above the new setting
    a.poll(1.0)
    assert a.state.mode is CustomMode.ALT_HOLD


def test_return_to_launch_flies_to_home_at_the_current_depth():
    a = Autopilot()
    at(a, 20.0, -7.0, 3.0)
    outs = a.handle(cmd(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH), P, 0.0)
    assert ack_of(outs) == mavlink.MAV_RESULT_ACCEPTED and a.state.mode is CustomMode.GUIDED
    assert a.modes.target == pytest.approx((0.0, 0.0, 3.0), abs=1e-9)


# ---------------------------------------------------------------------- home, origin
def test_do_set_home_keeps_full_precision_and_is_broadcast(tmp_path):
    a = Autopilot(tmp_path)
    lat, lon = 437680123, 112531987  # 1e-7 deg apart from any float32 value near them
    outs = a.handle(cmd_int(mavlink.MAV_CMD_DO_SET_HOME, mavlink.MAV_FRAME_GLOBAL, 0, 0, lat, lon, -0.5), P, 0.0)
    assert ack_of(outs) == mavlink.MAV_RESULT_ACCEPTED
    hp = of_type(outs, "HOME_POSITION")[0]
    assert (hp.latitude, hp.longitude, hp.altitude) == (lat, lon, -500)
    assert a.homes.home().lat_deg == lat / 1e7  # exact, not float32
    n, e, d = a.homes.home_ned()
    assert (hp.x, hp.y, hp.z) == pytest.approx((n, e, d)) and d == pytest.approx(0.5)
    at(a, 2.0, 3.0, 1.0)
    outs = a.handle(cmd(mavlink.MAV_CMD_DO_SET_HOME, 1), P, 1.0)
    assert a.homes.home_ned() == pytest.approx((2.0, 3.0, 1.0), abs=1e-6)
    bad = a.handle(cmd(mavlink.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 95.0, 0.0, 0.0), P, 2.0)
    assert ack_of(bad) == mavlink.MAV_RESULT_DENIED and of_type(bad, "HOME_POSITION") == []
    assert a.homes.home_ned() == pytest.approx((2.0, 3.0, 1.0), abs=1e-6)
    req = a.handle(cmd(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION), P, 3.0)
    assert of_type(req, "HOME_POSITION")[0].x == pytest.approx(2.0)


def test_set_gps_global_origin_moves_the_frame_exactly_and_persists(tmp_path):
    a = Autopilot(tmp_path)
    outs = a.handle(wire(mavlink.MAVLink_set_gps_global_origin_message(1, 437512345, 112567891, 2500)), P, 0.0)
    origin = of_type(outs, "GPS_GLOBAL_ORIGIN")[0]
    assert (origin.latitude, origin.longitude, origin.altitude) == (437512345, 112567891, 2500)
    assert a.params["HOME_LAT"] == 43.7512345 and a.home().lon_deg == 11.2567891
    assert {m.param_id for m in of_type(outs, "PARAM_VALUE")} == {"HOME_LAT", "HOME_LON", "HOME_ALT"}
    assert of_type(outs, "HOME_POSITION")[0].latitude == 437512345  # home follows the origin
    assert Autopilot(tmp_path).params["HOME_LAT"] == 43.7512345
    bad = a.handle(wire(mavlink.MAVLink_set_gps_global_origin_message(1, 950000000, 0, 0)), P, 1.0)
    assert of_type(bad, "GPS_GLOBAL_ORIGIN")[0].latitude == 437512345 and a.params["HOME_LAT"] == 43.7512345
    assert any("refused" in t for t in texts(bad))


# ---------------------------------------------------------------------- reboot
def test_reboot_acks_first_then_resets_state_and_keeps_mission_and_parameters(tmp_path):
    a = with_mission(3, tmp_path)
    a.params.set("WP_SPEED", 0.7)
    set_mode(a, CustomMode.AUTO)
    a.handle(cmd(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), P, 0.0)
    a.mission.item_reached(0)
    refused = a.handle(cmd(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1), P, 1.0)
    assert ack_of(refused) == mavlink.MAV_RESULT_DENIED and a.state.armed
    outs = a.handle(cmd(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1, 0, 0, 0, 0, 20190226), P, 2.0)
    kinds = [o.msg.get_type() for o in outs]
    assert kinds.index("COMMAND_ACK") < kinds.index("HEARTBEAT") and ack_of(outs) == mavlink.MAV_RESULT_ACCEPTED
    assert not a.state.armed and a.state.mode is CustomMode.POSHOLD
    assert (a.mission.current, a.mission.mission_state) == (0, mavlink.MISSION_STATE_NOT_STARTED)
    assert len(a.mission.items) == 3 and a.params["WP_SPEED"] == pytest.approx(0.7)
    assert any("Rebooted" in t for t in texts(outs))
    assert ack_of(a.handle(cmd(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 2), P, 3.0)) == mavlink.MAV_RESULT_UNSUPPORTED


# ---------------------------------------------------------------------- QGC / MAVProxy connect
def test_protocol_version_on_request():
    register(mavlink)
    a = Autopilot()
    outs = a.handle(cmd(mavlink.MAV_CMD_REQUEST_MESSAGE, 300), P, 0.0)
    assert ack_of(outs) == mavlink.MAV_RESULT_ACCEPTED
    pv = wire(of_type(outs, "PROTOCOL_VERSION")[0])  # packed and parsed back from the wire
    assert (pv.version, pv.min_version, pv.max_version) == (200, 100, 200)


def test_available_modes_list_the_modes_one_by_one_or_all():
    register(mavlink)
    a = Autopilot()
    every = [wire(m.msg) for m in a.handle(cmd(mavlink.MAV_CMD_REQUEST_MESSAGE, 435, 0), P, 0.0)
             if m.msg.get_type() == "AVAILABLE_MODES"]
    assert [(m.mode_index, m.custom_mode, m.mode_name) for m in every] == [
        (i + 1, int(mode), mode.name) for i, mode in enumerate(sorted(set(CustomMode), key=int))]
    assert all(m.number_modes == len(every) for m in every)
    one = a.handle(cmd(mavlink.MAV_CMD_REQUEST_MESSAGE, 435, 5), P, 0.1)
    assert [m.mode_name for m in of_type(one, "AVAILABLE_MODES")] == ["POSHOLD"]
    assert ack_of(a.handle(cmd(mavlink.MAV_CMD_REQUEST_MESSAGE, 435, 7), P, 0.2)) == mavlink.MAV_RESULT_DENIED


def test_ftp_requests_get_a_nak_so_clients_fall_back_at_once():
    import struct

    a = Autopilot()
    open_ro = struct.pack("<HBBBBBBI", 41, 0, 4, 13, 0, 0, 0, 0) + b"@PARAM/param.pck"
    outs = a.handle(wire(mavlink.MAVLink_file_transfer_protocol_message(0, 1, 1, open_ro.ljust(251, b"\0"))), P, 0.0)
    reply = of_type(outs, "FILE_TRANSFER_PROTOCOL")[0]
    seq, session, opcode, size, req_opcode = struct.unpack_from("<HBBBB", bytes(reply.payload))
    assert (seq, opcode, size, req_opcode, reply.payload[12]) == (42, OP_NAK, 1, 4, ERR_UNKNOWN_COMMAND)
    assert (reply.target_system, reply.target_component) == (P.sysid, P.compid)
    nak = struct.pack("<HBBBBBBI", 43, 0, OP_NAK, 0, 4, 0, 0, 0)
    assert a.handle(wire(mavlink.MAVLink_file_transfer_protocol_message(0, 1, 1, nak.ljust(251, b"\0"))), P, 0.1) == []


def test_sys_status_reports_no_fence_as_healthy():
    a = Autopilot()
    s = a.produce(mavlink.MAVLINK_MSG_ID_SYS_STATUS)
    fence = mavlink.MAV_SYS_STATUS_GEOFENCE
    assert not s.onboard_control_sensors_present & fence and s.onboard_control_sensors_health & fence


def test_sys_status_fence_bits_present_when_stored_enabled_when_checked():
    from ruvifist_hil.mission.geo import DEFAULT_HOME
    from ruvifist_hil.mission.items import MissionItem

    a = Autopilot()
    inc = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    square = []
    for i, (n, e) in enumerate(((50, 50), (50, -50), (-50, -50), (-50, 50))):
        lat, lon, _ = DEFAULT_HOME.to_geodetic(n, e, 0.0)
        square.append(MissionItem(i, mavlink.MAV_FRAME_GLOBAL_INT, inc, 4.0, 0.0, 0.0, 0.0, round(lat * 1e7),
                                  round(lon * 1e7), 0.0, mission_type=mavlink.MAV_MISSION_TYPE_FENCE))
    a.fence.set_items(tuple(square))
    fence = mavlink.MAV_SYS_STATUS_GEOFENCE
    s = a.produce(mavlink.MAVLINK_MSG_ID_SYS_STATUS)
    assert s.onboard_control_sensors_present & fence and s.onboard_control_sensors_enabled & fence
    a.params.set("FENCE_ENABLE", 0)  # MAVProxy's `fence disable`
    s = a.produce(mavlink.MAVLINK_MSG_ID_SYS_STATUS)
    assert s.onboard_control_sensors_present & fence and not s.onboard_control_sensors_enabled & fence
