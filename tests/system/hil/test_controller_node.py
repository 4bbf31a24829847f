"""The controller node, sans-IO: vehicle messages in (injected time), MAVLink answers out."""
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.control.controller import Controller
from ruvifist_hil.companion.node import CompanionNode, controls_from_pwm
from ruvifist_hil.control.guidance.path import path_from_mission
from ruvifist_hil.mavlink.heartbeat import CustomMode
from ruvifist_hil.mavlink.transport import wait_readable
from ruvifist_hil.mission.items import waypoint_from_local

from tests.support.companion import (  # the node's sans-IO harness
    DEFAULT_HOME, MISSION, from_vehicle, heartbeat, param, mission_current, odometry, item_int, feed, types, command, vehicle, connected, flying, rest, download,
)  # noqa: F401 (vehicle: a fixture)


def test_the_controller_asks_the_vehicle_to_stop_the_hil_messages_it_does_not_read(vehicle):
    """It flies on ODOMETRY: HIL_STATE_QUATERNION and HIL_SENSOR off (SET_MESSAGE_INTERVAL -1)
    when the vehicle is found; told to keep them, it asks for them (0: every step)."""
    asked = [(m.param1, m.param2) for m in feed(CompanionNode(vehicle), [heartbeat()])
             if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL]
    assert sorted(asked) == sorted([(mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, -1),
                                    (mavlink.MAVLINK_MSG_ID_HIL_SENSOR, -1)])
    kept = feed(CompanionNode(vehicle, hil_state="all"), [heartbeat()])  # undoes an earlier one's
    assert sorted((m.param1, m.param2) for m in kept if m.get_type() == "COMMAND_LONG"
                  and m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL) == sorted(
        [(mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 0), (mavlink.MAVLINK_MSG_ID_HIL_SENSOR, 0)])
    with pytest.raises(ValueError, match="hil_state"):
        CompanionNode(vehicle, hil_state="some")


def test_the_interval_request_is_repeated_until_the_vehicle_answers_it(vehicle):
    node = CompanionNode(vehicle)

    def asked(out):
        return [m for m in out if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL]

    assert len(asked(feed(node, [heartbeat()], now=0.0))) == 2
    assert asked(node.poll(0.5)) == [] and node.next_deadline() <= 1.0
    assert len(asked(node.poll(1.0))) == 2  # lost (UDP, a noisy serial link): again
    feed(node, [from_vehicle(mavlink.MAVLink_command_ack_message(
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_RESULT_ACCEPTED, 0, 0, 1, 191))], now=1.1)
    assert asked(node.poll(5.0)) == []


def test_a_vehicle_that_restarted_is_asked_again_to_stop_the_unused_hil_messages(vehicle):
    """A restarted sim starts its step clock at 0 again and sends everything by default."""
    node = CompanionNode(vehicle)
    feed(node, [heartbeat()])

    def asked(out):
        return [m.param1 for m in out if m.get_type() == "COMMAND_LONG"
                and m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL]

    assert asked(feed(node, [odometry(500, rest())])) == []
    assert asked(feed(node, [odometry(501, rest())])) == []
    assert sorted(asked(feed(node, [odometry(0, rest())]))) == sorted(
        [mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, mavlink.MAVLINK_MSG_ID_HIL_SENSOR])
    assert asked(feed(node, [odometry(1, rest())])) == []


def test_disarmed_answers_every_state_with_neutral_and_the_same_time_usec(vehicle):
    node = connected(vehicle)
    out = feed(node, [odometry(7, rest())])
    assert types(out) == ["HIL_ACTUATOR_CONTROLS"]
    cmd = command(out)
    assert cmd.time_usec == 70_000
    assert list(cmd.controls[:8]) == [0.0] * 8  # 1500 µs
    assert cmd.flags & mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
    assert cmd.mode == 0  # computed for a disarmed vehicle


