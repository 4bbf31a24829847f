"""Fence and rally through the mission protocol, mission sanity at upload, the fence enforced:
sans-IO with injected time (the vehicle's decisions; real clients are in test_mission_clients.py)."""
import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink import persist
from ruvifist_hil.mavlink.heartbeat import CustomMode, VehicleState
from ruvifist_hil.mavlink.mission import MissionService
from ruvifist_hil.mavlink.vehicle import Autopilot
from ruvifist_hil.mission.geo import DEFAULT_HOME
from ruvifist_hil.mission.items import FENCE, RALLY, MissionItem, waypoint_from_local
from ruvifist_hil.mission.sanity import Area

from tests.support.mavlink import gcs_peer, of_type, texts, wire

A = gcs_peer(0)
INC, EXC = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRCLE_EXC = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION


def at(seq, n, e, command=INC, p1=4.0, mtype=FENCE, z=0.0, frame=mavlink.MAV_FRAME_GLOBAL_INT):
    """A fence (or rally) item at north/east metres of the default home."""
    lat, lon, _ = DEFAULT_HOME.to_geodetic(n, e, 0.0)
    return MissionItem(seq, frame, command, p1, 0.0, 0.0, 0.0, round(lat * 1e7), round(lon * 1e7), z,
                       mission_type=mtype)


def square(half=20.0, first=0, command=INC):
    return [at(first + i, n, e, command) for i, (n, e) in
            enumerate(((half, half), (half, -half), (-half, -half), (-half, half)))]


