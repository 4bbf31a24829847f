"""The controller node in ArduSub's modes, sans-IO: it flies the vehicle's position target
(GUIDED, SURFACE), the surface before the target is heard, the origin as exact as the vehicle
has it, and a mission's RTL to the vehicle's home."""
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.companion.node import CompanionNode
from ruvifist_hil.mavlink.heartbeat import CustomMode
from ruvifist_hil.mavlink.modes import NO_TARGET, POSITION_ONLY
from ruvifist_hil.mission.items import MissionItem

from tests.support.companion import (MISSION, connected, feed, from_vehicle, heartbeat, item_int,
                                   odometry, param, rest, vehicle)  # noqa: F401 (vehicle: a fixture)


def target(n, e, d, mask=POSITION_ONLY):
    return from_vehicle(mavlink.MAVLink_position_target_local_ned_message(
        0, mavlink.MAV_FRAME_LOCAL_NED, mask, n, e, d, 0, 0, 0, 0, 0, 0, 0, 0))


def hold_point(node):
    return tuple(node.hold_ctl.path.ned[0])


def requested(out):
    return [m.param1 for m in out if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_REQUEST_MESSAGE]


def test_guided_flies_the_vehicle_target_and_poshold_holds_where_it_is(vehicle):  # noqa: F811
    node = connected(vehicle)
    feed(node, [heartbeat(True, CustomMode.GUIDED)], now=1.0)
    assert mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED in requested(node.poll(1.0))  # asked after a mode change
    feed(node, [odometry(1, rest())], now=1.0)
    assert hold_point(node) == pytest.approx(tuple(rest()[:3]))  # no target heard yet: here
    feed(node, [target(4.0, -2.0, 3.0), odometry(2, rest())], now=1.1)
    assert hold_point(node) == pytest.approx((4.0, -2.0, 3.0), abs=1e-6)
    feed(node, [target(5.0, 0.0, 1.0), odometry(3, rest())], now=1.2)  # a new "go here"
    assert hold_point(node) == pytest.approx((5.0, 0.0, 1.0), abs=1e-6)
    x = rest()
    x[0] = 2.5
    feed(node, [heartbeat(True, CustomMode.POSHOLD), odometry(4, x)], now=1.3)
    assert hold_point(node) == pytest.approx(tuple(x[:3]))  # the target was GUIDED's


def test_surface_rises_from_here_until_the_vehicle_target_is_heard(vehicle):  # noqa: F811
    node = connected(vehicle)
    x = rest()
    x[0:3] = 1.0, 2.0, 4.0
    feed(node, [heartbeat(True, CustomMode.SURFACE), odometry(1, x)], now=1.0)
    assert hold_point(node) == pytest.approx((1.0, 2.0, 0.0), abs=1e-6)
    feed(node, [target(1.1, 2.1, 0.0), odometry(2, x)], now=1.1)
    assert hold_point(node) == pytest.approx((1.1, 2.1, 0.0), abs=1e-6)
    feed(node, [heartbeat(True, CustomMode.ALT_HOLD), target(1.2, 2.0, 0.0), odometry(3, x)], now=1.2)
    assert hold_point(node) == pytest.approx((1.2, 2.0, 0.0), abs=1e-6)  # ALT_HOLD at the surface
    feed(node, [target(0, 0, 0, NO_TARGET), odometry(4, x)], now=1.3)
    assert hold_point(node) == pytest.approx((1.0, 2.0, 4.0))  # no target: here


def origin(lat_e7, lon_e7, alt_mm):
    return from_vehicle(mavlink.MAVLink_gps_global_origin_message(lat_e7, lon_e7, alt_mm, 0))


