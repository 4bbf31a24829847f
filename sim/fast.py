"""Compiled fast path of the plant: the equations of ``dynamics.py`` in scalar form, JIT-compiled.

Same model, same RK4, same sub-stepping rule as the reference (``dynamics.py`` +
``integrator.py``); the test suite checks the two agree on random states. Everything a step needs
is packed into one float64 parameter vector (:func:`pack`) so a call from Python costs one
dispatch. The full plant state is 21 numbers: the 13 of the rigid body plus the 8 actual
thruster forces (first-order lag towards the steady T200 thrust of the delayed command).
"""
from __future__ import annotations

import math

import numba
import numpy as np

from . import integrator, surface
from .vehicle import MAX_COLUMNS

N_BODY = 13
N_THR = 8
N_FULL = N_BODY + N_THR

# Offsets in the packed parameter vector.
P_M, P_W, P_B = 0, 1, 2
P_RG, P_RB = 3, 6
P_MINV = 9  # 36, row-major
P_IO = 45  # 9
P_MA = 54  # 36
P_DL, P_DQ = 90, 96  # 6 each
P_TCM = 102  # 48, row-major 6x8
P_INV_TAU = 150  # 1/time constant of the thruster lag (0: thrust applied directly)
P_CUR = 151  # NED current, 3
P_MDIAG = 154  # diag(M), 6
P_MARGIN = 160  # integrator.STABILITY_MARGIN (passed as data: numba's cache freezes imported globals)
P_MAXSUB = 161  # integrator.MAX_SUBSTEPS
# Free surface and sea floor (sim/surface.py); P_SURF = 0: an unbounded ocean.
P_SURF, P_BETA, P_VHULL = 162, 163, 164  # flag, N of buoyancy per wet m³, hull volume
P_RBOUND = 165  # no body point of hull or propellers is farther than this from CO
P_ZTOP, P_ZBOT = 166, 167  # body z of the hull's top and bottom faces
P_NCOL, P_PROPR = 168, 169  # hull columns, propeller radius
P_BOTTOM = 170  # depth of the sea floor, m (<= 0: none)
P_KC, P_CC, P_MU, P_VSLIP = 171, 172, 173, 174  # per-corner contact stiffness/damping, friction
P_R2C = 175  # largest squared distance of a corner from CO
P_MRB = 176  # M_RB, 36, row-major
P_THRPOS = 212  # thruster positions, 8 x 3
P_CORN = 236  # hull corners, 8 x 3
P_COLS = 260  # hull columns: x, y, area
# 1.0 where M_A and M⁻¹ are diagonal and T has RUVIFIST's zero pattern (thrusters 1-4 on X and N,
# 5-8 on Z, 5-6 on K, 7-8 on M: structured_pattern), as RUVIFIST's are: the submerged derivative
# then takes the products of the nonzero entries only. Skipping exact ±0 terms of a sum started
# at +0.0 gives the same float (s + ±0 == s for s != 0, and such a sum is never -0.0), so for
# finite inputs it is bit for bit the dense loops' result; a non-finite input makes a non-finite
# derivative either way (the step reports divergence).
P_SPARSE = P_COLS + 3 * MAX_COLUMNS
P_SIZE = P_SPARSE + 1
# Scratch rows: k1..k4, trial state, ESC chain, backup; columns: state + 18 scratch numbers
# + a 6 x 7 augmented matrix (the mass matrix of a partly wet hull).
WORK_ROWS, WORK_COLS = 7, N_FULL + 18 + 42

#: Magnitudes below this are flushed to zero after each step (far below any physical meaning).
TINY = 1e-150

_jit = numba.njit(cache=True, fastmath=False, nogil=True)
#: Inlined by numba into its one caller (derivative -> rk4_step -> step; a call of a compiled
#: function costs the reference counting of its array arguments, 4 derivatives a step).
_jit_inline = numba.njit(cache=True, fastmath=False, nogil=True, inline="always")


