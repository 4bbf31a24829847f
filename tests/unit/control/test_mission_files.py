"""Mission files: .plan and QGC WPL 110 load/save, the four missions, clear errors."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.geo import DEFAULT_HOME, Home
from ruvifist_hil.control.guidance import path_from_mission
from ruvifist_hil.mission.files import (MissionFileError, dumps_plan, dumps_wpl, load_mission,
                                        load_mission_with_home, loads_plan, loads_wpl,
                                        save_mission)
from ruvifist_hil.mission.items import MissionItem, waypoint_from_local

MISSIONS = Path(__file__).resolve().parents[3] / "ruvifist_hil" / "mission" / "plans"
HOME = Home(43.7680, 11.2531, 0.0)


def sample_items():
    return [
        waypoint_from_local(0, 0.0, 0.0, 2.0, HOME, 0.2),
        MissionItem(1, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0.0, 0.4, -1.0),
        waypoint_from_local(1 + 1, 10.0, 5.0, 2.5, HOME, 0.3),
        MissionItem(3, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_CMD_NAV_LOITER_TIME, 5.0, 0.0,
                    0.4, math.nan, 123456, -78901, 1.5),
    ]


def same(a: MissionItem, b: MissionItem) -> bool:
    fa, fb = a._asdict(), b._asdict()
    return all((isinstance(v, float) and math.isnan(v) and math.isnan(fb[k])) or v == fb[k]
               for k, v in fa.items())


def test_plan_round_trip_keeps_every_item_bit_exact():
    items = sample_items()
    back, home = loads_plan(dumps_plan(items, HOME))
    assert home == HOME
    assert len(back) == len(items)
    assert all(same(a, b) for a, b in zip(items, back))


def test_wpl_round_trip_keeps_every_item_bit_exact(tmp_path):
    items = sample_items()
    path = tmp_path / "m.waypoints"
    save_mission(items, path, HOME)
    assert path.read_text().startswith("QGC WPL 110\n")
    back, home = load_mission_with_home(path)
    assert home is None
    assert all(same(a, b) for a, b in zip(items, back))


def test_plan_in_qgc_layout_with_float_degrees():
    doc = json.loads(dumps_plan(sample_items(), HOME))
    item = doc["mission"]["items"][2]
    assert item["type"] == "SimpleItem" and item["command"] == 16
    assert item["params"][3] is None  # yaw NaN is written as null, as QGC does
    lat, lon = item["params"][4:6]
    n, e, _ = HOME.to_ned(lat, lon, 0.0)
    assert (n, e) == pytest.approx((10.0, 5.0), abs=0.01)


@pytest.mark.parametrize("name, n_wp, end", [
    ("straight", 2, (10.0, 10.0)), ("l_shape", 3, (10.0, 10.0)),
    ("curve", 21, (13.0, -5.0)), ("s_path", 21, (20.0, 5.0)),
])
def test_the_four_thesis_missions_load(name, n_wp, end):
    items, home = load_mission_with_home(MISSIONS / f"{name}.plan")
    assert home == DEFAULT_HOME
    path = path_from_mission(items, home)
    assert len(path) == n_wp
    assert tuple(path.ned[0]) == pytest.approx((0.0, 0.0, 2.0), abs=0.01)
    assert tuple(path.ned[-1, :2]) == pytest.approx(end, abs=0.01)


def _plan_with(item: dict) -> str:
    return json.dumps({"fileType": "Plan", "mission": {"items": [
        {"type": "SimpleItem", "command": 16, "frame": 3,
         "params": [0, 0.2, 0, None, 43.768, 11.2531, -2.0]}, item]}})


BAD_PLANS = [
    ({"type": "SimpleItem", "command": 999, "frame": 3,
      "params": [0, 0, 0, 0, 43.7, 11.2, -2]}, "item 1: command 999 is not supported"),
    ({"type": "SimpleItem", "command": 16, "frame": 3,
      "params": [0, 0.2, 0, None, None, 11.2, -2]}, "item 1: latitude/x must be a finite"),
    ({"type": "SimpleItem", "command": 16, "frame": 3,
      "params": [0, 0.2, 0, None, 43.7, 11.2, float("nan")]}, "item 1: altitude/depth nan"),
    ({"type": "ComplexItem", "complexItemType": "survey"}, "item 1: survey without TransectStyleComplexItem.Items"),
    ({"type": "ComplexItem", "complexItemType": "StructureScan", "version": 3},
     "item 1: a StructureScan: QGC does not store its mission items"),
    ({"type": "ComplexItem", "complexItemType": "CorridorScan", "TransectStyleComplexItem": {"Items": [
        {"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0, None, None, 11.2, -2]}]}},
     "item 1: CorridorScan item 0: latitude/x must be a finite"),
    ({"type": "Fancy"}, "item 1: item type 'Fancy' is not SimpleItem or ComplexItem"),
    ({"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0.2]},
     "item 1: params must be a list of 7"),
    ({"type": "SimpleItem", "command": 16, "frame": 3,
      "params": [0, -1, 0, None, 43.7, 11.2, -2]}, "item 1: acceptance radius -1"),
    ({"type": "SimpleItem", "command": "16", "frame": 3,
      "params": [0, 0.2, 0, None, 43.7, 11.2, -2]}, "item 1: command must be an integer"),
]


@pytest.mark.parametrize("item, message", BAD_PLANS)
def test_bad_plan_items_are_named(item, message):
    with pytest.raises(MissionFileError, match=message.replace("(", r"\(")) as info:
        loads_plan(_plan_with(item), "bad.plan")
    assert info.value.item == 1
    assert str(info.value).startswith("bad.plan: item 1: ")


def test_bad_json_and_wrong_documents(tmp_path):
    path = tmp_path / "broken.plan"
    path.write_text('{"fileType": "Plan", "mission": {"items": [}')
    with pytest.raises(MissionFileError, match=r"broken.plan: not valid JSON \(.* line 1"):
        load_mission(path)
    with pytest.raises(MissionFileError, match="expected a QGroundControl plan"):
        loads_plan("[1, 2]")
    with pytest.raises(MissionFileError, match="cannot read"):
        load_mission(tmp_path / "missing.plan")


def test_bad_wpl_lines_are_named():
    good = "0\t1\t3\t16\t0\t0.2\t0\t0\t43.768\t11.2531\t-2\t1"
    with pytest.raises(MissionFileError, match="first line must be 'QGC WPL 110'"):
        loads_wpl("QGC WPL 120\n" + good)
    with pytest.raises(MissionFileError, match="item 1: line 3: expected 12 fields"):
        loads_wpl(f"QGC WPL 110\n{good}\n1\t0\t3\t16\t0\n")
    with pytest.raises(MissionFileError, match="item 1: line 3: latitude/x must be a finite"):
        loads_wpl(f"QGC WPL 110\n{good}\n1\t0\t3\t16\t0\t0.2\t0\t0\tnan\t11.2\t-2\t1\n")
    with pytest.raises(MissionFileError, match="item 1: command 1234 is not supported"):
        loads_wpl(f"QGC WPL 110\n{good}\n1\t0\t3\t1234\t0\t0.2\t0\t0\t43.7\t11.2\t-2\t1\n")
    with pytest.raises(MissionFileError, match="item 1: line 3: sequence number 5, expected 1"):
        loads_wpl(f"QGC WPL 110\n{good}\n5\t0\t3\t16\t0\t0.2\t0\t0\t43.7\t11.2\t-2\t1\n")


def test_dumps_wpl_writes_all_digits():
    text = dumps_wpl([waypoint_from_local(0, 3.0, 4.0, 1.0, HOME, 0.2)])
    assert "QGC WPL 110" in text
    lat = float(text.splitlines()[1].split("\t")[8])
    assert round(lat * 1e7) == waypoint_from_local(0, 3.0, 4.0, 1.0, HOME, 0.2).x


# ------------------------------------------------------------------ fence, rally, complex items
from ruvifist_hil.mission.files import load_plan, loads_plan_file, save_plan  # noqa: E402
from ruvifist_hil.mission.items import FENCE, RALLY, same_mission, to_local_ned  # noqa: E402

PLANS = Path(__file__).resolve().parents[3] / "tests" / "data" / "plans"


def _geo_plan() -> dict:
    doc = json.loads(dumps_plan(sample_items(), HOME))
    doc["geoFence"] = {"version": 2, "polygons": [
        {"inclusion": True, "version": 1, "polygon": [[43.7690, 11.2520], [43.7690, 11.2545], [43.7670, 11.2545],
                                                      [43.7670, 11.2520]]},
        {"inclusion": False, "version": 1, "polygon": [[43.7681, 11.2532], [43.7681, 11.2534], [43.7679, 11.2533]]}],
        "circles": [{"inclusion": False, "version": 1, "circle": {"center": [43.7685, 11.2525], "radius": 7.5}}]}
    doc["rallyPoints"] = {"version": 2, "points": [[43.7682, 11.2531, -2.0], [43.7678, 11.2535, 0.0]]}
    return doc


def test_a_plan_with_geofence_and_rally_points_loads_as_fence_and_rally_items_and_saves_back(tmp_path):
    plan = loads_plan_file(json.dumps(_geo_plan()), "geo.plan")
    assert [it.command for it in plan.fence] == [5001] * 4 + [5002] * 3 + [5004]
    assert [it.param1 for it in plan.fence] == [4.0] * 4 + [3.0] * 3 + [7.5]
    assert {it.mission_type for it in plan.fence} == {FENCE} and [it.seq for it in plan.fence] == list(range(8))
    assert (plan.fence[0].x, plan.fence[0].y, plan.fence[0].frame) == (437690000, 112520000, mavlink.MAV_FRAME_GLOBAL)
    assert [(it.command, it.frame, it.x, it.y, it.z, it.mission_type) for it in plan.rally] == [
        (5100, 3, 437682000, 112531000, -2.0, RALLY), (5100, 3, 437678000, 112535000, 0.0, RALLY)]
    save_plan(plan, tmp_path / "back.plan", HOME)
    again = load_plan(tmp_path / "back.plan")
    for a, b in ((plan.mission, again.mission), (plan.fence, again.fence), (plan.rally, again.rally)):
        assert same_mission(a, b)
    doc = json.loads((tmp_path / "back.plan").read_text())
    assert doc["geoFence"]["polygons"][1] == {"inclusion": False, "version": 1, "polygon": [
        [43.7681, 11.2532], [43.7681, 11.2534], [43.7679, 11.2533]]}
    assert doc["rallyPoints"] == {"version": 2, "points": [[43.7682, 11.2531, -2.0], [43.7678, 11.2535, 0.0]]}


def test_the_fence_return_point_of_a_plan_loads_as_qgc_uploads_it_and_saves_back(tmp_path):
    doc = _geo_plan()
    doc["geoFence"]["breachReturn"] = [43.7683, 11.2529, -2.5]  # QGC's GeoFenceController key
    plan = loads_plan_file(json.dumps(doc), "geo.plan")
    ret = plan.fence[-1]  # QGC's GeoFenceManager sends it last, relative altitude
    assert (ret.command, ret.frame, ret.x, ret.y, ret.z, ret.seq) == (
        mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, 437683000, 112529000, -2.5, 8)
    save_plan(plan, tmp_path / "back.plan", HOME)
    assert json.loads((tmp_path / "back.plan").read_text())["geoFence"]["breachReturn"] == [43.7683, 11.2529, -2.5]
    assert same_mission(load_plan(tmp_path / "back.plan").fence, plan.fence)


def test_rally_points_of_every_frame_are_saved_as_version_2_relative_to_home_at_the_same_place(tmp_path):
    home = Home(43.7680, 11.2531, 12.5)  # an AMSL home: absolute altitudes differ from relative ones
    rel = MissionItem(0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_RALLY_POINT,
                      x=437682000, y=112531000, z=-2.0, mission_type=RALLY)
    points = [rel, rel._replace(seq=1, frame=mavlink.MAV_FRAME_GLOBAL, z=home.alt_m - 3.0),
              rel._replace(seq=2, frame=mavlink.MAV_FRAME_GLOBAL_INT, z=home.alt_m - 1.0),
              rel._replace(seq=3, frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT),
              MissionItem(4, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_CMD_NAV_RALLY_POINT, x=10000, y=20000, z=1.0,
                          mission_type=RALLY)]  # 1 m N, 2 m E, 1 m deep
    text = dumps_plan(sample_items(), home, rally=points)
    saved = json.loads(text)["rallyPoints"]
    assert saved["version"] == 2  # QGC's RallyPointController loads version 2 only; MAVSDK 4.1 refuses 3
    assert [p[2] for p in saved["points"]] == [-2.0, -3.0, -1.0, -2.0, -1.0]
    back = loads_plan_file(text).rally
    for a, b in zip(points, back):
        assert to_local_ned(b, home) == pytest.approx(to_local_ned(a, home), abs=0.01)  # degE7 is ~1 cm


def test_rally_version_3_objects_and_a_home_centred_circle_load():
    doc = _geo_plan()
    doc["rallyPoints"] = {"version": 3, "points": [{"coordinate": [43.7682, 11.2531, -3.0], "frame": 0}]}
    doc["geoFence"]["circles"] = [{"version": 2, "homeCentered": True, "inclusion": True,
                                   "circle": {"center": [0, 0], "radius": 40}}]
    plan = loads_plan_file(json.dumps(doc))
    assert [(it.frame, it.z) for it in plan.rally] == [(mavlink.MAV_FRAME_GLOBAL, -3.0)]
    circle = plan.fence[-1]
    assert (circle.command, circle.param1, circle.x, circle.y) == (5003, 40.0, round(HOME.lat_deg * 1e7),
                                                                   round(HOME.lon_deg * 1e7))
    doc["rallyPoints"]["points"][0]["frame"] = 10
    with pytest.raises(MissionFileError, match="rally point 0: frame 10 is not supported"):
        loads_plan_file(json.dumps(doc))


@pytest.mark.parametrize("change, message", [
    (lambda d: d["geoFence"]["polygons"][0].update(polygon=[[43.7, 11.2], [43.8, 11.2]]),
     "geoFence polygon 0: expected \"polygon\": \\[\\[lat, lon\\], ...\\] of 3 or more points"),
    (lambda d: d["geoFence"]["circles"][0]["circle"].update(radius=-1), "geoFence circle 0: .*radius .* must be a number > 0"),
    (lambda d: d["geoFence"].update(version=7), '"geoFence" must be an object with "version" 1 or 2'),
    (lambda d: d["rallyPoints"]["points"].append([43.7, 11.2]), "rally point 2: expected \\[latitude, longitude"),
    (lambda d: d["geoFence"]["polygons"][1].update(inclusion="false"),  # a string is not false
     'geoFence polygon 1: "inclusion" must be true or false, got \'false\''),
    (lambda d: d["geoFence"]["circles"][0].update(homeCentered=1), 'geoFence circle 0: "homeCentered" must be true or'),
    (lambda d: d["geoFence"].update(polygons="x"), 'geoFence "polygons" must be a list, got \'x\''),
    (lambda d: d["rallyPoints"].update(points="abc"), 'rallyPoints "points" must be a list'),
    (lambda d: d["geoFence"]["polygons"][1].update(polygon=[[43.7681, 11.2532]] * 3),
     "fence item 4: polygon of 3 vertices starting here encloses no area"),
])
def test_bad_fence_and_rally_entries_are_named(change, message):
    doc = _geo_plan()
    change(doc)
    with pytest.raises(MissionFileError, match=message):
        loads_plan_file(json.dumps(doc), "geo.plan")


def test_a_qgc_survey_is_expanded_into_the_items_qgc_stored_and_a_structure_scan_refused():
    plan = load_plan(PLANS / "qgc_survey.plan")
    raw = json.loads((PLANS / "qgc_survey.plan").read_text())["mission"]["items"]
    stored = raw[1]["TransectStyleComplexItem"]["Items"]
    assert len(plan.mission) == 1 + len(stored) == 13
    assert [it.command for it in plan.mission[1:]] == [s["command"] for s in stored]
    assert [it.seq for it in plan.mission] == list(range(13))
    first = plan.mission[1]
    assert (first.x, first.y, first.z) == (round(stored[0]["params"][4] * 1e7), round(stored[0]["params"][5] * 1e7), 50.0)
    assert math.isnan(plan.mission[0].z) and plan.mission[0].x == 0  # SET_CAMERA_MODE's nulls, as MAVSDK reads them
    with pytest.raises(MissionFileError, match="item 1: a StructureScan: QGC does not store its mission items"):
        load_plan(PLANS / "qgc_structure_scan.plan")


def test_return_to_launch_is_home_at_the_surface_and_the_items_after_it_are_flown():
    # ArduSub: do_RTL() = auto_wp_start(home), home at the surface; verify_RTL() = reached; go on
    rtl = MissionItem(2, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    items = [waypoint_from_local(0, 10.0, 5.0, 3.0, HOME), MissionItem(1, 2, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 0.4),
             rtl, waypoint_from_local(3, 30.0, 5.0, 3.0, HOME)]
    path = path_from_mission(items, HOME)
    assert path.seq.tolist() == [0, 2, 3]
    assert path.ned[1].tolist() == [0.0, 0.0, 0.0]
    assert path.ned[2] == pytest.approx(path_from_mission(items[3:], HOME).ned[0])
    assert path.speed_max_mps.tolist() == [math.inf, pytest.approx(0.4), pytest.approx(0.4)]
    back, _ = loads_plan(dumps_plan(items, HOME))
    assert same_mission(back, items)


def test_a_home_circle_is_saved_as_a_circle_on_the_plan_home():
    home_circle = MissionItem(0, mavlink.MAV_FRAME_GLOBAL, 5005, 25.0, mission_type=FENCE)  # MAVProxy addhomecircle
    doc = json.loads(dumps_plan(sample_items(), HOME, fence=[home_circle]))
    assert doc["geoFence"]["circles"] == [{"circle": {"center": [HOME.lat_deg, HOME.lon_deg], "radius": 25.0},
                                           "inclusion": True, "version": 1}]
