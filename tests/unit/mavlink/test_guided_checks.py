"""GUIDED targets get the checks mission items get (mission/sanity.py: MIS_MAX_DIST_M, above the
surface), and POSITION_TARGET_LOCAL_NED is stamped with the simulated time since boot; sans-IO
(the vehicle's :class:`Autopilot` with injected time and plant pose). MAVProxy's ``guided`` and
``reboot`` over a real link: tests/system/mavlink/test_mavproxy.py."""
import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.heartbeat import CustomMode
from ruvifist_hil.mavlink.telemetry import PlantSnapshot
from ruvifist_hil.mavlink.vehicle import Autopilot
from ruvifist_hil.mission.geo import DEFAULT_HOME
from ruvifist_hil.mission.items import MISSION, MissionItem, MissionItemError
from ruvifist_hil.mission.sanity import check_in_area, refusal_text

from tests.support.mavlink import gcs_peer, of_type, texts, wire

P = gcs_peer()
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
REL = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
FAR = (438130000, 112531000)  # 5 km north of the default home (MAVProxy: guided 43.813 11.2531 -2)
NEAR = (437681000, 112532000)


def cmd(command, *params):
    p = list(params) + [0.0] * (7 - len(params))
    return wire(mavlink.MAVLink_command_long_message(1, 1, command, 0, *p))


def reposition(lat, lon, alt, flags=mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE):
    return wire(mavlink.MAVLink_command_int_message(1, 1, REL, mavlink.MAV_CMD_DO_REPOSITION, 0, 0,
                                                    -1, flags, 0, 0, lat, lon, alt))


def at(a: Autopilot, north=0.0, east=0.0, down=0.0, t=0.0):
    x = np.zeros(13)
    x[0:3] = north, east, down
    x[3] = 1.0
    a.snapshot = PlantSnapshot(t=t, x=x)


def mission_words(lat, lon, alt) -> str:
    """What the mission upload says of a waypoint there (its reason, after 'item N: ')."""
    with pytest.raises(MissionItemError) as err:
        check_in_area(MissionItem(0, REL, mavlink.MAV_CMD_NAV_WAYPOINT, x=lat, y=lon, z=alt), DEFAULT_HOME)
    return refusal_text(err.value, MISSION).split(": ", 1)[1].split(" (z =")[0]


@pytest.mark.parametrize("lat, lon, alt", [(*FAR, -2.0), (*NEAR, 3.0)], ids=["5 km away", "above the water"])
def test_do_reposition_outside_the_mission_area_is_denied_in_the_mission_check_s_words(lat, lon, alt):
    a = Autopilot()
    at(a, 1.0, 2.0, 1.5)
    outs = a.handle(reposition(lat, lon, alt), P, 0.0)
    assert [m.result for m in of_type(outs, "COMMAND_ACK")] == [mavlink.MAV_RESULT_DENIED]
    assert a.state.mode is CustomMode.POSHOLD and a.modes.target is None  # nothing changed
    assert of_type(outs, "POSITION_TARGET_LOCAL_NED") == []
    said = [t for t in texts(outs) if t.startswith("DO_REPOSITION refused")]
    assert len(said) == 1 and mission_words(lat, lon, alt) in said[0], texts(outs)


def test_do_reposition_inside_the_area_and_a_larger_mis_max_dist_m_are_flown():
    a = Autopilot()
    outs = a.handle(reposition(*NEAR, -2.0), P, 0.0)
    assert of_type(outs, "COMMAND_ACK")[0].result == mavlink.MAV_RESULT_ACCEPTED
    assert a.state.mode is CustomMode.GUIDED and a.modes.target[2] == pytest.approx(2.0)
    a.params.set("MIS_MAX_DIST_M", 6000)
    outs = a.handle(reposition(*FAR, -2.0), P, 1.0)
    assert of_type(outs, "COMMAND_ACK")[0].result == mavlink.MAV_RESULT_ACCEPTED
    assert a.modes.target[0] == pytest.approx(DEFAULT_HOME.to_ned(43.813, 11.2531, 0.0)[0], abs=0.01)


