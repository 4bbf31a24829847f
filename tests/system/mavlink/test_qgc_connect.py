"""QGroundControl's initial connect sequence, played as its source defines it, against a signed sim.

QGC cannot run here (no package, no display), so this test plays its ``InitialConnectStateMachine``
(mavlink/qgroundcontrol ``src/Vehicle/InitialConnectStateMachine.cc``) with pymavlink, state by
state, each waiting for what QGC waits for:

1. REQUEST_MESSAGE(AUTOPILOT_VERSION) -> capabilities;
2. REQUEST_MESSAGE(PROTOCOL_VERSION, 300) - skipped by QGC for ArduPilot firmware only, which this
   vehicle does not claim; a failure here makes QGC cap the link at MAVLink 1 (no signing);
3. component information (REQUEST_MESSAGE COMPONENT_METADATA, then COMPONENT_INFORMATION): must
   be answered, here by a refusal, so that QGC moves on instead of waiting for its timeouts;
   standard modes (``StandardModes::request``, daily builds): REQUEST_MESSAGE(AVAILABLE_MODES,
   index) for index 1, 2, ... until ``mode_index`` reaches ``number_modes``; QGC then lists the
   vehicle's modes by those names;
4. parameters (PARAM_REQUEST_LIST), 5. the mission (MISSION_REQUEST_LIST), 6./7. fence and rally
   only if AUTOPILOT_VERSION declares MISSION_FENCE / MISSION_RALLY.

With the sim's signing key, every frame must stay MAVLink 2 and signed both ways, and an unsigned
write must still be refused.
"""
import hashlib

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink import persist
from ruvifist_hil.mavlink.spec_messages import register
from ruvifist_hil.mission.geo import DEFAULT_HOME
from ruvifist_hil.mission.items import FENCE, RALLY, MissionItem

from tests.support.mavlink import GCS_COMPID, GCS_SYSID, recv, udp_client

KEY = hashlib.sha256(b"ruvifist qgc key").digest()
COMPONENT_METADATA, COMPONENT_INFORMATION, AVAILABLE_MODES = 397, 395, 435


def request_message(c, msg_id: int, want: str | None, param2: float = 0):
    """Vehicle::requestMessage: COMMAND_LONG REQUEST_MESSAGE -> (ACK result, the message or None)."""
    c.mav.command_long_send(1, mavlink.MAV_COMP_ID_AUTOPILOT1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                            msg_id, param2, 0, 0, 0, 0, 0)
    got, ack = None, None
    types = ["COMMAND_ACK"] + ([want] if want else [])
    while ack is None or (want and got is None and ack.result == mavlink.MAV_RESULT_ACCEPTED):
        m = recv(c, types, timeout=5.0, condition=lambda m: m.get_type() != "COMMAND_ACK"
                 or m.command == mavlink.MAV_CMD_REQUEST_MESSAGE)
        if m.get_type() == "COMMAND_ACK":
            ack = m
        else:
            got = m
    return ack.result, got


#: what the vehicle holds when QGC connects: an inclusion circle of 30 m around home, a rally point
FENCE_ITEMS = (MissionItem(0, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 30.0,
                           x=round(DEFAULT_HOME.lat_deg * 1e7), y=round(DEFAULT_HOME.lon_deg * 1e7), mission_type=FENCE),)
RALLY_ITEMS = (MissionItem(0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_CMD_NAV_RALLY_POINT,
                           x=round(DEFAULT_HOME.lat_deg * 1e7) + 100, y=round(DEFAULT_HOME.lon_deg * 1e7), z=-1.0,
                           mission_type=RALLY),)


@pytest.fixture
def qgc(make_sim, tmp_path):
    """A signed sim holding a fence and a rally point, and a pymavlink 'QGC' holding the key
    (QGC's own signing setup)."""
    register(mavlink)  # pymavlink 2.4.50's dialect has no PROTOCOL_VERSION, AVAILABLE_MODES: decode them like QGC
    persist.save_mission(tmp_path / "state" / "fence.json", FENCE_ITEMS, 0)
    persist.save_mission(tmp_path / "state" / "rally.json", RALLY_ITEMS, 0)
    sim = make_sim(signing_key=KEY, state_dir=tmp_path / "state")
    c = udp_client(sim.port(0), GCS_SYSID, GCS_COMPID)
    c.setup_signing(KEY, sign_outgoing=True)
    frames = []
    original = c.mav.decode

    def decode(msgbuf):  # every frame the vehicle sends this GCS, as the parser sees it
        frames.append(bytes(msgbuf))
        return original(msgbuf)

    c.mav.decode = decode
    try:
        yield sim, c, frames
    finally:
        c.close()


