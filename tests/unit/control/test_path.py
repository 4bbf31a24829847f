"""The path built from mission items: radii, hold times, speed caps, turn angles."""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.geo import DEFAULT_HOME
from ruvifist_hil.control.guidance import path_from_mission, path_from_points
from ruvifist_hil.control.guidance.path import DEFAULT_ACCEPTANCE_M
from ruvifist_hil.mission.items import MissionItem, MissionItemError, waypoint_from_local


def test_items_become_waypoints_with_their_properties():
    items = [
        waypoint_from_local(0, 0.0, 0.0, 2.0, DEFAULT_HOME, 0.0),  # radius 0: the default
        MissionItem(1, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 0.4, -1),
        waypoint_from_local(2, 10.0, 0.0, 2.0, DEFAULT_HOME, 0.3),
        MissionItem(3, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_CMD_NAV_LOITER_TIME, 5.0, 0, 0,
                    math.nan, 100000, 100000, 3.0),
    ]
    path = path_from_mission(items, DEFAULT_HOME)
    assert list(path.seq) == [0, 2, 3]
    assert path.radius_m.tolist() == pytest.approx([DEFAULT_ACCEPTANCE_M, 0.3,
                                                    DEFAULT_ACCEPTANCE_M])
    assert path.hold_s.tolist() == [0.0, 0.0, 5.0]
    assert path.speed_max_mps[0] == math.inf and path.speed_max_mps[1] == 0.4
    assert path.ned[2].tolist() == pytest.approx([10.0, 10.0, 3.0])
    assert path.index_of_seq(1) == 1 and path.index_of_seq(3) == 2 and path.index_of_seq(9) == 3


def test_turn_angles_and_lengths():
    path = path_from_points([[0, 0, 1], [10, 0, 1], [10, 10, 1], [20, 20, 1]])
    assert path.turn_rad.tolist() == pytest.approx([0.0, math.pi / 2, math.pi / 4, 0.0])
    assert path.cumulative_m.tolist() == pytest.approx([0, 10, 20, 20 + 10 * math.sqrt(2)])
    assert path.table().shape == (4, 9)


def test_missions_without_positions_or_with_bad_items_are_refused():
    with pytest.raises(ValueError, match="no position item"):
        path_from_mission([MissionItem(0, mavlink.MAV_FRAME_MISSION,
                                       mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 1, -1)])
    with pytest.raises(MissionItemError, match="mission item 0: command 21"):
        path_from_mission([MissionItem(0, 3, mavlink.MAV_CMD_NAV_LAND)])
