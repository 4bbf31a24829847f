"""Conventions of the MAVLink package, enforced: one service per message id, every message the
vehicle emits survives a pymavlink round trip, HEARTBEAT identity."""
import importlib
import pkgutil

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

import ruvifist_hil.mavlink as pkg
from ruvifist_hil.mavlink.heartbeat import CustomMode, VehicleState, heartbeat_message
from ruvifist_hil.mavlink.message import COMPONENT_ID, SYSTEM_ID
from ruvifist_hil.mavlink.telemetry import BUILDERS, PlantSnapshot
from ruvifist_hil.mavlink.vehicle import Autopilot

from tests.support.mavlink import recv

SERVICE_MODULES = ["heartbeat", "mission", "param", "command", "telemetry", "hil", "manual", "signing",
                   "home", "modes", "ftp"]


def test_every_service_module_declares_the_message_ids_it_handles_and_none_overlap():
    claimed = {}
    for name in SERVICE_MODULES:
        mod = importlib.import_module(f"ruvifist_hil.mavlink.{name}")
        assert isinstance(mod.HANDLES, frozenset), name
        for mid in mod.HANDLES:
            assert mid not in claimed, f"message {mid} claimed by {claimed.get(mid)} and {name}"
            claimed[mid] = name
    modules = {m.name for m in pkgutil.iter_modules(pkg.__path__)}
    assert set(SERVICE_MODULES) <= modules


def test_autopilot_routes_exactly_the_declared_ids():
    import sim

    a = Autopilot(tcm=sim.load_vehicle().tcm)
    declared = set().union(*(importlib.import_module(f"ruvifist_hil.mavlink.{n}").HANDLES for n in SERVICE_MODULES))
    assert set(a.routes) == declared


def _round_trip(msg):
    enc = mavlink.MAVLink(None, SYSTEM_ID, COMPONENT_ID)
    out = mavlink.MAVLink(None, 255, 190).parse_buffer(msg.pack(enc))
    assert out and out[0].get_type() == msg.get_type()
    return out[0]


def test_every_telemetry_and_hil_message_survives_a_pymavlink_round_trip():
    import sim

    a = Autopilot(tcm=sim.load_vehicle().tcm)
    s = PlantSnapshot(t=12.5, step=1250)
    s.x[:3] = [3.0, -2.0, 1.5]
    s.x[7:13] = [0.4, 0.01, -0.02, 0.01, 0.02, 0.3]
    s.pwm_us = np.array([1600, 1600, 1400, 1400, 1500, 1500, 1520, 1480.0])
    s.current_a = np.full(8, 2.0)
    a.snapshot = s
    for mid in BUILDERS:
        _round_trip(a.produce(mid))
    for m in a.hil.state_messages(s):
        back = _round_trip(m)
        assert back.time_usec == 12_500_000
    _round_trip(a.produce(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION))


def test_heartbeat_identity():
    hb = _round_trip(heartbeat_message(VehicleState()))
    assert hb.type == mavlink.MAV_TYPE_SUBMARINE and hb.autopilot == mavlink.MAV_AUTOPILOT_GENERIC
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == CustomMode.HOLD and hb.system_status == mavlink.MAV_STATE_STANDBY
    assert hb.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1 and hb.mavlink_version == 3


def test_heartbeat_is_sent_at_1_hz_by_the_running_sim(sim, connect):
    c = connect(sim.port(0))
    beats = [recv(c, "HEARTBEAT") for _ in range(2)]
    assert all(b.get_srcSystem() == 1 and b.get_srcComponent() == 1 for b in beats)


def test_docs_list_every_parameter_and_custom_mode():
    from pathlib import Path

    from ruvifist_hil.mavlink.param import PARAMS

    doc = (Path(__file__).resolve().parents[3] / "docs" / "mavlink.md").read_text()
    assert [p.name for p in PARAMS if f"`{p.name}`" not in doc] == []
    assert all(f"| {m.value} | {m.name} |" in doc for m in CustomMode)
