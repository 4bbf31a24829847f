"""The controller's tunables are one table (ruvifist_hil/control/params.py); the defaults, ids,
kernel indices, the vehicle's parameter definitions, validation and the docs tables are derived
from it and cannot drift from it."""
from __future__ import annotations

import ast
import dataclasses
import math
import random
from pathlib import Path

import pytest

import sim
from ruvifist_hil.control import controller as control
from ruvifist_hil.control import params as control_params
from ruvifist_hil.control.controller import Controller
from ruvifist_hil.control.params import (BY_ID, BY_NAME, CONTROL_PARAMS, DEFAULT_PARAMS, KERNEL_SLOTS,
                                         PARAM_IDS, PARAM_NAMES, ControlParam, kernel_slots)
from ruvifist_hil.control.guidance import path_from_points
from ruvifist_hil.mavlink import param as vehicle_param
from ruvifist_hil.mavlink.param import PARAMS, ParamStore, f32

ROOT = Path(__file__).resolve().parents[2]
CONTROL_PY = ROOT / "ruvifist_hil" / "control" / "controller.py"


@pytest.fixture(scope="module")
def vehicle():
    return sim.load_vehicle()


@pytest.fixture
def ctrl(vehicle):
    return Controller.for_vehicle(path_from_points([[0, 0, 2], [10, 0, 2]]), vehicle)


def test_the_table_is_small_frozen_records_with_unique_names_and_ids():
    assert CONTROL_PARAMS and all(type(p) is ControlParam for p in CONTROL_PARAMS)
    with pytest.raises(dataclasses.FrozenInstanceError):
        CONTROL_PARAMS[0].default = 2.0
    names = [p.name for p in CONTROL_PARAMS]
    ids = [p.mavlink_id for p in CONTROL_PARAMS]
    assert len(set(names)) == len(names) and len(set(ids)) == len(ids)
    assert all(len(i) <= 16 and i.isupper() for i in ids)  # PARAM_SET ids, no NUL at 16
    for p in CONTROL_PARAMS:
        assert p.lo < p.hi and p.doc
        assert p.lo <= p.wire_default <= p.hi
        assert p.capacity == math.isnan(p.default)  # NaN only for "the thrusters' capacity"


def test_the_dead_cruise_gate_entries_are_gone():
    for name in ("gate_full_cruise_rad", "gate_zero_cruise_rad", "gate_speed_mps"):
        assert name not in BY_NAME
    assert "cruise" not in (ROOT / "ruvifist_hil" / "control" / "params.py").read_text()


def test_thesis_table_3_1_defaults():
    gains = {k: DEFAULT_PARAMS[k] for k in ("surge_kp", "surge_ki", "surge_kd", "yaw_kp", "yaw_ki", "yaw_kd")}
    assert gains == {"surge_kp": 35.0, "surge_ki": 0.10, "surge_kd": 20.0,
                     "yaw_kp": 80.0, "yaw_ki": 0.15, "yaw_kd": 35.0}


def test_defaults_ids_and_lookups_come_from_the_table_in_its_order():
    assert list(DEFAULT_PARAMS) == list(PARAM_NAMES) == [p.name for p in CONTROL_PARAMS]
    assert all(DEFAULT_PARAMS[p.name] is p.default for p in CONTROL_PARAMS)
    assert PARAM_IDS == {p.name: p.mavlink_id for p in CONTROL_PARAMS}
    assert BY_ID == {p.mavlink_id: p for p in CONTROL_PARAMS}
    assert BY_NAME == {p.name: p for p in CONTROL_PARAMS}
    # control.py re-exports them (the controller process and `run` import them from there)
    assert control.DEFAULT_PARAMS is DEFAULT_PARAMS and control.PARAM_IDS is PARAM_IDS
    assert control.PARAM_NAMES is PARAM_NAMES


