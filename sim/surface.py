"""The free surface (NED z = 0) and the sea floor: the reference model, state in, forces out.

Hydrostatics by strips. The hull box is split into vertical columns (body z); the water acts on
each column's submerged segment with ρ g per m³, vertically, at the segment's midpoint. That is
the pressure integral over the box when the waterline crosses every column's sides (exact then,
hence the linear heave and pitch stiffnesses ρ g A_wp and ρ g I_wp), and a conservative force
field always: each element feels a force that depends on its own depth only. Fully submerged it
is B at r_B, so the plant of thesis ch. 2 (``dynamics.restoring``) is used unchanged there.

Out of the water:
- added mass and damping scale with the submerged fraction s = V_sub / V of the displaced volume:
  a simplification in the spirit of strip theory, where each section's hydrodynamic
  coefficients come from its wetted part (Faltinsen 1990, Sea Loads on Ships and Offshore
  Structures); exact at s = 1, zero in air;
- a thruster gives its thrust times the wetted part of its propeller disc, approximated as
  linear over the diameter (0 with the hub one radius above the water, 1 one radius below).

The sea floor (a flat bottom at ``bottom_depth_m``) pushes on the eight hull corners with a
spring-damper that can only push (no sticking), plus Coulomb friction regularised to a viscous
slope below ``slip_speed_m_s``: it removes energy and never adds it.

``sim/fast.py`` compiles the same equations; ``tests/unit/plant/test_surface.py`` checks both.
"""
from __future__ import annotations

import numpy as np

from .kinematics import rotation


def depth_of(x: np.ndarray, r_body) -> np.ndarray:
    """NED depth (m, positive down) of body point(s) ``r_body`` for state ``x``."""
    return x[2] + np.asarray(r_body, dtype=float) @ rotation(x[3:7])[2]


def submerged(x: np.ndarray, vehicle) -> bool:
    """True when the whole hull and every propeller are under water (the ch. 2 model applies)."""
    if vehicle.hull is None:
        return True
    return bool(depth_of(x, vehicle.hull.corners()).min() > 0.0
                and depth_of(x, vehicle.thruster_positions_m).min() >= vehicle.propeller_radius_m)


def column_segments(x: np.ndarray, vehicle) -> tuple[np.ndarray, np.ndarray]:
    """Submerged length (m) and body z of its midpoint for each hull column."""
    hull = vehicle.hull
    cols = hull.columns()
    e = rotation(x[3:7])[2]  # depth = x[2] + e · r
    top, bottom = hull.center_m[2] - hull.height_m / 2, hull.center_m[2] + hull.height_m / 2
    d0 = x[2] + cols[:, 0] * e[0] + cols[:, 1] * e[1]  # depth of the column axis at body z = 0
    if abs(e[2]) < 1e-12:  # columns horizontal: all in or all out
        wet = d0 > 0.0
        return np.where(wet, bottom - top, 0.0), np.full(len(cols), 0.5 * (top + bottom))
    zeta = -d0 / e[2]  # body z where the column axis crosses the surface
    if e[2] > 0.0:  # deeper towards +z: wet part is [max(top, ζ*), bottom]
        lo, hi = np.clip(zeta, top, bottom), np.full(len(cols), bottom)
    else:
        lo, hi = np.full(len(cols), top), np.clip(zeta, top, bottom)
    return hi - lo, 0.5 * (lo + hi)


def hydrostatics(x: np.ndarray, vehicle) -> tuple[float, np.ndarray]:
    """Submerged fraction s and the body force/moment (6) of buoyancy near the surface."""
    hull = vehicle.hull
    cols = hull.columns()
    length, mid = column_segments(x, vehicle)
    vol = cols[:, 2] * length
    beta = vehicle.B / hull.volume_m3  # N per m³: fully submerged gives exactly B
    e = rotation(x[3:7])[2]
    f_b = -beta * vol.sum() * e  # R^T (0, 0, -β V_sub)
    first_moment = np.column_stack([cols[:, 0], cols[:, 1], mid]).T @ vol
    m_b = np.cross(first_moment, -beta * e)
    return float(vol.sum() / hull.volume_m3), np.concatenate([f_b, m_b])


