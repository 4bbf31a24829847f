"""Many cases of one mission advanced in one compiled call: the campaign's engine per worker.

:func:`fly_batch` runs each case of a batch through the same code as the offline runner - the
controller's compiled step (:func:`ruvifist_hil.control.controller.packed_step`), the plant's
ESC chain (dead time ring -> :func:`sim.fast.steady_thrust` -> :func:`sim.fast.step`, as
:func:`sim.fast.plant_steps` does it) - with no Python between steps. A case leaves the batch
when it completes, diverges or runs out of time (nothing more is computed for it).

No record is kept: of the offline runner's 70-column row the kernel keeps per step only what
:func:`ruvifist_hil.offline.metrics_of` reduces as a whole series - the cross-track and depth
errors (rms sums, the steady depth figures from the step the depth was reached) and the
current each of the 8 thrusts draws (energy; looked up as np.interp would, see :func:`_interp`) -
10 floats in a slab reused batch after batch
(at most :data:`SLAB_BYTES`), and the extremes (depth, roll, pitch) and the last row's state on
the fly. :func:`_metrics` then takes metrics_of's reductions of those same numbers: the rows are
bit for bit those of :func:`.single.run_case` and of ``ruvifist-hil run``
(tests/unit/campaign/test_kernel.py compares every key, so a change of metrics_of shows there).

The kernel is cached by numba (compiling it takes ~20 s CPU). numba's cache only notices a change of
this file, not of the functions it inlines from sim/fast.py and control/, and a stale plant in a
campaign would be silent: :func:`_drop_stale_cache` therefore keeps a digest of those sources
beside the cache and deletes the cached kernel when they change. Sizes (``fast.P_SIZE``, the
work arrays) come in as array shapes, never as constants.
"""
from __future__ import annotations

import hashlib
import importlib
import math
from pathlib import Path

import numpy as np
from numba import njit

from sim import fast
from ruvifist_hil.control import controller as ctl

#: The modules whose compiled functions the kernel inlines.
_INLINED = ("sim.fast", "ruvifist_hil.offline", "ruvifist_hil.control.controller", "ruvifist_hil.control.allocation",
            "ruvifist_hil.control.params", "ruvifist_hil.control.guidance.los",
            "ruvifist_hil.control.guidance.pid")


def _drop_stale_cache() -> None:
    """Delete numba's cached kernel of this module when a module it inlines has changed."""
    sources = [Path(importlib.import_module(name).__file__) for name in _INLINED]
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in sources)).hexdigest()
    cache_dir = Path(__file__).with_name("__pycache__")
    stamp = cache_dir / "batch.kernel-deps.sha256"
    try:
        if stamp.read_text() == digest:
            return
    except OSError:
        pass
    try:
        cache_dir.mkdir(exist_ok=True)
        for f in cache_dir.glob("batch.fly_batch-*"):
            f.unlink(missing_ok=True)
        stamp.write_text(digest)
    except OSError:  # a read-only install: numba then does not cache either
        pass


_drop_stale_cache()

from ruvifist_hil import offline as _offline

#: Upper bound of one batch's series slab, bytes.
SLAB_BYTES = 64 * 2 ** 20
#: Status of a case after the kernel.
ST_DONE, ST_DIVERGED, ST_BAD_PWM = 0, 1, 2
#: The per-step series the kernel keeps (what metrics_of reduces whole: the rms sums and the
#: energy through the T200 current table), per step: cross-track, depth error, the current of
#: each of the 8 thrusts (S_THRUST: the columns of the thrusts' currents).
S_CROSS, S_DEPTH, S_THRUST, N_SERIES = 0, 1, 2, 2 + fast.N_THR
#: Extremes kept on the fly (NaN-propagating like np.max/np.min): z min/max, |roll|, |pitch| max.
E_ZMIN, E_ZMAX, E_ROLL, E_PITCH = range(4)

