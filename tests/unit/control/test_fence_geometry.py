"""Fence geometry and the breach monitor (sans-IO): ArduPilot's rule - inside every inclusion
zone, outside every exclusion zone - on polygons (concave too) and circles around a home."""
import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.fence import Fence, FenceAction, FenceMonitor, check_fence
from ruvifist_hil.mission.geo import Home
from ruvifist_hil.mission.items import FENCE, MissionItem, MissionItemError

HOME = Home(-35.3632, 149.1652, 584.0)  # southern and eastern hemisphere: signs matter
INC, EXC = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
C_INC, C_EXC = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION


def polygon(points, command=INC, first=0):
    out = []
    for i, (n, e) in enumerate(points):
        lat, lon, _ = HOME.to_geodetic(n, e, 0.0)
        out.append(MissionItem(first + i, mavlink.MAV_FRAME_GLOBAL, command, float(len(points)), x=round(lat * 1e7),
                               y=round(lon * 1e7), mission_type=FENCE))
    return out


def circle(n, e, r, command, seq):
    lat, lon, _ = HOME.to_geodetic(n, e, 0.0)
    return MissionItem(seq, mavlink.MAV_FRAME_GLOBAL, command, r, x=round(lat * 1e7), y=round(lon * 1e7),
                       mission_type=FENCE)


# an L-shaped (concave) inclusion: 0..40 m north by 0..10 m east, plus 0..10 north by 10..30 east
L_SHAPE = [(0, 0), (40, 0), (40, 10), (10, 10), (10, 30), (0, 30)]


@pytest.mark.parametrize("n, e, inside", [
    (5, 5, True), (35, 5, True), (5, 25, True),  # in each arm
    (30, 20, False),  # in the notch of the L
    (-1, 5, False), (5, 31, False), (41, 5, False),
])
def test_a_concave_polygon(n, e, inside):
    fence = Fence.from_items(polygon(L_SHAPE), HOME)
    assert (fence.violated(n, e) is None) == inside


def test_inside_every_inclusion_and_outside_every_exclusion():
    items = polygon(L_SHAPE) + [circle(5, 5, 8.0, C_INC, 6), circle(3, 3, 1.0, C_EXC, 7)]
    fence = Fence.from_items(items, HOME)
    assert fence.violated(6, 6) is None
    assert fence.violated(35, 5).describe() == "inclusion circle of 8 m (item 6)"  # in the L, outside the circle
    assert fence.violated(3.2, 3.1).describe() == "exclusion circle of 1 m (item 7)"
    assert fence.violated(5, 25).describe() == "inclusion circle of 8 m (item 6)"


def test_the_monitor_counts_breaches_and_fills_fence_status():
    mon = FenceMonitor(Fence.from_items(polygon([(0, 0), (10, 0), (10, 10), (0, 10)]), HOME))
    assert mon.update(5, 5, 100) is None  # inside from the start: no event
    ev = mon.update(12, 5, 200)
    assert ev.breached and ev.zone.first_seq == 0
    assert mon.update(13, 5, 300) is None
    assert mon.status_fields(FenceAction.HOLD) == (1, 1, mavlink.FENCE_BREACH_BOUNDARY, 200,
                                                   mavlink.FENCE_MITIGATE_UNKNOWN)
    assert not mon.update(5, 5, 400).breached
    mon.update(-1, 5, 500)
    assert mon.status_fields(FenceAction.REPORT) == (1, 2, mavlink.FENCE_BREACH_BOUNDARY, 500,
                                                     mavlink.FENCE_MITIGATE_NONE)


@pytest.mark.parametrize("items, seq, words", [
    (polygon(L_SHAPE)[:5], 0, "polygon of 6 vertices (param1) starting here has 5"),
    (polygon(L_SHAPE)[:3] + polygon(L_SHAPE, EXC, 3)[3:], 0, "has 3 consecutive vertices of its kind"),
    ([circle(0, 0, 3, C_INC, 0)] + polygon(L_SHAPE[:3], first=1)[:2], 1, "polygon of 3 vertices"),
])
def test_a_polygon_that_does_not_add_up_is_refused_naming_its_first_item(items, seq, words):
    with pytest.raises(MissionItemError) as info:
        check_fence(items)
    assert (info.value.seq, info.value.result) == (seq, mavlink.MAV_MISSION_INVALID_PARAM1)
    assert words in info.value.reason


def test_inclusion_groups_the_point_must_be_inside_every_zone_of_one_group():
    """common.xml param2 of the inclusion items: inside ALL zones of a group, in at least one group."""
    north = [v._replace(param2=1.0) for v in polygon([(10, -10), (30, -10), (30, 10), (10, 10)])]
    south = [v._replace(param2=2.0) for v in polygon([(-30, -10), (-10, -10), (-10, 10), (-30, 10)], first=4)]
    wide = circle(0, 0, 25, C_INC, 8)._replace(param2=2.0)  # group 2 also needs this circle
    check_fence(north + south + [wide])
    fence = Fence.from_items(north + south + [wide], HOME)
    assert fence.violated(20, 0) is None  # group 1 holds it
    assert fence.violated(-20, 0) is None  # group 2: in its square and its circle
    assert fence.violated(0, 0).first_seq == 0  # between the squares: in no group
    assert fence.violated(-20, 9.9) is None and fence.violated(-24, 9.9) is not None  # out of group 2's circle
    same = Fence.from_items(polygon([(10, -10), (30, -10), (30, 10), (10, 10)]) + polygon(
        [(-30, -10), (-10, -10), (-10, 10), (-30, 10)], first=4), HOME)
    assert same.violated(20, 0).first_seq == 4  # one group (0): inside every zone, as ArduPilot


def test_a_polygon_with_vertices_in_two_inclusion_groups_is_refused():
    square = polygon([(10, -10), (30, -10), (30, 10), (10, 10)])
    square[2] = square[2]._replace(param2=1.0)
    with pytest.raises(MissionItemError) as info:
        check_fence(square)
    assert info.value.result == mavlink.MAV_MISSION_INVALID_PARAM2 and info.value.seq == 0
