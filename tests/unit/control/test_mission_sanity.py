"""Mission sanity: a waypoint above the surface or too far from home is refused, by the vehicle at
upload and by ``ruvifist-hil run`` / ``demo`` before flying, with the same words (one decision)."""
from __future__ import annotations

import math

import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.cli import main
from ruvifist_hil.mavlink.heartbeat import VehicleState
from ruvifist_hil.mavlink.message import Peer, Role
from ruvifist_hil.mavlink.mission import MissionService
from ruvifist_hil.mission import sanity
from ruvifist_hil.mission.files import dumps_plan
from ruvifist_hil.mission.geo import DEFAULT_HOME, Home
from ruvifist_hil.mission.items import RALLY, MissionItem, MissionItemError, to_local_ned, waypoint_from_local

GCS = Peer(0, ("127.0.0.1", 40000), Role.GCS, 255, 190)


def wp(seq, n, depth, frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, home=DEFAULT_HOME):
    return waypoint_from_local(seq, n, 0.0, depth, home, frame=frame)


@pytest.mark.parametrize("item, code, words", [
    (wp(3, 5.0, -0.5), mavlink.MAV_MISSION_INVALID_PARAM7, "waypoint 0.50 m above the water surface"),
    (wp(3, 5.0, -2.0, mavlink.MAV_FRAME_LOCAL_NED), mavlink.MAV_MISSION_INVALID_PARAM7, "2.00 m above"),
    (wp(3, 5.0, -1.0, mavlink.MAV_FRAME_GLOBAL_INT), mavlink.MAV_MISSION_INVALID_PARAM7, "1.00 m above"),
    (wp(3, -1200.0, 1.0), mavlink.MAV_MISSION_INVALID_PARAM5_X, "1200 m from home, farther than MIS_MAX_DIST_M = 1000 m"),
    (waypoint_from_local(3, 10.0, 1100.0, 1.0, DEFAULT_HOME), mavlink.MAV_MISSION_INVALID_PARAM6_Y, "1100 m from home"),
    (MissionItem(3, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_CMD_NAV_RALLY_POINT,
                 x=round(DEFAULT_HOME.lat_deg * 1e7), y=round(DEFAULT_HOME.lon_deg * 1e7), z=4.0, mission_type=RALLY),
     mavlink.MAV_MISSION_INVALID_PARAM7, "rally point 4.00 m above the water surface"),
])
def test_what_is_refused_and_with_which_code(item, code, words):
    with pytest.raises(MissionItemError) as info:
        sanity.check_in_area(item, DEFAULT_HOME, 1000.0)
    assert info.value.seq == 3 and info.value.result == code and words in info.value.reason


@pytest.mark.parametrize("item", [
    wp(0, 5.0, 0.0),  # at the surface
    wp(0, 999.0, 250.0),  # deep and just inside the limit
    wp(0, 5.0, 0.0, mavlink.MAV_FRAME_GLOBAL_INT, Home(DEFAULT_HOME.lat_deg, DEFAULT_HOME.lon_deg, 412.5)),
    MissionItem(0, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0.0, 0.5),  # no position
    MissionItem(0, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH),
])
def test_what_passes(item):
    home = Home(DEFAULT_HOME.lat_deg, DEFAULT_HOME.lon_deg, 412.5) if item.frame == mavlink.MAV_FRAME_GLOBAL_INT else DEFAULT_HOME
    sanity.check_in_area(item, home, 1000.0)


def test_a_limit_of_a_few_metres_refuses_the_first_waypoint_beyond_it():
    items = [wp(i, 4.0 * i, 1.0) for i in range(5)]
    err = sanity.first_problem(items, DEFAULT_HOME, 10.0)
    assert (err.seq, err.result) == (3, mavlink.MAV_MISSION_INVALID_PARAM5_X)
    assert sanity.first_problem(items, DEFAULT_HOME, 20.0) is None


@settings(max_examples=400, deadline=None)
@given(lat=st.floats(-89.9, 89.9), lon=st.floats(-180.0, 180.0), max_dist_m=st.floats(1.0, 100000.0),
       r=st.floats(0.0, 1.5), bearing=st.floats(0.0, 2.0 * math.pi), z=st.sampled_from([-0.01, 0.0, 5e-4, 2e-3]))
