"""Rigid-body kinematics in unit quaternions (Fossen 2021, ch. 2), pure functions.

Quaternion ``q = [η, ε1, ε2, ε3]``, scalar first, rotating body (FRD) vectors into NED.
The thesis's printed (2.14) has three wrong signs and (2.16) lacks the factor ½; these are the
correct forms (see the project's EQUATIONS notes).
"""
from __future__ import annotations

import numpy as np


def smtrx(a: np.ndarray) -> np.ndarray:
    """Skew-symmetric S(a) with S(a) b = a × b (Fossen (2.10))."""
    return np.array([[0.0, -a[2], a[1]],
                     [a[2], 0.0, -a[0]],
                     [-a[1], a[0], 0.0]])


def rotation(q: np.ndarray) -> np.ndarray:
    """R^n_b(q) = I + 2η S(ε) + 2 S(ε)², body to NED (Fossen (2.72); thesis (2.14) corrected)."""
    eta, e1, e2, e3 = q
    return np.array([
        [1 - 2 * (e2 * e2 + e3 * e3), 2 * (e1 * e2 - e3 * eta), 2 * (e1 * e3 + e2 * eta)],
        [2 * (e1 * e2 + e3 * eta), 1 - 2 * (e1 * e1 + e3 * e3), 2 * (e2 * e3 - e1 * eta)],
        [2 * (e1 * e3 - e2 * eta), 2 * (e2 * e3 + e1 * eta), 1 - 2 * (e1 * e1 + e2 * e2)],
    ])


def quat_rate_matrix(q: np.ndarray) -> np.ndarray:
    """T_q(q) with q̇ = T_q(q) ω (Fossen (2.78); thesis (2.16) with the missing ½)."""
    eta, e1, e2, e3 = q
    return 0.5 * np.array([[-e1, -e2, -e3],
                           [eta, -e3, e2],
                           [e3, eta, -e1],
                           [-e2, e1, eta]])


def quat_from_euler(phi: float, theta: float, psi: float) -> np.ndarray:
    """Unit quaternion of the zyx Euler angles roll φ, pitch θ, yaw ψ (rad)."""
    cr, sr = np.cos(phi / 2), np.sin(phi / 2)
    cp, sp = np.cos(theta / 2), np.sin(theta / 2)
    cy, sy = np.cos(psi / 2), np.sin(psi / 2)
    return np.array([cr * cp * cy + sr * sp * sy,
                     sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy])


def euler_from_quat(q: np.ndarray) -> tuple[float, float, float]:
    """zyx Euler angles (φ, θ, ψ) in rad of a unit quaternion (Fossen (2.83))."""
    R = rotation(q)
    phi = np.arctan2(R[2, 1], R[2, 2])
    theta = -np.arcsin(np.clip(R[2, 0], -1.0, 1.0))
    psi = np.arctan2(R[1, 0], R[0, 0])
    return float(phi), float(theta), float(psi)