def rally(seq, n, e, alt=-1.0):
    return at(seq, n, e, mavlink.MAV_CMD_NAV_RALLY_POINT, 0.0, RALLY, alt, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


def send(svc, items, mtype, peer=A, t=0.0):
    """Upload ``items`` of ``mtype``; returns the messages of the last step."""
    outs = svc.handle(wire(mavlink.MAVLink_mission_count_message(1, 1, len(items), mtype)), peer, t)
    for it in items:
        reqs = [m for m in of_type(outs, "MISSION_REQUEST_INT")]
        if not reqs:
            return outs
        assert (reqs[0].seq, reqs[0].mission_type) == (it.seq, mtype)
        outs = svc.handle(wire(mavlink.MAVLink_mission_item_int_message(
            1, 1, it.seq, it.frame, it.command, 0, 1, it.param1, it.param2, it.param3, it.param4,
            it.x, it.y, it.z, it.mission_type)), peer, t)
    return outs


def download(svc, mtype, peer=A):
    outs = svc.handle(wire(mavlink.MAVLink_mission_request_list_message(1, 1, mtype)), peer, 0.0)
    [count] = of_type(outs, "MISSION_COUNT")
    assert count.mission_type == mtype
    got = []
    for seq in range(count.count):
        [m] = of_type(svc.handle(wire(mavlink.MAVLink_mission_request_int_message(1, 1, seq, mtype)), peer, 0.0),
                      "MISSION_ITEM_INT")
        m = m.message()  # (a Prepacked: its fields as the ground station decodes them)
        got.append(MissionItem(m.seq, m.frame, m.command, m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z,
                               0, m.autocontinue, m.mission_type))
    return got


def acks(outs):
    return [(m.type, m.mission_type) for m in of_type(outs, "MISSION_ACK")]


def bits(items):
    return [persist.item_to_json(i._replace(current=0)) for i in items]


@pytest.fixture
def svc(tmp_path):
    return MissionService(VehicleState(), capacity=lambda: 100, path=tmp_path / "mission.json",
                          area=lambda: Area(DEFAULT_HOME, 1000.0))


def test_fence_and_rally_are_stores_of_their_own_persisted_and_downloaded_bit_exact(svc, tmp_path):
    mission = [waypoint_from_local(0, 5.0, 0.0, 2.0, DEFAULT_HOME)]
    fence = square() + [at(4, 0.0, 0.0, CIRCLE_EXC, 3.0)]
    points = [rally(0, 10.0, 10.0), rally(1, -10.0, 5.0, 0.0)]
    assert acks(send(svc, mission, 0)) == [(mavlink.MAV_MISSION_ACCEPTED, 0)]
    assert acks(send(svc, fence, FENCE)) == [(mavlink.MAV_MISSION_ACCEPTED, FENCE)]
    assert acks(send(svc, points, RALLY)) == [(mavlink.MAV_MISSION_ACCEPTED, RALLY)]
    assert bits(download(svc, FENCE)) == bits(fence) and bits(download(svc, RALLY)) == bits(points)
    assert bits(download(svc, 0)) == bits(mission)
    again = MissionService(VehicleState(), path=tmp_path / "mission.json")  # a restart
    assert (bits(again.fence_items), bits(again.rally_items), bits(again.items)) == (bits(fence), bits(points),
                                                                                     bits(mission))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fence.json", "mission.json", "rally.json"]


def test_a_half_finished_or_bad_fence_upload_keeps_the_old_fence(svc):
    old = square()
    send(svc, old, FENCE)
    svc.handle(wire(mavlink.MAVLink_mission_count_message(1, 1, 4, FENCE)), A, 1.0)
    for t in (1.3, 1.6, 1.9, 2.2, 2.5, 2.8):  # no item comes: the spec's 5 retries, then cancelled
        outs = svc.poll(t)
    assert acks(outs) == [(mavlink.MAV_MISSION_OPERATION_CANCELLED, FENCE)]
    assert "previous fence kept" in texts(outs)[0]
    # a polygon of 4 vertices with only 3 sent: refused at the last item, naming the polygon
    outs = send(svc, square(10.0)[:3] + [at(3, 0.0, 0.0, CIRCLE_EXC, 2.0)], FENCE, t=3.0)
    assert acks(outs) == [(mavlink.MAV_MISSION_INVALID_PARAM1, FENCE)]
    assert texts(outs) == ["Fence rejected, item 0: polygon of 4 vertices (param1) starting here has 3 "
                           "consecutive vertices of its kind; previous fence kept"]
    # a circle with no radius, a vertex count < 3, a mission command in the fence
    for bad, code in ((at(0, 0, 0, CIRCLE_EXC, 0.0), mavlink.MAV_MISSION_INVALID_PARAM1),
                      (at(0, 0, 0, INC, 2.0), mavlink.MAV_MISSION_INVALID_PARAM1),
                      (at(0, 0, 0, mavlink.MAV_CMD_NAV_WAYPOINT), mavlink.MAV_MISSION_UNSUPPORTED)):
        assert acks(send(svc, [bad], FENCE, t=4.0)) == [(code, FENCE)]
    assert bits(svc.fence_items) == bits(old)


def test_clear_all_clears_mission_fence_and_rally_and_a_typed_clear_only_its_own(svc):
    send(svc, [waypoint_from_local(0, 5.0, 0.0, 2.0, DEFAULT_HOME)], 0)
    send(svc, square(), FENCE)
    send(svc, [rally(0, 1.0, 1.0)], RALLY)
    outs = svc.handle(wire(mavlink.MAVLink_mission_clear_all_message(1, 1, RALLY)), A, 0.0)
    assert acks(outs) == [(mavlink.MAV_MISSION_ACCEPTED, RALLY)]
    assert (len(svc.items), len(svc.fence_items), len(svc.rally_items)) == (1, 4, 0)
    outs = svc.handle(wire(mavlink.MAVLink_mission_clear_all_message(1, 1, mavlink.MAV_MISSION_TYPE_ALL)), A, 0.0)
    assert acks(outs) == [(mavlink.MAV_MISSION_ACCEPTED, mavlink.MAV_MISSION_TYPE_ALL)]
    assert (svc.items, svc.fence_items, svc.rally_items) == ((), (), ())
    assert texts(outs) == ["Mission, fence and rally cleared"]


@pytest.mark.parametrize("depth, n, code, text", [
    (-2.5, 10.0, mavlink.MAV_MISSION_INVALID_PARAM7,
     "item 1: waypoint 2.50 m above the water surface (z = 2.5 in frame 6); depth must be >= 0 m"),
    (2.0, 1500.0, mavlink.MAV_MISSION_INVALID_PARAM5_X,
     "item 1: waypoint 1500 m from home, farther than MIS_MAX_DIST_M = 1000 m"),
])
def test_a_waypoint_above_the_surface_or_too_far_is_refused_naming_item_and_limit(svc, depth, n, code, text):
    old = [waypoint_from_local(0, 1.0, 0.0, 1.0, DEFAULT_HOME)]
    send(svc, old, 0)
    new = [waypoint_from_local(0, 5.0, 0.0, 2.0, DEFAULT_HOME), waypoint_from_local(1, n, 0.0, depth, DEFAULT_HOME),
           waypoint_from_local(2, 0.0, 0.0, 1.0, DEFAULT_HOME)]
    outs = send(svc, new, 0)
    assert acks(outs) == [(code, 0)]
    assert text in texts(outs)[0] and texts(outs)[0].endswith("previous mission kept")
    assert bits(svc.items) == bits(old)
    assert acks(send(svc, [rally(0, 0.0, 0.0, 3.0)], RALLY)) == [(mavlink.MAV_MISSION_INVALID_PARAM7, RALLY)]


def test_at_the_surface_is_not_above_it_and_absolute_altitudes_use_home(svc):
    surface = waypoint_from_local(0, 5.0, 0.0, 0.0, DEFAULT_HOME)
    amsl = waypoint_from_local(1, 5.0, 0.0, 3.0, DEFAULT_HOME, frame=mavlink.MAV_FRAME_GLOBAL_INT)
    assert acks(send(svc, [surface, amsl], 0)) == [(mavlink.MAV_MISSION_ACCEPTED, 0)]
    above = amsl._replace(seq=0, z=DEFAULT_HOME.alt_m + 0.5)
    assert acks(send(svc, [above], 0)) == [(mavlink.MAV_MISSION_INVALID_PARAM7, 0)]


def test_return_to_launch_is_a_mission_item_and_the_mission_goes_on_after_it_as_in_ardusub(svc):
    rtl = MissionItem(1, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    items = [waypoint_from_local(0, 5.0, 0.0, 2.0, DEFAULT_HOME), rtl,
             waypoint_from_local(2, 9.0, 0.0, 2.0, DEFAULT_HOME)]  # after RTL: flown (ArduSub's verify_RTL)
    assert acks(send(svc, items, 0)) == [(mavlink.MAV_MISSION_ACCEPTED, 0)]
    assert svc.start()[0] == mavlink.MAV_RESULT_ACCEPTED
    ctl = gcs_peer(2)
    svc.item_reached(0, ctl)
    assert svc.current == 1 and not svc.complete
    svc.item_reached(1, ctl)  # home reached: on to item 2
    assert svc.current == 2 and not svc.complete
    outs = svc.item_reached(2, ctl)
    assert svc.complete and svc.mission_state == mavlink.MISSION_STATE_COMPLETE
    assert "Mission complete" in texts(outs)[0]
    assert acks(send(svc, items[:2], 0)) == [(mavlink.MAV_MISSION_ACCEPTED, 0)]  # an RTL last ends it
    svc.start()
    svc.item_reached(0, ctl)
    assert "Mission complete" in texts(svc.item_reached(1, ctl))[0]


# ---------------------------------------------------------------------------- the fence enforced
def _vehicle_with_fence(action):
    a = Autopilot()
    a.params.set("FENCE_ACTION", action)
    outs = send(a, square(20.0) + square(5.0, first=4, command=EXC), FENCE)
    assert acks(outs) == [(mavlink.MAV_MISSION_ACCEPTED, FENCE)]
    return a


def _at(a, n, e, now):
    """The plant at north/east at ``now`` (simulated time running with the wall clock here)."""
    a.snapshot.x[0], a.snapshot.x[1] = n, e
    a.snapshot.t = now
    return a.poll(now)


def test_a_breach_is_said_once_counted_and_reported_in_fence_status_with_report_only():
    a = _vehicle_with_fence(0)
    assert of_type(_at(a, 10.0, 10.0, 1.0), "FENCE_STATUS")[0].breach_status == 0
    outs = _at(a, 25.0, 0.0, 1.2)  # north of the inclusion square
    [status] = of_type(outs, "FENCE_STATUS")
    assert (status.breach_status, status.breach_count, status.breach_type) == (1, 1, mavlink.FENCE_BREACH_BOUNDARY)
    assert texts(outs) == ["Fence breach at 25.0 m N, 0.0 m E of the origin: inclusion polygon of 4 (item 0)"]
    assert of_type(_at(a, 26.0, 0.0, 1.4), "STATUSTEXT") == []  # still out: said once
    outs = _at(a, 10.0, 10.0, 1.6)
    assert texts(outs) == ["Fence: back inside at 10.0 m N, 10.0 m E of the origin"]
    assert of_type(outs, "FENCE_STATUS")[0].breach_status == 0
    outs = _at(a, 0.0, 0.0, 1.8)  # inside the exclusion square: a second breach
    assert texts(outs) == ["Fence breach at 0.0 m N, 0.0 m E of the origin: exclusion polygon of 4 (item 4)"]
    assert of_type(outs, "FENCE_STATUS")[0].breach_count == 2
    assert of_type(_at(a, 0.0, 0.0, 1.9), "FENCE_STATUS") == []  # FENCE_STATUS at 1 Hz otherwise
    assert len(of_type(_at(a, 0.0, 0.0, 2.9), "FENCE_STATUS")) == 1
    a.snapshot.x[0] = 10.0  # moved without simulated time passing (a lockstep plant holding): not checked
    assert of_type(a.poll(3.0), "STATUSTEXT") == []
    assert a.state.armed is False


def test_fence_action_hold_switches_an_armed_vehicle_to_poshold():
    a = _vehicle_with_fence(1)
    a.state.armed = True
    a.state.mode = CustomMode.AUTO
    outs = _at(a, 0.0, 30.0, 1.0)
    assert int(a.state.mode) == 16, texts(outs)
    assert "Fence action: hold" in texts(outs)


def test_fence_action_surface_asks_for_surface_mode():
    a = _vehicle_with_fence(2)
    a.state.armed = True
    a.snapshot.x[2] = 5.0  # 5 m deep
    said = " | ".join(texts(_at(a, 0.0, 30.0, 1.0)))
    assert a.state.mode is CustomMode.SURFACE and "Fence action: surface" in said


def test_a_fence_over_another_home_moves_with_it():
    a = _vehicle_with_fence(0)
    assert of_type(_at(a, 10.0, 10.0, 1.0), "FENCE_STATUS")[0].breach_status == 0
    a.params.set("HOME_LAT", DEFAULT_HOME.lat_deg + 0.001)  # 111 m north: the fence is south of the vehicle now
    assert of_type(_at(a, 10.0, 10.0, 2.0), "FENCE_STATUS")[0].breach_status == 1
    assert math.isfinite(a.fence.monitor.breach_time_ms)


def test_a_damaged_fence_file_is_set_aside_and_said_and_the_mission_still_loads(svc, tmp_path):
    send(svc, [waypoint_from_local(0, 5.0, 0.0, 2.0, DEFAULT_HOME)], 0)
    send(svc, square(), FENCE)
    (tmp_path / "fence.json").write_text('{"format": 2, "items": [')  # a torn write by another tool
    again = MissionService(VehicleState(), path=tmp_path / "mission.json")
    assert len(again.items) == 1 and again.fence_items == ()
    [problem] = again.problems
    assert problem.startswith("Stored fence not loaded: ") and "kept as fence.json.bad-" in problem
    assert any(p.name.startswith("fence.json.bad-") for p in tmp_path.iterdir())


def _item_int(it, mtype):
    return wire(mavlink.MAVLink_mission_item_int_message(1, 1, it.seq, it.frame, it.command, 0, 1, it.param1, 0, 0, 0,
                                                         it.x, it.y, it.z, mtype))


def test_a_lost_final_ack_of_a_fence_upload_is_repeated_with_the_fence_type_and_only_for_it(svc):
    fence = square()
    assert acks(send(svc, fence, FENCE)) == [(mavlink.MAV_MISSION_ACCEPTED, FENCE)]
    # the GCS missed the ACK and resends the last item: MAVProxy waits for an ACK of TYPE_FENCE
    assert acks(svc.handle(_item_int(fence[-1], FENCE), A, 0.1)) == [(mavlink.MAV_MISSION_ACCEPTED, FENCE)]
    # a stray mission item with the same seq is not part of that upload: no "mission ACCEPTED"
    assert acks(svc.handle(_item_int(fence[-1], 0), A, 0.2)) == []


def test_a_bad_legacy_item_in_a_fence_upload_is_refused_as_a_fence():
    svc = MissionService(VehicleState(), capacity=lambda: 100, area=lambda: Area(DEFAULT_HOME, 1000.0))
    send(svc, square(), FENCE)
    svc.handle(wire(mavlink.MAVLink_mission_count_message(1, 1, 4, FENCE)), A, 1.0)
    outs = svc.handle(wire(mavlink.MAVLink_mission_item_message(
        1, 1, 0, mavlink.MAV_FRAME_GLOBAL, INC, 0, 1, 4, 0, 0, 0, math.nan, 11.0, 0, FENCE)), A, 1.0)
    assert acks(outs) == [(mavlink.MAV_MISSION_INVALID_PARAM5_X, FENCE)]
    assert texts(outs) == ["Fence rejected, item 0: x (latitude) nan is not a number; previous fence kept"]
    assert len(svc.fence_items) == 4


def _arm(a, now=0.0):
    outs = a.handle(wire(mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                               1, 0, 0, 0, 0, 0, 0)), A, now)
    return of_type(outs, "COMMAND_ACK")[0].result, texts(outs)


def test_a_breach_seen_disarmed_is_acted_on_at_the_first_check_after_arming():
    a = _vehicle_with_fence(1)
    assert texts(_at(a, 0.0, 30.0, 1.0))[1] == "Fence action hold not taken: disarmed (no arming outside the fence)"
    a.state.armed, a.state.mode = True, CustomMode.AUTO  # armed another way than ARM_DISARM (see below)
    outs = _at(a, 0.0, 35.0, 1.05)  # before the next 0.1 s check: the arming alone is enough
    assert a.state.mode is CustomMode.POSHOLD and "Fence action: hold" in texts(outs)
    assert texts(outs)[0] == "Fence: armed outside the fence (inclusion polygon of 4 (item 0))"
    a.state.mode = CustomMode.AUTO  # the operator resumes, still outside: the breach was acted on once
    assert texts(_at(a, 0.0, 60.0, 2.0)) == [] and a.state.mode is CustomMode.AUTO


def test_arming_outside_the_fence_is_refused_unless_the_fence_only_reports():
    a = _vehicle_with_fence(2)
    _at(a, 0.0, 30.0, 1.0)
    result, said = _arm(a, 1.0)
    assert result == mavlink.MAV_RESULT_DENIED and not a.state.armed
    assert said == ["Arming refused: outside the fence (inclusion polygon of 4 (item 0)) at 0.0 m N, 30.0 m E of "
                    "the origin with FENCE_ACTION 2 (surface); move inside, or FENCE_ACTION 0 (report only)"]
    _at(a, 10.0, 10.0, 1.2)  # back inside
    assert _arm(a, 1.2)[0] == mavlink.MAV_RESULT_ACCEPTED and a.state.armed
    b = _vehicle_with_fence(0)
    _at(b, 0.0, 30.0, 1.0)
    assert _arm(b, 1.0)[0] == mavlink.MAV_RESULT_ACCEPTED


def test_a_reboot_forgets_the_breaches_and_keeps_the_fence():
    a = _vehicle_with_fence(0)
    _at(a, 0.0, 30.0, 1.0)
    assert a.fence.monitor.breach_count == 1 and a.fence.breached
    a.handle(wire(mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0,
                                                       1, 0, 0, 0, 0, 0, 0)), A, 1.5)
    assert (a.fence.breached, a.fence.monitor.breach_count, a.fence.present) == (False, 0, True)
    [status] = of_type(_at(a, 0.0, 30.0, 2.0), "FENCE_STATUS")  # seen again after the boot
    assert (status.breach_status, status.breach_count) == (1, 1)


