"""Thrust allocation: generalised force tau (6) -> 8 thruster forces -> 8 ESC PWM commands.

Thesis §2.8.1: tau = T F (2.51) with the thrust configuration matrix T (2.52), rows
X, Y, Z, K, M, N. The printed inverse (2.54) T^T (T T^T)^-1 cannot be evaluated because the sway
row of T is zero (T T^T is singular, rank 5), so two allocators are offered:

``pinv``
    F = T^+ tau with the SVD pseudo-inverse (2.55), then each force clipped to the thruster's
    limits. Simple, but clipping one thruster changes the direction of the delivered tau (a
    saturated surge demand eats the yaw moment).
``bounded`` (default)
    The exact solution of the saturation-aware allocation, lexicographic in priority: the
    moments (N horizontally; K and M vertically) are delivered as closely as the box
    ``f_min <= F_i <= f_max`` allows, then the forces (X; Z), and among all force vectors doing
    that the one of least norm. Inside the achievable set it equals the pseudo-inverse. It is a
    closed form that exploits the structure of T (thrusters 1-4 act on X and N only, 5-8 on Z, K
    and M only), compiled with numba: ~0.04 µs per call, against ~1 ms for
    ``scipy.optimize.lsq_linear`` (which the tests use as the reference). A T of a different shape falls back to
    ``lsq_linear`` with priority weights.

Force -> PWM is the inverse of the Blue Robotics T200 table at the supply voltage (:class:`PwmMap`).
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from numba import njit

from sim.vehicle import DATA_DIR

#: Row indices of tau (2.50).
X, Y, Z, K, M, N = range(6)
#: Weight of a priority row when the general fallback solves the problem with lsq_linear.
PRIORITY_WEIGHT = 1e3
METHODS = ("bounded", "pinv")


def structured_arms(tcm: np.ndarray) -> tuple[float, float, float] | None:
    """Moment arms (l_N, l_K, l_M) if ``tcm`` has the RUVIFIST layout of (2.52), else ``None``.

    The layout: thrusters 1, 2 push +X and 3, 4 push -X with yaw arms +l, -l, +l, -l; thrusters
    5-8 push +Z, 5 and 6 with roll arms -l_K, +l_K, 7 and 8 with pitch arms -l_M, +l_M.
    """
    tcm = np.asarray(tcm, dtype=float)
    if tcm.shape != (6, 8):
        return None
    l_n, l_k, l_m = tcm[N, 0], tcm[K, 5], tcm[M, 7]
    template = np.zeros((6, 8))
    template[X, :4] = [1.0, 1.0, -1.0, -1.0]
    template[N, :4] = [l_n, -l_n, l_n, -l_n]
    template[Z, 4:] = 1.0
    template[K, 4:6] = [-l_k, l_k]
    template[M, 6:8] = [-l_m, l_m]
    if min(abs(l_n), abs(l_k), abs(l_m)) < 1e-9 or not np.allclose(tcm, template, atol=1e-12):
        return None
    return float(l_n), float(l_k), float(l_m)


@njit(cache=True)
def _split_difference(diff, lo, hi):
    """(F_a, F_b) with F_a - F_b = diff, lo <= F <= hi, and the least F_a^2 + F_b^2."""
    f_b = min(max(-0.5 * diff, max(lo, lo - diff)), min(hi, hi - diff))
    return diff + f_b, f_b


@njit(cache=True)
def _clip(v, lo, hi):
    return min(max(v, lo), hi)


@njit(cache=True)
def allocate_structured(tau, l_n, l_k, l_m, lo, hi, out):
    """Saturation-aware allocation for the RUVIFIST layout (see module docstring), into ``out``.

    Horizontal: the columns of thrusters 1 and 4 are opposite, as are 2 and 3, so
    tau_XN = a (1, l_N) + b (1, -l_N) with a = F1 - F4, b = F2 - F3 and |a|, |b| <= A = hi - lo
    (a parallelogram). N is clipped to its range first, then X to what is left at that N.
    Vertical: d1 = F6 - F5 = K / l_K and d2 = F8 - F7 = M / l_M are clipped to +-A, then the pair
    sums s1 = F5 + F6, s2 = F7 + F8 (each in [2 lo + |d|, 2 hi - |d|]) share Z equally where
    the bounds allow. Y is unactuated and ignored.
    """
    _structured(tau[0], tau[2], tau[3], tau[4], tau[5], l_n, l_k, l_m, lo, hi, out, 0)
    return out


@njit(cache=True, inline="always")
def allocate_structured_at(buf, i_tau, l_n, l_k, l_m, lo, hi, i_out):
    """:func:`allocate_structured` of tau at ``buf[i_tau:i_tau + 6]`` into ``buf[i_out:i_out + 8]``
    (offsets in one buffer, no views: the compiled controller step)."""
    _structured(buf[i_tau], buf[i_tau + 2], buf[i_tau + 3], buf[i_tau + 4], buf[i_tau + 5],
                l_n, l_k, l_m, lo, hi, buf, i_out)


@njit(cache=True, inline="always")
def _structured(tau_x, tau_z, tau_k, tau_m, tau_n, l_n, l_k, l_m, lo, hi, out, o):
    span = hi - lo
    # horizontal: yaw moment first, then surge
    n_max = 2.0 * abs(l_n) * span
    n_ach = _clip(tau_n, -n_max, n_max)
    delta = n_ach / l_n  # a - b
    x_ach = _clip(tau_x, -2.0 * span + abs(delta), 2.0 * span - abs(delta))
    a = 0.5 * (x_ach + delta)
    b = 0.5 * (x_ach - delta)
    out[o + 0], out[o + 3] = _split_difference(a, lo, hi)
    out[o + 1], out[o + 2] = _split_difference(b, lo, hi)
    # vertical: roll and pitch moments first, then heave
    d1 = _clip(tau_k / l_k, -span, span)
    d2 = _clip(tau_m / l_m, -span, span)
    lo1, hi1 = 2.0 * lo + abs(d1), 2.0 * hi - abs(d1)
    lo2, hi2 = 2.0 * lo + abs(d2), 2.0 * hi - abs(d2)
    z_ach = _clip(tau_z, lo1 + lo2, hi1 + hi2)
    s1 = _clip(0.5 * z_ach, max(lo1, z_ach - hi2), min(hi1, z_ach - lo2))
    s2 = z_ach - s1
    out[o + 4] = 0.5 * (s1 - d1)
    out[o + 5] = 0.5 * (s1 + d1)
    out[o + 6] = 0.5 * (s2 - d2)
    out[o + 7] = 0.5 * (s2 + d2)


@njit(cache=True)
def allocate_pinv(tau, tcm_pinv, lo, hi, out):
    """F = T^+ tau (2.55), each force clipped to [lo, hi], into ``out``."""
    for i in range(8):
        f = 0.0
        for j in range(6):
            f += tcm_pinv[i, j] * tau[j]
        out[i] = min(max(f, lo), hi)
    return out


@njit(cache=True, inline="always")
def allocate_pinv_at(buf, i_tau, i_pinv, lo, hi, i_out):
    """:func:`allocate_pinv` with tau, T^+ (8 x 6, row-major) and the forces at offsets of one
    buffer."""
    for i in range(8):
        f = 0.0
        for j in range(6):
            f += buf[i_pinv + 6 * i + j] * buf[i_tau + j]
        buf[i_out + i] = min(max(f, lo), hi)


class Allocator:
    """tau (6) -> thruster forces (8), N, within ``[f_min_n, f_max_n]``.

    Parameters
    ----------
    tcm : array_like, shape (6, 8)
        Thrust configuration matrix T (2.52).
    f_min_n, f_max_n : float
        Thrust limits of every thruster at the supply voltage, N (``f_min_n < 0 < f_max_n``).
    method : {"bounded", "pinv"}
        See the module docstring; ``bounded`` is the default.
    """

    def __init__(self, tcm, f_min_n: float, f_max_n: float, method: str = "bounded") -> None:
        if method not in METHODS:
            raise ValueError(f"allocation method {method!r} is not one of {METHODS}")
        if not f_min_n < 0.0 < f_max_n:
            raise ValueError(f"thrust limits must satisfy f_min < 0 < f_max, got "
                             f"{f_min_n} N, {f_max_n} N")
        self.tcm = np.array(tcm, dtype=float)
        if self.tcm.shape != (6, 8):
            raise ValueError(f"thrust configuration matrix must be 6x8, got {self.tcm.shape}")
        self.tcm_pinv = np.linalg.pinv(self.tcm)
        self.f_min_n = float(f_min_n)
        self.f_max_n = float(f_max_n)
        self.method = method
        self.arms = structured_arms(self.tcm)

    def forces(self, tau) -> np.ndarray:
        """Thruster forces (8,), N, for the generalised force ``tau`` (6,) (a new array)."""
        tau = np.asarray(tau, dtype=float)
        out = np.zeros(8)
        if self.method == "pinv":
            return allocate_pinv(tau, self.tcm_pinv, self.f_min_n, self.f_max_n, out)
        if self.arms is not None:
            return allocate_structured(tau, *self.arms, self.f_min_n, self.f_max_n, out)
        return self._lsq(tau)

    def _lsq(self, tau: np.ndarray) -> np.ndarray:
        from scipy.optimize import lsq_linear

        w = np.array([1.0, 1.0, 1.0, PRIORITY_WEIGHT, PRIORITY_WEIGHT, PRIORITY_WEIGHT])
        res = lsq_linear(w[:, None] * self.tcm, w * tau, bounds=(self.f_min_n, self.f_max_n))
        return res.x


# ---------------------------------------------------------------------------------------------
# Force -> PWM: inverse of the T200 table


def _default_csv() -> Path:
    """The table shipped with the plant package (``sim/data/t200_performance.csv``)."""
    return DATA_DIR / "t200_performance.csv"


def read_t200_csv(path: str | Path | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(voltages_v (nv,), pwm_us (np,), thrust_n (nv, np)) from the Blue Robotics table CSV."""
    path = Path(path) if path is not None else _default_csv()
    rows: dict[float, dict[float, float]] = {}
    with open(path, newline="") as fh:
        for rec in csv.DictReader(fh):
            rows.setdefault(float(rec["voltage_V"]), {})[float(rec["pwm_us"])] = \
                float(rec["thrust_kgf"]) * 9.80665
    volts = np.array(sorted(rows))
    pwm = np.array(sorted(rows[volts[0]]))
    thrust = np.array([[rows[v][p] for p in pwm] for v in volts])
    return volts, pwm, thrust


