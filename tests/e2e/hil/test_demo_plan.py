"""The demo uploads what a QGC .plan holds: mission, geofence and rally points, as QGC does."""
import json

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.hil_demo import run_demo
from ruvifist_hil.mission.files import Plan, save_plan
from ruvifist_hil.mission.geo import DEFAULT_HOME
from ruvifist_hil.mission.items import MissionItem, waypoint_from_local


def at(seq, n, e, command, p1, mission_type, z=0.0, frame=mavlink.MAV_FRAME_GLOBAL_INT):
    lat, lon, _ = DEFAULT_HOME.to_geodetic(n, e, 0.0)
    return MissionItem(seq, frame, command, p1, 0.0, 0.0, 0.0, round(lat * 1e7), round(lon * 1e7), z,
                       mission_type=mission_type)


def test_the_demo_uploads_the_plans_fence_and_rally_points(tmp_path):
    mission = [waypoint_from_local(0, 0.0, 0.0, 1.0, DEFAULT_HOME, 0.3),
               waypoint_from_local(1, 4.0, 0.0, 1.0, DEFAULT_HOME, 0.3)]
    inc = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    fence = [at(i, n, e, inc, 4.0, mavlink.MAV_MISSION_TYPE_FENCE)
             for i, (n, e) in enumerate(((30, 30), (30, -30), (-30, -30), (-30, 30)))]
    rally = [at(0, 10.0, 5.0, mavlink.MAV_CMD_NAV_RALLY_POINT, 0.0, mavlink.MAV_MISSION_TYPE_RALLY, -1.0,
                mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)]
    plan = tmp_path / "fenced.plan"
    save_plan(Plan(mission, fence, rally, DEFAULT_HOME), plan, DEFAULT_HOME)
    said = []
    result = run_demo(plan, tmp_path / "out", say=said.append)
    assert result.completed, result.metrics
    assert "geofence uploaded: 4 items" in said and "rally points uploaded: 1 item" in said
    state = tmp_path / "out" / "sim_state"
    stored_fence = json.loads((state / "fence.json").read_text())
    stored_rally = json.loads((state / "rally.json").read_text())
    assert len(stored_fence["items"]) == 4 and len(stored_rally["items"]) == 1


def test_a_plan_whose_fence_excludes_the_start_is_refused_in_the_vehicles_words(tmp_path):
    from ruvifist_hil.hil_demo import DemoError

    mission = [waypoint_from_local(0, 0.0, 0.0, 1.0, DEFAULT_HOME, 0.3),
               waypoint_from_local(1, 4.0, 0.0, 1.0, DEFAULT_HOME, 0.3)]
    inc = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    elsewhere = [at(i, n, e, inc, 4.0, mavlink.MAV_MISSION_TYPE_FENCE)  # a fence 100 m north
                 for i, (n, e) in enumerate(((110, 10), (110, -10), (90, -10), (90, 10)))]
    plan = tmp_path / "outside.plan"
    save_plan(Plan(mission, elsewhere, [], DEFAULT_HOME), plan, DEFAULT_HOME)
    said = []
    try:
        run_demo(plan, tmp_path / "out", say=said.append)
    except DemoError as exc:
        text = str(exc)
    else:
        raise AssertionError("the demo flew outside its fence")
    assert text.startswith("arming refused by the vehicle (MAV_RESULT_DENIED): ") and "fence" in text.lower()
