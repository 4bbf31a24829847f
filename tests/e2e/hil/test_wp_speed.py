"""WP_SPEED, the vehicle's cruise speed cap: 0 (the default) flies the surge PID alone, as the
thesis and every figure of the docs; a positive value caps a mission's speed up to its first
DO_CHANGE_SPEED as that item does. The controller process learns it from the vehicle's
PARAM_VALUE (sans-IO node; the vehicle's parameter table in tests/unit/test_control_params.py)."""
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.control.guidance.path import path_from_mission
from ruvifist_hil.mavlink.param import PARAMS, ParamStore, f32
from ruvifist_hil.mission.geo import DEFAULT_HOME as VEHICLE_HOME
from ruvifist_hil.mission.items import MissionItem

from tests.support.companion import DEFAULT_HOME, MISSION, download, connected, feed, param, types
from tests.support.companion import vehicle  # noqa: F401 (fixture)

SPEED = MissionItem(9, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_CHANGE_SPEED, 1.0, 0.5, -1.0)


def test_wp_speed_defaults_to_no_cap_and_zero_is_a_value_it_takes():
    (wp,) = [p for p in PARAMS if p.name == "WP_SPEED"]
    assert wp.default == 0.0 and wp.check(0.0) is None and wp.check(3.0) is None
    assert wp.check(-0.1) is not None and wp.check(99.0) is not None
    assert ParamStore()["WP_SPEED"] == 0.0


def test_the_cruise_speed_caps_the_path_until_the_first_do_change_speed():
    items = [MISSION[0], MISSION[1], SPEED._replace(seq=2), MISSION[2]._replace(seq=3)]
    capped = path_from_mission(items, DEFAULT_HOME, cruise_speed_mps=0.3)
    assert capped.speed_max_mps.tolist() == [0.3, 0.3, 0.5]  # DO_CHANGE_SPEED takes over
    for none in (0.0, -1.0, math.nan):
        assert path_from_mission(items, DEFAULT_HOME, cruise_speed_mps=none).speed_max_mps.tolist() == [
            math.inf, math.inf, 0.5]
    assert np.isinf(path_from_mission(MISSION, DEFAULT_HOME).speed_max_mps).all()  # as the thesis flies


def test_the_controller_flies_the_vehicle_s_wp_speed_and_follows_its_changes(vehicle):  # noqa: F811
    node = connected(vehicle)
    assert np.isinf(node.mission_path.speed_max_mps).all()  # the vehicle's default, 0: no cap
    assert types(feed(node, [param("WP_SPEED", 0.0)], 1.0)) == []  # unchanged: nothing to do
    out = feed(node, [param("WP_SPEED", 0.3)], 1.1)  # a ground station's PARAM_SET, broadcast
    assert types(out) == ["MISSION_REQUEST_LIST"]  # the path is built anew with it
    download(node, MISSION, 1.2)
    assert node.mission_path.speed_max_mps.tolist() == [f32(0.3)] * 3
    assert node.mission_ctl.path.speed_max_mps.tolist() == [f32(0.3)] * 3  # what the controller flies
    feed(node, [param("WP_SPEED", 0.0)], 2.0)
    download(node, MISSION, 2.1)
    assert np.isinf(node.mission_path.speed_max_mps).all()


def test_the_controller_takes_the_vehicle_s_wp_accept_rad_for_items_without_a_radius(vehicle):  # noqa: F811
    """WP_ACCEPT_RAD (0.3 m by default, the path's own default) is the radius of an item whose
    param2 is 0; a change builds the path anew (it was read by nothing)."""
    from ruvifist_hil.control.guidance.path import DEFAULT_ACCEPTANCE_M

    assert ParamStore()["WP_ACCEPT_RAD"] == f32(DEFAULT_ACCEPTANCE_M)
    node = connected(vehicle)
    no_radius = [it._replace(param2=0.0) for it in MISSION]
    out = feed(node, [param("WP_ACCEPT_RAD", 1.5)], 1.1)
    assert types(out) == ["MISSION_REQUEST_LIST"]
    download(node, no_radius, 1.2)
    assert node.mission_path.radius_m.tolist() == [f32(1.5)] * 3
    assert node.mission_ctl.path.radius_m.tolist() == [f32(1.5)] * 3


def test_a_ground_station_s_wp_speed_caps_the_mission_the_controller_flies(rig):
    """End to end: sim and controller as real processes (lockstep), a pymavlink ground station
    sets WP_SPEED and flies a 5 m leg; uncapped this leg peaks well above 0.5 m/s."""
    from ruvifist_hil.mission.files import Plan
    from ruvifist_hil.mission.items import waypoint_from_local

    r = rig()
    home = VEHICLE_HOME  # the sim's default frame origin
    assert r.set_param("WP_SPEED", 0.25) == pytest.approx(0.25)
    items = [waypoint_from_local(0, 0.0, 0.0, 0.5, home, 0.3), waypoint_from_local(1, 5.0, 0.0, 0.5, home, 0.3)]
    r.fly(Plan(items))  # upload, MISSION_START, arm (each refusal or silence raises)
    speeds = []

    def far_along(m) -> bool:
        speeds.append(math.hypot(m.vx, m.vy))
        return m.x > 4.0

    assert r.wait("LOCAL_POSITION_NED", 120.0, far_along) is not None, "the mission did not get along its leg"
    assert 0.15 < max(speeds) < 0.25 + 0.04, max(speeds)  # it cruised, at the cap