@njit(cache=True)
def _lerp(f, x0, x1, y0, y1):
    """The line through (x0, y0), (x1, y1) at f (both interpolations below: the same float)."""
    return y0 + (f - x0) * (y1 - y0) / (x1 - x0)


@njit(cache=True)
def _interp_knots(f, xp, fp):
    """Piecewise-linear interpolation at one point, clamped at the ends (np.interp, but a
    binary search without numba's per-call checks of xp: 8x faster here)."""
    n = xp.shape[0]
    if f <= xp[0]:
        return fp[0]
    if f >= xp[n - 1]:
        return fp[n - 1]
    j = np.searchsorted(xp, f, side="right")  # xp[j-1] <= f < xp[j]
    return _lerp(f, xp[j - 1], xp[j], fp[j - 1], fp[j])


@njit(cache=True)
def pwm_from_forces(force_n, thrust_fwd, pwm_fwd, thrust_rev, pwm_rev, out):
    """PWM (µs) of each force by piecewise-linear inversion of the table; 0 N -> 1500 µs."""
    for i in range(force_n.shape[0]):
        f = force_n[i]
        if f > 0.0:
            out[i] = _interp_knots(f, thrust_fwd, pwm_fwd)
        elif f < 0.0:
            out[i] = _interp_knots(f, thrust_rev, pwm_rev)
        else:
            out[i] = 1500.0
    return out