_D_REACHED = ctl.W_DIAG + ctl.D["reached_seq"]
_D_COMPLETE = ctl.W_DIAG + ctl.D["complete"]
_D_CROSS = ctl.W_DIAG + ctl.D["cross_track_m"]
_D_DEPTH = ctl.W_DIAG + ctl.D["depth_error_m"]
_D_ROLL = ctl.W_DIAG + ctl.D["roll_rad"]
_D_PITCH = ctl.W_DIAG + ctl.D["pitch_rad"]
_W_PWM = ctl.W_PWM
_N_BODY, _N_THR = fast.N_BODY, fast.N_THR
_PWM_MIN, _PWM_MAX = 1100.0, 1900.0  # the Basic ESC's saturation (sim.fast.set_pwm)


@njit(cache=True, nogil=True)
def _max(m, v):
    """np.max's answer so far: NaN once a NaN was seen."""
    if m != m or v != v or v > m:
        return v if m == m else m
    return m


@njit(cache=True, nogil=True)
def _min(m, v):
    if m != m or v != v or v < m:
        return v if m == m else m
    return m


_LIKELY_IN_CACHE = 8  # numpy's LIKELY_IN_CACHE_SIZE


@njit(cache=True, nogil=True, inline="always")
def _search_with_guess(key, arr, n, guess):
    """numpy's binary_search_with_guess (numpy/_core/src/multiarray/compiled_base.c), step for
    step: the index i with arr[i] <= key < arr[i + 1] (-1 below, n above) that np.interp uses.
    Where the table is not monotone (the T200's reverse branch at 12 V) the answer depends on the
    guess, so the guesses must follow np.interp's: the previous element's answer."""
    imin, imax = 0, n
    if key > arr[n - 1]:
        return n
    if key < arr[0]:
        return -1
    if n <= 4:
        i = 1
        while i < n and key >= arr[i]:
            i += 1
        return i - 1
    guess = max(min(guess, n - 3), 1)
    if key < arr[guess]:
        if key < arr[guess - 1]:
            imax = guess - 1
            if guess > _LIKELY_IN_CACHE and key >= arr[guess - _LIKELY_IN_CACHE]:
                imin = guess - _LIKELY_IN_CACHE
        else:
            return guess - 1
    else:
        if key < arr[guess + 1]:
            return guess
        if key < arr[guess + 2]:
            return guess + 1
        imin = guess + 2
        if guess < n - _LIKELY_IN_CACHE - 1 and key < arr[guess + _LIKELY_IN_CACHE]:
            imax = guess + _LIKELY_IN_CACHE
    while imin < imax:
        imid = imin + ((imax - imin) >> 1)
        if key >= arr[imid]:
            imin = imid + 1
        else:
            imax = imid
    return imin - 1


@njit(cache=True, nogil=True, inline="always")
def _interp(x, xp, fp, n, left, j):
    """One element of np.interp(x, xp[:n], fp[:n], left=left) after the element that left the
    search at ``j``: (value, new j), numpy's arithmetic and special cases in numpy's order."""
    if x != x:
        return x, j
    j = _search_with_guess(x, xp, n, j)
    if j == -1:
        return left, j
    if j == n:
        return fp[n - 1], j
    if j == n - 1 or xp[j] == x:
        return fp[j], j
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    y = slope * (x - xp[j]) + fp[j]
    if y != y:
        y = slope * (x - xp[j + 1]) + fp[j + 1]
        if y != y and fp[j] == fp[j + 1]:
            y = fp[j]
    return y, j


