"""What the controller node tells its operator, sans-IO with injected time: arming and mode
changes, and a vehicle that stops sending HEARTBEAT (lost) and comes back - asked for its
origin, home and parameters again, as a restarted vehicle needs."""
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.companion.node import VEHICLE_LOST_S, CompanionNode
from ruvifist_hil.mavlink.heartbeat import CustomMode

from tests.support.companion import feed, heartbeat, odometry, rest, types, vehicle  # noqa: F401 (a fixture)


def test_arming_and_mode_changes_are_told_once_each(vehicle):  # noqa: F811
    node = CompanionNode(vehicle)
    feed(node, [heartbeat(False, CustomMode.POSHOLD)], now=0.0)
    for t in (1.0, 2.0):  # the same state again: nothing new to tell
        feed(node, [heartbeat(False, CustomMode.POSHOLD)], now=t)
    feed(node, [heartbeat(False, CustomMode.AUTO)], now=3.0)
    feed(node, [heartbeat(True, CustomMode.AUTO)], now=4.0)
    feed(node, [heartbeat(False, CustomMode.AUTO)], now=5.0)
    assert node.events == ["vehicle found: system 1, component 1", "vehicle disarmed, mode POSHOLD",
                           "vehicle disarmed, mode AUTO", "vehicle armed, mode AUTO", "vehicle disarmed, mode AUTO"]


def test_a_silent_vehicle_is_lost_after_three_seconds_and_asked_anew_when_back(vehicle):  # noqa: F811
    node = CompanionNode(vehicle)
    feed(node, [heartbeat(True, CustomMode.AUTO), odometry(1, rest())], now=10.0)
    assert node.next_deadline() <= 10.0 + VEHICLE_LOST_S  # the process wakes up to notice
    node.poll(10.0 + VEHICLE_LOST_S)
    assert not node.lost  # exactly 3 s: not yet
    node.poll(10.0 + VEHICLE_LOST_S + 0.01)
    assert node.lost and node.events[-1] == ("vehicle lost: no HEARTBEAT for 3 s; waiting for it "
                                             "(commanding neutral while its states are missing)")
    node.poll(20.0)
    assert sum(e.startswith("vehicle lost") for e in node.events) == 1  # said once
    out = feed(node, [heartbeat(False, CustomMode.POSHOLD)], now=21.5)  # e.g. the sim restarted
    assert not node.lost and node.events[-2:] == ["vehicle back after 11.5 s without HEARTBEAT",
                                                  "vehicle disarmed, mode POSHOLD"]
    asked = [m.param1 for m in out if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_REQUEST_MESSAGE]
    assert {mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, mavlink.MAVLINK_MSG_ID_HOME_POSITION} <= set(asked)
    assert "PARAM_REQUEST_LIST" in types(out)