def pack(vehicle, current_ned=(0.0, 0.0, 0.0), lag: bool = True) -> np.ndarray:
    """Flatten a :class:`~sim.vehicle.Vehicle` into the parameter vector of the kernels."""
    p = np.zeros(P_SIZE)
    p[P_M], p[P_W], p[P_B] = vehicle.m, vehicle.W, vehicle.B
    p[P_RG:P_RG + 3] = vehicle.r_g
    p[P_RB:P_RB + 3] = vehicle.r_b
    p[P_MINV:P_MINV + 36] = vehicle.M_inv.ravel()
    p[P_IO:P_IO + 9] = vehicle.I_o.ravel()
    p[P_MA:P_MA + 36] = vehicle.M_A.ravel()
    p[P_DL:P_DL + 6] = vehicle.D_lin
    p[P_DQ:P_DQ + 6] = vehicle.D_quad
    p[P_TCM:P_TCM + 48] = vehicle.tcm.ravel()
    p[P_INV_TAU] = 1.0 / vehicle.time_constant_s if lag else 0.0
    p[P_CUR:P_CUR + 3] = current_ned
    p[P_MDIAG:P_MDIAG + 6] = np.diag(vehicle.M)
    p[P_MARGIN] = integrator.STABILITY_MARGIN
    p[P_MAXSUB] = integrator.MAX_SUBSTEPS
    p[P_MRB:P_MRB + 36] = vehicle.M_RB.ravel()
    hull = vehicle.hull
    if hull is not None:
        cols, corners = _hull_geometry(hull)
        p[P_SURF], p[P_BETA], p[P_VHULL] = 1.0, vehicle.B / hull.volume_m3, hull.volume_m3
        reach = np.concatenate([np.linalg.norm(corners, axis=1),
                                np.linalg.norm(vehicle.thruster_positions_m, axis=1) + vehicle.propeller_radius_m])
        p[P_RBOUND] = reach.max() * (1.0 + 1e-9) + 1e-9
        p[P_ZTOP], p[P_ZBOT] = hull.center_m[2] - hull.height_m / 2, hull.center_m[2] + hull.height_m / 2
        p[P_NCOL], p[P_PROPR] = len(cols), vehicle.propeller_radius_m
        p[P_BOTTOM] = vehicle.bottom_depth_m if vehicle.bottom_depth_m is not None else 0.0
        p[P_KC], p[P_CC] = surface.contact_gains(vehicle)
        p[P_MU], p[P_VSLIP] = vehicle.contact.friction, vehicle.contact.slip_speed_m_s
        p[P_R2C] = (corners ** 2).sum(axis=1).max()
        p[P_THRPOS:P_THRPOS + 24] = vehicle.thruster_positions_m.ravel()
        p[P_CORN:P_CORN + 24] = corners.ravel()
        p[P_COLS:P_COLS + cols.size] = cols.ravel()
    p[P_SPARSE] = 1.0 if sparse_pattern(vehicle.tcm, vehicle.M_A, vehicle.M_inv) else 0.0
    return p


_HULLS: dict = {}  # id(hull) -> (hull, columns, corners): a campaign packs thousands of vehicles of one hull


def _hull_geometry(hull):
    """``(hull.columns(), hull.corners())``, computed once per hull object (a frozen dataclass)."""
    hit = _HULLS.get(id(hull))
    if hit is None or hit[0] is not hull:
        if len(_HULLS) > 16:
            _HULLS.clear()
        hit = _HULLS[id(hull)] = (hull, hull.columns(), hull.corners())
    return hit[1], hit[2]


#: Where RUVIFIST's T (2.52) has nonzero entries (rows X Y Z K M N, thrusters 1-8).
TCM_PATTERN = np.array([[1, 1, 1, 1, 0, 0, 0, 0],
                        [0, 0, 0, 0, 0, 0, 0, 0],
                        [0, 0, 0, 0, 1, 1, 1, 1],
                        [0, 0, 0, 0, 1, 1, 0, 0],
                        [0, 0, 0, 0, 0, 0, 1, 1],
                        [1, 1, 1, 1, 0, 0, 0, 0]], dtype=bool)


_OFF_TCM = ~TCM_PATTERN
_OFF_DIAG = ~np.eye(6, dtype=bool)


def sparse_pattern(tcm, M_A, M_inv) -> bool:
    """M_A and M⁻¹ diagonal and T zero outside :data:`TCM_PATTERN` (see P_SPARSE)."""
    return not (np.asarray(tcm)[_OFF_TCM].any() or np.asarray(M_A)[_OFF_DIAG].any()
                or np.asarray(M_inv)[_OFF_DIAG].any())


@_jit_inline
def derivative(x, F_ss, p, out):
    """ẋ of the 21-state plant into ``out``; see dynamics.derivative for the equations.

    Deeper than any hull point reaches and clear of the floor, the ch. 2 model alone (the common
    case, kept as lean as before the surface existed); otherwise the surface-aware version.
    """
    if p[P_SURF] != 0.0 and (x[2] < p[P_RBOUND] or (p[P_BOTTOM] > 0.0 and x[2] + p[P_RBOUND] > p[P_BOTTOM])):
        derivative_surface(x, F_ss, p, out)
    else:
        derivative_submerged(x, F_ss, p, out)


