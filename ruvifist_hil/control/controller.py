"""The controller: mission progress, LOS + PID in the horizontal plane, depth and attitude hold,
allocation and PWM, as one pure object.

``Controller.step(t, x, current_seq) -> (pwm_us (8,), diag)`` does no I/O and keeps only
integrator states, the beta filter, hold/settle timers and the leg origin; the item being tracked
is an input and an output (so a controller process can resume a mission from the vehicle's
MISSION_CURRENT). Gains and guidance parameters can be changed between steps with
:meth:`Controller.set_param` (names of :data:`DEFAULT_PARAMS` or MAVLink ids of
:data:`PARAM_IDS`).

Per step (thesis ch. 3, with the errata of shared/design/EQUATIONS.md):

* progress first, so that the step steers at a waypoint not yet reached: a pass-through waypoint
  is reached inside its acceptance radius or once the vehicle has passed the perpendicular at
  the waypoint; a stop point inside its radius at a horizontal speed below ``settle_speed_mps``
  (or after ``settle_time_s`` inside it), then its hold time. At rest abreast of a stop point
  but outside its radius, a new leg starts from the vehicle;
* leg from the previous waypoint (or, for waypoint 0, the position where it became the target)
  to the target waypoint; LOS errors and desired heading (3.17)-(3.25), beta = atan2(v, u)
  low-passed;
* yaw PID (3.27) on the wrapped heading error (3.26) -> N;
* surge PID (3.27) on the distance still to go along the path to the next *stop point* -> X,
  multiplied by the **surge gate** g: 1 while |heading error| <= ``gate_full_rad``, 0 from
  ``gate_zero_rad`` on, linear in between, plus a brake -(1 - g) ``brake_kd`` u (turn first,
  then surge, thesis §4.1-4.2). Stop points are the last waypoint, waypoints with a hold time,
  and waypoints where the path turns by more than ``stop_turn_rad`` (the L-shape's corner);
  densely sampled curves are passed through. Near a stop point (``capture_m``) or past it the
  vehicle steers at the point itself, backing onto it after an overshoot. Elsewhere it reverses
  along a leg only while facing along it. A DO_CHANGE_SPEED caps X at ``speed_kp (v_max - U)``;
* depth PID on NED down (+ the ``heave_trim_n`` feed-forward for B - W), roll and pitch PIDs
  to level -> Z, K, M for thrusters 5-8;
* allocation (``bounded`` or ``pinv``) and the inverse T200 table -> 8 ESC commands.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ruvifist_hil.control.allocation import (Allocator, PwmMap, allocate_pinv_at, allocate_structured_at,
                                             pwm_from_forces_at)
# the tunables are one table (defaults - thesis table 3.1 gains -, MAVLink ids, ranges, units);
# DEFAULT_PARAMS, PARAM_IDS and PARAM_NAMES are re-exported from here
from ruvifist_hil.control.params import (BY_ID as _SPEC_BY_ID, BY_NAME as _SPEC, DEFAULT_PARAMS, KERNEL_SLOTS,
                             PARAM_IDS, PARAM_NAMES)
from ruvifist_hil.control.guidance.los import los_on_leg, sideslip, wrap_angle
from ruvifist_hil.control.guidance.path import (COL_CUM, COL_D, COL_E, COL_HOLD, COL_N, COL_RADIUS, COL_SEQ,
                            COL_SPEED, COL_TURN, Path)
from ruvifist_hil.control.guidance.pid import pid_update

# Indices of the kernel's parameter vector, by name (KERNEL_SLOTS is in name order, so the table's
# order does not move them; a test checks that every tunable has one and that each reads its own).
P_LOOKAHEAD = KERNEL_SLOTS["los_lookahead_m"]
P_LATIME = KERNEL_SLOTS["los_lookahead_time_s"]
P_CRAB = KERNEL_SLOTS["crab_compensation"]
P_BETA_MIN = KERNEL_SLOTS["beta_min_speed_mps"]
P_BETA_TAU = KERNEL_SLOTS["beta_filter_s"]
P_SKP = KERNEL_SLOTS["surge_kp"]
P_SKI = KERNEL_SLOTS["surge_ki"]
P_SKD = KERNEL_SLOTS["surge_kd"]
P_YKP = KERNEL_SLOTS["yaw_kp"]
P_YKI = KERNEL_SLOTS["yaw_ki"]
P_YKD = KERNEL_SLOTS["yaw_kd"]
P_DKP = KERNEL_SLOTS["depth_kp"]
P_DKI = KERNEL_SLOTS["depth_ki"]
P_DKD = KERNEL_SLOTS["depth_kd"]
P_SURFD = KERNEL_SLOTS["surface_depth_m"]
P_RKP = KERNEL_SLOTS["roll_kp"]
P_RKI = KERNEL_SLOTS["roll_ki"]
P_RKD = KERNEL_SLOTS["roll_kd"]
P_PKP = KERNEL_SLOTS["pitch_kp"]
P_PKI = KERNEL_SLOTS["pitch_ki"]
P_PKD = KERNEL_SLOTS["pitch_kd"]
P_TRIM = KERNEL_SLOTS["heave_trim_n"]
P_SMAX = KERNEL_SLOTS["surge_max_n"]
P_YMAX = KERNEL_SLOTS["yaw_max_nm"]
P_HMAX = KERNEL_SLOTS["heave_max_n"]
P_RMAX = KERNEL_SLOTS["roll_max_nm"]
P_PMAX = KERNEL_SLOTS["pitch_max_nm"]
P_GFULL = KERNEL_SLOTS["gate_full_rad"]
P_GZERO = KERNEL_SLOTS["gate_zero_rad"]
P_STOPTURN = KERNEL_SLOTS["stop_turn_rad"]
P_SETTLE = KERNEL_SLOTS["settle_speed_mps"]
P_CAPTURE = KERNEL_SLOTS["capture_m"]
P_SETTLE_T = KERNEL_SLOTS["settle_time_s"]
P_BRAKE = KERNEL_SLOTS["brake_kd"]
P_SPEEDKP = KERNEL_SLOTS["speed_kp"]
N_PARAMS = len(KERNEL_SLOTS)
#: The defaults as the kernel's parameter vector.
_KERNEL_DEFAULTS = np.array([DEFAULT_PARAMS[name]
                             for name in sorted(KERNEL_SLOTS, key=KERNEL_SLOTS.get)])

#: Diagnostics, one float each (``Controller.step`` returns them as an array in this order).
DIAG_NAMES = (
    "current_seq", "reached_seq", "complete", "waypoint_index",
    "along_track_m", "cross_track_m", "to_go_m", "gamma_p_rad", "psi_d_rad", "heading_error_rad",
    "surge_gate", "ref_n_m", "ref_e_m", "depth_ref_m", "depth_error_m",
    "roll_rad", "pitch_rad", "yaw_rad",
    "tau_x_n", "tau_y_n", "tau_z_n", "tau_k_nm", "tau_m_nm", "tau_n_nm",
    "f1_n", "f2_n", "f3_n", "f4_n", "f5_n", "f6_n", "f7_n", "f8_n",
)
D = {name: i for i, name in enumerate(DIAG_NAMES)}
_D_TAU = D["tau_x_n"]
_D_F = D["f1_n"]

# integrator slots and other state
(I_SURGE, I_YAW, I_DEPTH, I_ROLL, I_PITCH, S_TPREV, S_HOLD_T, S_ORIGIN_N, S_ORIGIN_E, S_ORIGIN_K,
 S_BETA, S_PSI_HOLD, S_TERM_DIR, S_INSIDE_T) = range(14)
N_STATE = 14
ALLOC_STRUCTURED, ALLOC_PINV, ALLOC_EXTERNAL = 0, 1, 2

# One float buffer holds everything the compiled step needs, so that the call from Python passes
# few arguments (numba's per-argument unboxing is most of the cost of a call):
# [params | state | diagnostics | pwm (8) | arms (3) | limits (2) | mode, n_fwd, n_rev | T+ (48)
#  | search hints (16)]. The compiled step indexes this one buffer (no views of it: a view handed
# to another compiled function costs two atomic reference-count updates, ~25 % of the step when
# there were 12 of them). W_PRM is 0: the parameter slots P_* index it directly.
W_PRM = 0
W_ST = W_PRM + N_PARAMS
W_DIAG = W_ST + N_STATE
W_PWM = W_DIAG + len(DIAG_NAMES)
W_ARMS = W_PWM + 8
W_LIM = W_ARMS + 3
W_MODE = W_LIM + 2
W_NFWD = W_MODE + 1
W_NREV = W_NFWD + 1
W_PINV = W_NREV + 1
W_HINT = W_PINV + 48  # per thruster, the knot index of the last force -> PWM (forward, reverse)
# Memo of the leg's geometry: (dx, dy) of the leg -> its length, angle gamma_p (3.19), cos, sin;
# and of the distance to the target: (dx, dy) -> hypot. The leg changes at a waypoint, the
# distance is asked twice a step (progress, then terminal phase): the same inputs give the same
# floats, so a hit returns what the call would (NaN never hits).
W_LEG = W_HINT + 16
W_DIST = W_LEG + 6
W_SIZE = W_DIST + 3


@njit(cache=True)
def _surge_gate(err_abs, full, zero):
    """Share of the surge command allowed at heading error |e| (turn first, then surge)."""
    if err_abs <= full:
        return 1.0
    if err_abs >= zero:
        return 0.0
    return (zero - err_abs) / (zero - full)


@njit(cache=True, inline="always")
def _leg_geometry(dx, dy, wk):
    """(length, gamma_p, cos gamma_p, sin gamma_p) of the leg (dx, dy), through the memo at W_LEG
    (the signs compared too: atan2 tells -0.0 from +0.0)."""
    if (dx != wk[W_LEG] or dy != wk[W_LEG + 1] or math.copysign(1.0, dx) != math.copysign(1.0, wk[W_LEG])
            or math.copysign(1.0, dy) != math.copysign(1.0, wk[W_LEG + 1])):
        gamma = math.atan2(dy, dx)  # (3.19)
        wk[W_LEG], wk[W_LEG + 1], wk[W_LEG + 2] = dx, dy, math.hypot(dx, dy)
        wk[W_LEG + 3], wk[W_LEG + 4], wk[W_LEG + 5] = gamma, math.cos(gamma), math.sin(gamma)
    return wk[W_LEG + 2], wk[W_LEG + 3], wk[W_LEG + 4], wk[W_LEG + 5]


@njit(cache=True, inline="always")
def _distance(dx, dy, wk):
    """math.hypot(dx, dy) through the memo at W_DIST."""
    if dx != wk[W_DIST] or dy != wk[W_DIST + 1]:
        wk[W_DIST], wk[W_DIST + 1], wk[W_DIST + 2] = dx, dy, math.hypot(dx, dy)
    return wk[W_DIST + 2]


@njit(cache=True, inline="always")
def _leg_start(k, x, wp, w):
    """Start (north, east, down) of the leg to waypoint ``k``: the previous waypoint, or a
    recorded position (the start of the mission, a re-approach of a stop point). Waypoint 0 has
    no previous waypoint: sent back to it (``S_ORIGIN_K`` -1), its leg starts at the vehicle."""
    if k == 0 and w[W_ST + S_ORIGIN_K] != 0.0:
        w[W_ST + S_ORIGIN_N], w[W_ST + S_ORIGIN_E], w[W_ST + S_ORIGIN_K] = x[0], x[1], 0.0
    if k == w[W_ST + S_ORIGIN_K]:
        return w[W_ST + S_ORIGIN_N], w[W_ST + S_ORIGIN_E], wp[k, COL_D]
    return wp[k - 1, COL_N], wp[k - 1, COL_E], wp[k - 1, COL_D]


@njit(cache=True, inline="always")
def _progress(t, x, speed, k, wp, w):
    """Mission progress at position ``x`` and horizontal speed ``speed`` (module docstring):
    returns the target index and the sequence number reached at this step (-1: none). ``w`` is
    the controller's buffer (layout ``W_*``)."""
    n = wp.shape[0]
    if k >= n:
        return k, -1.0
    xa, ya, _ = _leg_start(k, x, wp, w)
    xb, yb = wp[k, COL_N], wp[k, COL_E]
    leg = _leg_geometry(xb - xa, yb - ya, w)[0]
    x_e = ((x[0] - xa) * (xb - xa) + (x[1] - ya) * (yb - ya)) / leg if leg > 1e-6 else 0.0
    dist = _distance(xb - x[0], yb - x[1], w)
    radius = wp[k, COL_RADIUS]
    stop = k == n - 1 or wp[k, COL_TURN] > w[P_STOPTURN] or wp[k, COL_HOLD] > 0.0
    if dist > radius:
        w[W_ST + S_INSIDE_T] = math.nan
    elif w[W_ST + S_INSIDE_T] != w[W_ST + S_INSIDE_T]:
        w[W_ST + S_INSIDE_T] = t
    if stop:
        arrived = dist <= radius and (speed <= w[P_SETTLE] or
                                      t - w[W_ST + S_INSIDE_T] >= w[P_SETTLE_T])
    else:
        arrived = dist <= radius or (leg > 1e-6 and x_e >= leg)
    if stop and not arrived and abs(leg - x_e) <= radius and speed <= w[P_SETTLE]:
        # at rest abreast of the stop point but beside it: a new leg from here to it
        w[W_ST + S_ORIGIN_N], w[W_ST + S_ORIGIN_E], w[W_ST + S_ORIGIN_K] = x[0], x[1], k
    if arrived or w[W_ST + S_HOLD_T] == w[W_ST + S_HOLD_T]:
        if w[W_ST + S_HOLD_T] != w[W_ST + S_HOLD_T]:
            w[W_ST + S_HOLD_T] = t
        if t - w[W_ST + S_HOLD_T] >= wp[k, COL_HOLD]:
            w[W_ST + S_HOLD_T] = math.nan
            w[W_ST + S_INSIDE_T] = math.nan
            return k + 1, wp[k, COL_SEQ]
    return k, -1.0


