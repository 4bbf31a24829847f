"""One case made concrete: the mission's path, the plant's vehicle, the controller, the current.

The controller is built for the *nominal* vehicle (the campaign's vehicle YAML at the case's
supply voltage): it knows the thrust configuration, the T200 map and the voltage, as it would on
the real AUV. The plant flies the *perturbed* vehicle: the vehicle factors scale or offset the
YAML's values (:data:`.spec.VEHICLE_FACTORS`) and a thruster fault scales that thruster's column
of the thrust configuration matrix T (2.52), so the hull feels ``fault_gain`` times the
thruster's force while the controller still allocates to it. The thruster's current (energy) is
still that of its commanded thrust.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import yaml

from .cases import Case
from .spec import Campaign, factor_kind


class CaseError(ValueError):
    """A case whose factor values make no vehicle or controller (a row with this reason)."""


@dataclass
class CaseSetup:
    case: Case
    mission_name: str
    items: list
    home: object
    path: object  # guidance Path
    plant_vehicle: object
    controller_vehicle: object
    current_ned: tuple[float, float, float]
    params: dict
    allocation: str
    t_max_s: float
    x0: np.ndarray


@functools.lru_cache(maxsize=8)
def _mission(text: str, name: str):
    """(items, home, guidance path) of a mission file's text: the same for every case of it."""
    from ruvifist_hil.control.guidance.path import path_from_mission
    from ruvifist_hil.mission.files import loads_plan, loads_wpl
    from ruvifist_hil.mission.geo import DEFAULT_HOME

    if text.lstrip().startswith("QGC WPL"):
        items, home = loads_wpl(text, name), None
    else:
        items, home = loads_plan(text, name)
    home = home or DEFAULT_HOME
    return items, home, path_from_mission(items, home)


@functools.lru_cache(maxsize=4)
def _base_vehicle(text: str | None, name: str | None):
    import sim
    from sim.vehicle import vehicle_from_dict

    if text is None:
        return sim.load_vehicle()
    return vehicle_from_dict(yaml.safe_load(text), source=name or "<vehicle>")


def current_ned(values: dict) -> tuple[float, float, float]:
    """(N, E, D) m/s of the current factors: speed towards direction (clockwise from north)."""
    speed = values.get("current_speed_mps", 0.0)
    direction = math.radians(values.get("current_direction_deg", 0.0))
    return (speed * math.cos(direction), speed * math.sin(direction),
            values.get("current_down_mps", 0.0))


def _perturbed(vehicle, v: dict):
    g = v.get
    fault = int(g("fault_thruster", 0.0))
    tcm = vehicle.tcm.copy()
    if fault:
        tcm[:, fault - 1] *= g("fault_gain", 0.0)
    changes = dict(
        m=vehicle.m * g("mass", 1.0), W=vehicle.W * g("weight", 1.0), B=vehicle.B * g("buoyancy", 1.0),
        I_o=vehicle.I_o * g("inertia", 1.0), M_A=vehicle.M_A * g("added_mass", 1.0),
        D_lin=vehicle.D_lin * g("damping_linear", 1.0), D_quad=vehicle.D_quad * g("damping_quadratic", 1.0),
        r_g=vehicle.r_g + np.array([g("cg_x_m", 0.0), g("cg_y_m", 0.0), g("cg_z_m", 0.0)]),
        r_b=vehicle.r_b + np.array([g("cb_x_m", 0.0), g("cb_y_m", 0.0), g("cb_z_m", 0.0)]),
        tcm=tcm)
    try:
        out = vehicle.with_changes(**changes)
    except np.linalg.LinAlgError:
        raise CaseError("invalid vehicle: M_RB + M_A (2.19) is singular") from None
    eig = np.linalg.eigvalsh(0.5 * (out.M_RB + out.M_RB.T)).min()
    if eig <= 0.0:
        raise CaseError(f"invalid vehicle: M_RB (2.19) is not positive definite (smallest "
                        f"eigenvalue {eig:.4g})")
    return out


def start_state(vehicle, path) -> np.ndarray:
    """Where :func:`ruvifist_hil.offline.run_offline` starts: at the first waypoint's depth, or
    afloat if that is shallower."""
    import sim

    x0 = sim.floating_state(vehicle)
    x0[2] = max(x0[2], path.ned[0, 2])
    return x0


def setup_case(campaign: Campaign, case: Case) -> CaseSetup:
    """The concrete case; :class:`CaseError` if its values make no vehicle or controller."""
    from ruvifist_hil.mission import budget

    from .spec import check_value

    for name, value in case.values.items():
        why = check_value(name, value)
        if why:
            raise CaseError(f"{name}: {why}")
    mission = campaign.missions[case.mission]
    items, home, path = _mission(mission.text, mission.name)
    nominal = _base_vehicle(campaign.vehicle_text, campaign.vehicle_name)
    if "supply_voltage_v" in case.values:
        nominal = nominal.with_changes(voltage_v=case.values["supply_voltage_v"])
    plant_vehicle = _perturbed(nominal, case.values)
    params = {}
    for name, value in case.values.items():
        canonical, kind = factor_kind(name)
        if kind is None:
            params[canonical] = value
    x0 = start_state(plant_vehicle, path)
    t_max = campaign.t_max_s if campaign.t_max_s is not None else budget.default_t_max(path, x0[:3])
    return CaseSetup(case, mission.name, items, home, path, plant_vehicle, nominal,
                     current_ned(case.values), params, campaign.allocation, float(t_max), x0)