@_jit_inline
def derivative_submerged(x, F_ss, p, out):
    """ẋ of the fully submerged plant (thesis ch. 2, dynamics.derivative) into ``out``."""
    e0, e1, e2, e3 = x[3], x[4], x[5], x[6]
    u, v, w, pr, qr, rr = x[7], x[8], x[9], x[10], x[11], x[12]
    # R(q), body -> NED (Fossen (2.72))
    r00 = 1 - 2 * (e2 * e2 + e3 * e3); r01 = 2 * (e1 * e2 - e3 * e0); r02 = 2 * (e1 * e3 + e2 * e0)
    r10 = 2 * (e1 * e2 + e3 * e0); r11 = 1 - 2 * (e1 * e1 + e3 * e3); r12 = 2 * (e2 * e3 - e1 * e0)
    r20 = 2 * (e1 * e3 - e2 * e0); r21 = 2 * (e2 * e3 + e1 * e0); r22 = 1 - 2 * (e1 * e1 + e2 * e2)
    # current in body axes, ν_r (2.35), and ν̇_c = [-ω × v_c; 0]
    cn, ce, cd = p[P_CUR], p[P_CUR + 1], p[P_CUR + 2]
    vcx = r00 * cn + r10 * ce + r20 * cd
    vcy = r01 * cn + r11 * ce + r21 * cd
    vcz = r02 * cn + r12 * ce + r22 * cd
    ur, vr, wr = u - vcx, v - vcy, w - vcz
    acx = -(qr * vcz - rr * vcy)
    acy = -(rr * vcx - pr * vcz)
    acz = -(pr * vcy - qr * vcx)
    m = p[P_M]
    gx, gy, gz = p[P_RG], p[P_RG + 1], p[P_RG + 2]
    # τ = T F (2.51)
    rhs = out[N_FULL:N_FULL + 6]  # scratch behind the derivative
    sparse = p[P_SPARSE] != 0.0
    if sparse:  # the nonzero entries only, in the dense loop's order (see P_SPARSE)
        t, f = P_TCM, N_BODY
        rhs[0] = 0.0 + p[t] * x[f] + p[t + 1] * x[f + 1] + p[t + 2] * x[f + 2] + p[t + 3] * x[f + 3]
        rhs[1] = 0.0
        rhs[2] = (0.0 + p[t + 20] * x[f + 4] + p[t + 21] * x[f + 5] + p[t + 22] * x[f + 6]
                  + p[t + 23] * x[f + 7])
        rhs[3] = 0.0 + p[t + 28] * x[f + 4] + p[t + 29] * x[f + 5]
        rhs[4] = 0.0 + p[t + 38] * x[f + 6] + p[t + 39] * x[f + 7]
        rhs[5] = (0.0 + p[t + 40] * x[f] + p[t + 41] * x[f + 1] + p[t + 42] * x[f + 2]
                  + p[t + 43] * x[f + 3])
    else:
        for i in range(6):
            s = 0.0
            for j in range(N_THR):
                s += p[P_TCM + 8 * i + j] * x[N_BODY + j]
            rhs[i] = s
    # C_RB(ν)ν = [m ω×v + m ω×(ω×r_g); ω×(I_o ω) + m r_g×(ω×v)]   (2.20)
    wxv_x = qr * w - rr * v; wxv_y = rr * u - pr * w; wxv_z = pr * v - qr * u
    wxr_x = qr * gz - rr * gy; wxr_y = rr * gx - pr * gz; wxr_z = pr * gy - qr * gx
    wwr_x = qr * wxr_z - rr * wxr_y; wwr_y = rr * wxr_x - pr * wxr_z; wwr_z = pr * wxr_y - qr * wxr_x
    Iw_x = p[P_IO] * pr + p[P_IO + 1] * qr + p[P_IO + 2] * rr
    Iw_y = p[P_IO + 3] * pr + p[P_IO + 4] * qr + p[P_IO + 5] * rr
    Iw_z = p[P_IO + 6] * pr + p[P_IO + 7] * qr + p[P_IO + 8] * rr
    rhs[0] -= m * (wxv_x + wwr_x)
    rhs[1] -= m * (wxv_y + wwr_y)
    rhs[2] -= m * (wxv_z + wwr_z)
    rhs[3] -= (qr * Iw_z - rr * Iw_y) + m * (gy * wxv_z - gz * wxv_y)
    rhs[4] -= (rr * Iw_x - pr * Iw_z) + m * (gz * wxv_x - gx * wxv_z)
    rhs[5] -= (pr * Iw_y - qr * Iw_x) + m * (gx * wxv_y - gy * wxv_x)
    # C_A(ν_r)ν_r = [ω×a; v_r×a + ω×b], a = A11 v_r + A12 ω, b = A21 v_r + A22 ω   (2.31)
    a = out[N_FULL + 6:N_FULL + 12]  # scratch
    nur = out[N_FULL + 12:N_FULL + 18]  # scratch: ν_r
    nur[0], nur[1], nur[2], nur[3], nur[4], nur[5] = ur, vr, wr, pr, qr, rr
    if sparse:
        for i in range(6):
            a[i] = 0.0 + p[P_MA + 7 * i] * nur[i]
    else:
        for i in range(6):
            s = 0.0
            for j in range(6):
                s += p[P_MA + 6 * i + j] * nur[j]
            a[i] = s
    ax, ay, az, bx, by, bz = a[0], a[1], a[2], a[3], a[4], a[5]
    rhs[0] -= qr * az - rr * ay
    rhs[1] -= rr * ax - pr * az
    rhs[2] -= pr * ay - qr * ax
    rhs[3] -= (vr * az - wr * ay) + (qr * bz - rr * by)
    rhs[4] -= (wr * ax - ur * az) + (rr * bx - pr * bz)
    rhs[5] -= (ur * ay - vr * ax) + (pr * by - qr * bx)
    # D(ν_r)ν_r (2.32)
    for i in range(6):
        rhs[i] -= (p[P_DL + i] + p[P_DQ + i] * abs(nur[i])) * nur[i]
    # g(q) (2.25): f_g = W Rᵀe3, f_b = -B Rᵀe3;  g = -[f_g + f_b; r_g×f_g + r_b×f_b]
    W, B = p[P_W], p[P_B]
    fgx, fgy, fgz = W * r20, W * r21, W * r22
    fbx, fby, fbz = -B * r20, -B * r21, -B * r22
    bx_, by_, bz_ = p[P_RB], p[P_RB + 1], p[P_RB + 2]
    rhs[0] += fgx + fbx
    rhs[1] += fgy + fby
    rhs[2] += fgz + fbz
    rhs[3] += (gy * fgz - gz * fgy) + (by_ * fbz - bz_ * fby)
    rhs[4] += (gz * fgx - gx * fgz) + (bz_ * fbx - bx_ * fbz)
    rhs[5] += (gx * fgy - gy * fgx) + (bx_ * fby - by_ * fbx)
    # + M_A ν̇_c
    for i in range(6):
        rhs[i] += p[P_MA + 6 * i] * acx + p[P_MA + 6 * i + 1] * acy + p[P_MA + 6 * i + 2] * acz
    # ν̇ = M⁻¹ rhs
    if sparse:
        for i in range(6):
            out[7 + i] = 0.0 + p[P_MINV + 7 * i] * rhs[i]
    else:
        for i in range(6):
            s = 0.0
            for j in range(6):
                s += p[P_MINV + 6 * i + j] * rhs[j]
            out[7 + i] = s
    # kinematics: ṗ = R v, q̇ = T_q(q) ω
    out[0] = r00 * u + r01 * v + r02 * w
    out[1] = r10 * u + r11 * v + r12 * w
    out[2] = r20 * u + r21 * v + r22 * w
    out[3] = 0.5 * (-e1 * pr - e2 * qr - e3 * rr)
    out[4] = 0.5 * (e0 * pr - e3 * qr + e2 * rr)
    out[5] = 0.5 * (e3 * pr + e0 * qr - e1 * rr)
    out[6] = 0.5 * (-e2 * pr + e1 * qr + e0 * rr)
    # thruster lag: Ḟ = (F_ss - F)/τ
    k = p[P_INV_TAU]
    for j in range(N_THR):
        out[N_BODY + j] = k * (F_ss[j] - x[N_BODY + j])


