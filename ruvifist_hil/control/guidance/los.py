"""Line-of-sight guidance for straight legs in the horizontal plane (thesis §3.1).

Errata applied (shared/design/EQUATIONS.md 6): the side-slip is beta = atan2(v, u) (the printed
(3.24) swaps the arguments), and gamma_d in (3.22)/(3.25) is the gamma_p of (3.19).
"""
from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def wrap_angle(angle: float) -> float:
    """``angle`` wrapped to (-pi, pi], rad."""
    return angle - 2.0 * math.pi * math.ceil((angle - math.pi) / (2.0 * math.pi))


@njit(cache=True)
def sideslip(u: float, v: float, u_min: float) -> float:
    """beta = atan2(v, u) (3.24, corrected), with u floored at ``u_min`` > 0 m/s so that beta
    fades out instead of jumping to +-pi when the vehicle turns on the spot."""
    return math.atan2(v, max(u, u_min))


@njit(cache=True)
def los(x: float, y: float, xk: float, yk: float, xk1: float, yk1: float,
        lookahead_m: float, beta: float):
    """LOS errors and desired heading for the leg from WP_k to WP_k+1.

    Parameters
    ----------
    x, y : float
        Vehicle position (north, east), m.
    xk, yk, xk1, yk1 : float
        The leg's waypoints WP_k and WP_k+1, m.
    lookahead_m : float
        Lookahead distance Delta_h > 0, m (thesis default 0.05 m).
    beta : float
        Side-slip angle, rad (:func:`sideslip`); 0 disables crab compensation.

    Returns
    -------
    x_e, y_e, gamma_p, psi_d : float
        Along-track and cross-track error (3.20)-(3.21), m (y_e > 0: right of the leg), the
        path-tangential angle (3.19) and the desired heading (3.25), rad, wrapped to (-pi, pi].
    """
    gamma_p = math.atan2(yk1 - yk, xk1 - xk)  # (3.19)
    return los_on_leg(x, y, xk, yk, gamma_p, math.cos(gamma_p), math.sin(gamma_p), lookahead_m, beta)


@njit(cache=True)
def los_on_leg(x: float, y: float, xk: float, yk: float, gamma_p: float, c: float, s: float,
               lookahead_m: float, beta: float):
    """:func:`los` of a leg whose angle gamma_p (3.19) and its cosine and sine are known (the
    controller keeps them while the leg does not change)."""
    dx, dy = x - xk, y - yk
    x_e = dx * c + dy * s  # (3.20)
    y_e = -dx * s + dy * c  # (3.21)
    psi_d = wrap_angle(gamma_p + math.atan(-y_e / lookahead_m) - beta)  # (3.22)-(3.25)
    return x_e, y_e, gamma_p, psi_d
