"""Recompute every printed result of ch. 6-8 from its formula and say which ones are off.

The report always uses the formulas; this module is how the tests and ``bench design`` show
where the thesis's printed numbers do not follow from them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ruvifist_hil.bench import pulley
from ruvifist_hil.bench.geometry import RigGeometry
from ruvifist_hil.bench.thesis_data import (
    FEM_DISPLACEMENT_EX_MM, FEM_DISPLACEMENT_TH_MM, PRINTED, TESTS,
)

#: relative tolerance for "follows": the thesis rounds intermediates (e.g. eps = 0.0041 before
#: dividing in (7.15)), which moves results by up to ~0.5 %
RELATIVE_TOLERANCE = 0.005

#: why the printed values that do not follow are off (checked in the tests)
EXPLANATIONS = {
    "elongation_th_mm": "(7.20) printed 2.91 mm = 3 x 591.27 mm x eps_th; with L0 = 2.5 x 591.27 mm "
                        "from (7.11) it is 2.42 mm",
    "final_length_th_mm": "(7.21) printed 1776.7 mm = 3 x 591.27 mm + 2.91 mm, not L0 (7.11) + dL_th",
    "failure_angle_th_deg": "(7.22) asin(21.27 / 230) = 5.31 deg; printed 4.99 deg would need y = 20.0 mm",
}


@dataclass(frozen=True)
class Check:
    key: str
    equation: str
    printed: float
    computed: float
    unit: str
    follows: bool
    note: str = ""


def computed_values(rig: RigGeometry) -> dict[str, float]:
    """The printed quantities, recomputed from the formulas (in the printed units)."""
    design = pulley.design_numbers(rig)
    table_7_3 = TESTS[2]
    fc_kg = table_7_3.rows[-1][0] * rig.bd_m / rig.bc_m       # (7.1) on Fd, not the printed Fc
    chain = pulley.rope_modulus_chain(
        rig, rig.kg_to_n(round(fc_kg, 2)), math.radians(table_7_3.rows[-1][2]),
        math.radians(table_7_3.rows[0][2]))
    mm = 1e3
    return {
        "groove_depth_mm": design.groove_depth_m * mm,
        "groove_radius_mm": design.groove_radius_m * mm,
        "winding_radius_mm": design.winding_radius_m * mm,
        "alpha_rad": design.alpha_rad,
        "alpha_deg": math.degrees(design.alpha_rad),
        "min_rope_length_mm": design.min_rope_length_m * mm,
        "rope_force_n": chain.rope_force_n,
        "area_mm2": chain.area_m2 * 1e6,
        "stress_mpa": chain.stress_pa / 1e6,
        "wrap_arc_mm": chain.wrap_arc_m * mm,
        "free_span_mm": chain.free_span_m * mm,
        "segment_length_mm": chain.segment_length_m * mm,
        "initial_length_mm": chain.initial_length_m * mm,
        "rotation_deg": math.degrees(chain.rotation_rad),
        "elongation_ex_mm": chain.elongation_ex_m * mm,
        "strain_ex": chain.strain_ex,
        "modulus_ex_gpa": chain.modulus_ex_pa / 1e9,
        "failure_angle_ex_deg": math.degrees(pulley.failure_angle_rad(FEM_DISPLACEMENT_EX_MM / mm, rig.fork_length_m)),
        "strain_th": chain.strain_th,
        "elongation_th_mm": chain.elongation_th_m * mm,
        "final_length_th_mm": chain.final_length_th_m * mm,
        "failure_angle_th_deg": math.degrees(pulley.failure_angle_rad(FEM_DISPLACEMENT_TH_MM / mm, rig.fork_length_m)),
        "ratchet_rope_force_n": design.ratchet_rope_force_n,
        "ratchet_tooth_force_n": design.ratchet_tooth_force_n,
        "pawl_reaction_n": design.pawl_reaction_n,
    }


def check_printed_results(rig: RigGeometry) -> list[Check]:
    """Every printed result of ch. 6-8 next to its recomputed value."""
    values = computed_values(rig)
    checks = []
    for key, (equation, printed, unit, decimals) in PRINTED.items():
        computed = values[key]
        tolerance = max(0.5 * 10 ** -decimals, RELATIVE_TOLERANCE * abs(printed))
        follows = abs(computed - printed) <= tolerance
        note = "" if follows else EXPLANATIONS.get(key, "")
        if key == "modulus_ex_gpa" and follows:
            note = "printed value uses eps rounded to 0.0041; unrounded eps gives {:.2f} GPa".format(computed)
        checks.append(Check(key, equation, printed, computed, unit, follows, note))
    return checks


def check_printed_tables(rig: RigGeometry) -> list[Check]:
    """Column Fc = Fd bd / bc (7.1) of tables 7.1-7.3 and 9.1, at the printed 0.01 kg."""
    checks = []
    for test in TESTS:
        for i, (fd_kg, fc_kg, _) in enumerate(test.rows):
            computed = fd_kg * rig.bd_m / rig.bc_m
            follows = abs(round(computed, 2) - fc_kg) < 1e-9
            checks.append(Check(f"table {test.table} row {i + 1} Fc", "7.1", fc_kg, computed, "kg", follows,
                                "" if follows else f"{fd_kg:.2f} kg x 115/45 = {computed:.4f} kg"))
    return checks