@_jit
def derivative_surface(x, F_ss, p, out):
    """ẋ near the surface or the floor (sim/surface.py); equal to derivative_submerged when wet."""
    e0, e1, e2, e3 = x[3], x[4], x[5], x[6]
    u, v, w, pr, qr, rr = x[7], x[8], x[9], x[10], x[11], x[12]
    # R(q), body -> NED (Fossen (2.72))
    r00 = 1 - 2 * (e2 * e2 + e3 * e3); r01 = 2 * (e1 * e2 - e3 * e0); r02 = 2 * (e1 * e3 + e2 * e0)
    r10 = 2 * (e1 * e2 + e3 * e0); r11 = 1 - 2 * (e1 * e1 + e3 * e3); r12 = 2 * (e2 * e3 - e1 * e0)
    r20 = 2 * (e1 * e3 - e2 * e0); r21 = 2 * (e2 * e3 + e1 * e0); r22 = 1 - 2 * (e1 * e1 + e2 * e2)
    # current in body axes, ν_r (2.35), and ν̇_c = [-ω × v_c; 0]
    cn, ce, cd = p[P_CUR], p[P_CUR + 1], p[P_CUR + 2]
    vcx = r00 * cn + r10 * ce + r20 * cd
    vcy = r01 * cn + r11 * ce + r21 * cd
    vcz = r02 * cn + r12 * ce + r22 * cd
    ur, vr, wr = u - vcx, v - vcy, w - vcz
    acx = -(qr * vcz - rr * vcy)
    acy = -(rr * vcx - pr * vcz)
    acz = -(pr * vcy - qr * vcx)
    m = p[P_M]
    gx, gy, gz = p[P_RG], p[P_RG + 1], p[P_RG + 2]
    # τ = T F (2.51)
    rhs = out[N_FULL:N_FULL + 6]  # scratch behind the derivative
    # Near the surface (sim/surface.py): the wetted fraction sf scales M_A and D, each propeller
    # gives its wetted share of thrust, buoyancy follows the wet part of the hull.
    wet = True
    if p[P_SURF] != 0.0 and x[2] < p[P_RBOUND]:
        wet = all_wet(x[2], r20, r21, r22, p)
    sf = 1.0
    if wet:
        for i in range(6):
            s = 0.0
            for j in range(N_THR):
                s += p[P_TCM + 8 * i + j] * x[N_BODY + j]
            rhs[i] = s
    else:
        vol, smx, smy, smz = wet_hull(x[2], r20, r21, r22, p)
        sf = vol / p[P_VHULL]
        r = p[P_PROPR]
        for i in range(6):
            rhs[i] = 0.0
        for j in range(N_THR):
            o = P_THRPOS + 3 * j
            d = x[2] + r20 * p[o] + r21 * p[o + 1] + r22 * p[o + 2]
            f = min(max((d + r) / (2.0 * r), 0.0), 1.0) * x[N_BODY + j]
            for i in range(6):
                rhs[i] += p[P_TCM + 8 * i + j] * f
    # C_RB(ν)ν = [m ω×v + m ω×(ω×r_g); ω×(I_o ω) + m r_g×(ω×v)]   (2.20)
    wxv_x = qr * w - rr * v; wxv_y = rr * u - pr * w; wxv_z = pr * v - qr * u
    wxr_x = qr * gz - rr * gy; wxr_y = rr * gx - pr * gz; wxr_z = pr * gy - qr * gx
    wwr_x = qr * wxr_z - rr * wxr_y; wwr_y = rr * wxr_x - pr * wxr_z; wwr_z = pr * wxr_y - qr * wxr_x
    Iw_x = p[P_IO] * pr + p[P_IO + 1] * qr + p[P_IO + 2] * rr
    Iw_y = p[P_IO + 3] * pr + p[P_IO + 4] * qr + p[P_IO + 5] * rr
    Iw_z = p[P_IO + 6] * pr + p[P_IO + 7] * qr + p[P_IO + 8] * rr
    rhs[0] -= m * (wxv_x + wwr_x)
    rhs[1] -= m * (wxv_y + wwr_y)
    rhs[2] -= m * (wxv_z + wwr_z)
    rhs[3] -= (qr * Iw_z - rr * Iw_y) + m * (gy * wxv_z - gz * wxv_y)
    rhs[4] -= (rr * Iw_x - pr * Iw_z) + m * (gz * wxv_x - gx * wxv_z)
    rhs[5] -= (pr * Iw_y - qr * Iw_x) + m * (gx * wxv_y - gy * wxv_x)
    # C_A(ν_r)ν_r = [ω×a; v_r×a + ω×b], a = A11 v_r + A12 ω, b = A21 v_r + A22 ω   (2.31)
    a = out[N_FULL + 6:N_FULL + 12]  # scratch
    nur = out[N_FULL + 12:N_FULL + 18]  # scratch: ν_r
    nur[0], nur[1], nur[2], nur[3], nur[4], nur[5] = ur, vr, wr, pr, qr, rr
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += p[P_MA + 6 * i + j] * nur[j]
        a[i] = sf * s
    ax, ay, az, bx, by, bz = a[0], a[1], a[2], a[3], a[4], a[5]
    rhs[0] -= qr * az - rr * ay
    rhs[1] -= rr * ax - pr * az
    rhs[2] -= pr * ay - qr * ax
    rhs[3] -= (vr * az - wr * ay) + (qr * bz - rr * by)
    rhs[4] -= (wr * ax - ur * az) + (rr * bx - pr * bz)
    rhs[5] -= (ur * ay - vr * ax) + (pr * by - qr * bx)
    # D(ν_r)ν_r (2.32)
    for i in range(6):
        rhs[i] -= sf * ((p[P_DL + i] + p[P_DQ + i] * abs(nur[i])) * nur[i])
    # g(q) (2.25): f_g = W Rᵀe3, f_b = -B Rᵀe3;  g = -[f_g + f_b; r_g×f_g + r_b×f_b]
    W, B = p[P_W], p[P_B]
    fgx, fgy, fgz = W * r20, W * r21, W * r22
    if wet:
        fbx, fby, fbz = -B * r20, -B * r21, -B * r22
        bx_, by_, bz_ = p[P_RB], p[P_RB + 1], p[P_RB + 2]
        rhs[0] += fgx + fbx
        rhs[1] += fgy + fby
        rhs[2] += fgz + fbz
        rhs[3] += (gy * fgz - gz * fgy) + (by_ * fbz - bz_ * fby)
        rhs[4] += (gz * fgx - gx * fgz) + (bz_ * fbx - bx_ * fbz)
        rhs[5] += (gx * fgy - gy * fgx) + (bx_ * fby - by_ * fbx)
    else:  # buoyancy β V_sub at the wet part's centroid: f_b = -β V_sub Rᵀe3, m_b = S × (-β Rᵀe3)
        beta = p[P_BETA]
        ex, ey, ez = -beta * r20, -beta * r21, -beta * r22
        rhs[0] += fgx + vol * ex
        rhs[1] += fgy + vol * ey
        rhs[2] += fgz + vol * ez
        rhs[3] += (gy * fgz - gz * fgy) + (smy * ez - smz * ey)
        rhs[4] += (gz * fgx - gx * fgz) + (smz * ex - smx * ez)
        rhs[5] += (gx * fgy - gy * fgx) + (smx * ey - smy * ex)
    # + M_A ν̇_c
    for i in range(6):
        rhs[i] += sf * (p[P_MA + 6 * i] * acx + p[P_MA + 6 * i + 1] * acy + p[P_MA + 6 * i + 2] * acz)
    if p[P_BOTTOM] > 0.0 and x[2] + p[P_RBOUND] > p[P_BOTTOM]:
        add_bottom_contact(x, r00, r01, r02, r10, r11, r12, r20, r21, r22, p, rhs)
    if wet:  # ν̇ = M⁻¹ rhs
        for i in range(6):
            s = 0.0
            for j in range(6):
                s += p[P_MINV + 6 * i + j] * rhs[j]
            out[7 + i] = s
    else:  # (M_RB + sf M_A) ν̇ = rhs
        solve_mass(p, sf, rhs, out[N_FULL + 18:N_FULL + 60].reshape((6, 7)), out[7:13])
    # kinematics: ṗ = R v, q̇ = T_q(q) ω
    out[0] = r00 * u + r01 * v + r02 * w
    out[1] = r10 * u + r11 * v + r12 * w
    out[2] = r20 * u + r21 * v + r22 * w
    out[3] = 0.5 * (-e1 * pr - e2 * qr - e3 * rr)
    out[4] = 0.5 * (e0 * pr - e3 * qr + e2 * rr)
    out[5] = 0.5 * (e3 * pr + e0 * qr - e1 * rr)
    out[6] = 0.5 * (-e2 * pr + e1 * qr + e0 * rr)
    # thruster lag: Ḟ = (F_ss - F)/τ
    k = p[P_INV_TAU]
    for j in range(N_THR):
        out[N_BODY + j] = k * (F_ss[j] - x[N_BODY + j])