@njit(cache=True, inline="always")
def _interp_row(f, pm, row, n, buf, i_hint):
    """:func:`_interp_knots` on knots ``pm[row, :n]`` -> ``pm[row + 1, :n]``, the knot found by
    walking from the index kept in ``buf[i_hint]`` (the last step's: a force moves little from one
    step to the next) instead of a binary search. The walk ends at the same index as
    ``searchsorted(side="right")`` - the first knot above f - from any start, so the same float."""
    if f <= pm[row, 0]:
        return pm[row + 1, 0]
    if f >= pm[row, n - 1]:
        return pm[row + 1, n - 1]
    j = min(max(int(buf[i_hint]), 1), n - 1)
    while j < n - 1 and pm[row, j] <= f:
        j += 1
    while j > 1 and pm[row, j - 1] > f:
        j -= 1
    buf[i_hint] = j
    return _lerp(f, pm[row, j - 1], pm[row, j], pm[row + 1, j - 1], pm[row + 1, j])


@njit(cache=True, inline="always")
def pwm_from_forces_at(buf, i_f, pmap, n_fwd, n_rev, i_out, i_hint):
    """:func:`pwm_from_forces` of the 8 forces at ``buf[i_f:]`` into ``buf[i_out:]``; ``pmap``
    rows thrust_fwd, pwm_fwd, thrust_rev, pwm_rev (``n_fwd``, ``n_rev`` long), 16 search hints at
    ``buf[i_hint:]`` (forward, reverse; any start values: see :func:`_interp_row`)."""
    for i in range(8):
        f = buf[i_f + i]
        if f > 0.0:
            buf[i_out + i] = _interp_row(f, pmap, 0, n_fwd, buf, i_hint + i)
        elif f < 0.0:
            buf[i_out + i] = _interp_row(f, pmap, 2, n_rev, buf, i_hint + 8 + i)
        else:
            buf[i_out + i] = 1500.0


