"""The ground station's mission transfers (mission_client.Upload / Download), sans-IO with a fake
clock: a scripted vehicle for each protocol case, then the vehicle's own MissionService over a
link that loses chosen messages. No sockets, no sleeping."""
from collections import Counter

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.heartbeat import VehicleState
from ruvifist_hil.mavlink.mission import MissionService
from ruvifist_hil.mavlink.mission_client import Download, Timeouts, Upload
from ruvifist_hil.mission.geo import DEFAULT_HOME
from ruvifist_hil.mission.items import FENCE, RALLY, MissionItem, same_mission, waypoint_from_local

from tests.support.mavlink import GCS_SYSID, gcs_peer, wire

A = gcs_peer(0)
ACCEPTED = mavlink.MAV_MISSION_ACCEPTED


def wp(seq, n=0.0):
    return waypoint_from_local(seq, n, 0.0, 1.0, DEFAULT_HOME)


def rally(seq, n):
    lat, lon, _ = DEFAULT_HOME.to_geodetic(n, 0.0, 0.0)
    return MissionItem(seq, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_RALLY_POINT, 0.0, 0.0,
                       0.0, 0.0, round(lat * 1e7), round(lon * 1e7), -1.0, mission_type=RALLY)


def vehicle(msg, sysid=1, compid=1):
    """``msg`` as the ground station receives it from the vehicle (header included)."""
    return wire(msg, sysid, compid)


def request(seq, mtype=0, target=GCS_SYSID):
    return vehicle(mavlink.MAVLink_mission_request_int_message(target, 190, seq, mtype))


def ack(result=ACCEPTED, mtype=0):
    return vehicle(mavlink.MAVLink_mission_ack_message(GCS_SYSID, 190, result, mtype))


def count(n, mtype=0):
    return vehicle(mavlink.MAVLink_mission_count_message(GCS_SYSID, 190, n, mtype))


def item(it, mtype=0):
    return vehicle(mavlink.MAVLink_mission_item_int_message(
        GCS_SYSID, 190, it.seq, it.frame, it.command, 0, 1, it.param1, it.param2, it.param3, it.param4,
        it.x, it.y, it.z, mtype))


def names(msgs):
    return [m.get_type() for m in msgs]


# ---------------------------------------------------------------- upload, scripted vehicle
def test_upload_answers_each_request_in_the_order_asked_and_ends_on_the_ack():
    items = [wp(i, float(i)) for i in range(3)]
    up = Upload(items=items, own_system=GCS_SYSID)
    [c] = up.start(0.0)
    assert (c.get_type(), c.count, c.mission_type, c.target_system) == ("MISSION_COUNT", 3, 0, 1)
    for seq in (0, 2, 1, 2):  # out of order and repeated: each answered with the item asked for
        [m] = up.handle(request(seq), 0.1)
        assert (m.get_type(), m.seq, m.x) == ("MISSION_ITEM_INT", seq, items[seq].x)
    assert up.handle(request(3), 0.1) == []  # no such item: the vehicle's timeout sorts it out
    assert not up.done
    assert up.handle(ack(), 0.2) == [] and up.done and (up.result, up.error) == (ACCEPTED, None)
    assert up.handle(ack(), 0.3) == [] and up.result == ACCEPTED  # the vehicle's repeated ACK
    assert up.poll(100.0) == [] and up.next_deadline() == float("inf")


def test_lost_count_is_resent_after_1_5_s_five_times_then_the_upload_gives_up():
    up = Upload(items=[wp(0)])
    up.start(0.0)
    assert up.poll(1.49) == [] and up.next_deadline() == 1.5
    sent = []
    while not up.done:
        t = up.next_deadline()
        sent.append(names(up.poll(t)))
        assert up.done or up.next_deadline() == pytest.approx(t + 1.5)
    assert sent == [["MISSION_COUNT"]] * 5 + [[]]
    assert up.done and up.result is None and up.error == "no MISSION_REQUEST from the vehicle after 5 retries"


def test_lost_item_or_lost_ack_resends_the_last_item_and_the_repeated_ack_ends_it():
    items = [wp(0), wp(1, 1.0)]
    up = Upload(items=items)
    up.start(0.0)
    up.handle(request(0), 0.0)
    [last] = up.handle(request(1), 0.01)
    assert up.poll(1.0) == []  # the vehicle re-requests a lost item itself first
    [again] = up.poll(1.02)
    assert (again.get_type(), again.seq) == ("MISSION_ITEM_INT", 1) and again.x == last.x
    assert up.handle(ack(), 1.03) == [] and up.result == ACCEPTED