def test_armed_auto_mission_runs_the_offline_controller_unchanged(vehicle):
    node = connected(vehicle)
    feed(node, [heartbeat(True, CustomMode.AUTO), mission_current(0, state=mavlink.MISSION_STATE_ACTIVE)])
    # a mission start re-downloads the mission first: answer it
    node.poll(0.0)
    assert node.download is not None
    feed(node, [from_vehicle(mavlink.MAVLink_mission_count_message(255, 0, len(MISSION), 0))])
    for it in MISSION:
        feed(node, [item_int(it)])
    assert node.executing_mission
    reference = Controller.for_vehicle(path_from_mission(MISSION, DEFAULT_HOME), vehicle)
    x = rest()
    for k in range(5):
        cmd = command(feed(node, [odometry(k, x)]))
        pwm, _ = reference.step(k * 0.01, x.astype(np.float32).astype(float))
        assert np.allclose(cmd.controls[:8], controls_from_pwm(pwm)[:8], atol=1e-6)
        assert cmd.mode == mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    assert cmd.controls[0] > 0.05  # surging towards waypoint 1


def test_a_gain_set_on_the_vehicle_reaches_the_running_controller(vehicle):
    node = connected(vehicle)
    assert node.mission_ctl.params["yaw_kp"] == 80.0  # thesis table 3.1
    feed(node, [param("YAW_KP", 120.0)])
    assert node.mission_ctl.params["yaw_kp"] == 120.0
    feed(node, [param("SURGE_MAX", 0.0)])  # 0 on the vehicle = the thrusters' capacity
    assert node.mission_ctl.params["surge_max_n"] > 50.0


def test_reached_waypoints_are_reported_until_the_vehicle_moves_on(vehicle):
    node = flying(vehicle)
    x = rest()  # sitting on waypoint 0, at rest
    out = []
    for k in range(400):
        out += feed(node, [odometry(k, x)])
        if "MISSION_ITEM_REACHED" in types(out):
            break
    assert [m.seq for m in out if m.get_type() == "MISSION_ITEM_REACHED"] == [0]
    assert types(node.poll(0.6)).count("MISSION_ITEM_REACHED") == 1  # repeated: no confirmation yet
    feed(node, [mission_current(1, state=mavlink.MISSION_STATE_ACTIVE)], now=0.7)
    assert "MISSION_ITEM_REACHED" not in types(node.poll(1.5))


def test_a_ground_station_set_current_makes_the_controller_jump(vehicle):
    node = flying(vehicle)
    x = rest()
    x[0] = 3.0  # half-way along the first leg
    feed(node, [odometry(0, x)])
    feed(node, [mission_current(2, state=mavlink.MISSION_STATE_ACTIVE)])
    feed(node, [odometry(1, x)])
    assert node.mission_ctl.current_seq == 2


