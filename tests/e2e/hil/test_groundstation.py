"""The one ground station and the one HIL launch sequence against a vehicle that is not system 1:
the sim as a process with MAV_SYS_ID 7 (a persisted parameter, as a real vehicle's), the controller
process and a pymavlink ground station on loopback - nothing told the vehicle's id."""
from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.launch import HilLaunch
from ruvifist_hil.mavlink.client import GroundStation, NotHeard, Refused
from ruvifist_hil.mavlink.heartbeat import CustomMode
from ruvifist_hil.mavlink.param import ParamStore
from ruvifist_hil.mission.files import load_plan

from tests.support.hil import MISSIONS

FLIGHT_S = 240.0  # lockstep on 2 shared cores: seconds, with headroom


@pytest.fixture
def vehicle_7(tmp_path):
    state = tmp_path / "state"
    state.mkdir()
    assert ParamStore(state / "params.json").set("MAV_SYS_ID", 7) is None
    launch = HilLaunch(state, pin=False)
    try:
        yield launch.start_sim()
    finally:
        launch.close()


def test_the_ground_station_learns_vehicle_7_and_the_launch_sequence_flies_it(vehicle_7):
    launch = vehicle_7
    gcs = launch.connect()
    assert gcs.target == (7, mavlink.MAV_COMP_ID_AUTOPILOT1)
    # parameters, missions and commands go to 7/1 and are answered by it
    assert gcs.set_param("WP_SPEED", 0.25) == pytest.approx(0.25)
    plan = load_plan(MISSIONS / "straight.plan")
    gcs.upload(plan.mission)
    assert [(i.seq, i.command, i.x, i.y, i.z) for i in gcs.download()] == \
        [(i.seq, i.command, i.x, i.y, i.z) for i in plan.mission]
    gcs.set_mode(CustomMode.ALT_HOLD)
    assert gcs.wait("HEARTBEAT", 10.0, lambda m: m.custom_mode == CustomMode.ALT_HOLD).get_srcSystem() == 7
    # a refusal comes with the vehicle's own words
    with pytest.raises(Refused, match=r"mode 1 refused by the vehicle \(MAV_RESULT_\w+\): Mode refused: "
                                      r"ArduSub mode ACRO \(1\) is not flown"):
        gcs.set_mode(1)
    # a ground station told to look for system 1 does not take vehicle 7 for it, and says so
    other = GroundStation(f"udpout:127.0.0.1:{launch.port('gcs')}", target_system=1)
    try:
        with pytest.raises(NotHeard, match=r"no HEARTBEAT from vehicle 1 on udpout:127\.0\.0\.1:\d+ within 3 s"):
            other.wait_heartbeat(3.0)
    finally:
        other.close()
    # the launch sequence: the controller finds vehicle 7 by itself, the mission is flown to its end
    launch.start_controller()
    launch.fly(plan)
    assert gcs.wait("HEARTBEAT", 10.0, lambda m: m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
                    and m.custom_mode == CustomMode.AUTO) is not None
    reached = gcs.wait("MISSION_ITEM_REACHED", FLIGHT_S, lambda m: m.seq == plan.mission[-1].seq,
                       what="last MISSION_ITEM_REACHED")
    assert reached.get_srcSystem() == 7
    gcs.disarm()


def test_a_command_nobody_acknowledges_is_resent_then_said_in_words():
    """The one retry policy: COMMAND_LONG to the explicit target, resent with confirmation + 1,
    then an error naming the command, the vehicle, the link and the tries."""
    import socket

    from ruvifist_hil.mavlink.client import Retry

    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # a vehicle that hears and never answers
    silent.bind(("127.0.0.1", 0))
    silent.settimeout(10.0)
    url = f"udpout:127.0.0.1:{silent.getsockname()[1]}"
    gcs = GroundStation(url, 7, 1, retry=Retry(tries=2, wait_s=0.2))
    try:
        with pytest.raises(NotHeard, match=rf"no COMMAND_ACK for MAV_CMD_COMPONENT_ARM_DISARM from vehicle 7/1 "
                                           rf"on {url} after 2 tries, 0.2 s apart"):
            gcs.arm()
        parser = mavlink.MAVLink(None, 7, 1)
        got = []
        while len(got) < 2:
            m = parser.parse_char(silent.recv(300))
            if m is not None and m.get_type() == "COMMAND_LONG":
                got.append(m)
        assert [(m.target_system, m.target_component, m.command, m.confirmation, m.param1) for m in got] == \
            [(7, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, k, 1.0) for k in (0, 1)]
    finally:
        gcs.close()
        silent.close()
