"""Mission sanity and the fence over real loopback sockets, against pymavlink ground stations:
a waypoint above the surface or beyond MIS_MAX_DIST_M is refused with the spec's code and a
STATUSTEXT naming the item and the limit (the old mission kept); a fence the vehicle is outside
of is reported with FENCE_STATUS and STATUSTEXT."""
import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink import persist
from ruvifist_hil.mavlink.client import MissionClient
from ruvifist_hil.mission.geo import DEFAULT_HOME
from ruvifist_hil.mission.items import FENCE, MissionItem, to_local_ned, waypoint_from_local

from tests.support.mavlink import recv


def statustext(conn, starts: str, timeout: float = 10.0) -> str:
    """The whole text of the next STATUSTEXT from the vehicle that starts with ``starts``
    (chunks of 50 characters with one id joined, as the spec splits them)."""
    first = recv(conn, "STATUSTEXT", timeout, condition=lambda m: m.text.startswith(starts))
    text = first.text
    while first.id and len(text) % 50 == 0:
        text += recv(conn, "STATUSTEXT", timeout, condition=lambda m: m.id == first.id).text
    return text


def wp(seq, north, depth):
    return waypoint_from_local(seq, north, 0.0, depth, DEFAULT_HOME)


def bits(items):
    return [persist.item_to_json(i) for i in items]


def test_a_waypoint_above_the_surface_or_beyond_mis_max_dist_m_is_refused_at_upload(sim, connect):
    c = connect(sim.port(0))
    client = MissionClient(c)
    old = [wp(0, 2.0, 1.0), wp(1, 4.0, 1.0)]
    assert client.upload(old) == mavlink.MAV_MISSION_ACCEPTED
    assert client.upload([wp(0, 2.0, 1.0), wp(1, 6.0, -1.5), wp(2, 8.0, 1.0)]) == mavlink.MAV_MISSION_INVALID_PARAM7
    assert statustext(c, "Mission rejected") == (
        "Mission rejected, item 1: waypoint 1.50 m above the water surface (z = 1.5 in frame 6); depth must be "
        ">= 0 m, the surface is NED z = 0; previous mission kept")
    c.mav.param_set_send(1, 1, b"MIS_MAX_DIST_M", 200.0, mavlink.MAV_PARAM_TYPE_REAL32)
    recv(c, "PARAM_VALUE", condition=lambda m: m.param_id == "MIS_MAX_DIST_M" and m.param_value == 200.0)
    assert client.upload([wp(0, 150.0, 1.0), wp(1, 250.0, 1.0)]) == mavlink.MAV_MISSION_INVALID_PARAM5_X
    assert statustext(c, "Mission rejected") == (
        "Mission rejected, item 1: waypoint 250 m from home, farther than MIS_MAX_DIST_M = 200 m; "
        "previous mission kept")
    assert bits(sim.server.autopilot.mission.items) == bits(old)
    assert client.upload([wp(0, 150.0, 1.0), wp(1, 199.0, 1.0)]) == mavlink.MAV_MISSION_ACCEPTED


def test_a_fence_the_vehicle_is_outside_of_is_reported_with_fence_status_and_statustext(sim, connect):
    c = connect(sim.port(0))
    lat0, lon0 = round(DEFAULT_HOME.lat_deg * 1e7), round(DEFAULT_HOME.lon_deg * 1e7)
    north = [(lat0 + 450, lon0 - 300), (lat0 + 450, lon0 + 300), (lat0 + 900, lon0 + 300), (lat0 + 900, lon0 - 300)]
    fence = [MissionItem(i, mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 4.0,
                         x=x, y=y, mission_type=FENCE) for i, (x, y) in enumerate(north)]  # 5-10 m north of home
    assert MissionClient(c).upload(fence, mission_type=FENCE) == mavlink.MAV_MISSION_ACCEPTED
    # in this order: what happened, what the vehicle did (FENCE_ACTION 1 = hold; it is disarmed), the status
    assert statustext(c, "Fence breach") == "Fence breach at 0.0 m N, 0.0 m E of the origin: inclusion polygon of 4 (item 0)"
    assert statustext(c, "Fence action") == "Fence action hold not taken: disarmed (no arming outside the fence)"
    status = recv(c, "FENCE_STATUS")
    assert (status.breach_status, status.breach_count, status.breach_type) == (1, 1, mavlink.FENCE_BREACH_BOUNDARY)
    # ArduPilot's fence pre-arm check: no arming outside the fence while a breach would act
    c.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert statustext(c, "Arming refused").startswith(  # (said before the ACK)
        "Arming refused: outside the fence (inclusion polygon of 4 (item 0)) at 0.0 m N, 0.0 m E of the origin")
    assert recv(c, "COMMAND_ACK", condition=lambda m: m.command == 400).result == mavlink.MAV_RESULT_DENIED
    assert not sim.server.autopilot.state.armed
    got = MissionClient(c).download(mission_type=FENCE)
    assert bits([g._replace(current=0) for g in got]) == bits(fence)


def test_a_plan_with_fence_and_rally_uploads_downloads_and_saves_back(sim, connect, tmp_path):
    import json

    from ruvifist_hil.mission.files import dumps_plan, load_plan, save_plan
    from ruvifist_hil.mission.items import RALLY, same_mission

    lat, lon = DEFAULT_HOME.lat_deg, DEFAULT_HOME.lon_deg
    doc = json.loads(dumps_plan([wp(0, 3.0, 1.0), wp(1, 6.0, 2.0)], DEFAULT_HOME))
    doc["geoFence"]["polygons"] = [{"inclusion": True, "version": 1, "polygon": [
        [lat + 3e-4, lon - 3e-4], [lat + 3e-4, lon + 3e-4], [lat - 3e-4, lon + 3e-4], [lat - 3e-4, lon - 3e-4]]}]
    doc["geoFence"]["circles"] = [{"inclusion": False, "version": 1, "circle": {"center": [lat, lon + 1e-4],
                                                                               "radius": 2.0}}]
    doc["geoFence"]["breachReturn"] = [lat - 1e-4, lon, -1.5]
    doc["rallyPoints"] = {"version": 3, "points": [{"coordinate": [lat, lon, -1.0], "frame": 3},
                                                   {"coordinate": [lat + 1e-4, lon, DEFAULT_HOME.alt_m], "frame": 0}]}
    src = tmp_path / "in.plan"
    src.write_text(json.dumps(doc))
    plan = load_plan(src)
    client = MissionClient(connect(sim.port(0)))
    for items, mtype in ((plan.mission, 0), (plan.fence, FENCE), (plan.rally, RALLY)):
        assert client.upload(items, mission_type=mtype) == mavlink.MAV_MISSION_ACCEPTED
    back = type(plan)(*(client.download(mission_type=t) for t in (0, FENCE, RALLY)), home=plan.home)
    save_plan(back, tmp_path / "out.plan", DEFAULT_HOME)
    again = load_plan(tmp_path / "out.plan")
    for a, b in ((plan.mission, again.mission), (plan.fence, again.fence)):
        assert len(a) and same_mission(a, b)
    assert plan.fence[-1].command == mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT
    # rally points are saved as version 2, relative to home (QGC loads no other): same places
    assert len(again.rally) == len(plan.rally) == 2
    for a, b in zip(plan.rally, again.rally):
        assert to_local_ned(b, DEFAULT_HOME) == pytest.approx(to_local_ned(a, DEFAULT_HOME), abs=0.01)
