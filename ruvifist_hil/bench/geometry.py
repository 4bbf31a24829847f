"""Rig geometry from YAML, converted to SI once.

The YAML keeps the lab's units (mm, kg, deg, GPa) with the unit in every key name; everything
in :class:`RigGeometry` is SI (m, N, rad, Pa).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

DEFAULT_RIG_PATH: Path = Path(__file__).with_name("rig.yaml")


class RigConfigError(ValueError):
    """The rig YAML is missing a value or holds an impossible one."""


@dataclass(frozen=True)
class RigGeometry:
    """Bench geometry and material data in SI units (thesis ch. 6-8)."""

    bd_m: float
    bc_m: float
    fork_length_m: float
    centre_distance_m: float
    pulley_outer_diameter_m: float
    rope_diameter_m: float
    groove_depth_factor: float
    groove_radius_factor: float
    rope_length_factor: float
    encoder_rest_reading_rad: float
    rope_modulus_pa: float
    rope_safe_working_load_n: float
    rope_breaking_load_n: float
    ratchet_design_load_n: float
    ratchet_tooth_radius_m: float
    pawl_tooth_arm_m: float
    pawl_housing_arm_m: float
    ratchet_teeth: int
    g_m_s2: float

    def kg_to_n(self, mass_kg: float) -> float:
        """Convert a force given as kg (kgf, as the thesis tables do) to N."""
        return mass_kg * self.g_m_s2

    def n_to_kg(self, force_n: float) -> float:
        """Convert N to kgf, for tables in the thesis's units."""
        return force_n / self.g_m_s2


def _get(tree: dict[str, Any], section: str, key: str, source: str) -> float:
    try:
        value = tree[section][key]
    except (KeyError, TypeError):
        raise RigConfigError(f"{source}: missing '{section}: {key}'") from None
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise RigConfigError(f"{source}: '{section}: {key}' must be a number, got {value!r}") from None
    if not math.isfinite(number) or number < 0 or (number == 0 and key != "encoder_rest_reading_deg"):
        raise RigConfigError(f"{source}: '{section}: {key}' must be a positive number, got {value!r}")
    return number


def load_rig(path: str | Path | None = None) -> RigGeometry:
    """Read a rig YAML (the packaged ``rig.yaml`` by default).

    Raises
    ------
    RigConfigError
        A key is missing or a value is not a positive number.
    """
    path = Path(path) if path else DEFAULT_RIG_PATH
    source = str(path)
    try:
        tree = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise RigConfigError(f"cannot read rig file {source}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise RigConfigError(f"{source} is not valid YAML: {exc}") from None
    if not isinstance(tree, dict):
        raise RigConfigError(f"{source}: expected sections geometry, rope, ratchet")
    try:
        g = float(tree["standard_gravity_m_s2"])
    except (KeyError, TypeError, ValueError):
        raise RigConfigError(f"{source}: missing or bad 'standard_gravity_m_s2'") from None
    mm = 1e-3

    def geo(key: str) -> float:
        return _get(tree, "geometry", key, source)

    rig = RigGeometry(
        bd_m=geo("disturbance_arm_mm") * mm,
        bc_m=geo("rope_arm_mm") * mm,
        fork_length_m=geo("fork_length_mm") * mm,
        centre_distance_m=geo("centre_distance_mm") * mm,
        pulley_outer_diameter_m=geo("pulley_outer_diameter_mm") * mm,
        rope_diameter_m=geo("rope_diameter_mm") * mm,
        groove_depth_factor=geo("groove_depth_factor"),
        groove_radius_factor=geo("groove_radius_factor"),
        rope_length_factor=geo("rope_length_factor"),
        encoder_rest_reading_rad=math.radians(geo("encoder_rest_reading_deg")),
        rope_modulus_pa=_get(tree, "rope", "elastic_modulus_gpa", source) * 1e9,
        rope_safe_working_load_n=_get(tree, "rope", "safe_working_load_kg", source) * g,
        rope_breaking_load_n=_get(tree, "rope", "breaking_load_kg", source) * g,
        ratchet_design_load_n=_get(tree, "ratchet", "design_load_kg", source) * g,
        ratchet_tooth_radius_m=_get(tree, "ratchet", "tooth_radius_mm", source) * mm,
        pawl_tooth_arm_m=_get(tree, "ratchet", "pawl_tooth_arm_mm", source) * mm,
        pawl_housing_arm_m=_get(tree, "ratchet", "pawl_housing_arm_mm", source) * mm,
        ratchet_teeth=int(_get(tree, "ratchet", "teeth", source)),
        g_m_s2=g,
    )
    if rig.groove_depth_factor * rig.rope_diameter_m >= rig.pulley_outer_diameter_m / 2:
        raise RigConfigError(f"{source}: the groove is deeper than the pulley radius")
    if 2 * winding_radius_m(rig) >= rig.centre_distance_m:
        raise RigConfigError(f"{source}: pulleys of this size overlap at this centre distance")
    return rig


def winding_radius_m(rig: RigGeometry) -> float:
    """RR = D/2 - h + d/2, the radius the rope wraps around (6.5)."""
    h = rig.groove_depth_factor * rig.rope_diameter_m
    return rig.pulley_outer_diameter_m / 2 - h + rig.rope_diameter_m / 2