def _first_crossings(pwm, thrust, start, step):
    """Knots (thrust, pwm) of the inverse of one branch of the curve, walking from the zero band
    at index ``start`` in direction ``step`` (+1 forward, -1 reverse).

    Each force maps to the PWM nearest the band where the piecewise-linear table reaches it, so
    the inverse is exact where the table dips (12 V: -2.917 kgf at 1104 µs, -2.904 at 1100).
    A dip adds a second knot at the same force: the jump over it.
    """
    sign = float(step)
    record = thrust[start]
    knots_f, knots_p = [record], [pwm[start]]
    for i in range(start + step, pwm.size if step > 0 else -1, step):
        if sign * thrust[i] > sign * record:
            prev = i - step
            if sign * thrust[prev] < sign * record:  # came back up out of a dip
                frac = (record - thrust[prev]) / (thrust[i] - thrust[prev])
                knots_f.append(record)
                knots_p.append(pwm[prev] + frac * (pwm[i] - pwm[prev]))
            record = thrust[i]
            knots_f.append(record)
            knots_p.append(pwm[i])
    return np.ascontiguousarray(knots_f), np.ascontiguousarray(knots_p)


class PwmMap:
    """Thrust (N) -> ESC command (µs): the monotone inverse of the T200 curve at one voltage.

    The table's zero band (1472-1528 µs at 16 V) is skipped: 0 N maps to 1500 µs, a positive
    force to the forward branch that starts at the band's upper edge, a negative one to the
    reverse branch below its lower edge. The table interpolates linearly between its 4 µs points,
    so the smallest forces land inside the first step beside the band (on the real ESC that
    step is a jump to about 0.4 N). Where the table is not monotone (12 V: -2.917 kgf at
    1104 µs, -2.904 kgf at 1100 µs) a force maps to the PWM nearest the band that delivers it,
    so the inverse is exact on the table: ``thrust(pwm(F)) == F`` for
    ``f_min_n <= F <= f_max_n``, and monotone.

    Parameters
    ----------
    pwm_us, thrust_n : array_like
        The steady thrust curve at the supply voltage, PWM ascending.
    """

    def __init__(self, pwm_us, thrust_n) -> None:
        pwm = np.asarray(pwm_us, dtype=float)
        thrust = np.asarray(thrust_n, dtype=float)
        if pwm.ndim != 1 or pwm.shape != thrust.shape or np.any(np.diff(pwm) <= 0):
            raise ValueError("pwm_us must be ascending and thrust_n of the same length")
        zero = np.flatnonzero(thrust == 0.0)
        if zero.size == 0 or thrust[0] >= 0.0 or thrust[-1] <= 0.0:
            raise ValueError("thrust curve must have a zero band between reverse and forward")
        i0, i1 = zero[0], zero[-1]
        self.thrust_fwd, self.pwm_fwd = _first_crossings(pwm, thrust, i1, +1)
        thrust_rev, pwm_rev = _first_crossings(pwm, thrust, i0, -1)
        self.thrust_rev = np.ascontiguousarray(thrust_rev[::-1])
        self.pwm_rev = np.ascontiguousarray(pwm_rev[::-1])
        self.f_max_n = float(self.thrust_fwd[-1])
        self.f_min_n = float(self.thrust_rev[0])
        self.deadband_us = (float(pwm[i0]), float(pwm[i1]))

    @classmethod
    def from_csv(cls, voltage_v: float = 16.0, path: str | Path | None = None) -> "PwmMap":
        """The inverse at ``voltage_v`` of the table in ``path`` (default: the packaged CSV),
        with thrust interpolated linearly in voltage between the table's sheets."""
        volts, pwm, thrust = read_t200_csv(path)
        if not volts[0] <= voltage_v <= volts[-1]:
            raise ValueError(f"supply voltage {voltage_v} V is outside the table's "
                             f"{volts[0]}-{volts[-1]} V")
        j = min(int(np.searchsorted(volts, voltage_v, side="right")) - 1, volts.size - 2)
        w = (voltage_v - volts[j]) / (volts[j + 1] - volts[j])
        return cls(pwm, (1.0 - w) * thrust[j] + w * thrust[j + 1])

    @classmethod
    def from_t200(cls, t200, voltage_v: float) -> "PwmMap":
        """The inverse of a plant's T200 table object (``.pwm_grid``, ``.thrust_n(pwm, V)``)."""
        grid = np.asarray(t200.pwm_grid, dtype=float)
        return cls(grid, np.asarray(t200.thrust_n(grid, voltage_v), dtype=float))

    def pwm(self, force_n) -> np.ndarray:
        """ESC commands (µs) for the forces ``force_n`` (N); forces beyond the limits saturate."""
        f = np.atleast_1d(np.asarray(force_n, dtype=float))
        return pwm_from_forces(f, self.thrust_fwd, self.pwm_fwd, self.thrust_rev, self.pwm_rev,
                               np.empty_like(f))