def test_states_stopping_means_neutral(vehicle):
    node = connected(vehicle, state_timeout_s=0.5)
    feed(node, [heartbeat(True, CustomMode.HOLD), odometry(3, rest())], now=10.0)
    assert "HIL_ACTUATOR_CONTROLS" not in types(node.poll(10.2))
    out = [m for m in node.poll(10.6) if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
    assert len(out) == 1 and list(out[0].controls[:8]) == [0.0] * 8


def test_hold_keeps_station_where_it_stopped(vehicle):
    node = connected(vehicle)
    feed(node, [heartbeat(True, CustomMode.HOLD)])
    x = rest()
    x[9] = -0.1  # rising: the vertical thrusters must push down
    cmd = command(feed(node, [odometry(0, x)]))
    assert cmd.mode == mavlink.MAV_MODE_FLAG_SAFETY_ARMED  # armed, not executing the mission
    assert all(c > 0 for c in cmd.controls[4:8])


def test_a_silent_vehicle_fails_the_download_and_keeps_the_previous_mission(vehicle):
    node = connected(vehicle)
    old = node.mission_ctl
    out = feed(node, [mission_current(0, total=5)])  # another mission on the vehicle
    assert types(out) == ["MISSION_REQUEST_LIST"]
    t, resent = 0.0, 0
    while not any("mission download failed" in e for e in node.events):
        t += 2.0
        resent += types(node.poll(t)).count("MISSION_REQUEST_LIST")
        assert t < 60
    assert resent == 5  # the spec's retries, then it gives up
    assert "MISSION_REQUEST_LIST" not in types(node.poll(t + 1.0))  # backs off before trying again
    assert "MISSION_REQUEST_LIST" in types(node.poll(t + 6.0))
    assert node.mission_ctl is old


def test_reached_is_sent_before_the_command_that_releases_the_next_step(vehicle):
    node = flying(vehicle)
    for k in range(400):
        out = feed(node, [odometry(k, rest())])
        if "MISSION_ITEM_REACHED" in types(out):
            assert types(out) == ["MISSION_ITEM_REACHED", "HIL_ACTUATOR_CONTROLS"]
            return
    raise AssertionError("waypoint 0 never reached")


def test_a_late_mission_current_after_our_report_is_not_a_jump_back(vehicle):
    node = flying(vehicle)
    x = rest()
    k = 0
    while node.mission_ctl.current_seq < 1:  # reach item 0 at the start point
        feed(node, [odometry(k, x)])
        k += 1
    x[0] = 6.0  # then sit on item 1: reached too, the controller moves on to 2
    while node.mission_ctl.current_seq < 2:
        feed(node, [odometry(k, x)])
        k += 1
        assert k < 2000
    feed(node, [mission_current(1, state=mavlink.MISSION_STATE_ACTIVE)])  # the vehicle, one report late
    feed(node, [odometry(k, x)])
    assert node.mission_ctl.current_seq == 2


def test_a_non_finite_state_is_answered_with_neutral_and_does_not_poison_the_pids(vehicle):
    node = flying(vehicle)
    bad = rest()
    bad[7] = math.nan
    cmd = command(feed(node, [odometry(0, bad)]))
    assert list(cmd.controls[:8]) == [0.0] * 8 and cmd.mode == 0
    assert any("non-finite" in e for e in node.events)
    x = rest()
    x[0] = 3.0
    good = command(feed(node, [odometry(1, x)]))
    assert all(math.isfinite(c) for c in good.controls) and any(c != 0.0 for c in good.controls[:8])


def test_an_upload_that_finishes_during_our_download_is_downloaded_again(vehicle):
    node = connected(vehicle)
    out = feed(node, [mission_current(0, total=4)])  # new mission B (4 items) on the vehicle
    assert types(out) == ["MISSION_REQUEST_LIST"]
    feed(node, [mission_current(0, total=5)])  # ... and C (5 items) while we download B
    out = feed(node, [from_vehicle(mavlink.MAVLink_mission_count_message(255, 0, 4, 0))])
    four = MISSION + [waypoint_from_local(3, 0.0, 6.0, 1.0, DEFAULT_HOME, 0.3)]
    for it in four:
        out = feed(node, [item_int(it)])
    assert "MISSION_REQUEST_LIST" in types(out) or "MISSION_REQUEST_LIST" in types(node.poll(0.0))


def test_a_repeated_state_gets_the_same_answer_without_stepping_again(vehicle):
    node = flying(vehicle)
    x = rest()
    x[0] = 3.0
    first = command(feed(node, [odometry(5, x)]))
    steps = node.steps
    again = command(feed(node, [odometry(5, x)]))  # the sim lost our answer and asks again
    assert node.steps == steps and list(again.controls) == list(first.controls)
    feed(node, [odometry(6, x)])
    assert node.steps == steps + 1


def _mis_version(value):
    return from_vehicle(mavlink.MAVLink_param_value_message(b"MIS_VERSION", float(value),
                                                            mavlink.MAV_PARAM_TYPE_INT32, 50, 0))


def test_a_new_mission_of_the_same_count_is_downloaded_when_mis_version_changes(vehicle):
    node = connected(vehicle)
    assert types(feed(node, [_mis_version(4), mission_current(0)], 1.0)) == []  # first value: nothing new
    assert types(feed(node, [_mis_version(4)], 1.1)) == []  # the same again (the periodic read)
    out = feed(node, [_mis_version(5), mission_current(0)], 1.2)  # same count, still at item 0
    assert types(out) == ["MISSION_REQUEST_LIST"] and node.download is not None
    polls = [m for m in node.poll(10.0) if m.get_type() == "PARAM_REQUEST_READ"]
    assert [m.param_id for m in polls] == ["MIS_VERSION"]  # asked with MISSION_CURRENT: a lost broadcast heals


def test_the_demo_notices_the_controller_even_while_waiting_for_other_messages():
    import socket


    from ruvifist_hil.mavlink.client import GroundStation

    gcs = GroundStation("udpin:127.0.0.1:0", say=lambda text: None)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        port = gcs.conn.port.getsockname()[1]
        mav = mavlink.MAVLink(None, 1, 1)
        text = b"Controller 1/191 connected (lockstep, first time_u"  # the first 50-char chunk
        tx.sendto(mavlink.MAVLink_statustext_message(6, text, 7, 0).pack(mav), ("127.0.0.1", port))
        tx.sendto(mavlink.MAVLink_param_value_message(b"WP_SPEED", 0.3, 9, 65, 5).pack(mav), ("127.0.0.1", port))
        assert gcs.conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=10) is not None  # skips the text
        assert gcs.controller_seen
    finally:
        tx.close()
        gcs.close()


