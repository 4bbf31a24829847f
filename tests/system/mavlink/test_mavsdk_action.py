"""MAVSDK's Action plugin (its C++ core, ``mavsdk`` 4.x) against the sim: the calls of an
operator's tool - hold, go to a location, return to launch, set home / origin, reboot - and what
the vehicle does with them (MAVSDK speaks PX4's modes to a non-ArduPilot autopilot)."""
import math

import pytest
from mavsdk.plugins.action import Action, ActionError

from ruvifist_hil.mission.geo import DEFAULT_HOME

from tests.system.mavlink.test_mavsdk import vehicle  # noqa: F401 (the fixture: sim + MAVSDK System)


def test_mavsdk_hold_goto_rtl_set_home_and_reboot(vehicle):  # noqa: F811
    sim, system = vehicle
    ap = sim.server.autopilot
    action = Action(system)
    action.hold()  # PX4 AUTO.LOITER -> POSHOLD
    assert ap.state.mode.name == "POSHOLD"
    action.goto_location(43.7681, 11.2532, -2.0, math.nan)  # DO_REPOSITION, AMSL -2 m = 2 m deep
    n, e, _ = DEFAULT_HOME.to_ned(43.7681, 11.2532, 0.0)
    assert ap.state.mode.name == "GUIDED" and ap.modes.target == pytest.approx((n, e, 2.0), abs=0.02)
    action.set_home(False, 43.76805, 11.25315, 0.0)
    home = ap.homes.home_ned()
    assert home[:2] == pytest.approx(DEFAULT_HOME.to_ned(43.76805, 11.25315, 0.0)[:2], abs=1e-6)
    action.return_to_launch()  # PX4 AUTO.RTL -> GUIDED to home at the current depth
    assert ap.state.mode.name == "GUIDED" and ap.modes.target[:2] == pytest.approx(home[:2])
    action.arm()
    with pytest.raises(ActionError):
        action.reboot()  # refused while armed
    assert ap.state.armed
    action.disarm()
    action.reboot()
    assert not ap.state.armed and ap.state.mode.name == "POSHOLD" and ap.modes.target is None
    assert ap.homes.home_ned() == pytest.approx((0.0, 0.0, 0.0))  # home back on the origin