@njit(cache=True)
def control_step(t, x, k, wp, wk, pmap):
    """One controller step (see the module docstring). Returns the new waypoint index.

    ``wk`` is the controller's buffer (layout ``W_*``: parameters, state, diagnostics, PWM, the
    allocator's constants); the step writes the diagnostics (``DIAG_NAMES``: tau and the 8
    forces included) and the 8 ESC commands (left untouched with mode ``ALLOC_EXTERNAL``) into
    it. ``pmap`` holds the inverse T200 curve (rows thrust_fwd, pwm_fwd, thrust_rev, pwm_rev,
    ``wk[W_NFWD]`` and ``wk[W_NREV]`` long). ``x`` is read up to index 12 (a 13- or 21-state).
    """
    alloc_mode = int(wk[W_MODE])
    n = wp.shape[0]
    qe, q1, q2, q3 = x[3], x[4], x[5], x[6]
    u, v, w, p, q, r = x[7], x[8], x[9], x[10], x[11], x[12]
    # Euler angles (zyx) of the body->NED quaternion
    phi = math.atan2(2.0 * (qe * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
    theta = math.asin(min(max(2.0 * (qe * q2 - q3 * q1), -1.0), 1.0))
    psi = math.atan2(2.0 * (qe * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
    # NED velocity R(q) nu_1 (2.14, corrected form)
    vn = (1.0 - 2.0 * (q2 * q2 + q3 * q3)) * u + 2.0 * (q1 * q2 - q3 * qe) * v \
        + 2.0 * (q1 * q3 + q2 * qe) * w
    ve = 2.0 * (q1 * q2 + q3 * qe) * u + (1.0 - 2.0 * (q1 * q1 + q3 * q3)) * v \
        + 2.0 * (q2 * q3 - q1 * qe) * w
    vd = 2.0 * (q1 * q3 - q2 * qe) * u + 2.0 * (q2 * q3 + q1 * qe) * v \
        + (1.0 - 2.0 * (q1 * q1 + q2 * q2)) * w
    dt = t - wk[W_ST + S_TPREV] if wk[W_ST + S_TPREV] == wk[W_ST + S_TPREV] else 0.0
    dt = max(dt, 0.0)
    if wk[W_ST + S_ORIGIN_N] != wk[W_ST + S_ORIGIN_N]:  # first step: the first leg starts here
        wk[W_ST + S_ORIGIN_N], wk[W_ST + S_ORIGIN_E] = x[0], x[1]
    wk[W_ST + S_TPREV] = t

    # ---- the target first: a waypoint reached at this position is not steered at any more
    # (started inside waypoint 0's radius, the leg "start -> waypoint 0" points anywhere)
    k, reached = _progress(t, x, math.hypot(vn, ve), k, wp, wk)

    # ---- the leg: previous waypoint (or the start position) -> target waypoint
    kk = min(k, n - 1)
    xa, ya, za = _leg_start(kk, x, wp, wk)
    xb, yb, zb = wp[kk, COL_N], wp[kk, COL_E], wp[kk, COL_D]
    leg, gamma_p, cos_g, sin_g = _leg_geometry(xb - xa, yb - ya, wk)
    # side-slip (3.24), low-passed so that the sway of a turn does not feed back into heading
    wk[W_ST + S_BETA] += (sideslip(u, v, wk[P_BETA_MIN]) - wk[W_ST + S_BETA]) * min(dt / max(
        wk[P_BETA_TAU], 1e-9), 1.0)
    beta = wk[P_CRAB] * wk[W_ST + S_BETA]
    if leg > 1e-6:
        lookahead = wk[P_LOOKAHEAD] + wk[P_LATIME] * max(u, 0.0)
        x_e, y_e, gamma, psi_d = los_on_leg(x[0], x[1], xa, ya, gamma_p, cos_g, sin_g, lookahead, beta)
        u_along = vn * cos_g + ve * sin_g
        frac = min(max(x_e / leg, 0.0), 1.0)
    else:  # zero-length leg (already at the waypoint): hold heading
        x_e, y_e, gamma, psi_d = 0.0, 0.0, psi, psi
        u_along = u
        frac = 1.0
    # distance to go along the path to the next stop point j >= kk
    j = kk
    while j < n - 1 and not (wp[j, COL_TURN] > wk[P_STOPTURN] or wp[j, COL_HOLD] > 0.0):
        j += 1
    to_go = (leg - x_e) + wp[j, COL_CUM] - wp[kk, COL_CUM]
    # terminal phase at a stop point: face the point (or back onto it when it is behind: no
    # U-turn for an overshoot), surge on the distance along the heading; hold the heading
    # inside half the acceptance radius, where the bearing is meaningless
    dist = _distance(xb - x[0], yb - x[1], wk)
    # near it, past it along-track, or a leg of zero length (holding a point)
    terminal = j == kk and (dist < wk[P_CAPTURE] or x_e > leg or leg <= 1e-6)
    if terminal:
        bearing = math.atan2(yb - x[1], xb - x[0])
        rel = wrap_angle(bearing - psi)
        if wk[W_ST + S_TERM_DIR] == 0.0:
            wk[W_ST + S_TERM_DIR] = 1.0 if math.cos(rel) >= 0.0 else -1.0
        elif wk[W_ST + S_TERM_DIR] * math.cos(rel) < -0.35:  # hysteresis of +-20 deg about abeam
            wk[W_ST + S_TERM_DIR] = -wk[W_ST + S_TERM_DIR]
        if dist > 0.5 * wp[kk, COL_RADIUS]:
            aim = bearing if wk[W_ST + S_TERM_DIR] > 0.0 else bearing + math.pi
            wk[W_ST + S_PSI_HOLD] = wrap_angle(aim - beta)
        elif wk[W_ST + S_PSI_HOLD] != wk[W_ST + S_PSI_HOLD]:
            wk[W_ST + S_PSI_HOLD] = wrap_angle(gamma - beta)
        psi_d = wk[W_ST + S_PSI_HOLD]
        to_go = dist * math.cos(rel)
    else:
        wk[W_ST + S_TERM_DIR] = 0.0
        wk[W_ST + S_PSI_HOLD] = math.nan

    # ---- horizontal: yaw PID, gated surge PID
    e_psi = wrap_angle(psi_d - psi)  # (3.26)
    tau_n = pid_update(wk, W_ST + I_YAW, wk[P_YKP], wk[P_YKI], wk[P_YKD], e_psi, r, dt,
                       -wk[P_YMAX], wk[P_YMAX])
    gate = _surge_gate(abs(e_psi), wk[P_GFULL], wk[P_GZERO])
    dt_s = dt if gate >= 1.0 else 0.0  # no surge integration while turning
    tau_x = gate * pid_update(wk, W_ST + I_SURGE, wk[P_SKP], wk[P_SKI], wk[P_SKD], to_go, u_along,
                              dt_s, -wk[P_SMAX], wk[P_SMAX]) - (1.0 - gate) * wk[P_BRAKE] * u
    if tau_x < 0.0 and not terminal:
        # backwards along the leg only when facing along it: off to the side, reversing would
        # carry the vehicle away from the leg it is turned towards
        tau_x *= max(math.cos(psi - gamma), 0.0)
    v_cap = wp[kk, COL_SPEED]
    if v_cap < 1e300:
        tau_x = min(tau_x, wk[P_SPEEDKP] * (v_cap - u_along))

    # ---- vertical: depth (NED down) and level attitude with thrusters 5-8
    z_ref = max(za + (zb - za) * frac, wk[P_SURFD])  # no target above the surface
    e_z = z_ref - x[2]
    if z_ref <= wk[P_SURFD] and x[2] <= wk[P_SURFD]:  # at the surface: float, like ArduSub
        wk[W_ST + I_DEPTH] = 0.0
        f_down = 0.0
    else:
        f_down = wk[P_TRIM] + pid_update(wk, W_ST + I_DEPTH, wk[P_DKP], wk[P_DKI], wk[P_DKD], e_z, vd,
                                          dt, -wk[P_HMAX], wk[P_HMAX])
    tau_z = f_down / max(math.cos(phi) * math.cos(theta), 0.5)
    tau_k = pid_update(wk, W_ST + I_ROLL, wk[P_RKP], wk[P_RKI], wk[P_RKD], -phi, p, dt,
                       -wk[P_RMAX], wk[P_RMAX])
    tau_m = pid_update(wk, W_ST + I_PITCH, wk[P_PKP], wk[P_PKI], wk[P_PKD], -theta, q, dt,
                       -wk[P_PMAX], wk[P_PMAX])

    d_tau, d_f = W_DIAG + _D_TAU, W_DIAG + _D_F
    wk[d_tau], wk[d_tau + 1], wk[d_tau + 2] = tau_x, 0.0, tau_z
    wk[d_tau + 3], wk[d_tau + 4], wk[d_tau + 5] = tau_k, tau_m, tau_n
    if alloc_mode == ALLOC_STRUCTURED:
        allocate_structured_at(wk, d_tau, wk[W_ARMS], wk[W_ARMS + 1], wk[W_ARMS + 2], wk[W_LIM],
                               wk[W_LIM + 1], d_f)
    elif alloc_mode == ALLOC_PINV:
        allocate_pinv_at(wk, d_tau, W_PINV, wk[W_LIM], wk[W_LIM + 1], d_f)
    if alloc_mode != ALLOC_EXTERNAL:
        pwm_from_forces_at(wk, d_f, pmap, int(wk[W_NFWD]), int(wk[W_NREV]), W_PWM, W_HINT)

    wk[W_DIAG + 0] = wp[min(k, n - 1), COL_SEQ]
    wk[W_DIAG + 1] = reached
    wk[W_DIAG + 2] = 1.0 if k >= n else 0.0
    wk[W_DIAG + 3] = k
    wk[W_DIAG + 4], wk[W_DIAG + 5], wk[W_DIAG + 6] = x_e, y_e, to_go
    wk[W_DIAG + 7], wk[W_DIAG + 8], wk[W_DIAG + 9], wk[W_DIAG + 10] = gamma, psi_d, e_psi, gate
    wk[W_DIAG + 11] = xa + x_e * cos_g if leg > 1e-6 else xb
    wk[W_DIAG + 12] = ya + x_e * sin_g if leg > 1e-6 else yb
    wk[W_DIAG + 13], wk[W_DIAG + 14] = z_ref, e_z
    wk[W_DIAG + 15], wk[W_DIAG + 16], wk[W_DIAG + 17] = phi, theta, psi
    return k


#: The name the callers use (the controller's step, campaign.batch): ``packed_step(t, x, k, wp,
#: work, pmap)`` with the buffers of :attr:`Controller.packed`.
packed_step = control_step


class Controller:
    """Mission-following controller for RUVIFIST (see the module docstring).

    Parameters
    ----------
    path : Path
        The mission's waypoints (:func:`~ruvifist_hil.control.guidance.path_from_mission`).
    tcm : array_like (6, 8)
        Thrust configuration matrix (2.52).
    pwm_map : PwmMap
        Inverse T200 curve at the supply voltage; also gives the thrust limits.
    params : dict, optional
        Overrides of :data:`DEFAULT_PARAMS`.
    allocation : {"bounded", "pinv"}
        Allocator (see :mod:`ruvifist_hil.control.allocation`).
    """

    def __init__(self, path: Path, tcm, pwm_map: PwmMap, params: dict | None = None,
                 allocation: str = "bounded") -> None:
        self.path = path
        self.pwm_map = pwm_map
        self.allocator = Allocator(tcm, pwm_map.f_min_n, pwm_map.f_max_n, allocation)
        self._wp = path.table()
        self._work = np.zeros(W_SIZE)
        self._prm = self._work[W_PRM:W_ST]
        self._prm[:] = _KERNEL_DEFAULTS
        span = pwm_map.f_max_n - pwm_map.f_min_n
        if self.allocator.arms is not None:
            l_n, l_k, l_m = self.allocator.arms
            capacity = {"surge_max_n": 2 * span, "yaw_max_nm": 2 * abs(l_n) * span,
                        "heave_max_n": 4 * min(pwm_map.f_max_n, -pwm_map.f_min_n),
                        "roll_max_nm": abs(l_k) * span, "pitch_max_nm": abs(l_m) * span}
        else:
            capacity = dict.fromkeys(("surge_max_n", "yaw_max_nm", "heave_max_n", "roll_max_nm",
                                      "pitch_max_nm"), 8 * span)
        self._capacity = capacity
        for name, value in (params or {}).items():
            self.set_param(name, value)
        self._apply_capacity_defaults()
        if allocation == "pinv":
            self._mode = ALLOC_PINV
        elif self.allocator.arms is not None:
            self._mode = ALLOC_STRUCTURED
        else:
            self._mode = ALLOC_EXTERNAL
        self._external = self._mode == ALLOC_EXTERNAL
        w = self._work
        w[W_ARMS:W_LIM] = self.allocator.arms or (1.0, 1.0, 1.0)
        w[W_LIM:W_MODE] = pwm_map.f_min_n, pwm_map.f_max_n
        w[W_MODE] = self._mode
        w[W_PINV:W_HINT] = self.allocator.tcm_pinv.ravel()
        self._pwm = w[W_PWM:W_ARMS]
        self._pwm[:] = 1500.0
        self._diag = w[W_DIAG:W_PWM]
        self._state = w[W_ST:W_DIAG]
        curves = (pwm_map.thrust_fwd, pwm_map.pwm_fwd, pwm_map.thrust_rev, pwm_map.pwm_rev)
        w[W_NFWD], w[W_NREV] = len(pwm_map.thrust_fwd), len(pwm_map.thrust_rev)
        w[W_HINT:W_LEG] = 1.0  # any start is right (the search walks from it), this one is near 0 N
        w[W_LEG:W_SIZE] = math.nan  # empty memos
        self._pmap = np.zeros((4, max(len(c) for c in curves)))
        for row, curve in zip(self._pmap, curves):
            row[:len(curve)] = curve
        self.reset()

    @classmethod
    def for_vehicle(cls, path: Path, vehicle, **kwargs) -> "Controller":
        """A controller for a :mod:`sim` vehicle description (its TCM, T200 table and voltage)."""
        return cls(path, vehicle.tcm, PwmMap.from_t200(vehicle.t200, vehicle.voltage_v), **kwargs)

    # ------------------------------------------------------------------ parameters
    def _apply_capacity_defaults(self) -> None:
        for name, value in self._capacity.items():
            if math.isnan(self._prm[KERNEL_SLOTS[name]]):
                self._prm[KERNEL_SLOTS[name]] = value

    @property
    def params(self) -> dict[str, float]:
        """Current parameter values (a copy), in the order of :data:`PARAM_NAMES`."""
        return {name: float(self._prm[KERNEL_SLOTS[name]]) for name in PARAM_NAMES}

    def set_path(self, path: Path) -> None:
        """Follow a new mission (for example after a new upload): gains are kept, progress,
        integrators and the start position are reset."""
        self.path = path
        self._wp = path.table()
        self.reset()

    def set_param(self, name: str, value: float) -> None:
        """Change one parameter; takes effect at the next :meth:`step`.

        ``name`` is a key of :data:`DEFAULT_PARAMS` or its MAVLink id in :data:`PARAM_IDS`; the
        value must be inside the parameter's range (:mod:`~ruvifist_hil.control.params`, as on
        the vehicle). NaN for a force/moment limit means the allocator's capacity.
        """
        spec = _SPEC_BY_ID.get(name) or _SPEC.get(name)
        if spec is None:
            raise KeyError(f"unknown controller parameter {name!r} (known: {', '.join(PARAM_NAMES)})")
        value = float(value)
        why = spec.check(value)
        if why:
            raise ValueError(why)
        if spec.capacity and math.isnan(value):
            value = self._capacity[spec.name]
        self._prm[KERNEL_SLOTS[spec.name]] = value
        if self._prm[P_GZERO] <= self._prm[P_GFULL]:
            self._prm[P_GZERO] = self._prm[P_GFULL] + 1e-6

    # ------------------------------------------------------------------ running
    def reset(self) -> None:
        """Forget integrators, the hold timer and the start position (next step sets it)."""
        self._state[:] = 0.0
        self._state[S_TPREV] = math.nan
        self._state[S_HOLD_T] = math.nan
        self._state[S_ORIGIN_N] = math.nan
        self._state[S_ORIGIN_K] = 0
        self._state[S_PSI_HOLD] = math.nan
        self._state[S_INSIDE_T] = math.nan
        self._k = 0
        self._diag[:] = 0.0

    @property
    def current_seq(self) -> int:
        """Sequence number of the item being tracked (the last one once complete)."""
        return int(self._wp[min(self._k, len(self._wp) - 1), COL_SEQ])

    @property
    def outputs(self) -> np.ndarray:
        """View of the last step's diagnostics followed by its 8 PWM values (one buffer)."""
        return self._work[W_DIAG:W_ARMS]

    @property
    def complete(self) -> bool:
        return self._k >= len(self._wp)

    @property
    def packed(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """``(work, pmap, external)``: the arrays :func:`packed_step` takes (the controller's own
        buffers, not copies: layout ``W_*``, rows thrust_fwd, pwm_fwd, thrust_rev, pwm_rev) and
        whether the allocation runs in Python after it (``packed_step`` alone then leaves the PWM
        untouched). For callers that run the compiled step themselves (campaign.batch)."""
        return self._work, self._pmap, self._external

    def step(self, t: float, x, current_seq: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Control for state ``x`` (13,) at time ``t``, s.

        Parameters
        ----------
        t : float
            Time, s (monotone; the PIDs integrate over its increments).
        x : array (13)
            Plant state ``[x y z, qη qε1 qε2 qε3, u v w, p q r]`` (NED, FRD body).
        current_seq : int, optional
            Mission item to track (MISSION_CURRENT); ``None`` keeps the controller's own.

        Returns
        -------
        pwm_us : ndarray (8)
            ESC commands, µs (the controller's buffer: copy it to keep it).
        diag : ndarray
            Diagnostics in the order of :data:`DIAG_NAMES` (index with ``D[name]``); also a
            buffer reused by the next step.
        """
        if current_seq is not None and current_seq != self.current_seq:
            self._k = self.path.index_of_seq(current_seq)
            self._state[S_HOLD_T] = math.nan
            self._state[S_ORIGIN_K] = -1  # from the previous waypoint (waypoint 0: from here)
        self._k = packed_step(float(t), x, self._k, self._wp, self._work, self._pmap)
        if self._external:
            forces = self.allocator.forces(self._diag[_D_TAU:_D_TAU + 6])
            self._diag[_D_F:_D_F + 8] = forces
            self._pwm[:] = self.pwm_map.pwm(forces)
        return self._pwm, self._diag

    def diagnostics(self) -> dict[str, float]:
        """The last step's diagnostics by name."""
        return {name: float(self._diag[i]) for i, name in enumerate(DIAG_NAMES)}
