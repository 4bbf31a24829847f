"""Opt-in hardware tier: the same emulator -> logger session on a real python-can interface.

Set ``RUVIFIST_CAN_INTERFACE`` and ``RUVIFIST_CAN_CHANNEL`` (e.g. ``socketcan`` / ``vcan0``,
or two ports of a USB adapter wired together with ``RUVIFIST_CAN_CHANNEL_2``); skipped otherwise.
"""
from __future__ import annotations

import os

import pytest

from ruvifist_hil.bench.logger import open_bus
from ruvifist_hil.bench.script import parse_script

INTERFACE = os.environ.get("RUVIFIST_CAN_INTERFACE")
CHANNEL = os.environ.get("RUVIFIST_CAN_CHANNEL")
CHANNEL_2 = os.environ.get("RUVIFIST_CAN_CHANNEL_2", CHANNEL)

pytestmark = pytest.mark.skipif(not (INTERFACE and CHANNEL), reason="set RUVIFIST_CAN_INTERFACE/CHANNEL")


def test_a_faulty_session_on_real_hardware_is_counted_exactly(tmp_path, session_runner):
    script = parse_script({"hold_s": 0.5, "ramp_s": 0.1, "rest_s": 0.6,
                           "tests": [{"preload_kg": 5, "loads_kg": [10, 20]}],
                           "faults": [{"at_s": 0.8, "node": 3, "kind": "bad_checksum", "frames": 3},
                                      {"at_s": 1.0, "node": 2, "kind": "counter_gap", "frames": 2}]})
    tx = open_bus(INTERFACE, CHANNEL)
    try:
        rx = open_bus(INTERFACE, CHANNEL_2)
        try:
            _, result = session_runner(tx, rx, script, tmp_path, speed=1.0)  # real bus: real time
        finally:
            rx.shutdown()
    finally:
        tx.shutdown()
    assert result.ok, result.reason
    assert result.health["3"]["checksum_failures"] == 3
    assert (result.health["2"]["counter_gaps"], result.health["2"]["missing_frames"]) == (1, 2)