@_jit
def all_wet(z, r20, r21, r22, p):
    """Hull corners all below the surface and every propeller at least one radius under."""
    for k in range(8):
        o = P_CORN + 3 * k
        if z + r20 * p[o] + r21 * p[o + 1] + r22 * p[o + 2] <= 0.0:
            return False
    for j in range(N_THR):
        o = P_THRPOS + 3 * j
        if z + r20 * p[o] + r21 * p[o + 1] + r22 * p[o + 2] < p[P_PROPR]:
            return False
    return True


@_jit
def wet_hull(z, r20, r21, r22, p):
    """Wet volume and its first moment (body axes) by columns, see surface.column_segments."""
    top, bot = p[P_ZTOP], p[P_ZBOT]
    vol = 0.0
    sx = 0.0
    sy = 0.0
    sz = 0.0
    for i in range(int(p[P_NCOL])):
        o = P_COLS + 3 * i
        cx, cy, area = p[o], p[o + 1], p[o + 2]
        d0 = z + r20 * cx + r21 * cy
        if abs(r22) < 1e-12:
            if d0 > 0.0:
                lo, hi = top, bot
            else:
                lo, hi = top, top
        else:
            zeta = min(max(-d0 / r22, top), bot)
            if r22 > 0.0:
                lo, hi = zeta, bot
            else:
                lo, hi = top, zeta
        v = area * (hi - lo)
        vol += v
        sx += v * cx
        sy += v * cy
        sz += v * 0.5 * (lo + hi)
    return vol, sx, sy, sz