def test_fence_status_breach_time_is_the_time_since_boot():
    a = Autopilot()
    a.params.set("FENCE_ACTION", 0)
    for t in (1.0, 100.0, 600.0):
        _at(a, 0.0, 0.0, t)  # ten minutes of simulated time without a fence
    send(a, square(20.0), FENCE, t=600.0)
    _at(a, 0.0, 0.0, 600.5)
    [status] = of_type(_at(a, 0.0, 30.0, 601.0), "FENCE_STATUS")
    assert status.breach_status == 1 and status.breach_time == 601000  # ms, as the telemetry's time_boot_ms


def test_hold_does_not_stop_a_vehicle_that_is_surfacing():
    a = _vehicle_with_fence(1)
    a.state.armed, a.state.mode = True, CustomMode.SURFACE
    a.snapshot.x[2] = 5.0
    outs = _at(a, 0.0, 30.0, 1.0)
    assert a.state.mode is CustomMode.SURFACE
    assert "Fence action hold not taken: surfacing (SURFACE kept)" in texts(outs)


@pytest.mark.timeout(30)  # (a polygon of 0 vertices used to stall the fence geometry for ever)
@pytest.mark.parametrize("stored, why", [
    ([(0, 5001, 0.0)] * 3, "fence.json item 0: FENCE_POLYGON_VERTEX_INCLUSION: vertex count (param1) 0.0 must be "
                           "a whole number >= 3"),
    ([(0, 5001, 4.0)] * 3, "fence.json item 0: polygon of 4 vertices (param1) starting here has 3 consecutive"),
    ([(0, 16, 0.0)], "fence.json item 0: command 16 is not a fence item"),
])
def test_a_stored_fence_an_upload_would_refuse_is_set_aside_and_said_at_start(tmp_path, stored, why):
    items = tuple(MissionItem(i, mavlink.MAV_FRAME_GLOBAL, cmd, p1, x=437680000 + i * 1000, y=112531000,
                              mission_type=FENCE) for i, (_, cmd, p1) in enumerate(stored))
    persist.save_mission(tmp_path / "fence.json", items, 0)
    send_rally = [rally(0, 1.0, 1.0)]
    persist.save_mission(tmp_path / "rally.json", tuple(send_rally), 0)
    a = Autopilot(state_dir=tmp_path)
    assert a.mission.fence_items == () and not a.fence.present and len(a.mission.rally_items) == 1
    [problem] = a.mission.problems
    assert problem.startswith(f"Stored fence not loaded: {why}") and "kept as fence.json.bad-" in problem
    assert any(p.name.startswith("fence.json.bad-") for p in tmp_path.iterdir())