@njit(cache=True, nogil=True)
def fly_batch(X, P, G, NG, RING, ND, CW, PM, CUR, NCUR, wp, dt, NMAX, work, SER, EXT, XLAST, REACHED, OUT):
    """Fly every case of the batch.

    X (N, 21) plant states (in place: the final state), P (N, P_SIZE) packed vehicles, G (N, ng)
    T200 grids (NG[i] used), RING (N, nd, 8) dead-time rings at neutral (ND[i] used), CW (N,
    W_SIZE) controller work vectors after reset, PM (N, 4, m) inverse T200 curves, wp the
    mission's waypoint table, NMAX (N,) step budgets, work a plant scratch (fast.new_work()),
    CUR (N, 4, m) the T200 current tables (rows fwd_thrust, fwd_current, rev_thrust, rev_current,
    NCUR[i] = (n_fwd, n_rev) long: t200.current_branches).
    Out, of the offline record's rows (state and thrust at t, before the step; diagnostics and
    PWM of the controller's step at t): SER (N, n, N_SERIES) the series (the thrusts as the current
    they draw: t200.current_for_thrust_a of the record's thrust columns, element by element in
    the record's order, so the same floats), EXT (N, 4) the extremes
    (``E_*``), XLAST (N, 13) the last row's state, REACHED (N, n_wp, 2) (seq, t), OUT (N, 4):
    steps, status, waypoint index, reached count.
    """
    n_cases = X.shape[0]
    cmd = np.empty(_N_THR)
    applied = np.empty(_N_THR)
    f_ss = np.empty(_N_THR)
    n_x = X.shape[1]
    backup = np.empty(n_x)
    for i in range(n_cases):
        x = X[i]
        p = P[i]
        grid = G[i, :NG[i]]
        nd = ND[i]
        ring = RING[i]
        cw = CW[i]
        pmap = PM[i]
        ser = SER[i]
        head = 0
        k_wp = 0
        n_reached = 0
        status = ST_DONE
        n_max = NMAX[i]
        steps = n_max
        fwd_x, fwd_y, rev_x, rev_y = CUR[i, 0], CUR[i, 1], CUR[i, 2], CUR[i, 3]  # views once a case
        n_fwd, n_rev = NCUR[i, 0], NCUR[i, 1]
        j_fwd = j_rev = 0  # np.interp's guesses, one per branch, carried over the record
        z_min, z_max = np.inf, -np.inf
        roll_max, pitch_max = -np.inf, -np.inf
        for k in range(n_max):
            t = k * dt
            k_wp = ctl.packed_step(t, x, k_wp, wp, cw, pmap)  # reads x[:13]; no view
            # what metrics_of reads of the record row t | x | diagnostics | thrust | PWM (indexed,
            # not through a row view: a view costs two atomic reference-count updates)
            ser[k, S_CROSS] = cw[_D_CROSS]
            ser[k, S_DEPTH] = cw[_D_DEPTH]
            for j in range(_N_THR):  # current_for_thrust_a: both branches at every element
                f = x[_N_BODY + j]
                i_fwd, j_fwd = _interp(f, fwd_x, fwd_y, n_fwd, 0.0, j_fwd)
                i_rev, j_rev = _interp(-f, rev_x, rev_y, n_rev, 0.0, j_rev)
                ser[k, S_THRUST + j] = i_fwd if f > 0 else (i_rev if f < 0 else 0.0)
            z_min = _min(z_min, x[2])
            z_max = _max(z_max, x[2])
            roll_max = _max(roll_max, abs(cw[_D_ROLL]))
            pitch_max = _max(pitch_max, abs(cw[_D_PITCH]))
            for j in range(n_x):
                backup[j] = x[j]
            finite = True
            for j in range(_N_THR):
                v = cw[_W_PWM + j]
                if not math.isfinite(v):
                    finite = False
                cmd[j] = min(max(v, _PWM_MIN), _PWM_MAX)
            if not finite:
                status, steps = ST_BAD_PWM, k + 1
                break
            # the ESC chain of sim.fast.plant_steps, one step
            if nd > 0:
                for j in range(_N_THR):
                    applied[j] = ring[head, j]
                    ring[head, j] = cmd[j]
                head = (head + 1) % nd
            else:
                for j in range(_N_THR):
                    applied[j] = cmd[j]
            fast.steady_thrust(applied, grid, f_ss)
            if fast.step(x, f_ss, p, dt, work) < 0:
                for j in range(n_x):
                    x[j] = backup[j]
                status, steps = ST_DIVERGED, k + 1
                break
            seq = cw[_D_REACHED]
            if seq >= 0:
                REACHED[i, n_reached, 0] = seq
                REACHED[i, n_reached, 1] = t
                n_reached += 1
                if cw[_D_COMPLETE] != 0.0:
                    steps = k + 1
                    break
        XLAST[i] = backup[:_N_BODY]
        EXT[i, E_ZMIN], EXT[i, E_ZMAX] = z_min, z_max
        EXT[i, E_ROLL], EXT[i, E_PITCH] = roll_max, pitch_max
        OUT[i, 0] = steps
        OUT[i, 1] = status
        OUT[i, 2] = k_wp
        OUT[i, 3] = n_reached