def test_qgc_initial_connect_keeps_mavlink2_and_signing(qgc):
    sim, c, frames = qgc
    c.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    hb = recv(c, "HEARTBEAT")
    assert hb.autopilot != mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA  # so QGC does ask for PROTOCOL_VERSION

    result, version = request_message(c, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION")
    assert result == mavlink.MAV_RESULT_ACCEPTED
    caps = version.capabilities
    assert caps & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 and caps & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert not caps & mavlink.MAV_PROTOCOL_CAPABILITY_FTP  # QGC then reads parameters the plain way

    result, proto = request_message(c, 300, "PROTOCOL_VERSION")
    assert result == mavlink.MAV_RESULT_ACCEPTED and proto is not None
    assert proto.max_version >= 200  # QGC keeps MAVLink 2 (_setMaxProtoVersionFromBothSources)

    for msg_id in (COMPONENT_METADATA, COMPONENT_INFORMATION):  # answered, not left to time out
        result, _ = request_message(c, msg_id, None)
        assert result in (mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_UNSUPPORTED)
    modes, index = {}, 1
    while True:
        result, mode = request_message(c, AVAILABLE_MODES, "AVAILABLE_MODES", index)
        assert result == mavlink.MAV_RESULT_ACCEPTED and mode.mode_index == index
        modes[mode.custom_mode] = (mode.mode_name, mode.standard_mode)
        if mode.mode_index >= mode.number_modes:
            break
        index += 1
    assert modes == {2: ("ALT_HOLD", mavlink.MAV_STANDARD_MODE_ALTITUDE_HOLD),
                     3: ("AUTO", mavlink.MAV_STANDARD_MODE_MISSION), 4: ("GUIDED", 0), 9: ("SURFACE", 0),
                     16: ("POSHOLD", mavlink.MAV_STANDARD_MODE_POSITION_HOLD), 19: ("MANUAL", 0)}

    c.mav.param_request_list_send(1, mavlink.MAV_COMP_ID_AUTOPILOT1)
    first = recv(c, "PARAM_VALUE")
    seen = {first.param_index}
    while len(seen) < first.param_count:
        seen.add(recv(c, "PARAM_VALUE").param_index)

    # QGC's GeoFenceController / RallyPointController transfer fence and rally only if these are set
    assert caps & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    assert caps & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    for mtype, stored in ((mavlink.MAV_MISSION_TYPE_MISSION, ()), (FENCE, FENCE_ITEMS), (RALLY, RALLY_ITEMS)):
        c.mav.mission_request_list_send(1, mavlink.MAV_COMP_ID_AUTOPILOT1, mtype)  # QGC's PlanManager
        count = recv(c, "MISSION_COUNT", condition=lambda m: m.mission_type == mtype)
        assert count.count == len(stored)
        for it in stored:
            c.mav.mission_request_int_send(1, mavlink.MAV_COMP_ID_AUTOPILOT1, it.seq, mtype)
            got = recv(c, "MISSION_ITEM_INT", condition=lambda m: m.mission_type == mtype and m.seq == it.seq)
            assert (got.command, got.frame, got.param1, got.x, got.y, got.z) == (
                it.command, it.frame, it.param1, it.x, it.y, it.z)
        c.mav.mission_ack_send(1, mavlink.MAV_COMP_ID_AUTOPILOT1, mavlink.MAV_MISSION_ACCEPTED, mtype)

    # signing works on the link QGC kept at MAVLink 2: a signed write is done, an unsigned refused
    c.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert recv(c, "COMMAND_ACK", condition=lambda m: m.command == 400).result == mavlink.MAV_RESULT_ACCEPTED
    c.mav.signing.sign_outgoing = False
    c.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
    assert recv(c, "COMMAND_ACK", condition=lambda m: m.command == 400).result == mavlink.MAV_RESULT_DENIED
    assert sim.server.autopilot.state.armed

    assert frames and all(f[0] == mavlink.PROTOCOL_MARKER_V2 for f in frames)  # never MAVLink 1
    assert all(f[2] & mavlink.MAVLINK_IFLAG_SIGNED for f in frames)  # every frame signed
    assert c.mav.signing.badsig_count == 0 and c.mav.signing.goodsig_count >= len(frames)