@_jit
def add_bottom_contact(x, r00, r01, r02, r10, r11, r12, r20, r21, r22, p, rhs):
    """Sea-floor force on the hull corners into rhs, see surface.bottom_contact."""
    u, v, w, pr, qr, rr = x[7], x[8], x[9], x[10], x[11], x[12]
    k, c, mu, vslip, bottom = p[P_KC], p[P_CC], p[P_MU], p[P_VSLIP], p[P_BOTTOM]
    for n in range(8):
        o = P_CORN + 3 * n
        cx, cy, cz = p[o], p[o + 1], p[o + 2]
        pen = x[2] + r20 * cx + r21 * cy + r22 * cz - bottom
        if pen <= 0.0:
            continue
        # velocity of the corner, body then NED
        bvx = u + (qr * cz - rr * cy)
        bvy = v + (rr * cx - pr * cz)
        bvz = w + (pr * cy - qr * cx)
        vn = r00 * bvx + r01 * bvy + r02 * bvz
        ve = r10 * bvx + r11 * bvy + r12 * bvz
        vd = r20 * bvx + r21 * bvy + r22 * bvz
        normal = k * pen + c * vd
        if normal <= 0.0:
            continue
        slip = max(math.sqrt(vn * vn + ve * ve), vslip)
        fn_ = -mu * normal * vn / slip
        fe_ = -mu * normal * ve / slip
        fd_ = -normal
        fx = r00 * fn_ + r10 * fe_ + r20 * fd_  # Rᵀ f
        fy = r01 * fn_ + r11 * fe_ + r21 * fd_
        fz = r02 * fn_ + r12 * fe_ + r22 * fd_
        rhs[0] += fx
        rhs[1] += fy
        rhs[2] += fz
        rhs[3] += cy * fz - cz * fy
        rhs[4] += cz * fx - cx * fz
        rhs[5] += cx * fy - cy * fx


@_jit
def solve_mass(p, sf, rhs, a, out):
    """out = (M_RB + sf M_A)⁻¹ rhs by Gaussian elimination with partial pivoting (6 x 6)."""
    for i in range(6):
        for j in range(6):
            a[i, j] = p[P_MRB + 6 * i + j] + sf * p[P_MA + 6 * i + j]
        a[i, 6] = rhs[i]
    for col in range(6):
        piv = col
        for i in range(col + 1, 6):
            if abs(a[i, col]) > abs(a[piv, col]):
                piv = i
        if piv != col:
            for j in range(7):
                t = a[col, j]
                a[col, j] = a[piv, j]
                a[piv, j] = t
        for i in range(col + 1, 6):
            f = a[i, col] / a[col, col]
            for j in range(col, 7):
                a[i, j] -= f * a[col, j]
    for i in range(5, -1, -1):
        s = a[i, 6]
        for j in range(i + 1, 6):
            s -= a[i, j] * out[j]
        out[i] = s / a[i, i]


@_jit
def contact_rate(x, p):
    """Fastest rate (1/s) of the bottom contact when a corner is within 5 cm of the floor, else 0."""
    if p[P_BOTTOM] <= 0.0 or x[2] + p[P_RBOUND] <= p[P_BOTTOM] - 0.05:
        return 0.0
    e0, e1, e2, e3 = x[3], x[4], x[5], x[6]
    r20 = 2 * (e1 * e3 - e2 * e0); r21 = 2 * (e2 * e3 + e1 * e0); r22 = 1 - 2 * (e1 * e1 + e2 * e2)
    near = False
    spring = 0.0
    for n in range(8):
        o = P_CORN + 3 * n
        pen = x[2] + r20 * p[o] + r21 * p[o + 1] + r22 * p[o + 2] - p[P_BOTTOM]
        if pen > -0.05:
            near = True
        if pen > 0.0:
            spring += p[P_KC] * pen
    if not near:
        return 0.0
    m = min(p[P_MDIAG], min(p[P_MDIAG + 1], p[P_MDIAG + 2]))
    inertia = min(p[P_MDIAG + 3], min(p[P_MDIAG + 4], p[P_MDIAG + 5]))
    r2 = p[P_R2C]
    c4, k4 = 4.0 * p[P_CC], 4.0 * p[P_KC]
    friction = p[P_MU] * spring / p[P_VSLIP]
    rate = max(c4 / m, c4 * r2 / inertia)
    rate = max(rate, max(math.sqrt(k4 / m), math.sqrt(k4 * r2 / inertia)))
    return max(rate, max(friction / m, friction * r2 / inertia))