def test_downloading_the_same_mission_again_keeps_the_running_controller(vehicle):
    """An upload bumps MIS_VERSION and moves MISSION_CURRENT: both make the controller check the
    mission. The same mission again (current flag aside) must not reset the PIDs mid-flight."""
    node = connected(vehicle)
    feed(node, [_mis_version(4)], 1.0)
    ctl, events = node.mission_ctl, list(node.events)
    assert types(feed(node, [_mis_version(5)], 1.1)) == ["MISSION_REQUEST_LIST"]
    download(node, [it._replace(current=1 if it.seq == 1 else 0) for it in MISSION])
    assert node.mission_ctl is ctl and node.events == events  # same mission: nothing changes
    changed = MISSION[:2] + [MISSION[2]._replace(x=MISSION[2].x + 10)]
    assert types(feed(node, [_mis_version(6)], 1.2)) == ["MISSION_REQUEST_LIST"]
    download(node, changed)
    assert node.mission_ctl is not ctl and node.events[-1] == "mission of 3 items downloaded"


# ---------------------------------------------------------------------------- which vehicle
def from_system(msg, sysid, comp=1):
    """``msg`` (a message as received) as received from system ``sysid``, component ``comp``."""
    return mavlink.MAVLink(None, 255, 0).parse_buffer(msg.pack(mavlink.MAVLink(None, sysid, comp)))[0]


def addressed(out):
    """The (target_system, target_component) pairs the messages are addressed to."""
    return {(m.target_system, m.target_component) for m in out if hasattr(m, "target_system")}


HOME_PARAMS = (("HOME_LAT", DEFAULT_HOME.lat_deg), ("HOME_LON", DEFAULT_HOME.lon_deg), ("HOME_ALT", DEFAULT_HOME.alt_m))