def test_an_accepted_ack_before_the_last_item_is_not_this_uploads():
    up = Upload(items=[wp(0), wp(1)])
    up.start(0.0)
    assert up.handle(ack(), 0.0) == [] and not up.done  # a repeat of the previous upload's ACK
    up.handle(request(0), 0.0)
    up.handle(request(1), 0.0)
    up.handle(ack(), 0.0)
    assert up.result == ACCEPTED
    empty = Upload(items=[])  # clearing: COUNT 0 is answered with the ACK directly
    empty.start(0.0)
    empty.handle(ack(), 0.0)
    assert empty.result == ACCEPTED


def test_a_nack_ends_the_upload_with_the_vehicles_code():
    up = Upload(items=[wp(0)] * 1)
    up.start(0.0)
    assert up.handle(ack(mavlink.MAV_MISSION_NO_SPACE), 0.0) == []
    assert up.done and up.result == mavlink.MAV_MISSION_NO_SPACE
    assert up.error == f"vehicle refused the upload (MAV_MISSION_RESULT {mavlink.MAV_MISSION_NO_SPACE})"
    assert up.poll(10.0) == []


def test_messages_of_another_mission_type_component_or_system_are_ignored():
    up = Upload(items=[rally(0, 5.0)], mission_type=RALLY, own_system=GCS_SYSID)
    [c] = up.start(0.0)
    assert c.mission_type == RALLY
    assert up.handle(request(0, mtype=0), 0.0) == []  # the mission's transfer, not ours
    assert up.handle(ack(mavlink.MAV_MISSION_DENIED, mtype=FENCE), 0.0) == []
    assert up.handle(vehicle(mavlink.MAVLink_mission_request_int_message(255, 190, 0, RALLY), compid=2), 0.0) == []
    assert up.handle(request(0, RALLY, target=7), 0.0) == []  # to another ground station
    assert not up.done
    [m] = up.handle(request(0, RALLY), 0.0)
    assert (m.seq, m.mission_type) == (0, RALLY)


def test_legacy_upload_sends_float_mission_items():
    it = wp(0, 12.5)
    up = Upload(items=[it], legacy=True)
    up.start(0.0)
    [m] = up.handle(vehicle(mavlink.MAVLink_mission_request_message(255, 190, 0, 0)), 0.0)
    assert m.get_type() == "MISSION_ITEM" and m.x == pytest.approx(it.x / 1e7)


# ---------------------------------------------------------------- download, scripted vehicle
def test_download_requests_items_in_order_drops_out_of_sequence_ones_and_acks():
    items = [wp(i, float(i)) for i in range(3)]
    down = Download(mission_type=0)
    assert names(down.start(0.0)) == ["MISSION_REQUEST_LIST"]
    [r] = down.handle(count(3), 0.0)
    assert (r.get_type(), r.seq) == ("MISSION_REQUEST_INT", 0)
    assert down.handle(count(3), 0.0) == []  # a repeated COUNT (our resent REQUEST_LIST)
    assert down.handle(item(items[1]), 0.0) == []  # out of sequence: dropped
    [r] = down.handle(item(items[0]), 0.0)
    assert r.seq == 1
    assert down.handle(item(items[0]), 0.0) == []  # a duplicate
    down.handle(item(items[1]), 0.0)
    [a] = down.handle(item(items[2]), 0.0)
    assert (a.get_type(), a.type, a.mission_type) == ("MISSION_ACK", ACCEPTED, 0)
    assert down.done and down.result == ACCEPTED and same_mission(down.items, items)


def test_an_empty_mission_without_the_final_ack():
    down = Download(ack=False)
    down.start(0.0)
    assert down.handle(count(0), 0.0) == [] and down.result == ACCEPTED and down.items == []


def test_lost_request_list_and_lost_item_are_resent_at_the_spec_timeouts():
    down = Download()
    down.start(0.0)
    assert down.poll(1.4) == [] and names(down.poll(1.5)) == ["MISSION_REQUEST_LIST"]
    down.handle(count(1), 1.6)
    assert down.poll(1.8) == []
    [r] = down.poll(1.85)  # 250 ms per item
    assert (r.get_type(), r.seq) == ("MISSION_REQUEST_INT", 0)
    for k in range(2, 6):
        assert names(down.poll(1.6 + 0.25 * k + 0.001)) == ["MISSION_REQUEST_INT"]
    assert down.poll(1.6 + 0.25 * 6 + 0.001) == []
    assert down.done and down.result is None and down.error == "no item 0 from the vehicle after 5 retries"


def test_a_silent_vehicle_fails_the_download_naming_the_count():
    down = Download()
    down.start(0.0)
    for k in range(1, 7):
        down.poll(1.5 * k)
    assert down.error == "no MISSION_COUNT from the vehicle after 5 retries"


