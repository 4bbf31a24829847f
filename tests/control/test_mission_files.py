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

MISSIONS = Path(__file__).resolve().parents[2] / "ruvifist_hil" / "mission" / "plans"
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