def _command(a, command, *params, now=0.0):
    p = list(params) + [0.0] * (7 - len(params))
    outs = a.handle(wire(mavlink.MAVLink_command_long_message(1, 1, command, 0, *p)), A, now)
    return of_type(outs, "COMMAND_ACK")[0].result, texts(outs)


def test_a_home_circle_is_centred_on_home_and_follows_do_set_home():
    a = Autopilot()
    a.params.set("FENCE_ACTION", 0)
    home_circle = MissionItem(0, mavlink.MAV_FRAME_GLOBAL, 5005, 10.0, mission_type=FENCE)  # x/y ignored (0, 0)
    assert acks(send(a, [home_circle], FENCE)) == [(mavlink.MAV_MISSION_ACCEPTED, FENCE)]
    assert of_type(_at(a, 0.0, 8.0, 1.0), "FENCE_STATUS")[0].breach_status == 0
    assert texts(_at(a, 0.0, 12.0, 1.2)) == [
        "Fence breach at 0.0 m N, 12.0 m E of the origin: inclusion circle of 10 m (item 0)"]
    lat, lon, _ = DEFAULT_HOME.to_geodetic(0.0, 20.0, 0.0)
    assert _command(a, mavlink.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, lat, lon, DEFAULT_HOME.alt_m, now=1.3)[0] == 0
    _at(a, 0.0, 12.0, 1.4)  # home 20 m east: the circle with it (the breach state decided afresh)
    assert not a.fence.breached and of_type(_at(a, 0.0, 12.0, 2.5), "FENCE_STATUS")[0].breach_status == 0
    assert "inclusion circle of 10 m" in texts(_at(a, 0.0, 0.0, 2.6))[0]  # 20 m from home now