def test_set_position_targets_outside_the_area_are_ignored_with_a_statustext():
    a = Autopilot()
    at(a, 1.0, 2.0, 1.5)
    a.handle(cmd(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, CustomMode.GUIDED), P, 0.0)
    held = a.modes.target
    assert held == (1.0, 2.0, 1.5)
    far_global = wire(mavlink.MAVLink_set_position_target_global_int_message(
        0, 1, 1, REL, 0x0DF8, *FAR, -2.0, 0, 0, 0, 0, 0, 0, 0, 0))
    above_local = wire(mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x0DF8, 3.0, 0.0, -0.5, 0, 0, 0, 0, 0, 0, 0, 0))
    far_offset = wire(mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_OFFSET_NED, 0x0DF8, 0.0, 1500.0, 0.0, 0, 0, 0, 0, 0, 0, 0, 0))
    for msg, words in ((far_global, "farther than MIS_MAX_DIST_M = 1000 m"),
                       (above_local, "0.50 m above the water surface"),
                       (far_offset, "farther than MIS_MAX_DIST_M = 1000 m")):
        outs = a.handle(msg, P, 1.0)
        assert of_type(outs, "POSITION_TARGET_LOCAL_NED") == [] and a.modes.target == held
        assert any(t.startswith(f"{msg.get_type()} refused") and words in t for t in texts(outs)), texts(outs)
    ok = a.handle(wire(mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x0DF8, 3.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0, 0, 0)), P, 2.0)
    assert a.modes.target == (3.0, 0.0, 0.0) and of_type(ok, "POSITION_TARGET_LOCAL_NED")  # the surface is fine


def test_a_guided_mission_item_outside_the_area_gets_the_mission_item_s_code():
    a = Autopilot()
    a.handle(cmd(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, CustomMode.GUIDED), P, 0.0)
    for (lat, lon, alt), code in (((*FAR, -2.0), mavlink.MAV_MISSION_INVALID_PARAM5_X),
                                  ((*NEAR, 3.0), mavlink.MAV_MISSION_INVALID_PARAM7)):
        outs = a.handle(wire(mavlink.MAVLink_mission_item_int_message(
            1, 1, 0, REL, mavlink.MAV_CMD_NAV_WAYPOINT, 2, 0, 0, 0, 0, 0, lat, lon, alt, 0)), P, 1.0)
        assert of_type(outs, "MISSION_ACK")[0].type == code
        assert a.modes.target == (0.0, 0.0, 0.0) and any(mission_words(lat, lon, alt) in t for t in texts(outs))


def test_return_to_launch_is_never_refused():
    a = Autopilot()
    at(a, 0.0, 0.0, 2.0)
    a.params.set("MIS_MAX_DIST_M", 1)
    at(a, 30.0, 0.0, 2.0)
    outs = a.handle(cmd(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH), P, 0.0)
    assert of_type(outs, "COMMAND_ACK")[0].result == mavlink.MAV_RESULT_ACCEPTED
    assert a.modes.target == pytest.approx((0.0, 0.0, 2.0))


# ---------------------------------------------------------------------- time_boot_ms
def test_position_target_is_stamped_with_the_simulated_time_since_boot():
    """Broadcast on a change, on REQUEST_MESSAGE and at a reboot: the plant's time, as ATTITUDE
    (MAVProxy says "Time has wrapped" when time_boot_ms jumps back by 30 s)."""
    a = Autopilot()
    at(a, 1.0, 2.0, 1.5, t=42.5)
    now = 987654.321  # the server's monotonic clock: not the vehicle's time since boot
    stamps = [m.time_boot_ms for m in of_type(
        a.handle(cmd(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, CustomMode.GUIDED), P, now), "POSITION_TARGET_LOCAL_NED")]
    stamps += [m.time_boot_ms for m in of_type(a.handle(cmd(
        mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED), P, now),
        "POSITION_TARGET_LOCAL_NED")]
    a.handle(cmd(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, CustomMode.POSHOLD), P, now)
    stamps += [m.time_boot_ms for m in of_type(
        a.handle(cmd(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1), P, now), "POSITION_TARGET_LOCAL_NED")]
    attitude = a.produce(mavlink.MAVLINK_MSG_ID_ATTITUDE)
    assert stamps == [42500, 42500, 42500] and attitude.time_boot_ms == 42500