def test_a_controller_starts_at_the_defaults_in_table_order(ctrl):
    assert list(ctrl.params) == list(PARAM_NAMES)
    for p in CONTROL_PARAMS:
        if p.capacity:  # NaN: the allocator's capacity for the axis, a positive force/moment
            assert ctrl.params[p.name] == ctrl._capacity[p.name] > 0
        else:
            assert ctrl.params[p.name] == p.default


# ---------------------------------------------------------------------------- kernel indices
def _kernel_lookups() -> dict[str, str]:
    """``P_X = KERNEL_SLOTS["name"]`` assignments of control.py: constant -> parameter name."""
    found = {}
    for node in ast.parse(CONTROL_PY.read_text()).body:
        if (isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name)
                and node.targets[0].id.startswith("P_") and isinstance(node.value, ast.Subscript)
                and isinstance(node.value.value, ast.Name) and node.value.value.id == "KERNEL_SLOTS"):
            found[node.targets[0].id] = ast.literal_eval(node.value.slice)
    return found


def _names_read_in_kernel() -> set[str]:
    """Names used inside the compiled functions of control.py."""
    used = set()
    for node in ast.parse(CONTROL_PY.read_text()).body:
        if isinstance(node, ast.FunctionDef) and any(
                isinstance(d, ast.Call) and getattr(d.func, "id", "") == "njit" for d in node.decorator_list):
            used |= {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}
    return used


def test_each_kernel_index_is_looked_up_by_its_name_and_every_tunable_is_read():
    lookups = _kernel_lookups()
    # every constant is its own parameter's slot, one constant per parameter, every slot taken
    for const, name in lookups.items():
        assert getattr(control, const) == KERNEL_SLOTS[name], const
    assert len(set(lookups.values())) == len(lookups)
    assert sorted(KERNEL_SLOTS.values()) == list(range(len(CONTROL_PARAMS))) == list(range(control.N_PARAMS))
    # every tunable has a kernel index, and the kernel reads each one: no dead table entries
    assert set(lookups.values()) == set(PARAM_NAMES)
    assert set(lookups) <= _names_read_in_kernel()
    # no positional unpack of the parameter vector is left
    assert "range(len(PARAM_NAMES))" not in CONTROL_PY.read_text()


def test_kernel_indices_do_not_depend_on_the_table_order():
    rng = random.Random(13)
    for _ in range(20):
        shuffled = list(CONTROL_PARAMS)
        rng.shuffle(shuffled)
        assert kernel_slots(tuple(shuffled)) == KERNEL_SLOTS
    assert kernel_slots(tuple(reversed(CONTROL_PARAMS))) == KERNEL_SLOTS


def test_set_param_writes_the_slot_the_kernel_reads_for_that_name(ctrl):
    values = {}
    for i, p in enumerate(CONTROL_PARAMS):
        value = p.lo + (p.hi - p.lo) * (i + 1) / (len(CONTROL_PARAMS) + 2)  # distinct, in range
        if p.name == "gate_zero_rad":
            value = max(value, ctrl.params["gate_full_rad"] + 0.01)  # above gate_full: not clamped
        ctrl.set_param(p.mavlink_id if i % 2 else p.name, value)
        values[p.name] = value
    prm = ctrl._work[control.W_PRM:control.W_ST]
    for const, name in _kernel_lookups().items():
        assert prm[getattr(control, const)] == values[name], (const, name)
    assert ctrl.params == values


# ---------------------------------------------------------------------------- the vehicle
def test_the_vehicles_parameter_definitions_are_the_table():
    ids = [p.name for p in PARAMS]
    start = ids.index(CONTROL_PARAMS[0].mavlink_id)
    block = PARAMS[start:start + len(CONTROL_PARAMS)]  # one block, in table order
    for d, p in zip(block, CONTROL_PARAMS):
        assert (d.name, d.default, d.min, d.max, d.unit, d.doc) == \
            (p.mavlink_id, f32(p.wire_default), p.lo, p.hi, p.unit, p.doc)
        assert d.type == vehicle_param.REAL32 and not d.whole and not d.read_only
    others = [i for i in ids if i not in BY_ID]
    assert len(others) == 35 and len(PARAMS) == 70  # the count README.md and docs state