@_jit_inline
def n_substeps(x, p, dt):
    """Sub-steps that keep RK4 stable (integrator.fastest_rate / substeps, compiled)."""
    e0, e1, e2, e3 = x[3], x[4], x[5], x[6]
    cn, ce, cd = p[P_CUR], p[P_CUR + 1], p[P_CUR + 2]
    vcx = (1 - 2 * (e2 * e2 + e3 * e3)) * cn + 2 * (e1 * e2 + e3 * e0) * ce + 2 * (e1 * e3 - e2 * e0) * cd
    vcy = 2 * (e1 * e2 - e3 * e0) * cn + (1 - 2 * (e1 * e1 + e3 * e3)) * ce + 2 * (e2 * e3 + e1 * e0) * cd
    vcz = 2 * (e1 * e3 + e2 * e0) * cn + 2 * (e2 * e3 - e1 * e0) * ce + (1 - 2 * (e1 * e1 + e2 * e2)) * cd
    rate = p[P_INV_TAU]
    for i in range(6):
        nr = x[7 + i]
        if i == 0:
            nr -= vcx
        elif i == 1:
            nr -= vcy
        elif i == 2:
            nr -= vcz
        lam = (p[P_DL + i] + 2.0 * p[P_DQ + i] * abs(nr)) / p[P_MDIAG + i]
        if lam > rate:
            rate = lam
    if p[P_BOTTOM] > 0.0:
        rate = max(rate, contact_rate(x, p))
    limit = dt * rate / p[P_MARGIN]
    if not limit <= p[P_MAXSUB]:  # also catches NaN
        return int(p[P_MAXSUB]) + 1
    return max(int(math.ceil(limit)), 1)


@_jit_inline
def rk4_step(x, F_ss, p, dt, work):
    """One RK4 step of the 21-state plant in place; ``work`` is a :func:`new_work` scratch.

    The four stages are one loop around one derivative call, so that numba inlines the
    derivative once (four copies took 3x the compile time). ``acc`` sums k1 + 2 k2 + 2 k3 + k4
    left to right, the order of the written-out formula: the same floats."""
    k, acc, xt = work[0], work[1], work[4]
    for i in range(N_FULL):
        xt[i] = x[i]
    for stage in range(4):
        derivative(xt, F_ss, p, k)
        if stage == 0:
            for i in range(N_FULL):
                acc[i] = k[i]
                xt[i] = x[i] + 0.5 * dt * k[i]
        elif stage == 1:
            for i in range(N_FULL):
                acc[i] = acc[i] + 2.0 * k[i]
                xt[i] = x[i] + 0.5 * dt * k[i]
        elif stage == 2:
            for i in range(N_FULL):
                acc[i] = acc[i] + 2.0 * k[i]
                xt[i] = x[i] + dt * k[i]
        else:
            for i in range(N_FULL):
                acc[i] = acc[i] + k[i]
    for i in range(N_FULL):
        x[i] += dt / 6.0 * acc[i]


@_jit
def step(x, F_ss, p, dt, work):
    """Advance ``x`` by dt with sub-steps; renormalise q. Returns sub-steps used, -1 on divergence."""
    n = n_substeps(x, p, dt)
    if n > p[P_MAXSUB]:
        return -1
    h = dt / n
    for _ in range(n):
        rk4_step(x, F_ss, p, h, work)
    norm = math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6])
    for i in range(3, 7):
        x[i] /= norm
    for i in range(N_FULL):
        xi = x[i]
        if not math.isfinite(xi):
            return -1
        if abs(xi) < TINY:
            x[i] = 0.0  # decaying rates would otherwise crawl through subnormals (~20x slower)
    return n


@_jit
def steady_thrust(pwm, grid_n, out):
    """T200 steady thrust by linear interpolation on the 1100..1900 µs grid (uniform step)."""
    n = grid_n.shape[0]
    step_us = 800.0 / (n - 1)
    for j in range(N_THR):
        s = (min(max(pwm[j], 1100.0), 1900.0) - 1100.0) / step_us
        i = min(int(s), n - 2)
        f = s - i
        out[j] = (1.0 - f) * grid_n[i] + f * grid_n[i + 1]


