"""Many cases of one mission advanced in one compiled call: the campaign's engine per worker.

:func:`fly_batch` runs each case of a batch through the same code as the offline runner - the
controller's compiled step (:func:`ruvifist_hil.control.controller.packed_step`), the plant's
ESC chain (dead time ring -> :func:`sim.fast.steady_thrust` -> :func:`sim.fast.step`, as
:func:`sim.fast.plant_steps` does it) - with no Python between steps. A case leaves the batch
when it completes, diverges or runs out of time (its slot is masked: nothing more is computed
for it). The results are bit for bit those of :func:`.single.run_case` (tests/campaign).

Per step only what the metrics need is kept (cross-track, depth error, roll, pitch and the 8
thruster forces: 12 numbers), in a slab sized for the batch; batches are sized so that the slab
stays under :data:`SLAB_BYTES`. The metrics are then computed with the same NumPy expressions
as :func:`ruvifist_hil.offline.metrics_of` (:func:`metrics_from_columns`), so they are equal to
the last bit.

The kernel is cached by numba (compiling it takes ~10 s). numba's cache only notices a change of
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
_INLINED = ("sim.fast", "ruvifist_hil.control.controller", "ruvifist_hil.control.allocation",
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

#: Columns kept per step.
R_CROSS, R_DEPTH, R_ROLL, R_PITCH, R_THRUST = 0, 1, 2, 3, 4
N_REC = R_THRUST + fast.N_THR
#: Upper bound of one batch's per-step slab, bytes.
SLAB_BYTES = 96 * 2 ** 20
#: Status of a case after the kernel.
ST_DONE, ST_DIVERGED, ST_BAD_PWM = 0, 1, 2

_D_CROSS = ctl.W_DIAG + ctl.D["cross_track_m"]
_D_DEPTH = ctl.W_DIAG + ctl.D["depth_error_m"]
_D_ROLL = ctl.W_DIAG + ctl.D["roll_rad"]
_D_PITCH = ctl.W_DIAG + ctl.D["pitch_rad"]
_D_REACHED = ctl.W_DIAG + ctl.D["reached_seq"]
_D_COMPLETE = ctl.W_DIAG + ctl.D["complete"]
_W_PWM = ctl.W_PWM
_N_BODY, _N_THR = fast.N_BODY, fast.N_THR
_PWM_MIN, _PWM_MAX = 1100.0, 1900.0  # the Basic ESC's saturation (sim.fast.set_pwm)


@njit(cache=True, nogil=True)
def fly_batch(X, P, G, NG, RING, ND, CW, PM, wp, dt, n_max, work, REC, REACHED, OUT):
    """Fly every case of the batch.

    X (N, 21) plant states (in place: the final state), P (N, P_SIZE) packed vehicles, G (N, ng)
    T200 grids (NG[i] used), RING (N, nd, 8) dead-time rings at neutral (ND[i] used), CW (N,
    W_SIZE) controller work vectors after reset, PM (N, 4, m) inverse T200 curves, wp the
    mission's waypoint table, work a plant scratch (fast.new_work()). Out: REC (N, n_max,
    N_REC), REACHED (N, n_wp, 2) (seq, t), OUT (N, 6): steps, status, waypoint index, reached
    count, north and east of the last recorded state.
    """
    n_cases = X.shape[0]
    cmd = np.empty(_N_THR)
    applied = np.empty(_N_THR)
    f_ss = np.empty(_N_THR)
    backup = np.empty(X.shape[1])
    for i in range(n_cases):
        x = X[i]
        p = P[i]
        grid = G[i, :NG[i]]
        nd = ND[i]
        ring = RING[i]
        cw = CW[i]
        pmap = PM[i]
        rec = REC[i]
        head = 0
        k_wp = 0
        n_reached = 0
        status = ST_DONE
        steps = n_max
        for k in range(n_max):
            t = k * dt
            k_wp = ctl.packed_step(t, x[:_N_BODY], k_wp, wp, cw, pmap)
            row = rec[k]
            row[R_CROSS] = cw[_D_CROSS]
            row[R_DEPTH] = cw[_D_DEPTH]
            row[R_ROLL] = cw[_D_ROLL]
            row[R_PITCH] = cw[_D_PITCH]
            for j in range(_N_THR):
                row[R_THRUST + j] = x[_N_BODY + j]
            OUT[i, 4] = x[0]
            OUT[i, 5] = x[1]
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
            backup[:] = x
            if fast.step(x, f_ss, p, dt, work) < 0:
                x[:] = backup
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
        OUT[i, 0] = steps
        OUT[i, 1] = status
        OUT[i, 2] = k_wp
        OUT[i, 3] = n_reached


def metrics_from_columns(rec: np.ndarray, path, dt: float, completed: bool, voltage_v: float,
                         t200, reached, end_ne, allocation: str, current_ned, params: dict) -> dict:
    """:func:`ruvifist_hil.offline.metrics_of` of the kept columns ``rec`` (steps, N_REC): the
    same expressions on the same numbers, so the same floats (``wall_s`` is not measured)."""
    from ruvifist_hil.offline import DEPTH_REACHED_M, steady_depth_metrics

    steps = len(rec)
    duration = steps * dt
    cross = rec[:, R_CROSS]
    depth_err = rec[:, R_DEPTH]
    current_a = np.asarray(t200.current_for_thrust_a(rec[:, R_THRUST:R_THRUST + fast.N_THR], voltage_v))
    final = path.ned[-1]
    return {
        "completed": bool(completed),
        "duration_s": round(duration, 6),
        "wall_s": None,
        "steps": steps,
        "real_time_factor": None,
        "max_cross_track_m": float(np.max(np.abs(cross))),
        "rms_cross_track_m": float(np.sqrt(np.mean(cross ** 2))),
        "max_depth_error_m": float(np.max(np.abs(depth_err))),
        **steady_depth_metrics(np.arange(steps) * dt, depth_err, DEPTH_REACHED_M),
        "energy_wh": float(np.sum(current_a) * voltage_v * dt / 3600.0),
        "final_position_error_m": float(np.hypot(end_ne[0] - final[0], end_ne[1] - final[1])),
        "max_roll_deg": float(np.degrees(np.max(np.abs(rec[:, R_ROLL])))),
        "max_pitch_deg": float(np.degrees(np.max(np.abs(rec[:, R_PITCH])))),
        "path_length_m": float(path.cumulative_m[-1]),
        "waypoints": len(path),
        "waypoints_reached": [{"seq": int(s), "t_s": round(float(tr), 6)} for s, tr in reached],
        "allocation": allocation,
        "current_ned_mps": [float(c) for c in current_ned],
        "voltage_v": float(voltage_v),
        "params": dict(params or {}),
    }


def batch_size(n_max: int, limit: int = 256) -> int:
    """Cases per batch for a mission of ``n_max`` steps: the slab stays under SLAB_BYTES."""
    return max(1, min(limit, SLAB_BYTES // (n_max * N_REC * 8)))


def fly_setups(setups, dt: float):
    """Fly case setups of one mission (same path and t_max) together; returns, per setup,
    ``(metrics, failure)`` as :func:`.single.run_case` would (no ``wall_s``)."""
    from ruvifist_hil.control.controller import Controller
    from ruvifist_hil.control.guidance.path import COL_SEQ
    from ruvifist_hil.mission import budget

    from .single import BAD_PWM, DIVERGED, failure_text

    if not setups:
        return []
    path = setups[0].path
    wp = path.table()
    t_max = setups[0].t_max_s
    n_max = int(math.ceil(t_max / dt)) + 1
    n = len(setups)
    controllers = [Controller.for_vehicle(s.path, s.controller_vehicle, params=s.params,
                                          allocation=s.allocation) for s in setups]
    if any(c._external for c in controllers):  # allocation in Python: not in the kernel
        raise ValueError("the batch kernel needs a structured or pinv allocation")
    grids = [s.plant_vehicle.t200.at_voltage(s.plant_vehicle.voltage_v)[0] for s in setups]
    nds = [int(round(s.plant_vehicle.dead_time_s / dt)) for s in setups]
    X = np.zeros((n, fast.N_FULL))
    P = np.zeros((n, fast.P_SIZE))
    G = np.zeros((n, max(len(g) for g in grids)))
    RING = np.full((n, max(max(nds), 1), fast.N_THR), 1500.0)  # PWM_NEUTRAL_US
    CW = np.zeros((n, ctl.W_SIZE))
    PM = np.zeros((n, 4, max(c._pmap.shape[1] for c in controllers)))
    for i, (s, c, g) in enumerate(zip(setups, controllers, grids)):
        X[i, :fast.N_BODY] = s.x0  # Plant.reset
        X[i, 3:7] /= np.linalg.norm(X[i, 3:7])
        P[i] = fast.pack(s.plant_vehicle, s.current_ned, lag=True)
        G[i, :len(g)] = g
        CW[i] = c._work
        PM[i, :, :c._pmap.shape[1]] = c._pmap
    REC = np.empty((n, n_max, N_REC))
    REACHED = np.zeros((n, len(path), 2))
    OUT = np.zeros((n, 6))
    fly_batch(X, P, G, np.array([len(g) for g in grids]), RING, np.array(nds), CW, PM, wp,
              float(dt), n_max, fast.new_work(), REC, REACHED, OUT)
    results = []
    for i, (s, c) in enumerate(zip(setups, controllers)):
        steps, status, k_wp, n_reached = (int(v) for v in OUT[i, :4])
        completed = k_wp >= len(wp)
        reached = [(int(REACHED[i, j, 0]), float(REACHED[i, j, 1])) for j in range(n_reached)]
        voltage = s.plant_vehicle.voltage_v
        m = metrics_from_columns(REC[i, :steps], path, dt, completed, voltage, s.plant_vehicle.t200,
                                 reached, OUT[i, 4:6], s.allocation, s.current_ned, c.params)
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
            m["stop_reason"] = budget.out_of_time(path, t_max, path.index_of_seq(seq), X[i, :3])
        m["t_max_s"] = t_max
        results.append((m, failure))
    return results
