"""The controller node's sans-IO harness: vehicle messages as received (packed and parsed, so
they have a header), fed to a :class:`CompanionNode` with injected time. Shared by the node's
unit tests and the HIL tests that start from a connected node."""
import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

import sim
from ruvifist_hil.companion.node import CompanionNode
from ruvifist_hil.mavlink.heartbeat import CustomMode
from ruvifist_hil.mission.geo import Home
from ruvifist_hil.mission.items import waypoint_from_local

ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
# Home travels as float32 parameters (HOME_LAT/LON/ALT): pick one that float32 holds exactly.
DEFAULT_HOME = Home(43.75, 11.25, 0.0)
MISSION = [waypoint_from_local(0, 0.0, 0.0, 1.0, DEFAULT_HOME, 0.3),
           waypoint_from_local(1, 6.0, 0.0, 1.0, DEFAULT_HOME, 0.3),
           waypoint_from_local(2, 6.0, 6.0, 1.0, DEFAULT_HOME, 0.3)]


def from_vehicle(msg, comp=1):
    """``msg`` as received from vehicle 1 (packed and parsed, so it has a header)."""
    mav = mavlink.MAVLink(None, 1, comp)
    return mavlink.MAVLink(None, 255, 0).parse_buffer(msg.pack(mav))[0]


def heartbeat(armed=False, mode=CustomMode.HOLD):
    base = ARMED if armed else mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    return from_vehicle(mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_GENERIC, base, int(mode), 4, 3))


def param(name, value):
    return from_vehicle(mavlink.MAVLink_param_value_message(name.encode(), value,
                                                            mavlink.MAV_PARAM_TYPE_REAL32, 50, 0))


def mission_current(seq, total=len(MISSION), state=mavlink.MISSION_STATE_NOT_STARTED):
    return from_vehicle(mavlink.MAVLink_mission_current_message(seq, total, state, 0))


def odometry(step, x):
    return from_vehicle(mavlink.MAVLink_odometry_message(
        step * 10_000, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, *x[:3], list(x[3:7]),
        *x[7:13], [math.nan] * 21, [math.nan] * 21, 0, 0, 100))


def item_int(it):
    return from_vehicle(mavlink.MAVLink_mission_item_int_message(
        255, 0, it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1, it.param2,
        it.param3, it.param4, it.x, it.y, it.z, it.mission_type))


def feed(node, msgs, now=0.0):
    out = []
    for m in msgs:
        out += node.handle(m, now)
    return out


def types(out):
    return [m.get_type() for m in out]


def command(out):
    (cmd,) = [m for m in out if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
    return cmd


@pytest.fixture(scope="module")
def vehicle():
    return sim.load_vehicle()


def connected(vehicle, **kw):
    """A node that has found the vehicle, read home and downloaded MISSION."""
    node = CompanionNode(vehicle, **kw)
    out = feed(node, [heartbeat()])
    assert "PARAM_REQUEST_LIST" in types(out)
    out = feed(node, [param("HOME_LAT", DEFAULT_HOME.lat_deg), param("HOME_LON", DEFAULT_HOME.lon_deg),
                      param("HOME_ALT", DEFAULT_HOME.alt_m)])
    assert types(out) == ["MISSION_REQUEST_LIST"]
    out = feed(node, [from_vehicle(mavlink.MAVLink_mission_count_message(255, 0, len(MISSION), 0))])
    for it in MISSION:
        assert types(out) == ["MISSION_REQUEST_INT"] and out[0].seq == it.seq
        out = feed(node, [item_int(it)])
    assert types(out) == ["MISSION_ACK"]
    assert [(i.seq, i.x, i.y, i.z) for i in node.mission_items] == [(i.seq, i.x, i.y, i.z) for i in MISSION]
    assert node.mission_ctl is not None
    feed(node, [mission_current(0)])
    return node


def flying(vehicle):
    """A connected node, armed in AUTO with the mission active (as the vehicle reports it)."""
    node = connected(vehicle)
    node.download_wanted = False
    feed(node, [heartbeat(True, CustomMode.AUTO)])
    node.mission_state = mavlink.MISSION_STATE_ACTIVE
    return node


def rest():
    x = sim.rest_state()
    x[2] = 1.0
    return x


def download(node, items, now=2.0):
    out = feed(node, [from_vehicle(mavlink.MAVLink_mission_count_message(255, 0, len(items), 0))], now)
    for it in items:
        assert types(out) == ["MISSION_REQUEST_INT"] and out[0].seq == it.seq
        out = feed(node, [item_int(it)], now)
    assert types(out) == ["MISSION_ACK"]