@_jit
def plant_steps(x, pwm_cmd, ring, head, grid_n, p, dt, n, work):
    """n steps with the ESC chain: dead time (ring of past commands) -> T200 map -> lag.

    ``ring`` holds the last ``len(ring)`` commands (empty ring: no dead time); ``head`` is the
    oldest. Returns the new head, or -1 - head on divergence (state left at the last good step);
    ``work[6, -1]`` holds the number of steps completed.
    """
    nd = ring.shape[0]
    applied = work[5, :N_THR]
    F_ss = work[5, N_THR:2 * N_THR]
    backup = work[6, :N_FULL]
    work[6, -1] = 0.0
    for _ in range(n):
        if nd > 0:
            for j in range(N_THR):
                applied[j] = ring[head, j]
                ring[head, j] = pwm_cmd[j]
            head = (head + 1) % nd
        else:
            for j in range(N_THR):
                applied[j] = pwm_cmd[j]
        steady_thrust(applied, grid_n, F_ss)
        for i in range(N_FULL):
            backup[i] = x[i]
        if step(x, F_ss, p, dt, work) < 0:
            for i in range(N_FULL):
                x[i] = backup[i]
            return -1 - head
        work[6, -1] += 1.0
    return head


@_jit
def direct_steps(x, p, dt, n, work):
    """n steps with the forces in x[13:21] held constant (p[P_INV_TAU] must be 0)."""
    F_ss = work[5, N_THR:2 * N_THR]
    for j in range(N_THR):
        F_ss[j] = x[N_BODY + j]
    for _ in range(n):
        if step(x, F_ss, p, dt, work) < 0:
            return -1
    return 0


@numba.njit(cache=True, parallel=True, nogil=True)
def batch_steps(X, PWM, grid_n, P, dt, n):
    """Step N vehicles at once (no dead time): X (N, 21), PWM (N, 8), P (N, P_SIZE).

    Each vehicle has its own parameters (a tuning sweep, a Monte Carlo over currents). Returns
    the number of vehicles that diverged (each is left at its last good step).
    """
    N = X.shape[0]
    bad = np.zeros(N, dtype=np.int64)
    for k in numba.prange(N):
        work = np.empty((WORK_ROWS, WORK_COLS))
        x = X[k]
        F_ss = np.empty(N_THR)
        backup = np.empty(N_FULL)
        steady_thrust(PWM[k], grid_n, F_ss)
        for _ in range(n):
            backup[:] = x
            if step(x, F_ss, P[k], dt, work) < 0:
                x[:] = backup
                bad[k] = 1
                break
    return bad.sum()


def new_work() -> np.ndarray:
    return np.zeros((WORK_ROWS, WORK_COLS))


# ---------------------------------------------------------------- one buffer, one dispatch
# A Python call into numba costs ~0.1 µs per array argument. The plant therefore keeps all it
# needs in one float64 buffer: header | x (21) | pwm (8) | p | work | T200 grid | dead-time ring.
H_ND, H_HEAD, H_DT, H_NGRID, H_DIRECT, H_DONE = 0, 1, 2, 3, 4, 5
O_X = 8
O_PWM = O_X + N_FULL
O_P = O_PWM + N_THR
O_WORK = O_P + P_SIZE
O_GRID = O_WORK + WORK_ROWS * WORK_COLS


def new_buffer(p: np.ndarray, grid_n: np.ndarray, delay_steps: int, dt: float, direct: bool = False) -> np.ndarray:
    """Allocate and fill the buffer of :func:`advance`."""
    ng = len(grid_n)
    buf = np.zeros(O_GRID + ng + delay_steps * N_THR)
    buf[H_ND], buf[H_DT], buf[H_NGRID], buf[H_DIRECT] = delay_steps, dt, ng, 1.0 if direct else 0.0
    buf[O_P:O_P + P_SIZE] = p
    buf[O_GRID:O_GRID + ng] = grid_n
    buf[O_PWM:O_PWM + N_THR] = 1500.0
    buf[O_GRID + ng:] = 1500.0
    return buf


@_jit
def advance(buf, n):
    """n steps of the plant held in ``buf`` (see :func:`new_buffer`); returns 0, or -1 on divergence.

    ``buf[H_DONE]`` holds the steps completed; the state is left at the last good step.
    """
    nd = int(buf[H_ND])
    ng = int(buf[H_NGRID])
    dt = buf[H_DT]
    x = buf[O_X:O_X + N_FULL]
    p = buf[O_P:O_P + P_SIZE]
    work = buf[O_WORK:O_GRID].reshape((WORK_ROWS, WORK_COLS))
    if buf[H_DIRECT] != 0.0:
        buf[H_DONE] = 0.0
        status = direct_steps(x, p, dt, n, work)
        buf[H_DONE] = n if status == 0 else 0.0
        return status
    pwm = buf[O_PWM:O_PWM + N_THR]
    grid = buf[O_GRID:O_GRID + ng]
    ring = buf[O_GRID + ng:O_GRID + ng + nd * N_THR].reshape((nd, N_THR))
    head = plant_steps(x, pwm, ring, int(buf[H_HEAD]), grid, p, dt, n, work)
    buf[H_DONE] = work[6, WORK_COLS - 1]
    if head < 0:
        buf[H_HEAD] = -1 - head
        return -1
    buf[H_HEAD] = head
    return 0


@_jit
def set_pwm(buf, pwm):
    """Check and saturate eight ESC commands into the buffer; returns -1, or the index of the
    first non-finite command (the buffer then keeps the previous commands)."""
    for j in range(N_THR):
        if not math.isfinite(pwm[j]):
            return j
    for j in range(N_THR):
        buf[O_PWM + j] = min(max(pwm[j], 1100.0), 1900.0)
    return -1
