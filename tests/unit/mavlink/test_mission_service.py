"""Mission service state machine with injected time: no sockets, no sleeping."""
import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.geo import DEFAULT_HOME
from ruvifist_hil.mavlink import persist
from ruvifist_hil.mavlink.heartbeat import CustomMode, VehicleState
from ruvifist_hil.mavlink.message import Role
from ruvifist_hil.mavlink.mission import MissionService, MissionTimeouts
from ruvifist_hil.mission.items import MissionItem, waypoint_from_local

from tests.support.mavlink import gcs_peer, of_type, texts, wire

A, B = gcs_peer(0), gcs_peer(1, sysid=254)
GLOBAL_REL = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def wp(seq, n=0.0, e=0.0, d=1.0):
    return waypoint_from_local(seq, n, e, d, DEFAULT_HOME)


def item_int(it: MissionItem, **over):
    f = dict(seq=it.seq, frame=it.frame, command=it.command, current=0, autocontinue=1,
             param1=it.param1, param2=it.param2, param3=it.param3, param4=it.param4, x=it.x, y=it.y,
             z=it.z, mission_type=0)
    f.update(over)
    return wire(mavlink.MAVLink_mission_item_int_message(1, 1, f["seq"], f["frame"], f["command"], f["current"],
                                                         f["autocontinue"], f["param1"], f["param2"], f["param3"],
                                                         f["param4"], f["x"], f["y"], f["z"], f["mission_type"]))


def same(a, b) -> bool:
    """Bit-exact equality of item sequences (NaN yaw compares equal to itself)."""
    return [persist.item_to_json(i) for i in a] == [persist.item_to_json(i) for i in b]


def count(n, mtype=0):
    return wire(mavlink.MAVLink_mission_count_message(1, 1, n, mtype))


def requests(outs):
    return [m.seq for m in of_type(outs, "MISSION_REQUEST_INT")]


def acks(outs):
    return [m.type for m in of_type(outs, "MISSION_ACK")]


@pytest.fixture
def svc(tmp_path):
    return MissionService(VehicleState(), capacity=lambda: 100, path=tmp_path / "mission.json")


def upload(svc, items, peer=A, t=0.0):
    outs = svc.handle(count(len(items)), peer, t)
    for it in items:
        assert requests(outs) == [it.seq]
        outs = svc.handle(item_int(it), peer, t)
    return outs


def test_upload_requests_each_item_then_acks_and_stores(svc):
    items = [wp(i, i * 2.0) for i in range(3)]
    outs = upload(svc, items)
    assert acks(outs) == [mavlink.MAV_MISSION_ACCEPTED]
    assert same(svc.items, items)
    cur = of_type(outs, "MISSION_CURRENT")[0]
    assert (cur.seq, cur.total) == (0, 3)


def test_fields_are_stored_bit_exact_including_nan_yaw(svc, tmp_path):
    it = MissionItem(0, GLOBAL_REL, mavlink.MAV_CMD_NAV_WAYPOINT, 0.0, 0.35, 0.0, math.nan, 437680123,
                     112531456, -2.5)
    upload(svc, [it])
    stored = svc.items[0]
    assert math.isnan(stored.param4) and (stored.x, stored.y, stored.z, stored.param2) == (
        437680123, 112531456, -2.5, pytest.approx(0.35))
    reloaded = MissionService(VehicleState(), path=tmp_path / "mission.json").items[0]
    assert persist.item_to_json(reloaded) == persist.item_to_json(stored)


def test_item_timeout_resends_request_then_gives_up_and_keeps_old_mission(svc):
    old = [wp(0, 5.0)]
    upload(svc, old)
    outs = svc.handle(count(2), A, 10.0)
    assert requests(outs) == [0]
    assert svc.poll(10.2) == []  # before the 250 ms item timeout
    for k in range(1, 6):
        assert requests(svc.poll(10.0 + 0.25 * k + 0.001)) == [0]
    outs = svc.poll(10.0 + 0.25 * 6 + 0.01)
    assert acks(outs) == [mavlink.MAV_MISSION_OPERATION_CANCELLED]
    assert "previous mission kept" in texts(outs)[0]
    assert svc.upload is None and same(svc.items, old)


def test_a_timeout_is_not_an_error_the_upload_continues_after_a_retry(svc):
    items = [wp(0), wp(1, 1.0)]
    svc.handle(count(2), A, 0.0)
    svc.handle(item_int(items[0]), A, 0.0)
    assert requests(svc.poll(0.3)) == [1]  # resent
    assert acks(svc.handle(item_int(items[1]), A, 0.31)) == [mavlink.MAV_MISSION_ACCEPTED]


