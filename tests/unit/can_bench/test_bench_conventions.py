"""Meta-tests: conventions of firmware_protocol and the bench that no single test would catch."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

from firmware_protocol.database import NODES, data_frame_name, heartbeat_frame_name, command_frame_name, ack_frame_name, load_database

BENCH_DIR = Path(__file__).resolve().parents[3] / "ruvifist_hil" / "bench"


def test_every_node_has_data_heartbeat_command_and_ack_frames_and_nothing_else():
    names = {m.name for m in load_database().messages}
    expected = {f(n) for n in NODES for f in (data_frame_name, heartbeat_frame_name, command_frame_name, ack_frame_name)}
    assert names == expected


def test_frame_ids_are_base_plus_node_id():
    db = load_database()
    for n in NODES:
        assert db.get_message_by_name(data_frame_name(n)).frame_id == 0x180 + n
        assert db.get_message_by_name(heartbeat_frame_name(n)).frame_id == 0x700 + n
        assert db.get_message_by_name(command_frame_name(n)).frame_id == 0x600 + n
        assert db.get_message_by_name(ack_frame_name(n)).frame_id == 0x580 + n


@pytest.mark.parametrize("module", ["pulley.py", "rig_model.py", "results.py", "health.py", "thesis_check.py"])
def test_physics_and_analysis_modules_do_no_io(module):
    tree = ast.parse((BENCH_DIR / module).read_text())
    imported = {alias.name.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    imported |= {node.module.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module}
    assert not imported & {"socket", "time", "can", "threading", "subprocess"}, module


def test_the_stopped_state_that_ends_a_session_is_the_dbcs():
    from ruvifist_hil.bench import health, nodes

    choices = load_database().get_message_by_name(heartbeat_frame_name(1)).get_signal_by_name("NodeState").choices
    stopped = {str(name): value for value, name in choices.items()}["STOPPED"]
    assert health.NODE_STOPPED == nodes.NODE_STOPPED == stopped
