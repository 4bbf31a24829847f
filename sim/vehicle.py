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
#: Most hull columns the compiled kernel holds (sim/fast.py packs them into its parameter vector).
MAX_COLUMNS = 128


class VehicleConfigError(ValueError):
    """A vehicle YAML that cannot describe a vehicle; the message says where and why."""


@dataclass(frozen=True)
class Hull:
    """The displacing hull as a box in body axes, for the free surface (``sim/surface.py``).

    The box is split into ``strips`` (along x, along y) vertical columns; the hydrostatics
    integrate each column's submerged length, so the waterplane area is ``length x beam`` and
    its second moments those of the box (less a 1/n² discretisation term).
    """

    length_m: float
    beam_m: float
    height_m: float
    center_m: np.ndarray
    strips: tuple[int, int]

    @property
    def volume_m3(self) -> float:
        return self.length_m * self.beam_m * self.height_m

    def columns(self) -> np.ndarray:
        """(n, 3): body x, body y and plan area (m²) of each column."""
        nx, ny = self.strips
        dx, dy = self.length_m / nx, self.beam_m / ny
        xs = self.center_m[0] - self.length_m / 2 + dx * (np.arange(nx) + 0.5)
        ys = self.center_m[1] - self.beam_m / 2 + dy * (np.arange(ny) + 0.5)
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        return np.column_stack([X.ravel(), Y.ravel(), np.full(nx * ny, dx * dy)])

    def corners(self) -> np.ndarray:
        """(8, 3): the box's corners in body axes (the bottom-contact points)."""
        half = np.array([self.length_m, self.beam_m, self.height_m]) / 2
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
        return self.center_m + signs * half


@dataclass(frozen=True)
class BottomContact:
    """Spring-damper-friction contact of the hull corners with a flat sea floor."""

    stiffness_n_m: float
    damping_ratio: float
    friction: float
    slip_speed_m_s: float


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
    #: Free surface and sea floor (None: an unbounded ocean, the model of thesis ch. 2).
    hull: Hull | None = None
    thruster_positions_m: np.ndarray | None = None  # (8, 3) body axes, consistent with tcm
    propeller_radius_m: float = 0.038
    rho_kg_m3: float = 1000.0
    bottom_depth_m: float | None = None
    contact: BottomContact = BottomContact(4.0e4, 1.0, 0.5, 0.02)
    gps_antenna_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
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
    def g(self) -> float:
        """Gravity, m/s², as the YAML's weight and mass imply (W = m g, table 2.2: 9.81)."""
        return self.W / self.m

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


def _surface(tree: dict, *, W: float, B: float, m: float, r_b: np.ndarray, tcm: np.ndarray) -> dict:
    """The free-surface and sea-floor part of the YAML: hull, thruster positions, water, bottom."""
    hull = Hull(length_m=_number(tree, "hull.length_m", positive=True),
                beam_m=_number(tree, "hull.beam_m", positive=True),
                height_m=_number(tree, "hull.height_m", positive=True),
                center_m=_array(tree, "hull.center_m", (3,)),
                strips=_strips(tree))
    rho = _number(tree, "water.density_kg_m3", positive=True)
    g = W / m
    displaced = rho * g * hull.volume_m3
    if abs(displaced - B) > 0.02 * B:
        raise VehicleConfigError(
            f"the hull ({hull.length_m:g} x {hull.beam_m:g} x {hull.height_m:g} m = {hull.volume_m3:.4f} m³) "
            f"displaces rho g V = {displaced:.1f} N, but 'rigid_body.buoyancy_n' is {B:g} N; "
            f"make them agree within 2 % (height {B / (rho * g * hull.length_m * hull.beam_m):.4f} m would)")
    if np.linalg.norm(hull.center_m - r_b) > 1e-3:
        raise VehicleConfigError(
            f"'hull.center_m' {hull.center_m.tolist()} is not 'rigid_body.center_of_buoyancy_m' "
            f"{r_b.tolist()}: a fully submerged box has its centre of buoyancy at its centre")
    pos = _array(tree, "thrusters.positions_m", (tcm.shape[1], 3))
    for j in range(tcm.shape[1]):
        force, moment = tcm[:3, j], tcm[3:, j]
        if np.abs(np.cross(pos[j], force) - moment).max() > 1e-6:
            raise VehicleConfigError(
                f"thruster {j + 1} at {pos[j].tolist()} m with direction {force.tolist()} gives moment "
                f"{(np.cross(pos[j], force).round(6) + 0.0).tolist()} N m per N, but column {j + 1} of "
                f"'thrust_configuration' has {moment.tolist()} (r x f, (2.50))")
    bottom = tree.get("water", {}).get("bottom_depth_m")
    if bottom is not None:
        bottom = _number(tree, "water.bottom_depth_m", positive=True)
    contact = BottomContact(stiffness_n_m=_number(tree, "water.bottom_contact.stiffness_n_m", positive=True),
                            damping_ratio=_number(tree, "water.bottom_contact.damping_ratio", nonneg=True),
                            friction=_number(tree, "water.bottom_contact.friction_coefficient", nonneg=True),
                            slip_speed_m_s=_number(tree, "water.bottom_contact.slip_speed_m_s", positive=True))
    return dict(hull=hull, thruster_positions_m=pos,
                propeller_radius_m=_number(tree, "thrusters.propeller_radius_m", positive=True),
                rho_kg_m3=rho, bottom_depth_m=bottom, contact=contact,
                gps_antenna_m=_array(tree, "sensors.gps_antenna_m", (3,)))


def _strips(tree: dict) -> tuple[int, int]:
    value = _get(tree, "hull.strips")
    if (not isinstance(value, list) or len(value) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 32 for v in value)
            or value[0] * value[1] > MAX_COLUMNS):
        raise VehicleConfigError(
            f"'hull.strips' is {value!r}; expected [columns along x, columns along y], whole numbers "
            f"1-32 with at most {MAX_COLUMNS} columns in all")
    return value[0], value[1]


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
        surface = _surface(tree, W=W, B=B, m=m, r_b=r_b, tcm=tcm) if "hull" in tree else {}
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
                          dead_time_s=dead, time_constant_s=tau, source=source, **surface)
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