def test_out_of_sequence_item_is_rerequested_and_duplicate_ignored(svc):
    items = [wp(i, float(i)) for i in range(3)]
    svc.handle(count(3), A, 0.0)
    assert requests(svc.handle(item_int(items[1]), A, 0.0)) == [0]  # ahead: re-request 0
    assert requests(svc.handle(item_int(items[0]), A, 0.0)) == [1]
    assert svc.handle(item_int(items[0]), A, 0.0) == []  # duplicate: 1 is already requested
    assert requests(svc.handle(item_int(items[1]), A, 0.0)) == [2]
    assert acks(svc.handle(item_int(items[2]), A, 0.0)) == [mavlink.MAV_MISSION_ACCEPTED]
    assert same(svc.items, items)


def test_lost_final_ack_is_repeated_when_gcs_resends_last_item(svc):
    items = [wp(0), wp(1)]
    upload(svc, items)
    assert acks(svc.handle(item_int(items[1]), A, 1.0)) == [mavlink.MAV_MISSION_ACCEPTED]
    assert svc.version == 1  # not stored twice


@pytest.mark.parametrize("over, code", [
    (dict(x=91 * 10**7), mavlink.MAV_MISSION_INVALID_PARAM5_X),
    (dict(y=-181 * 10**7), mavlink.MAV_MISSION_INVALID_PARAM6_Y),
    (dict(z=math.nan), mavlink.MAV_MISSION_INVALID_PARAM7),
    (dict(z=-400.0), mavlink.MAV_MISSION_INVALID_PARAM7),
    (dict(command=mavlink.MAV_CMD_NAV_TAKEOFF), mavlink.MAV_MISSION_UNSUPPORTED),
    (dict(frame=mavlink.MAV_FRAME_BODY_FRD), mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
])
def test_invalid_item_rejected_with_spec_code_and_old_mission_kept(svc, over, code):
    old = [wp(0, 7.0)]
    upload(svc, old)
    svc.handle(count(2), A, 1.0)
    svc.handle(item_int(wp(0)), A, 1.0)
    outs = svc.handle(item_int(wp(1), **over), A, 1.0)
    assert acks(outs) == [code]
    assert "item 1" in texts(outs)[0] and "previous mission kept" in texts(outs)[0]
    assert same(svc.items, old) and svc.upload is None


def test_count_above_capacity_is_no_space(svc):
    outs = svc.handle(count(65535), A, 0.0)
    assert acks(outs) == [mavlink.MAV_MISSION_NO_SPACE]
    assert "capacity is 100" in texts(outs)[0]
    assert svc.upload is None


def test_cancel_by_gcs_keeps_previous_mission(svc):
    old = [wp(0, 3.0)]
    upload(svc, old)
    svc.handle(count(2), A, 1.0)
    svc.handle(item_int(wp(0)), A, 1.0)
    svc.handle(wire(mavlink.MAVLink_mission_ack_message(1, 1, mavlink.MAV_MISSION_OPERATION_CANCELLED, 0)), A, 1.0)
    assert svc.upload is None and same(svc.items, old)
    assert svc.poll(5.0) == []


def test_second_gcs_is_denied_while_first_uploads_and_nothing_mixes(svc):
    a_items = [wp(i, 10.0 + i) for i in range(3)]
    b_items = [wp(i, 20.0 + i) for i in range(2)]
    svc.handle(count(3), A, 0.0)
    svc.handle(item_int(a_items[0]), A, 0.0)
    outs = svc.handle(count(2), B, 0.0)
    assert acks(outs) == [mavlink.MAV_MISSION_DENIED]
    assert "is uploading now" in texts(outs)[0]
    assert svc.handle(item_int(b_items[1]), B, 0.0) == []  # B's stray item is ignored
    svc.handle(item_int(a_items[1]), A, 0.0)
    svc.handle(item_int(a_items[2]), A, 0.0)
    assert same(svc.items, a_items)
    assert requests(svc.handle(count(2), B, 1.0)) == [0]  # B may upload now


def test_new_count_from_same_gcs_restarts_upload(svc):
    svc.handle(count(5), A, 0.0)
    svc.handle(item_int(wp(0)), A, 0.0)
    assert requests(svc.handle(count(1), A, 0.1)) == [0]
    assert acks(svc.handle(item_int(wp(0, 9.0)), A, 0.1)) == [mavlink.MAV_MISSION_ACCEPTED]
    assert len(svc.items) == 1


def test_count_zero_and_clear_all_clear(svc):
    upload(svc, [wp(0)])
    assert acks(svc.handle(count(0), A, 1.0)) == [mavlink.MAV_MISSION_ACCEPTED]
    assert svc.items == ()
    upload(svc, [wp(0)])
    outs = svc.handle(wire(mavlink.MAVLink_mission_clear_all_message(1, 1, 0)), A, 2.0)
    assert acks(outs) == [mavlink.MAV_MISSION_ACCEPTED] and svc.items == ()
    assert svc.mission_state == mavlink.MISSION_STATE_NO_MISSION


def test_download_from_snapshot_without_closing_ack(svc):
    items = [wp(i, float(i)) for i in range(3)]
    upload(svc, items)
    outs = svc.handle(wire(mavlink.MAVLink_mission_request_list_message(1, 1, 0)), A, 1.0)
    assert of_type(outs, "MISSION_COUNT")[0].count == 3
    upload(svc, [wp(0, 99.0)], peer=B, t=1.1)  # another GCS replaces the mission meanwhile
    got = [of_type(svc.handle(wire(mavlink.MAVLink_mission_request_int_message(1, 1, s, 0)), A, 1.2),
                   "MISSION_ITEM_INT")[0] for s in range(3)]
    assert [g.x for g in got] == [i.x for i in items]
    # a new REQUEST_LIST at any time (MAVProxy never ACKs a download) sees the new mission
    outs = svc.handle(wire(mavlink.MAVLink_mission_request_list_message(1, 1, 0)), A, 1.3)
    assert of_type(outs, "MISSION_COUNT")[0].count == 1


def test_request_beyond_count_is_invalid_sequence(svc):
    upload(svc, [wp(0)])
    outs = svc.handle(wire(mavlink.MAVLink_mission_request_int_message(1, 1, 5, 0)), A, 1.0)
    assert acks(outs) == [mavlink.MAV_MISSION_INVALID_SEQUENCE]


def test_legacy_mission_item_and_request_work(svc):
    it = wp(0, 3.0, 4.0, 2.0)
    svc.handle(count(1), A, 0.0)
    legacy = wire(mavlink.MAVLink_mission_item_message(1, 1, 0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                                       it.command, 0, 1, 0, 0.5, 0, math.nan, it.x / 1e7,
                                                       it.y / 1e7, it.z, 0))
    outs = svc.handle(legacy, A, 0.0)
    assert acks(outs) == [mavlink.MAV_MISSION_ACCEPTED]
    # float32 degrees carry ~4e-6 deg (0.4 m): the reason the spec prefers MISSION_ITEM_INT
    assert abs(svc.items[0].x - it.x) <= 40 and abs(svc.items[0].y - it.y) <= 40
    outs = svc.handle(wire(mavlink.MAVLink_mission_request_message(1, 1, 0, 0)), A, 1.0)
    m = of_type(outs, "MISSION_ITEM")[0]
    assert m.x == pytest.approx(svc.items[0].x / 1e7, abs=1e-5) and m.current == 1


def test_legacy_item_with_nan_latitude_is_param5_error(svc):
    svc.handle(count(1), A, 0.0)
    bad = wire(mavlink.MAVLink_mission_item_message(1, 1, 0, 3, 16, 0, 1, 0, 0, 0, 0, math.nan, 11.0, -1.0, 0))
    assert acks(svc.handle(bad, A, 0.0)) == [mavlink.MAV_MISSION_INVALID_PARAM5_X]


def test_an_unknown_mission_type_is_unsupported(svc):
    assert acks(svc.handle(count(3, 7), A, 0.0)) == [mavlink.MAV_MISSION_UNSUPPORTED]
    outs = svc.handle(wire(mavlink.MAVLink_mission_request_list_message(1, 1, 7)), A, 0.0)
    assert acks(outs) == [mavlink.MAV_MISSION_UNSUPPORTED]


def test_set_current_broadcasts_and_bad_seq_keeps_current(svc):
    upload(svc, [wp(i) for i in range(3)])
    outs = svc.handle(wire(mavlink.MAVLink_mission_set_current_message(1, 1, 2)), A, 1.0)
    assert of_type(outs, "MISSION_CURRENT")[0].seq == 2 and outs[0].peer is None
    result, outs = svc.set_current(7)
    assert result == mavlink.MAV_RESULT_DENIED and svc.current == 2
    assert "has 3 items" in texts(outs)[0]


def test_item_reached_from_controller_advances_and_completes():
    state = VehicleState(mode=CustomMode.AUTO)
    svc = MissionService(state)
    upload(svc, [wp(0), wp(1)])
    svc.start(0)
    ctl = gcs_peer(5, Role.CONTROLLER, sysid=1, compid=191)
    reached = wire(mavlink.MAVLink_mission_item_reached_message(0))
    assert svc.handle(reached, gcs_peer(0), 1.0) == []  # only the controller reports progress
    outs = svc.handle(reached, ctl, 1.0)
    assert [m.seq for m in of_type(outs, "MISSION_ITEM_REACHED")] == [0]
    assert of_type(outs, "MISSION_CURRENT")[0].seq == 1
    assert svc.mission_state == mavlink.MISSION_STATE_ACTIVE
    outs = svc.handle(wire(mavlink.MAVLink_mission_item_reached_message(1)), ctl, 2.0)
    assert svc.mission_state == mavlink.MISSION_STATE_COMPLETE
    assert any("Mission complete" in t for t in texts(outs))


def test_persisted_file_is_replaced_atomically_not_on_failed_upload(svc, tmp_path):
    upload(svc, [wp(0, 1.0)])
    before = (tmp_path / "mission.json").read_bytes()
    svc.handle(count(2), A, 1.0)
    svc.handle(item_int(wp(0)), A, 1.0)
    svc.handle(item_int(wp(1), z=math.nan), A, 1.0)
    assert (tmp_path / "mission.json").read_bytes() == before
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_custom_timeouts_are_honoured():
    svc = MissionService(VehicleState(), timeouts=MissionTimeouts(item_s=1.0, max_retries=1))
    svc.handle(count(1), A, 0.0)
    assert svc.poll(0.9) == []
    assert requests(svc.poll(1.0)) == [0]
    assert acks(svc.poll(2.0)) == [mavlink.MAV_MISSION_OPERATION_CANCELLED]


def test_ack_for_another_mission_type_does_not_cancel_an_upload(svc):
    svc.handle(count(2), A, 0.0)
    svc.handle(wire(mavlink.MAVLink_mission_ack_message(1, 1, 0, mavlink.MAV_MISSION_TYPE_FENCE)), A, 0.0)
    assert svc.upload is not None


def test_clear_all_of_every_mission_type_clears_the_mission(svc):
    upload(svc, [wp(0)])
    outs = svc.handle(wire(mavlink.MAVLink_mission_clear_all_message(1, 1, mavlink.MAV_MISSION_TYPE_ALL)), A, 1.0)
    [ack] = of_type(outs, "MISSION_ACK")
    assert (ack.type, ack.mission_type) == (mavlink.MAV_MISSION_ACCEPTED, mavlink.MAV_MISSION_TYPE_ALL)
    assert svc.items == ()


def speed(seq, v=0.5):
    return MissionItem(seq, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0.0, v)


def test_reaching_the_last_waypoint_completes_a_mission_that_ends_in_a_do_item():
    svc = MissionService(VehicleState(mode=CustomMode.AUTO))
    upload(svc, [wp(0), wp(1), speed(2)])
    svc.start(0)
    ctl = gcs_peer(5, Role.CONTROLLER, sysid=1, compid=191)
    outs = svc.handle(wire(mavlink.MAVLink_mission_item_reached_message(1)), ctl, 1.0)
    assert svc.mission_state == mavlink.MISSION_STATE_COMPLETE
    assert any("Mission complete" in t for t in texts(outs))


def test_a_mission_with_nothing_to_fly_to_is_not_started():
    svc = MissionService(VehicleState(mode=CustomMode.HOLD))
    upload(svc, [speed(0)])
    result, outs = svc.start(0)
    assert result == mavlink.MAV_RESULT_DENIED and not svc.started
    assert "nothing to fly to" in texts(outs)[0]


def test_mission_start_tells_every_link_the_mission_is_active():
    from ruvifist_hil.mavlink.vehicle import Autopilot

    ap = Autopilot()
    peer = gcs_peer(0)
    upload(ap.mission, [wp(0), wp(1)])
    start = wire(mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0))
    outs = ap.handle(start, peer, 1.0)
    states = [m.mission_state for m in of_type(outs, "MISSION_CURRENT")]
    assert states and states[-1] == mavlink.MISSION_STATE_ACTIVE  # not a stale PAUSED
    assert mavlink.MISSION_STATE_PAUSED not in states


def test_mission_start_at_another_item_while_flying_broadcasts_the_new_current_item():
    from ruvifist_hil.mavlink.vehicle import Autopilot

    ap = Autopilot()
    peer = gcs_peer(0)
    upload(ap.mission, [wp(0), wp(1), wp(2), wp(3)])

    def start(first):
        return ap.handle(wire(mavlink.MAVLink_command_long_message(
            1, 1, mavlink.MAV_CMD_MISSION_START, 0, first, 0, 0, 0, 0, 0, 0)), peer, 1.0)

    start(0)
    outs = start(2)  # already ACTIVE in AUTO: only the current item changes
    current = of_type(outs, "MISSION_CURRENT")
    assert [m.seq for m in current] == [2] and current[0].mission_state == mavlink.MISSION_STATE_ACTIVE
