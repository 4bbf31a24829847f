"""The 6-DOF RUVIFIST model: state in, derivative out (Fossen 2021; thesis ch. 2).

This is the plain reference implementation, written to be checked line by line against the
equations; ``sim/fast.py`` compiles the same equations and is tested against this module.

State ``x = [p^n (3), q (4), ν (6)]``: NED position of CO, unit quaternion body->NED (scalar
first), absolute body velocities ν = [u v w p q r]. With an irrotational ocean current constant
in NED, v_c^n, the hydrodynamic terms act on ν_r = ν − ν_c (2.35):

    (M_RB + M_A) ν̇ = τ − C_RB(ν) ν − C_A(ν_r) ν_r − D(ν_r) ν_r − g(q) + M_A ν̇_c      (2.39)

where ν_c = [R(q)ᵀ v_c^n; 0] and ν̇_c = [−ω × (R(q)ᵀ v_c^n); 0] is the current's acceleration as
seen in the rotating body frame (constant in NED, it turns with the vehicle).
"""
from __future__ import annotations

import numpy as np

from . import surface
from .kinematics import quat_rate_matrix, rotation, smtrx

N_STATE = 13


def coriolis_rigid_body(nu: np.ndarray, m: float, r_g: np.ndarray, I_o: np.ndarray) -> np.ndarray:
    """C_RB(ν) of (2.20), the linear-velocity-independent form, for a general CG r_g."""
    w = nu[3:]
    Sw = smtrx(w)
    Sr = smtrx(r_g)
    return np.block([[m * Sw, -m * Sw @ Sr],
                     [m * Sr @ Sw, -smtrx(I_o @ w)]])


def coriolis_added_mass(nu_r: np.ndarray, M_A: np.ndarray) -> np.ndarray:
    """C_A(ν_r) of (2.31), skew-symmetric (C_A = −C_Aᵀ; the thesis text says C_Aᵀ), Fossen m2c."""
    a = M_A[:3, :3] @ nu_r[:3] + M_A[:3, 3:] @ nu_r[3:]
    b = M_A[3:, :3] @ nu_r[:3] + M_A[3:, 3:] @ nu_r[3:]
    Sa, Sb = smtrx(a), smtrx(b)
    return np.block([[np.zeros((3, 3)), -Sa], [-Sa, -Sb]])


def damping(nu_r: np.ndarray, D_lin: np.ndarray, D_quad: np.ndarray) -> np.ndarray:
    """D(ν_r) = D_L + D_NL(ν_r), diagonal linear plus quadratic damping (2.32)."""
    return np.diag(D_lin + D_quad * np.abs(nu_r))


def restoring(R: np.ndarray, W: float, B: float, r_g: np.ndarray, r_b: np.ndarray) -> np.ndarray:
    """g(q) of (2.25)/(2.26): weight W at r_g and buoyancy B at r_b, NED z down."""
    f_g = R.T @ np.array([0.0, 0.0, W])
    f_b = R.T @ np.array([0.0, 0.0, -B])
    return -np.concatenate([f_g + f_b, np.cross(r_g, f_g) + np.cross(r_b, f_b)])


def derivative(x: np.ndarray, forces: np.ndarray, vehicle, current_ned=(0.0, 0.0, 0.0),
               bottom_depth_m: float | None = None) -> np.ndarray:
    """ẋ for state ``x`` (13), thruster forces ``forces`` (8, N) and NED current (m/s).

    Fully submerged this is (2.39) with τ = T F (2.51). Near the surface (``sim/surface.py``)
    buoyancy follows the wetted hull, M_A and D scale with the submerged fraction s, and each
    thrust with its propeller's wetted fraction. ``bottom_depth_m`` adds the sea floor.
    """
    q = x[3:7]
    nu = x[7:13]
    R = rotation(q)
    w = nu[3:]
    v_c = R.T @ np.asarray(current_ned, dtype=float)
    nu_c = np.concatenate([v_c, np.zeros(3)])
    nu_c_dot = np.concatenate([-np.cross(w, v_c), np.zeros(3)])
    nu_r = nu - nu_c

    forces = np.asarray(forces, dtype=float)
    if surface.submerged(x, vehicle):
        s, M, tau = 1.0, vehicle.M, vehicle.tcm @ forces
        g = restoring(R, vehicle.W, vehicle.B, vehicle.r_g, vehicle.r_b)
    else:
        s, buoyancy = surface.hydrostatics(x, vehicle)
        M = vehicle.M_RB + s * vehicle.M_A
        tau = vehicle.tcm @ (surface.thrust_factors(x, vehicle) * forces)
        g = restoring(R, vehicle.W, 0.0, vehicle.r_g, vehicle.r_b) - buoyancy
    rhs = (tau
           - coriolis_rigid_body(nu, vehicle.m, vehicle.r_g, vehicle.I_o) @ nu
           - coriolis_added_mass(nu_r, s * vehicle.M_A) @ nu_r
           - s * damping(nu_r, vehicle.D_lin, vehicle.D_quad) @ nu_r
           - g
           + s * vehicle.M_A @ nu_c_dot
           + surface.bottom_contact(x, vehicle, bottom_depth_m))
    nu_dot = vehicle.M_inv @ rhs if s == 1.0 else np.linalg.solve(M, rhs)

    xdot = np.empty(N_STATE)
    xdot[0:3] = R @ nu[:3]  # ṗ^n = R(q) v, (2.17)
    xdot[3:7] = quat_rate_matrix(q) @ w  # q̇ = T_q(q) ω, (2.17)
    xdot[7:13] = nu_dot
    return xdot