def test_the_origin_is_the_vehicle_s_exact_one(vehicle):  # noqa: F811
    f32 = lambda v: struct.unpack("<f", struct.pack("<f", v))[0]  # noqa: E731 (PARAM_VALUE's float)
    node = CompanionNode(vehicle)
    feed(node, [heartbeat(), param("HOME_LAT", f32(43.768)), param("HOME_LON", 11.25), param("HOME_ALT", 0.0)])
    assert node.home.lat_deg == f32(43.768) != 43.768
    feed(node, [origin(437680000, 112500000, 0)])  # the vehicle holds 43.768 exactly
    assert (node.home.lat_deg, node.home.lon_deg) == (43.768, 11.25) and node.download_wanted
    set_by_param = CompanionNode(vehicle)  # a PARAM_SET'd float32: the parameter is the exact value
    feed(set_by_param, [heartbeat(), param("HOME_LAT", f32(43.7681)), param("HOME_LON", 11.25),
                        param("HOME_ALT", 0.0), origin(round(f32(43.7681) * 1e7), 112500000, 0)])
    assert set_by_param.home.lat_deg == f32(43.7681)


def test_a_mission_rtl_goes_to_the_vehicle_home(vehicle):  # noqa: F811
    node = connected(vehicle)
    rtl = MissionItem(3, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    feed(node, [from_vehicle(mavlink.MAVLink_home_position_message(
        437500000, 112500000, 0, 7.0, -3.0, 0.0, [1, 0, 0, 0], 0, 0, 0, 0))])
    node.download_wanted = True  # (as a new upload's MIS_VERSION would)
    out = feed(node, [heartbeat()])
    assert [m.get_type() for m in out] == ["MISSION_REQUEST_LIST"]
    out = feed(node, [from_vehicle(mavlink.MAVLink_mission_count_message(255, 0, 4, 0))])
    for it in MISSION + [rtl]:
        out = feed(node, [item_int(it)])
    assert node.mission_path.ned[-1] == pytest.approx((7.0, -3.0, 0.0))  # home, at the surface (ArduSub's RTL)
    assert np.array_equal(node.mission_path.seq, [0, 1, 2, 3])
    # the mission goes on after an RTL, so a second one (after more waypoints) is home too
    more = [MISSION[1]._replace(seq=4), MissionItem(5, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)]
    node.download_wanted = True
    feed(node, [heartbeat()])
    feed(node, [from_vehicle(mavlink.MAVLink_mission_count_message(255, 0, 6, 0))])
    for it in MISSION + [rtl] + more:
        feed(node, [item_int(it)])
    assert np.array_equal(node.mission_path.seq, [0, 1, 2, 3, 4, 5])
    assert node.mission_path.ned[3] == pytest.approx((7.0, -3.0, 0.0)) and node.mission_path.ned[5] == pytest.approx((7.0, -3.0, 0.0))


def test_after_a_completed_mission_poshold_holds_where_it_is_entered_not_at_the_last_waypoint(vehicle):  # noqa: F811
    """AUTO holds the last waypoint once complete (ArduSub); POSHOLD / ALT_HOLD entered later hold
    where the vehicle is (a fence 'hold' must not fly it back to the mission's end)."""
    import sim
    from ruvifist_hil.mavlink.hil import pwm_from_controls

    from tests.support.companion import flying

    node = flying(vehicle)
    plant = sim.Plant(vehicle, x0=rest())
    for step in range(1, 12_000):  # fly the 3-waypoint mission, node and plant in lockstep
        (cmd,) = [m for m in feed(node, [odometry(step, plant.x)], now=step * 0.01)
                  if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
        plant.set_pwm(pwm_from_controls(cmd.controls))
        plant.step()
        if node.mission_ctl.complete:
            break
    assert node.mission_ctl.complete
    node.mission_state = mavlink.MISSION_STATE_COMPLETE  # as the vehicle reports it next
    feed(node, [odometry(step + 1, plant.x)], now=200.0)
    last = tuple(node.mission_path.ned[-1])
    assert hold_point(node) == pytest.approx(last)  # AUTO, complete: the last waypoint
    x = rest()
    x[0:3] = 20.0, -5.0, 1.5  # (say GUIDED took it elsewhere meanwhile)
    feed(node, [heartbeat(True, CustomMode.POSHOLD), odometry(step + 2, x)], now=201.0)
    assert hold_point(node) == pytest.approx((20.0, -5.0, 1.5))
    feed(node, [heartbeat(True, CustomMode.ALT_HOLD), odometry(step + 3, x)], now=202.0)
    assert hold_point(node) == pytest.approx((20.0, -5.0, 1.5))