def test_a_vehicle_with_another_system_id_is_found_and_flown(vehicle):
    """MAV_SYS_ID 7: the node learns the vehicle from its HEARTBEAT, addresses everything to 7/1,
    sends as system 7 (a companion computer shares its vehicle's id), downloads its mission and
    flies on its states; system 1 is a stranger from then on."""
    node = CompanionNode(vehicle)
    assert node.target is None and node.system_id == 1  # (its HEARTBEAT goes out before it knows)
    assert feed(node, [odometry(1, rest())]) == []  # states of no vehicle found yet
    out = feed(node, [from_system(heartbeat(), 7)])
    assert node.connected and node.target == (7, 1) and node.system_id == 7
    assert "vehicle found: system 7, component 1" in node.events
    assert {"PARAM_REQUEST_LIST", "COMMAND_LONG"} <= set(types(out)) and addressed(out) == {(7, 1)}
    out = feed(node, [from_system(param(n, v), 7) for n, v in HOME_PARAMS])
    assert types(out) == ["MISSION_REQUEST_LIST"] and addressed(out) == {(7, 1)}
    assert node.download.target == (7, 1)
    out = feed(node, [from_system(from_vehicle(mavlink.MAVLink_mission_count_message(255, 0, len(MISSION), 0)), 7)])
    for it in MISSION:
        assert types(out) == ["MISSION_REQUEST_INT"] and addressed(out) == {(7, 1)}
        assert feed(node, [item_int(it)]) == []  # the same item from system 1: not our vehicle's
        out = feed(node, [from_system(item_int(it), 7)])
    assert types(out) == ["MISSION_ACK"] and addressed(out) == {(7, 1)} and node.mission_ctl is not None
    feed(node, [from_system(mission_current(0, state=mavlink.MISSION_STATE_ACTIVE), 7),
                from_system(heartbeat(True, CustomMode.AUTO), 7)])
    assert node.executing_mission
    x = rest()
    x[:3] = (0.5, 0.0, 1.0)
    cmd = command(feed(node, [from_system(odometry(3, x), 7)]))
    assert cmd.mode == mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    assert feed(node, [odometry(4, x), heartbeat()]) == [] and node.armed  # vehicle 1: ignored
    assert addressed(node.poll(10.0)) == {(7, 1)}


def test_ground_stations_and_companion_computers_are_not_taken_for_the_vehicle(vehicle):
    node = CompanionNode(vehicle)
    strangers = [
        from_system(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                                      0, 0, 0, 3), 255, 190),
        from_system(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                                      mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3), 1, 191),
        # a vehicle's other component (a camera): no autopilot
        from_system(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_CAMERA, mavlink.MAV_AUTOPILOT_INVALID,
                                                      0, 0, 4, 3), 1, 100),
        # a ground station that says it is a GCS but names an autopilot type (QGC-style)
        from_system(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_GENERIC,
                                                      0, 0, 4, 3), 254, 190),
    ]
    assert feed(node, strangers) == [] and node.target is None and not node.connected
    feed(node, [heartbeat()])
    assert node.target == (1, 1) and node.connected


def test_target_system_flies_that_vehicle_only(vehicle):
    """``--target-system 7``: vehicle 1 (heard first) is ignored and said once, 7 is flown."""
    node = CompanionNode(vehicle, target_system=7)
    assert node.system_id == 7  # already its own id before the vehicle is found
    assert feed(node, [heartbeat(), heartbeat(), odometry(1, rest())]) == [] and node.target is None
    assert [e for e in node.events if "ignored" in e] == [
        "vehicle 1 ignored: waiting for system 7 (--target-system)"]
    out = feed(node, [from_system(heartbeat(), 7, 1)])
    assert node.target == (7, 1) and addressed(out) == {(7, 1)}
    assert feed(node, [heartbeat(True, CustomMode.AUTO)]) == [] and not node.armed  # still a stranger
    with pytest.raises(ValueError, match="target_system"):
        CompanionNode(vehicle, target_system=0)


