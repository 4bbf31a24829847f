"""ArduSub's GUIDED and SURFACE flown end to end: sim and controller as real processes
(lockstep), a pymavlink ground station clicking "go here" (DO_REPOSITION) and SURFACE; the
controller flies both with the mission's control code."""
from pymavlink import mavutil

from ruvifist_hil.mission.geo import DEFAULT_HOME

from tests.support.hil import START_S

mav = mavutil.mavlink


def test_guided_go_here_then_surface(rig):
    r = rig()
    assert r.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    lat, lon, _ = DEFAULT_HOME.to_geodetic(3.0, 1.0, 0.0)
    r.gcs.mav.command_int_send(1, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_CMD_DO_REPOSITION, 0, 0,
                               -1, mav.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, 0,
                               round(lat * 1e7), round(lon * 1e7), -1.5)
    ack = r.wait("COMMAND_ACK", 10.0, lambda m: m.command == mav.MAV_CMD_DO_REPOSITION)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
    there = r.wait("LOCAL_POSITION_NED", START_S, lambda m: abs(m.x - 3.0) < 0.3 and abs(m.y - 1.0) < 0.3
                   and abs(m.z - 1.5) < 0.2)
    assert there is not None, "GUIDED did not reach its target"
    assert r.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9) == mav.MAV_RESULT_ACCEPTED
    # ArduSub: at the surface SURFACE becomes ALT_HOLD (2), holding the surface
    alt_hold = r.wait("HEARTBEAT", START_S, lambda m: m.get_srcSystem() == 1 and m.custom_mode == 2)
    assert alt_hold is not None, "SURFACE did not reach the surface"
    up = r.wait("LOCAL_POSITION_NED", 10.0)
    assert up.z < 0.3 and abs(up.x - 3.0) < 0.5 and abs(up.y - 1.0) < 0.5