def batch_size(n_max: int, limit: int = 64) -> int:
    """Cases per kernel call for a mission of ``n_max`` steps: the slab stays under SLAB_BYTES."""
    return max(1, min(limit, SLAB_BYTES // (n_max * N_SERIES * 8)))


_SLAB: list[np.ndarray] = []


def _slab(n: int, n_max: int) -> np.ndarray:
    """A (n, n_max, N_SERIES) series slab, reused from call to call (a worker flies chunk after
    chunk: its pages are faulted in once, not per chunk)."""
    need = n * n_max * N_SERIES
    if not _SLAB or _SLAB[0].size < need:
        _SLAB[:] = [np.empty(need)]
    return _SLAB[0][:need].reshape((n, n_max, N_SERIES))


def fly_setups(setups, dt: float):
    """Fly case setups of one mission together; returns, per setup, ``(metrics, failure)`` as
    :func:`.single.run_case` would (``wall_s`` not measured: None)."""
    out = []
    if not setups:
        return out
    n_max = max(int(math.ceil(s.t_max_s / dt)) + 1 for s in setups)
    size = batch_size(n_max)
    slab = _slab(min(size, len(setups)), n_max)
    controllers = _Controllers()
    for k in range(0, len(setups), size):
        out += _fly(setups[k:k + size], dt, slab, controllers)
    return out


class _Controllers:
    """The controllers' packed buffers of a batch's cases: one Controller is built per controller
    vehicle (its thrust configuration, T200 map and voltage: the allocator's and the PWM map's
    set-up, most of the cost), and a case's parameters are then set on a copy of its freshly
    reset buffer, as Controller(params=...) sets them on its defaults (set_param in the order
    given; capacity defaults fill the limits not given)."""

    def __init__(self) -> None:
        self._base: dict = {}  # (id(vehicle), allocation) -> (vehicle, controller, reset work)

    def packed(self, setup):
        from ruvifist_hil.control.controller import Controller

        key = (id(setup.controller_vehicle), setup.allocation)
        hit = self._base.get(key)
        if hit is None or hit[0] is not setup.controller_vehicle:
            c = Controller.for_vehicle(setup.path, setup.controller_vehicle,
                                       allocation=setup.allocation)
            hit = self._base[key] = (setup.controller_vehicle, c, c.packed[0].copy())
        _, c, reset = hit
        work, pmap, external = c.packed
        work[:] = reset
        for name, value in setup.params.items():
            c.set_param(name, value)
        return work.copy(), pmap, external, c.params


def _fly(setups, dt: float, slab: np.ndarray, controllers: _Controllers):
    from ruvifist_hil.control.guidance.path import COL_SEQ
    from ruvifist_hil.mission import budget

    from .single import BAD_PWM, DIVERGED, failure_text

    path = setups[0].path
    wp = path.table()
    n = len(setups)
    nmax = np.array([int(math.ceil(s.t_max_s / dt)) + 1 for s in setups])
    packed = [controllers.packed(s) for s in setups]
    if any(external for _, _, external, _ in packed):  # allocation in Python: not in the kernel
        raise ValueError("the batch kernel needs a structured or pinv allocation")
    grids = [s.plant_vehicle.t200.at_voltage(s.plant_vehicle.voltage_v)[0] for s in setups]
    nds = [int(round(s.plant_vehicle.dead_time_s / dt)) for s in setups]
    X = np.zeros((n, fast.N_FULL))
    P = np.zeros((n, fast.P_SIZE))
    G = np.zeros((n, max(len(g) for g in grids)))
    RING = np.full((n, max(max(nds), 1), fast.N_THR), 1500.0)  # PWM_NEUTRAL_US
    CW = np.zeros((n, ctl.W_SIZE))
    PM = np.zeros((n, 4, max(pmap.shape[1] for _, pmap, _, _ in packed)))
    for i, (s, (work, pmap, _, _), g) in enumerate(zip(setups, packed, grids)):
        X[i, :fast.N_BODY] = s.x0  # Plant.reset
        X[i, 3:7] /= np.linalg.norm(X[i, 3:7])
        P[i] = fast.pack(s.plant_vehicle, s.current_ned, lag=True)
        G[i, :len(g)] = g
        CW[i] = work
        PM[i, :, :pmap.shape[1]] = pmap
    SER = slab[:n]
    EXT = np.zeros((n, 4))
    XLAST = np.zeros((n, fast.N_BODY))
    REACHED = np.zeros((n, len(path), 2))
    OUT = np.zeros((n, 4))
    tables = [s.plant_vehicle.t200.current_branches(s.plant_vehicle.voltage_v) for s in setups]
    CUR = np.zeros((n, 4, max(max(len(t[0]), len(t[2])) for t in tables)))
    NCUR = np.zeros((n, 2), dtype=np.int64)
    for i, t in enumerate(tables):
        for row, values in enumerate(t):
            CUR[i, row, :len(values)] = values
        NCUR[i] = len(t[0]), len(t[2])
    fly_batch(X, P, G, np.array([len(g) for g in grids]), RING, np.array(nds), CW, PM, CUR, NCUR, wp,
              float(dt), nmax, fast.new_work(), SER, EXT, XLAST, REACHED, OUT)
    results = []
    for i, (s, (_, _, _, params)) in enumerate(zip(setups, packed)):
        steps, status, k_wp, n_reached = (int(v) for v in OUT[i])
        completed = k_wp >= len(wp)
        reached = [(int(REACHED[i, j, 0]), float(REACHED[i, j, 1])) for j in range(n_reached)]
        m = _metrics(SER[i, :steps], EXT[i], XLAST[i], s, path, dt, completed, reached, params)
        failure = None
        t_last = (steps - 1) * dt
        if status == ST_DIVERGED:
            failure = failure_text(DIVERGED, t_last)
        elif status == ST_BAD_PWM:
            failure = failure_text(BAD_PWM, t_last)
        if failure:
            m["stop_reason"] = failure
        elif completed:
            m["stop_reason"] = f"all {len(path)} waypoints reached"
        else:
            seq = int(wp[min(k_wp, len(wp) - 1), COL_SEQ])
            m["stop_reason"] = budget.out_of_time(path, s.t_max_s, path.index_of_seq(seq), X[i, :3])
        m["t_max_s"] = s.t_max_s
        results.append((m, failure))
    return results


def _metrics(ser, ext, x_end, s, path, dt, completed, reached, params) -> dict:
    """:func:`ruvifist_hil.offline.metrics_of` of the record the kernel did not keep, from its
    series and extremes: the same NumPy reductions of the same numbers (every sum over a whole
    column is taken over a contiguous copy there too: ``cross ** 2``, the current table), so
    the same floats. tests/unit/campaign/test_kernel.py compares the two key for key: a change of
    metrics_of shows there."""
    voltage = s.plant_vehicle.voltage_v
    cross = ser[:, S_CROSS]
    depth_err = ser[:, S_DEPTH]
    current = np.ascontiguousarray(ser[:, S_THRUST:S_THRUST + _N_THR])  # laid out as metrics_of's
    steps = len(ser)
    duration = steps * dt
    final = path.ned[-1]
    return {
        "completed": bool(completed),
        "duration_s": round(duration, 6),
        "wall_s": None,
        "steps": steps,
        "real_time_factor": _offline.real_time_factor(duration, None),
        "max_cross_track_m": float(np.max(np.abs(cross))),
        "rms_cross_track_m": float(np.sqrt(np.mean(cross ** 2))),
        "max_depth_error_m": float(np.max(np.abs(depth_err))),
        "min_depth_m": float(ext[E_ZMIN]),
        "max_depth_m": float(ext[E_ZMAX]),
        **_offline.steady_depth_metrics(np.arange(steps) * dt, depth_err,
                                        _offline.DEPTH_REACHED_M),
        "energy_wh": float(np.sum(current) * voltage * dt / 3600.0),
        "final_position_error_m": float(np.hypot(x_end[0] - final[0], x_end[1] - final[1])),
        "max_roll_deg": float(np.degrees(ext[E_ROLL])),
        "max_pitch_deg": float(np.degrees(ext[E_PITCH])),
        "path_length_m": float(path.cumulative_m[-1]),
        "waypoints": len(path),
        "waypoints_reached": [{"seq": int(q), "t_s": round(float(tr), 6)} for q, tr in reached],
        "allocation": s.allocation,
        "current_ned_mps": [float(c) for c in s.current_ned],
        "voltage_v": float(voltage),
        "params": dict(params or {}),
    }