@example(lat=43.768, lon=11.2531, max_dist_m=1000.0, r=1.001, bearing=math.pi / 4, z=0.0)  # the box's corner
@example(lat=89.9, lon=-170.0, max_dist_m=100000.0, r=0.7, bearing=3 * math.pi / 4, z=0.0)  # box > 360 deg wide
def test_the_area_decides_as_the_distance_in_ned_does(lat, lon, max_dist_m, r, bearing, z):
    """Area.check's shortcut (a degE7 box inside the circle) changes no decision: an item is
    refused exactly when its local NED position is above the surface or outside the circle."""
    home = Home(lat, lon, 0.0)
    north, east = r * math.cos(bearing), r * math.sin(bearing)
    item = MissionItem(0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT, 0.0, 0.5,
                       x=round((lat + math.degrees(north * max_dist_m / home.radii[0])) * 1e7),
                       y=round((lon + math.degrees(east * max_dist_m / home.radii[1])) * 1e7), z=z)
    assume(-90e7 <= item.x <= 90e7 and -180e7 <= item.y <= 180e7)
    n, e, down = to_local_ned(item, home)
    assume(abs(math.hypot(n, e) - max_dist_m) > 1e-9 * max_dist_m)  # not on the circle to rounding
    refused = down < -sanity.SURFACE_TOLERANCE_M or math.hypot(n, e) > max_dist_m
    try:
        sanity.Area(home, max_dist_m).check(item)
    except MissionItemError:
        assert refused
    else:
        assert not refused


def test_a_waypoint_across_the_antimeridian_is_as_far_as_it_is_in_metres():
    home = Home(43.768, 179.9999, 0.0)
    near = MissionItem(0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT, 0.0, 0.5,
                       x=round(43.768e7), y=round(-179.9995e7), z=-1.0)  # ~48 m east, 1 m deep
    sanity.Area(home, 100.0).check(near)
    with pytest.raises(MissionItemError, match="48 m from home"):
        sanity.Area(home, 40.0).check(near)


def _vehicle_says(items) -> str:
    """The STATUSTEXT of the mission service refusing ``items`` (default MIS_MAX_DIST_M)."""
    svc = MissionService(VehicleState(), area=lambda: sanity.Area(DEFAULT_HOME))
    svc.handle(_wire(mavlink.MAVLink_mission_count_message(1, 1, len(items), 0)), GCS, 0.0)
    outs = []
    for it in items:
        outs += svc.handle(_wire(mavlink.MAVLink_mission_item_int_message(
            1, 1, it.seq, it.frame, it.command, 0, 1, it.param1, it.param2, it.param3, it.param4, it.x, it.y,
            it.z, 0)), GCS, 0.0)
    chunks = [o.msg.text for o in outs if o.msg.get_type() == "STATUSTEXT"]  # (50 characters each)
    return "".join(c.decode() if isinstance(c, bytes) else c for c in chunks)


def _wire(msg):
    return mavlink.MAVLink(None, 1, 1).parse_buffer(msg.pack(mavlink.MAVLink(None, 255, 190)))[0]


