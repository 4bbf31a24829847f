"""The bench results as printed in the thesis: tables 7.1-7.4 and 9.1, and the printed
results of equations (6.7)-(8.6). Units as printed (kg, deg, mm, MPa, GPa)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PrintedTest:
    """One table of chapter 7 or 9: rows of (Fd kg, Fc kg, joint opening deg)."""

    name: str
    table: str
    rows: tuple[tuple[float, float, float], ...]
    preload_before_kg: float | None
    preload_after_kg: float | None


TESTS: tuple[PrintedTest, ...] = (
    PrintedTest("test 1", "7.1", (
        (0.00, 0.00, 0.272), (4.50, 11.50, 0.272), (9.50, 24.28, 2.469), (14.00, 35.78, 4.149),
        (18.50, 47.28, 6.864), (23.00, 58.78, 9.413), (28.00, 71.56, 10.083)), 6.00, 3.20),
    PrintedTest("test 2", "7.2", (
        (0.00, 0.00, 0.272), (4.20, 10.73, 0.272), (8.50, 21.72, 1.041), (14.00, 35.78, 3.085),
        (18.00, 46.00, 4.491), (23.00, 58.78, 5.809), (29.00, 74.11, 10.028)), 11.80, 5.20),
    PrintedTest("test 3", "7.3", (
        (0.00, 0.00, 0.272), (3.90, 9.97, 0.272), (8.90, 22.74, 0.799), (13.30, 33.99, 2.909),
        (18.00, 46.00, 3.964), (23.00, 58.78, 5.809), (27.50, 70.28, 8.023)), 14.20, 10.60),
    PrintedTest("final test", "9.1", (
        (0.00, 0.00, 0.272), (3.80, 9.71, 1.503), (8.20, 20.95, 6.513), (12.90, 32.97, 10.380),
        (17.00, 43.44, 13.368), (23.70, 60.57, 17.059), (28.30, 72.32, 19.257),
        (28.10, 71.80, 13.104)), None, None),
)

#: printed results: key -> (equation, printed value, unit, decimals printed)
PRINTED: dict[str, tuple[str, float, str, int]] = {
    "groove_depth_mm": ("6.1", 7.0, "mm", 0),
    "groove_radius_mm": ("6.2", 2.1, "mm", 1),
    "winding_radius_mm": ("6.5", 45.0, "mm", 0),
    "alpha_rad": ("6.7", 0.158, "rad", 3),
    "alpha_deg": ("6.7", 9.05, "deg", 2),
    "min_rope_length_mm": ("6.12", 1437.0, "mm", 0),
    "rope_force_n": ("7.4", 689.45, "N", 2),
    "area_mm2": ("7.5", 12.57, "mm2", 2),
    "stress_mpa": ("7.6", 54.86, "MPa", 2),
    "wrap_arc_mm": ("7.8", 7.1, "mm", 1),
    "free_span_mm": ("7.9", 577.06, "mm", 2),
    "segment_length_mm": ("7.10", 591.27, "mm", 2),
    "initial_length_mm": ("7.11", 1478.17, "mm", 2),
    "rotation_deg": ("7.12", 7.75, "deg", 2),
    "elongation_ex_mm": ("7.13", 6.1, "mm", 1),
    "strain_ex": ("7.14", 0.0041, "", 4),
    "modulus_ex_gpa": ("7.15", 13.38, "GPa", 2),
    "failure_angle_ex_deg": ("7.17", 7.76, "deg", 2),
    "strain_th": ("7.19", 0.0016, "", 4),
    "elongation_th_mm": ("7.20", 2.91, "mm", 2),
    "final_length_th_mm": ("7.21", 1776.7, "mm", 1),
    "failure_angle_th_deg": ("7.22", 4.99, "deg", 2),
    "ratchet_rope_force_n": ("8.1", 392.4, "N", 1),
    "ratchet_tooth_force_n": ("8.3", 525.38, "N", 2),
    "pawl_reaction_n": ("8.6", 526.42, "N", 2),
}

#: FEM displacements along y read from figures 7.7 and 7.8 (mm), inputs of (7.17) and (7.22)
FEM_DISPLACEMENT_EX_MM = 31.04
FEM_DISPLACEMENT_TH_MM = 21.27