def thrust_factors(x: np.ndarray, vehicle) -> np.ndarray:
    """Wetted fraction of each propeller disc (8), 1 deeper than one radius."""
    r = vehicle.propeller_radius_m
    d = depth_of(x, vehicle.thruster_positions_m)
    return np.clip((d + r) / (2.0 * r), 0.0, 1.0)


def contact_gains(vehicle) -> tuple[float, float]:
    """Stiffness and damping of one corner: a quarter of the whole-hull values."""
    c = vehicle.contact
    k = c.stiffness_n_m
    return k / 4.0, 2.0 * c.damping_ratio * np.sqrt(k * vehicle.m) / 4.0


def bottom_contact(x: np.ndarray, vehicle, bottom_depth_m: float | None) -> np.ndarray:
    """Body force/moment (6) of the sea floor on the hull corners (zeros when clear of it)."""
    out = np.zeros(6)
    if bottom_depth_m is None or vehicle.hull is None:
        return out
    R = rotation(x[3:7])
    k, c = contact_gains(vehicle)
    mu, v_slip = vehicle.contact.friction, vehicle.contact.slip_speed_m_s
    v, w = x[7:10], x[10:13]
    for corner in vehicle.hull.corners():
        pen = x[2] + R[2] @ corner - bottom_depth_m
        if pen <= 0.0:
            continue
        v_n = R @ (v + np.cross(w, corner))  # velocity of the corner in NED
        normal = k * pen + c * v_n[2]
        if normal <= 0.0:
            continue  # separating faster than the spring pushes: no pull
        v_t = v_n[:2]
        force = np.zeros(3)
        force[:2] = -mu * normal * v_t / max(float(np.hypot(*v_t)), v_slip)
        force[2] = -normal
        f_body = R.T @ force
        out[:3] += f_body
        out[3:] += np.cross(corner, f_body)
    return out


def contact_rate(x: np.ndarray, vehicle, bottom_depth_m: float | None) -> float:
    """Fastest rate (1/s) of the contact dynamics when a corner is within 5 cm of the floor, else 0.

    Bounds for the integrator's sub-stepping (integrator.substeps): spring and damper of the four
    corners on the lightest mass and the smallest inertia (at the largest lever arm), and the
    slope of the regularised friction at the present spring force.
    """
    if bottom_depth_m is None or vehicle.hull is None:
        return 0.0
    corners = vehicle.hull.corners()
    pen = depth_of(x, corners) - bottom_depth_m
    if pen.max() <= -0.05:
        return 0.0
    k, c = contact_gains(vehicle)
    spring = float((k * pen[pen > 0.0]).sum())
    diag = np.diag(vehicle.M)
    m, inertia = diag[:3].min(), diag[3:].min()
    r2 = (corners ** 2).sum(axis=1).max()
    friction = vehicle.contact.friction * spring / vehicle.contact.slip_speed_m_s
    return float(max(4 * c / m, 4 * c * r2 / inertia, np.sqrt(4 * k / m), np.sqrt(4 * k * r2 / inertia),
                     friction / m, friction * r2 / inertia))


def floating_draft(vehicle) -> float:
    """NED z of the body origin when level and afloat at rest (B V_sub / V = W), m."""
    hull = vehicle.hull
    if vehicle.W >= vehicle.B:
        raise ValueError(f"{vehicle.name} is not positively buoyant (W = {vehicle.W:g} N >= B = "
                         f"{vehicle.B:g} N): it does not float")
    wet_height = hull.height_m * vehicle.W / vehicle.B
    return wet_height - (hull.center_m[2] + hull.height_m / 2)