@pytest.mark.parametrize("command", ["run", "demo"])
@pytest.mark.parametrize("bad", [wp(1, 5.0, -3.0), wp(1, 2000.0, 2.0)])
def test_run_and_demo_refuse_before_flying_with_the_vehicles_words(tmp_path, capsys, command, bad):
    items = [wp(0, 1.0, 1.0), bad, wp(2, 0.0, 1.0)]
    plan = tmp_path / "bad.plan"
    plan.write_text(dumps_plan(items, DEFAULT_HOME))
    rc = main([command, "--mission", str(plan), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    said = _vehicle_says(items)  # "Mission rejected, item 1: ...; previous mission kept"
    assert said.startswith("Mission rejected, item 1: ") and said.endswith("; previous mission kept")
    assert rc == 2 and err == f"ruvifist-hil {command}: {plan}: {said.removesuffix('; previous mission kept')}\n"
    assert "above the water surface" in err or "MIS_MAX_DIST_M = 1000 m" in err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())  # nothing flown


@pytest.mark.parametrize("command", ["run", "demo"])
def test_run_and_demo_refuse_a_rally_point_above_the_water_in_the_vehicles_words(tmp_path, capsys, command):
    import json

    doc = json.loads(dumps_plan([wp(0, 1.0, 1.0), wp(1, 3.0, 1.0)], DEFAULT_HOME))
    doc["rallyPoints"] = {"version": 2, "points": [[DEFAULT_HOME.lat_deg, DEFAULT_HOME.lon_deg, -1.0],
                                                   [DEFAULT_HOME.lat_deg, DEFAULT_HOME.lon_deg, 2.5]]}
    plan = tmp_path / "rally.plan"
    plan.write_text(json.dumps(doc))
    rc = main([command, "--mission", str(plan), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    svc = MissionService(VehicleState(), area=lambda: sanity.Area(DEFAULT_HOME))
    from ruvifist_hil.mission.files import load_plan
    svc.handle(_wire(mavlink.MAVLink_mission_count_message(1, 1, 2, RALLY)), GCS, 0.0)
    outs = []
    for it in load_plan(plan).rally:
        outs += svc.handle(_wire(mavlink.MAVLink_mission_item_int_message(
            1, 1, it.seq, it.frame, it.command, 0, 0, 0, 0, 0, 0, it.x, it.y, it.z, RALLY)), GCS, 0.0)
    said = "".join(o.msg.text for o in outs if o.msg.get_type() == "STATUSTEXT")
    assert said.startswith("Rally points rejected, item 1: rally point 2.50 m above the water surface")
    assert rc == 2 and err == f"ruvifist-hil {command}: {plan}: {said.removesuffix('; previous rally points kept')}\n"


def test_run_says_that_a_plans_fence_and_rally_points_are_not_used_offline(tmp_path, capsys):
    import json

    doc = json.loads(dumps_plan([wp(0, 1.0, 1.0), wp(1, 2.0, 1.0)], DEFAULT_HOME))
    lat, lon = DEFAULT_HOME.lat_deg, DEFAULT_HOME.lon_deg
    doc["geoFence"]["circles"] = [{"inclusion": True, "version": 1, "circle": {"center": [lat, lon], "radius": 50}}]
    plan = tmp_path / "fenced.plan"
    plan.write_text(json.dumps(doc))
    rc = main(["run", "--mission", str(plan), "--out", str(tmp_path / "out"), "--no-plots"])
    out = capsys.readouterr().out
    assert rc == 0
    assert f"{plan}: its geofence (1 items) and rally points (0) are not used offline" in out


def test_the_vehicle_s_area_follows_the_origin_and_mis_max_dist_m():
    """The Autopilot keeps one Area; after a PARAM_SET of MIS_MAX_DIST_M or HOME_LAT, or a
    SET_GPS_GLOBAL_ORIGIN, the next upload is decided with the values now."""
    from ruvifist_hil.mavlink.vehicle import Autopilot

    a = Autopilot()
    far = [wp(0, 1.0, 1.0), wp(1, 600.0, 1.0)]  # 600 m north of the default origin

    def upload(items):
        outs = a.handle(_wire(mavlink.MAVLink_mission_count_message(1, 1, len(items), 0)), GCS, 0.0)
        for it in items:
            outs = a.handle(_wire(mavlink.MAVLink_mission_item_int_message(
                1, 1, it.seq, it.frame, it.command, 0, 1, it.param1, it.param2, it.param3, it.param4,
                it.x, it.y, it.z, 0)), GCS, 0.0)
        return [o.msg.type for o in outs if o.msg.get_type() == "MISSION_ACK"]

    assert upload(far) == [mavlink.MAV_MISSION_ACCEPTED]
    a.params.set("MIS_MAX_DIST_M", 500.0)
    assert upload(far) == [mavlink.MAV_MISSION_INVALID_PARAM5_X]
    a.params.set("MIS_MAX_DIST_M", 1000.0)
    a.params.set("HOME_LAT", DEFAULT_HOME.lat_deg - 0.005)  # the origin ~555 m south: item 1 1155 m away
    assert upload(far) == [mavlink.MAV_MISSION_INVALID_PARAM5_X]
    a.handle(_wire(mavlink.MAVLink_set_gps_global_origin_message(1, round(DEFAULT_HOME.lat_deg * 1e7),
                                                                  round(DEFAULT_HOME.lon_deg * 1e7), 0, 0)), GCS, 0.0)
    assert upload(far) == [mavlink.MAV_MISSION_ACCEPTED]  # the origin back where the items were made
