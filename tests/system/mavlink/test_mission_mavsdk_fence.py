"""MAVSDK (its C++ core, through the ``mavsdk`` 4.x Python package) uploads and downloads a
geofence and rally points, and its own QGC importer reads a real QGC survey ``.plan`` exactly as
ours does: the items it produces are what the vehicle stores and flies."""
import json
import struct
from pathlib import Path

import pytest
from mavsdk.plugins.geofence import Circle, FenceType, Geofence, GeofenceData, Point, Polygon
from mavsdk.plugins.mission_raw import MissionItem as RawItem, MissionRaw
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.files import loads_plan_file
from ruvifist_hil.mission.geo import DEFAULT_HOME
from ruvifist_hil.mission.items import FENCE, RALLY, MissionItem

SURVEY = Path(__file__).resolve().parents[3] / "tests" / "data" / "plans" / "qgc_survey.plan"
H = DEFAULT_HOME


@pytest.fixture
def vehicle(mavsdk_vehicle):
    """(sim, MAVSDK System of the sim's first ground-station link): tests/support/mavlink.py."""
    return mavsdk_vehicle


def fields(it):
    """An item's MISSION_ITEM_INT fields as the wire carries them (float32 bits, NaN included),
    ``current`` left out (it marks the download's current item, not the mission)."""
    f32 = lambda v: struct.pack("<f", v)  # noqa: E731
    return (it.seq, it.frame, it.command, it.autocontinue, f32(it.param1), f32(it.param2), f32(it.param3),
            f32(it.param4), it.x, it.y, f32(it.z), it.mission_type)


def test_mavsdk_geofence_upload_is_stored_and_comes_back(vehicle):
    sim, system = vehicle
    square = [Point(H.lat_deg + dn, H.lon_deg + de) for dn, de in ((2e-4, -3e-4), (2e-4, 3e-4), (-2e-4, 3e-4),
                                                                    (-2e-4, -3e-4))]
    keep_out = Circle(Point(H.lat_deg, H.lon_deg + 1e-4), 4.0, FenceType.EXCLUSION)
    Geofence(system).upload_geofence(GeofenceData([Polygon(square, FenceType.INCLUSION)], [keep_out]))
    fence = sim.server.autopilot.mission.fence_items
    assert [(i.command, i.param1, i.mission_type) for i in fence] == [
        (mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 4.0, FENCE)] * 4 + [
        (mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 4.0, FENCE)]
    assert (fence[1].x, fence[1].y) == (round((H.lat_deg + 2e-4) * 1e7), round((H.lon_deg + 3e-4) * 1e7))
    back = MissionRaw(system).download_geofence()
    assert [fields(b) for b in back] == [fields(i) for i in fence]
    data = Geofence(system).download_geofence()
    got = [c for p in data.polygons[0].points for c in (p.latitude_deg, p.longitude_deg)]
    assert got == pytest.approx([c for p in square for c in (p.latitude_deg, p.longitude_deg)], abs=1e-7)
    assert (data.circles[0].radius, data.circles[0].fence_type) == (4.0, FenceType.EXCLUSION)


def test_mavsdk_rally_points_upload_and_download(vehicle):
    sim, system = vehicle
    raw = MissionRaw(system)
    points = [RawItem(i, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_RALLY_POINT, 0, 1,
                      0.0, 0.0, 0.0, 0.0, round((H.lat_deg + 1e-4 * i) * 1e7), round(H.lon_deg * 1e7), -1.5 * i,
                      RALLY) for i in range(3)]
    raw.upload_rally_points(points)
    assert [fields(i) for i in sim.server.autopilot.mission.rally_items] == [fields(p) for p in points]
    assert [fields(b) for b in raw.download_rallypoints()] == [fields(p) for p in points]
    assert sim.server.autopilot.mission.items == ()  # the mission is another store


def _underwater_survey() -> str:
    """QGC's survey .plan (tests/control/plans/README.md) 5 m under water instead of 50 m above
    (the sim refuses a waypoint above the surface), with a fence around it and two rally points."""
    doc = json.loads(SURVEY.read_text())
    for it in doc["mission"]["items"][1]["TransectStyleComplexItem"]["Items"]:
        if it["command"] == mavlink.MAV_CMD_NAV_WAYPOINT:
            it["params"][6] = -5.0
    lat, lon, _ = doc["mission"]["plannedHomePosition"]
    doc["geoFence"]["polygons"] = [{"inclusion": True, "version": 1, "polygon": [
        [lat + 1e-3, lon - 1e-3], [lat + 1e-3, lon + 2e-3], [lat - 1e-3, lon + 2e-3], [lat - 1e-3, lon - 1e-3]]}]
    doc["geoFence"]["circles"] = [{"inclusion": False, "version": 1, "circle": {"center": [lat, lon + 5e-4],
                                                                               "radius": 2.5}}]
    doc["rallyPoints"]["points"] = [[lat, lon, -1.0], [lat + 2e-4, lon + 1e-3, 0.0]]
    return json.dumps(doc)


def test_a_qgc_survey_is_read_as_mavsdk_reads_it_and_flown_item_for_item(vehicle):
    from ruvifist_hil.offline import run_offline

    sim, system = vehicle
    text = _underwater_survey()
    raw = MissionRaw(system)
    imported = raw.import_qgroundcontrol_mission_from_string(text)
    ours = loads_plan_file(text, "survey.plan")
    # MAVSDK puts a home item first for ArduPilot only; this vehicle reports MAV_AUTOPILOT_GENERIC
    assert [fields(i) for i in imported.mission_items] == [fields(i) for i in ours.mission]
    assert [fields(i) for i in imported.geofence_items] == [fields(i) for i in ours.fence]
    assert [fields(i) for i in imported.rally_items] == [fields(i) for i in ours.rally]
    ap = sim.server.autopilot

    def set_home():  # the plan's home becomes the vehicle's (as the demo does), on the sim's thread
        ap.params.set("HOME_LAT", ours.home.lat_deg)
        ap.params.set("HOME_LON", ours.home.lon_deg)

    sim.call(set_home)
    raw.upload_mission(imported.mission_items)
    raw.upload_geofence(imported.geofence_items)
    raw.upload_rally_points(imported.rally_items)
    items, fence, rally = sim.call(lambda: (list(ap.mission.items), list(ap.mission.fence_items),
                                            list(ap.mission.rally_items)))
    assert [fields(i) for i in items] == [fields(i) for i in imported.mission_items]
    assert [fields(i) for i in fence] == [fields(i) for i in imported.geofence_items]
    assert [fields(i) for i in rally] == [fields(i) for i in imported.rally_items]
    # fly what the vehicle stored (offline: the same controller and plant as the HIL run)
    stored = [MissionItem(*(getattr(i, f) for f in MissionItem._fields)) for i in items]
    result = run_offline(stored, ours.home)
    waypoints = [i.seq for i in imported.mission_items if i.command == mavlink.MAV_CMD_NAV_WAYPOINT]
    assert result.metrics["completed"], result.metrics["stop_reason"]
    assert [w["seq"] for w in result.metrics["waypoints_reached"]] == waypoints == [1, 3, 5, 6, 7, 8, 10, 11]
