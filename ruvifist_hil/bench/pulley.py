"""Pulley, rope and ratchet formulas of the thesis (ch. 6-8), in SI units.

Each function implements one numbered equation; the chains that combine them are
:func:`rope_modulus_chain` (7.2)-(7.22) and :func:`design_numbers` (6.1)-(6.11), (8.1)-(8.6).
Angles are radians, lengths metres, forces newtons, stresses pascals.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from ruvifist_hil.bench.geometry import RigGeometry, winding_radius_m


def groove_depth_m(rope_diameter_m: float, factor: float = 1.75) -> float:
    """Groove depth h = factor * d, factor in 1.5..2 (6.1)."""
    if not 1.5 <= factor <= 2.0:
        raise ValueError(f"groove depth factor must be within 1.5..2 (6.1), got {factor}")
    return factor * rope_diameter_m


def groove_radius_m(rope_diameter_m: float, factor: float = 1.05) -> float:
    """Groove radius r = 1.05 d/2 (6.2)."""
    return factor * rope_diameter_m / 2


def wrap_angle_alpha_rad(r1_m: float, r2_m: float, centre_distance_m: float) -> float:
    """alpha ~ sin(alpha) = (R1 + R2) / l, small-angle form (6.4)."""
    return (r1_m + r2_m) / centre_distance_m


def embrace_angle_rad(alpha_rad: float) -> float:
    """theta1 = theta2 = pi + 2 alpha, cross configuration (6.3)."""
    return math.pi + 2 * alpha_rad


def rope_length_exact_m(rr_m: float, centre_distance_m: float) -> float:
    """L = theta1 R1 + theta2 R2 + 2 l cos(alpha) with alpha = asin(2RR/l) (6.8), no approximation."""
    alpha = math.asin(2 * rr_m / centre_distance_m)
    return 2 * embrace_angle_rad(alpha) * rr_m + 2 * centre_distance_m * math.cos(alpha)


def min_rope_length_m(rr_m: float, centre_distance_m: float) -> float:
    """L = 2 pi RR + 2 l + 4 RR^2 / l, equal pulleys, small-angle expansion (6.11)."""
    return 2 * math.pi * rr_m + 2 * centre_distance_m + 4 * rr_m ** 2 / centre_distance_m


def rope_force_n(disturbance_force_n: float, bd_m: float, bc_m: float) -> float:
    """Fc = Fd bd / bc, moment equilibrium about the joint axis (7.1)."""
    return disturbance_force_n * bd_m / bc_m


def rope_area_m2(rope_diameter_m: float) -> float:
    """A = pi d^2 / 4 (7.5)."""
    return math.pi * rope_diameter_m ** 2 / 4


def arc_length_m(rr_m: float, angle_rad: float) -> float:
    """Arc C/360 * angle = RR * angle (7.8), (7.13)."""
    return rr_m * angle_rad


def free_span_m(rr_m: float, centre_distance_m: float) -> float:
    """Ll/2 = 2 sqrt(RR^2 + l^2/4), the crossing rope between the pulleys (7.9)."""
    return 2 * math.sqrt(rr_m ** 2 + centre_distance_m ** 2 / 4)


def failure_angle_rad(displacement_m: float, fork_length_m: float) -> float:
    """gamma = asin(y / a) (7.16)-(7.17)."""
    if not 0 <= displacement_m <= fork_length_m:
        raise ValueError(f"displacement {displacement_m} m must be within 0..fork length {fork_length_m} m")
    return math.asin(displacement_m / fork_length_m)


@dataclass(frozen=True)
class ModulusChain:
    """Every intermediate of the experimental-modulus chain (7.2)-(7.22), SI units."""

    rope_force_n: float          # F (7.4)
    area_m2: float               # A (7.5)
    stress_pa: float             # sigma (7.6)
    alpha_rad: float             # alpha (6.7)
    wrap_arc_m: float            # L_alpha (7.8)
    free_span_m: float           # Ll/2 (7.9)
    segment_length_m: float      # L0 = Ll/2 + 2 L_alpha (7.10)
    initial_length_m: float      # L0 approx = factor * L0 (7.11)
    rotation_rad: float          # beta (7.12)
    elongation_ex_m: float       # dL_ex (7.13)
    strain_ex: float             # eps_ex (7.14)
    modulus_ex_pa: float         # E_ex (7.15)
    modulus_th_pa: float         # E_th (table 6.1)
    strain_th: float             # eps_th (7.19)
    elongation_th_m: float       # dL_th = L0 eps_th (7.20)
    final_length_th_m: float     # L = L0 + dL_th (7.21)

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def rope_modulus_chain(rig: RigGeometry, rope_force_max_n: float, opening_max_rad: float,
                       opening_rest_rad: float) -> ModulusChain:
    """Experimental elastic modulus of the rope from one test's largest load step.

    Parameters
    ----------
    rig : RigGeometry
    rope_force_max_n : float
        Fc of the largest load step (7.4).
    opening_max_rad, opening_rest_rad : float
        Encoder reading at that step and with no load; their difference is beta (7.12).
    """
    rr = winding_radius_m(rig)
    area = rope_area_m2(rig.rope_diameter_m)
    stress = rope_force_max_n / area                                        # (7.3), (7.6)
    alpha = wrap_angle_alpha_rad(rr, rr, rig.centre_distance_m)             # (6.7)
    wrap = arc_length_m(rr, alpha)                                          # (7.8)
    span = free_span_m(rr, rig.centre_distance_m)                           # (7.9)
    segment = span + 2 * wrap                                               # (7.10)
    l0 = rig.rope_length_factor * segment                                   # (7.11)
    beta = opening_max_rad - opening_rest_rad                               # (7.12)
    if beta <= 0:
        raise ValueError("the joint did not open under load (beta <= 0): no strain to compute E")
    d_l = arc_length_m(rr, beta)                                            # (7.13)
    strain = d_l / l0                                                       # (7.7), (7.14)
    strain_th = stress / rig.rope_modulus_pa                                # (7.19)
    d_l_th = l0 * strain_th                                                 # (7.20)
    return ModulusChain(
        rope_force_n=rope_force_max_n, area_m2=area, stress_pa=stress, alpha_rad=alpha,
        wrap_arc_m=wrap, free_span_m=span, segment_length_m=segment, initial_length_m=l0,
        rotation_rad=beta, elongation_ex_m=d_l, strain_ex=strain,
        modulus_ex_pa=stress / strain,                                      # (7.2), (7.15)
        modulus_th_pa=rig.rope_modulus_pa, strain_th=strain_th,
        elongation_th_m=d_l_th, final_length_th_m=l0 + d_l_th,              # (7.21)
    )


@dataclass(frozen=True)
class DesignNumbers:
    """Chapter 6 and 8 design values, SI units."""

    groove_depth_m: float          # h (6.1)
    groove_radius_m: float         # r (6.2)
    winding_radius_m: float        # RR (6.5)
    alpha_rad: float               # (6.7)
    embrace_angle_rad: float       # theta (6.3)
    min_rope_length_m: float       # L (6.11)
    rope_length_exact_m: float     # (6.8) without the small-angle expansion
    ratchet_rope_force_n: float    # FR (8.1)
    ratchet_tooth_force_n: float   # FD (8.3)
    pawl_reaction_n: float         # FL (8.6)
    ratchet_pitch_rad: float       # 2 pi / teeth

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def design_numbers(rig: RigGeometry) -> DesignNumbers:
    """Groove, rope length and ratchet forces for the rig (6.1)-(6.11), (8.1)-(8.6)."""
    rr = winding_radius_m(rig)
    alpha = wrap_angle_alpha_rad(rr, rr, rig.centre_distance_m)
    f_r = rig.ratchet_design_load_n                                          # (8.1)
    f_d = f_r * rr / rig.ratchet_tooth_radius_m                              # (8.2)-(8.3)
    f_l = f_d * rig.pawl_tooth_arm_m / rig.pawl_housing_arm_m                # (8.5)-(8.6)
    return DesignNumbers(
        groove_depth_m=groove_depth_m(rig.rope_diameter_m, rig.groove_depth_factor),
        groove_radius_m=groove_radius_m(rig.rope_diameter_m, rig.groove_radius_factor),
        winding_radius_m=rr, alpha_rad=alpha, embrace_angle_rad=embrace_angle_rad(alpha),
        min_rope_length_m=min_rope_length_m(rr, rig.centre_distance_m),
        rope_length_exact_m=rope_length_exact_m(rr, rig.centre_distance_m),
        ratchet_rope_force_n=f_r, ratchet_tooth_force_n=f_d, pawl_reaction_n=f_l,
        ratchet_pitch_rad=2 * math.pi / rig.ratchet_teeth,
    )