def test_do_fence_enable_0_keeps_the_fence_unchecked_and_1_checks_it_again():
    a = _vehicle_with_fence(1)
    _at(a, 0.0, 30.0, 1.0)
    assert _command(a, mavlink.MAV_CMD_DO_FENCE_ENABLE, 0, now=1.0) == (
        mavlink.MAV_RESULT_ACCEPTED, ["Fence disabled (kept, not checked) (FENCE_ENABLE 0)"])
    assert a.params["FENCE_ENABLE"] == 0 and len(a.mission.fence_items) == 8
    for t in (1.5, 2.5):  # no FENCE_STATUS, no breach
        assert [o for o in _at(a, 0.0, 35.0, t) if o.msg.get_type() in ("FENCE_STATUS", "STATUSTEXT")] == []
    assert a.fence.present and not a.fence.checking and not a.fence.breached  # stored, not checked
    assert _arm(a, 2.6)[0] == mavlink.MAV_RESULT_ACCEPTED  # no pre-arm fence check either
    a.state.mode = CustomMode.AUTO
    assert _command(a, mavlink.MAV_CMD_DO_FENCE_ENABLE, 1, now=3.0)[0] == mavlink.MAV_RESULT_ACCEPTED
    outs = _at(a, 0.0, 35.0, 3.1)  # still outside: a breach again, and its action
    assert "Fence action: hold" in texts(outs) and a.state.mode is CustomMode.POSHOLD
    assert _command(a, mavlink.MAV_CMD_DO_FENCE_ENABLE, 3, now=3.2)[0] == mavlink.MAV_RESULT_DENIED


def test_a_short_polygon_among_polygons_of_its_kind_is_named_from_the_first_of_them(svc):
    two = square(20.0)[:3] + [x._replace(seq=x.seq + 3) for x in square(10.0)]  # the first sent with 3 of 4
    outs = send(svc, two, FENCE)
    assert acks(outs) == [(mavlink.MAV_MISSION_INVALID_PARAM1, FENCE)]
    assert texts(outs) == ["Fence rejected, item 0: 7 consecutive vertices of polygons of 4 (param1) starting here "
                           "are not a whole number of polygons: one has fewer; previous fence kept"]
    v = at(0, 0.0, 0.0, INC, 3.0)  # three times the same point: no area, always breached
    outs = send(svc, [v, v._replace(seq=1), at(2, 0.0, 0.0, INC, 3.0)], FENCE)
    assert acks(outs) == [(mavlink.MAV_MISSION_INVALID_PARAM1, FENCE)]
    assert "item 0: polygon of 3 vertices starting here encloses no area" in texts(outs)[0]
    assert acks(send(svc, square(20.0) + square(10.0, first=4), FENCE)) == [(mavlink.MAV_MISSION_ACCEPTED, FENCE)]
