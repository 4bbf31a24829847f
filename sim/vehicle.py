"""Vehicle description: load and validate the YAML, derive Fossen's matrices once.

The file (``sim/vehicle.yaml`` is RUVIFIST from thesis table 2.2 and (2.52)) is checked on load;
a wrong file raises :class:`VehicleConfigError` naming the key, the value found and what was
expected, so that a lab engineer editing the YAML knows what to fix.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .kinematics import smtrx
from .t200 import T200Table

DEFAULT_VEHICLE = Path(__file__).with_name("vehicle.yaml")
DATA_DIR = Path(__file__).with_name("data")


class VehicleConfigError(ValueError):
    """A vehicle YAML that cannot describe a vehicle; the message says where and why."""


@dataclass(frozen=True)
class Vehicle:
    """Parameters of one vehicle in SI units, with the constant matrices of the model.

    Attributes follow Fossen (2021): ``M_RB`` (2.19), ``M_A`` (2.30), ``M = M_RB + M_A``,
    ``D_lin``/``D_quad`` the magnitudes of the diagonal damping (2.32), ``tcm`` the thrust
    configuration matrix T (2.52), rows X Y Z K M N, one column per thruster.
    """

    name: str
    m: float
    W: float
    B: float
    I_o: np.ndarray
    r_g: np.ndarray
    r_b: np.ndarray
    M_A: np.ndarray
    D_lin: np.ndarray
    D_quad: np.ndarray
    tcm: np.ndarray
    t200: T200Table
    voltage_v: float
    dead_time_s: float
    time_constant_s: float
    source: str = ""
    M_RB: np.ndarray = field(init=False, repr=False)
    M: np.ndarray = field(init=False, repr=False)
    M_inv: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        m, S = self.m, smtrx(self.r_g)
        M_RB = np.block([[m * np.eye(3), -m * S], [m * S, self.I_o]])  # (2.19)
        M = M_RB + self.M_A
        object.__setattr__(self, "M_RB", M_RB)
        object.__setattr__(self, "M", M)
        object.__setattr__(self, "M_inv", np.linalg.inv(M))

    @property
    def n_thrusters(self) -> int:
        return self.tcm.shape[1]

    def with_changes(self, **changes: Any) -> "Vehicle":
        """A copy with some parameters changed (for example ``voltage_v=12.0``), re-derived."""
        return replace(self, **changes)


# ---------------------------------------------------------------- validation helpers
def _get(tree: dict, path: str) -> Any:
    node: Any = tree
    walked = []
    for key in path.split("."):
        walked.append(key)
        if not isinstance(node, dict) or key not in node:
            where = ".".join(walked[:-1]) or "the top level"
            raise VehicleConfigError(f"missing key '{'.'.join(walked)}' (expected under {where})")
        node = node[key]
    return node


def _number(tree: dict, path: str, *, positive: bool = False, nonneg: bool = False) -> float:
    value = _get(tree, path)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise VehicleConfigError(f"'{path}' is {value!r} ({type(value).__name__}); expected a number")
    value = float(value)
    if not math.isfinite(value):
        raise VehicleConfigError(f"'{path}' is {value!r}; expected a finite number")
    if positive and value <= 0.0:
        raise VehicleConfigError(f"'{path}' is {value!r}; expected a positive number")
    if nonneg and value < 0.0:
        raise VehicleConfigError(f"'{path}' is {value!r}; expected a number >= 0")
    return value


def _array(tree: dict, path: str, shape: tuple[int, ...], *, nonneg: bool = False) -> np.ndarray:
    value = _get(tree, path)
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise VehicleConfigError(
            f"'{path}' is {value!r}; expected numbers in shape {'x'.join(map(str, shape))}") from None
    if arr.shape != shape:
        raise VehicleConfigError(
            f"'{path}' has shape {'x'.join(map(str, arr.shape)) or 'scalar'}; "
            f"expected {'x'.join(map(str, shape))}")
    if not np.all(np.isfinite(arr)):
        raise VehicleConfigError(f"'{path}' is {value!r}; expected finite numbers")
    if nonneg and np.any(arr < 0.0):
        raise VehicleConfigError(f"'{path}' is {value!r}; expected magnitudes >= 0 (the sign is in the model)")
    return arr


def _positive_definite(path: str, matrix: np.ndarray) -> None:
    sym = 0.5 * (matrix + matrix.T)
    eig = np.linalg.eigvalsh(sym)
    if eig.min() <= 0.0:
        raise VehicleConfigError(
            f"{path} is not positive definite (smallest eigenvalue {eig.min():.4g}); "
            "check the inertia, the products of inertia and the centre of gravity")


def vehicle_from_dict(tree: dict, *, base_dir: Path = DATA_DIR, source: str = "<dict>") -> Vehicle:
    """Build a validated :class:`Vehicle` from the parsed YAML tree."""
    if not isinstance(tree, dict):
        raise VehicleConfigError(f"{source}: expected a mapping of keys at the top level, got {type(tree).__name__}")
    try:
        rb = "rigid_body"
        m = _number(tree, f"{rb}.mass_kg", positive=True)
        W = _number(tree, f"{rb}.weight_n", positive=True)
        B = _number(tree, f"{rb}.buoyancy_n", nonneg=True)
        inertia = {k: _number(tree, f"{rb}.inertia_kg_m2.{k}") for k in ("Ix", "Iy", "Iz", "Ixy", "Ixz", "Iyz")}
        for k in ("Ix", "Iy", "Iz"):
            if inertia[k] <= 0.0:
                raise VehicleConfigError(f"'{rb}.inertia_kg_m2.{k}' is {inertia[k]!r}; expected a positive number")
        I_o = np.array([[inertia["Ix"], -inertia["Ixy"], -inertia["Ixz"]],
                        [-inertia["Ixy"], inertia["Iy"], -inertia["Iyz"]],
                        [-inertia["Ixz"], -inertia["Iyz"], inertia["Iz"]]])
        r_g = _array(tree, f"{rb}.center_of_gravity_m", (3,))
        r_b = _array(tree, f"{rb}.center_of_buoyancy_m", (3,))
        M_A = np.diag(_array(tree, "added_mass", (6,), nonneg=True))
        D_lin = _array(tree, "damping.linear", (6,), nonneg=True)
        D_quad = _array(tree, "damping.quadratic", (6,), nonneg=True)
        tcm = np.array(_get(tree, "thrust_configuration"), dtype=object)
        try:
            tcm = np.array(tcm.tolist(), dtype=float)
        except (TypeError, ValueError):
            raise VehicleConfigError(
                f"'thrust_configuration' must be 6 rows (X Y Z K M N) of 8 numbers; got {tcm.tolist()!r}") from None
        if tcm.shape != (6, 8):
            raise VehicleConfigError(
                f"'thrust_configuration' has shape {'x'.join(map(str, tcm.shape))}; "
                "expected 6x8 (rows X Y Z K M N, one column per thruster)")
        if not np.all(np.isfinite(tcm)):
            raise VehicleConfigError("'thrust_configuration' contains a value that is not a finite number")
        table_name = _get(tree, "thrusters.performance_table")
        if not isinstance(table_name, str):
            raise VehicleConfigError(f"'thrusters.performance_table' is {table_name!r}; expected a file name")
        voltage = _number(tree, "thrusters.supply_voltage_v", positive=True)
        dead = _number(tree, "thrusters.dead_time_s", nonneg=True)
        tau = _number(tree, "thrusters.time_constant_s", positive=True)
    except VehicleConfigError as exc:
        raise VehicleConfigError(f"{source}: {exc}") from None

    table_path = Path(table_name)
    if not table_path.is_absolute():
        candidates = [base_dir / table_path, DATA_DIR / table_path]
        table_path = next((p for p in candidates if p.exists()), candidates[0])
    try:
        t200 = T200Table.from_csv(table_path)
    except ValueError as exc:
        raise VehicleConfigError(f"{source}: 'thrusters.performance_table': {exc}") from None
    if not t200.v_min <= voltage <= t200.v_max:
        raise VehicleConfigError(
            f"{source}: 'thrusters.supply_voltage_v' is {voltage}; the T200 table covers "
            f"{t200.v_min:g}-{t200.v_max:g} V")
    try:
        vehicle = Vehicle(name=str(tree.get("name", "vehicle")), m=m, W=W, B=B, I_o=I_o, r_g=r_g, r_b=r_b,
                          M_A=M_A, D_lin=D_lin, D_quad=D_quad, tcm=tcm, t200=t200, voltage_v=voltage,
                          dead_time_s=dead, time_constant_s=tau, source=source)
    except np.linalg.LinAlgError:
        raise VehicleConfigError(f"{source}: M_RB + M_A (2.19) is singular; check the inertia, the "
                                 "centre of gravity and the added mass") from None
    try:
        _positive_definite("M_RB (2.19)", vehicle.M_RB)
    except VehicleConfigError as exc:
        raise VehicleConfigError(f"{source}: {exc}") from None
    return vehicle


def load_vehicle(path: str | Path | None = None) -> Vehicle:
    """Load and validate a vehicle YAML (default: the shipped RUVIFIST description)."""
    path = Path(path) if path is not None else DEFAULT_VEHICLE
    try:
        text = path.read_text()
    except OSError as exc:
        raise VehicleConfigError(f"cannot read vehicle file {path}: {exc.strerror}") from None
    try:
        tree = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise VehicleConfigError(f"{path}: not valid YAML: {exc}") from None
    return vehicle_from_dict(tree, base_dir=path.parent, source=str(path))