def test_a_nack_or_another_mission_type_during_the_download():
    down = Download(mission_type=FENCE)
    [r] = down.start(0.0)
    assert r.mission_type == FENCE
    assert down.handle(count(4, mtype=0), 0.0) == [] and down.count is None  # the mission's count
    assert down.handle(ack(mavlink.MAV_MISSION_DENIED, mtype=0), 0.0) == [] and not down.done
    down.handle(count(2, FENCE), 0.0)
    assert down.handle(ack(mavlink.MAV_MISSION_INVALID_SEQUENCE, mtype=FENCE), 0.0) == []
    assert down.done and down.result == mavlink.MAV_MISSION_INVALID_SEQUENCE
    assert down.error == f"vehicle refused the mission download (MAV_MISSION_RESULT {down.result})"


# ---------------------------------------------------------------- against the vehicle's service
def exchange(transfer, svc, lose=(), t=0.0) -> Counter:
    """Run ``transfer`` against ``svc`` until it is done, in fake time (each side's deadlines), losing
    the messages named in ``lose`` as (type, n): the n-th of that type, either direction. Returns
    how many of each type were sent."""
    lose, sent = set(lose), Counter()

    def through(msgs):
        for m in msgs:
            sent[m.get_type()] += 1
            if (m.get_type(), sent[m.get_type()]) not in lose:
                yield m

    up, down = list(transfer.start(t)), []
    for _ in range(1000):
        while up or down:
            for m in through(up):
                down += [o.msg for o in svc.handle(wire(m), A, t) if o.peer in (None, A)]
            up = []
            for m in through(down):
                up += transfer.handle(vehicle(m), t)
            down = []
        if transfer.done:
            return sent
        t = min(transfer.next_deadline(), svc.next_deadline())
        up, down = transfer.poll(t), [o.msg for o in svc.poll(t)]
    raise AssertionError("the transfer did not end")


@pytest.fixture
def svc(tmp_path):
    return MissionService(VehicleState(), capacity=lambda: 100, path=tmp_path / "mission.json")


@pytest.mark.parametrize("lose", [(), [("MISSION_COUNT", 1)], [("MISSION_REQUEST_INT", 2)],
                                  [("MISSION_ITEM_INT", 3)], [("MISSION_ACK", 1)],
                                  [("MISSION_ITEM_INT", 1), ("MISSION_ITEM_INT", 2), ("MISSION_REQUEST_INT", 5)]])
def test_upload_then_download_through_a_lossy_link_gets_the_mission_across(svc, tmp_path, lose):
    items = [wp(i, 2.0 * i) for i in range(5)]
    clean = MissionService(VehicleState(), capacity=lambda: 100, path=tmp_path / "clean.json")
    for make in (lambda: Upload(items=items, own_system=GCS_SYSID), lambda: Download(own_system=GCS_SYSID)):
        lossless, lossy = make(), make()
        sent = sum(exchange(lossless, clean).values()), sum(exchange(lossy, svc, lose).values())
        assert lossy.result == ACCEPTED and lossy.error is None
        # what was lost was resent (but the download's final ACK: nothing waits for it)
        only_final_ack = isinstance(lossy, Download) and lose == [("MISSION_ACK", 1)]
        assert (sent[1] > sent[0]) == (bool(lose) and not only_final_ack)
    assert same_mission(svc.items, items) and same_mission(lossy.items, items)


def test_rally_points_go_up_and_come_back_beside_the_mission(svc):
    mission, points = [wp(0, 3.0)], [rally(0, 5.0), rally(1, -5.0)]
    for mtype, its in ((0, mission), (RALLY, points)):
        up = Upload(items=its, mission_type=mtype)
        exchange(up, svc)
        assert up.result == ACCEPTED
    down = Download(mission_type=RALLY)
    exchange(down, svc, [("MISSION_ITEM_INT", 1)])
    assert same_mission(down.items, points) and same_mission(svc.items, mission)


def test_a_vehicle_that_refuses_an_item_leaves_the_error_and_the_old_mission(svc):
    old = [wp(0, 1.0)]
    exchange(Upload(items=old), svc)
    bad = [wp(0), wp(1)._replace(x=91 * 10**7)]  # latitude 91 deg
    up = Upload(items=bad)
    exchange(up, svc)
    assert up.result == mavlink.MAV_MISSION_INVALID_PARAM5_X and "refused the upload" in up.error
    assert same_mission(svc.items, old)


def test_shorter_timeouts_are_honoured():
    down = Download(timeouts=Timeouts(list_s=0.3, item_s=0.1, retries=2))
    down.start(0.0)
    assert names(down.poll(0.3)) == ["MISSION_REQUEST_LIST"]
    down.poll(0.6)
    down.poll(0.9)
    assert down.error == "no MISSION_COUNT from the vehicle after 2 retries"