def test_the_process_sends_as_its_vehicle_and_says_which_it_waits_for(vehicle):
    """Frames leave with the node's system id: the placeholder (or --target-system) until the
    vehicle is found, the vehicle's after; component 191 always."""
    import socket

    from ruvifist_hil.companion.process import CompanionProcess
    from ruvifist_hil.mavlink.fastpath import header

    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(5.0)
    url = f"udpout:127.0.0.1:{rx.getsockname()[1]}"
    procs = []
    try:
        named = CompanionNode(vehicle, target_system=7)
        procs.append(CompanionProcess(url, named))
        assert "waiting for a HEARTBEAT of system 7 on udpout:127.0.0.1:" in procs[0].waiting_for()
        procs[0].send(named.poll(0.0))  # its HEARTBEAT
        assert header(rx.recv(65535))[5:7] == (7, 191)
        node = CompanionNode(vehicle)
        procs.append(CompanionProcess(url, node))
        assert procs[1].waiting_for().startswith("waiting for a HEARTBEAT on udpout:")
        procs[1].send(node.poll(0.0))
        assert header(rx.recv(65535))[5:7] == (1, 191)
        procs[1].send(node.handle(from_system(heartbeat(), 42), 0.1))  # found: vehicle 42
        h = header(rx.recv(65535))
        assert (h.sysid, h.compid) == (42, 191) and procs[1].waiting_for() is None
    finally:
        for proc in procs:
            proc.close()
        rx.close()


def test_a_sim_with_another_mav_sys_id_is_flown_end_to_end(vehicle, tmp_path):
    """The sim with MAV_SYS_ID 7 and the controller process on loopback, in one thread: the
    controller finds vehicle 7, downloads its mission and answers its states as 7/191."""
    import time

    from ruvifist_hil.companion.process import CompanionProcess
    from ruvifist_hil.mavlink.param import ParamStore
    from ruvifist_hil.mavlink.persist import save_mission
    from ruvifist_hil.simulator.server import SimServer

    tmp_path.mkdir(exist_ok=True)
    assert ParamStore(tmp_path / "params.json").set("MAV_SYS_ID", 7) is None
    save_mission(tmp_path / "mission.json", tuple(MISSION), 0)
    server = SimServer(gcs=[], controller=["udpin:127.0.0.1:0"], state_dir=tmp_path)
    texts = []
    send = server.send
    server.send = lambda outs: (texts.extend(o.msg.text for o in outs if o.msg.get_type() == "STATUSTEXT"),
                                send(outs))[1]
    proc = None
    try:
        assert server.autopilot.system_id == 7
        node = CompanionNode(vehicle, lockstep=False)
        proc = CompanionProcess(f"udpout:127.0.0.1:{server.links[0].local_address()[1]}", node)
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and not (node.mission_items and node.steps > 20):
            proc.run_once(0.002)
            server.run_once(0.002)
        assert node.target == (7, 1) and node.system_id == 7
        assert [(i.seq, i.x, i.y, i.z) for i in node.mission_items] == [(i.seq, i.x, i.y, i.z) for i in MISSION]
        assert node.steps > 20 and server.autopilot.hil.received > 0
        assert any(t.startswith("Controller 7/191 connected") for t in texts), texts
    finally:
        if proc is not None:
            proc.close()
        server.close()


def test_a_heartbeat_waiting_in_the_socket_after_a_stall_is_read_before_the_vehicle_is_called_lost(vehicle):  # noqa: F811
    """The loop came round 3.2 s after the last HEARTBEAT it read (a stall), but the next one
    arrived on time and waits in the socket: the process reads it first, no 'lost'."""
    import socket

    from ruvifist_hil.companion.process import CompanionProcess

    t = [0.0]
    node = CompanionNode(vehicle)
    proc = CompanionProcess("udpin:127.0.0.1:0", node, clock=lambda: t[0])
    veh = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        mav = mavlink.MAVLink(None, 1, 1)
        beat = bytes(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_GENERIC,
                                                       mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, 4, 3).pack(mav))
        veh.sendto(beat, proc.link.local_address())
        while not node.connected:
            proc.run_once(5.0)
        t[0] = 2.9
        veh.sendto(beat, proc.link.local_address())
        assert wait_readable(proc.link.filenos(), 10.0)  # it is there, unread
        t[0] = 3.2
        proc.run_once(0.0)
        assert node.connected and not node.lost and not any("lost" in e for e in node.events), node.events
        t[0] = 6.3
        proc.run_once(0.0)  # and with nothing waiting, 3.1 s on: lost
        assert node.lost and node.events[-1].startswith("vehicle lost")
    finally:
        veh.close()
        proc.close()
