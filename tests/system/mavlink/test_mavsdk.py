"""MAVSDK (its C++ core, through the ``mavsdk`` 4.x Python package) as the ground station of
the sim: the mission, parameter and arming paths a MAVSDK-based tool uses."""
import math
import struct

import pytest
from mavsdk.plugins.action import Action
from mavsdk.plugins.mission_raw import MissionItem, MissionRaw, MissionRawError
from mavsdk.plugins.param import Param, ParamError
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.geo import DEFAULT_HOME
from ruvifist_hil.mission.items import waypoint_from_local


@pytest.fixture
def vehicle(mavsdk_vehicle):
    """(sim, MAVSDK System of the sim's first ground-station link): tests/support/mavlink.py."""
    return mavsdk_vehicle


def _mission(n: int) -> list[MissionItem]:
    """Waypoints with NaN yaw (as QGC sends it), a speed change and a loiter."""
    out = []
    for i in range(n):
        it = waypoint_from_local(i, 2.0 * i, 0.5 * (i % 3), 1.0 + 0.1 * i, DEFAULT_HOME)
        out.append(MissionItem(i, it.frame, it.command, 1 if i == 0 else 0, 1, it.param1, 0.4,
                               it.param3, math.nan, it.x, it.y, it.z, 0))
    out[3] = MissionItem(3, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 1,
                         1.0, 0.5, -1.0, 0.0, 0, 0, 0.0, 0)
    last = out[-1]
    out[-1] = MissionItem(last.seq, last.frame, mavlink.MAV_CMD_NAV_LOITER_TIME, 0, 1, 5.0, 0.0,
                          0.0, 0.0, last.x, last.y, last.z, 0)
    return out


def _fields(it: MissionItem):
    f32 = lambda v: struct.pack("<f", v)  # noqa: E731 (bit-exact, NaN included)
    return (it.seq, it.frame, it.command, it.autocontinue, f32(it.param1), f32(it.param2),
            f32(it.param3), f32(it.param4), it.x, it.y, f32(it.z), it.mission_type)


def test_mavsdk_uploads_and_downloads_a_mission_bit_exact(vehicle):
    sim, system = vehicle
    mission = MissionRaw(system)
    items = _mission(40)
    mission.upload_mission(items)
    assert len(sim.server.autopilot.mission.items) == 40
    back = mission.download_mission()
    assert [_fields(b) for b in back] == [_fields(i) for i in items]


def test_a_mavsdk_upload_with_a_bad_latitude_is_refused_and_the_previous_mission_kept(vehicle):
    sim, system = vehicle
    mission = MissionRaw(system)
    good = _mission(6)
    mission.upload_mission(good)
    bad = _mission(8)
    bad[5].x = -(2**31)  # latitude -214.7 degrees: MAV_MISSION_INVALID_PARAM5_X
    with pytest.raises(MissionRawError):
        mission.upload_mission(bad)
    assert [_fields(b) for b in mission.download_mission()] == [_fields(i) for i in good]
    assert len(sim.server.autopilot.mission.items) == 6


def test_mavsdk_reads_and_sets_parameters_and_an_out_of_range_set_is_refused(vehicle):
    sim, system = vehicle
    params = Param(system)
    assert params.get_param_float("MIS_CAPACITY") == 5000.0  # REAL32: MAVSDK would read an INT32 byte-wise
    assert params.get_param_float("FS_TIMEOUT") == pytest.approx(0.5)
    params.set_param_float("FS_TIMEOUT", 1.25)
    assert params.get_param_float("FS_TIMEOUT") == pytest.approx(1.25)
    assert sim.server.autopilot.params["FS_TIMEOUT"] == pytest.approx(1.25)
    with pytest.raises(ParamError):
        params.set_param_float("WP_SPEED", 99.0)  # outside 0..3 m/s
    assert sim.server.autopilot.params["WP_SPEED"] == 0.0  # the default, unchanged


def test_mavsdk_arms_and_disarms_the_vehicle(vehicle):
    sim, system = vehicle
    action = Action(system)
    action.arm()
    assert sim.server.autopilot.state.armed
    action.disarm()
    assert not sim.server.autopilot.state.armed


def test_mavsdk_telemetry_sees_the_landed_state_follow_arming(vehicle):
    """MAVSDK's telemetry subscribes to EXTENDED_SYS_STATE: disarmed is ON_GROUND, armed
    (under way in the water) IN_AIR."""
    import threading

    from mavsdk.plugins.telemetry import LandedState, Telemetry

    sim, system = vehicle
    telemetry, seen = Telemetry(system), {}
    events = {LandedState.ON_GROUND: threading.Event(), LandedState.IN_AIR: threading.Event()}

    def on_state(state, _):
        seen[state] = seen.get(state, 0) + 1
        if state in events:
            events[state].set()

    handle = telemetry.subscribe_landed_state(on_state)
    try:
        assert events[LandedState.ON_GROUND].wait(15.0), f"landed states seen: {seen}"
        Action(system).arm()
        assert events[LandedState.IN_AIR].wait(15.0), f"landed states seen: {seen}"
    finally:
        telemetry.unsubscribe_landed_state(handle)