def test_wire_values_zero_is_capacity_for_limits_only():
    for p in CONTROL_PARAMS:
        if p.capacity:
            assert p.wire_default == 0.0 and math.isnan(p.from_wire(0.0)) and p.to_wire(math.nan) == 0.0
            assert p.from_wire(50.0) == 50.0 == p.to_wire(50.0)
        else:
            assert p.wire_default == p.default and p.from_wire(0.0) == 0.0
        assert p.to_controller(1.5) == p.from_wire(1.5)  # the controller process's name


# ---------------------------------------------------------------------------- validation
@pytest.mark.parametrize("p", CONTROL_PARAMS, ids=lambda p: p.name)
def test_controller_and_vehicle_accept_and_refuse_the_same_values(p, ctrl):
    store = ParamStore()
    step = max(1.0, abs(p.lo), abs(p.hi)) * 1e-3
    for value in (p.lo, p.hi, 0.5 * (p.lo + p.hi)):
        ctrl.set_param(p.name, value)
        assert store.set(p.mavlink_id, value) is None
    for value in (p.lo - step, p.hi + step):
        with pytest.raises(ValueError) as err:
            ctrl.set_param(p.name, value)
        assert str(err.value) == (f"controller parameter {p.name} ({p.mavlink_id}) must be within "
                                  f"{p.range_text}, got {value:g}")
        assert p.unit in str(err.value) and p.check(value) == str(err.value)
        assert "outside" in store.set(p.mavlink_id, value)
    for value in (math.inf, -math.inf):
        with pytest.raises(ValueError, match=f"{p.name} .* must be a finite number"):
            ctrl.set_param(p.mavlink_id, value)
    if p.capacity:  # NaN: back to the thrusters' capacity
        ctrl.set_param(p.name, math.nan)
        assert ctrl.params[p.name] == ctrl._capacity[p.name]
    else:
        with pytest.raises(ValueError, match="finite"):
            ctrl.set_param(p.name, math.nan)
    ctrl.set_param(p.name, p.default)


def test_capacity_flags_are_the_limits_the_controller_fills_in(ctrl):
    assert {p.name for p in CONTROL_PARAMS if p.capacity} == set(ctrl._capacity)


# ---------------------------------------------------------------------------- docs
def _table_in(doc: Path, header: str) -> str:
    lines = doc.read_text().splitlines(keepends=True)
    assert [line for line in lines if line == header + "\n"] == [header + "\n"], f"{doc}: one table"
    i = lines.index(header + "\n")
    j = i
    while j < len(lines) and lines[j].startswith("|"):
        j += 1
    return "".join(lines[i:j])


@pytest.mark.parametrize("doc, render, command", [
    ("docs/control.md", control_params.markdown_table, "python -m ruvifist_hil.control.params"),
    ("docs/mavlink.md", vehicle_param.markdown_table, "python -m ruvifist_hil.mavlink.param"),
])
def test_the_docs_contain_exactly_the_rendered_table(doc, render, command):
    rendered = render()
    assert _table_in(ROOT / doc, rendered.splitlines()[0]) == rendered, \
        f"{doc} differs from the parameter table: paste the output of `{command}`"


def test_the_rendered_tables_list_every_tunable_and_escape_pipes():
    ours = control_params.markdown_table().splitlines()[2:]
    assert [row.split(" | ")[0] for row in ours] == [f"| `{p.name}`" for p in CONTROL_PARAMS]
    vehicle = vehicle_param.markdown_table().splitlines()[2:]
    assert [row.split(" | ")[0] for row in vehicle] == [f"| `{p.name}`" for p in PARAMS]
    for row in ours + vehicle:  # a bare | inside a cell would split it into more columns
        assert row.replace(r"\|", "").count("|") == 7, row
