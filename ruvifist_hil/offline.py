"""Offline closed loop: plant and controller in lockstep in one process, plus its outputs.

:func:`run_offline` steps ``sim.Plant`` and :class:`~ruvifist_hil.control.Controller` at the
plant's ``dt`` (100 Hz) until the mission completes or ``t_max_s`` passes, recording every step.
:func:`write_outputs` writes the CSV time series, the PNG plots (like thesis figures 4.1-4.11) and
``metrics.json``.
"""
from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from . import mission_budget
from .control import D, DIAG_NAMES, Controller
from .geo import DEFAULT_HOME, Home
from .guidance.path import Path as GuidancePath
from .guidance.path import path_from_mission
from .mission_items import MissionItem

# Columns of the record (``RunResult.record``): t | plant state (13) | controller diagnostics
# (DIAG_NAMES) | thrust of each thruster (8) | PWM (8). The controller process (HIL) fills the same
# layout, so keep it stable.
_NX, _ND = 13, len(DIAG_NAMES)
_C_X = 1
_C_D = _C_X + _NX
_C_F = _C_D + _ND
_C_PWM = _C_F + 8
_N_COLS = _C_PWM + 8
#: Public names of the record layout: first column of each block, and the row width.
COL_T, COL_X, COL_DIAG, COL_THRUST, COL_PWM, N_COLUMNS = 0, _C_X, _C_D, _C_F, _C_PWM, _N_COLS


@dataclass
class RunResult:
    """What an offline run produced.

    Attributes
    ----------
    metrics : dict
        ``completed``, ``duration_s``, ``wall_s``, ``max_cross_track_m``, ``rms_cross_track_m``,
        ``max_depth_error_m``, ``max_depth_error_steady_m``, ``energy_wh`` and more (see
        :func:`metrics_of`).
    record : ndarray (steps, n)
        One row per step: t, plant state (13), diagnostics (``DIAG_NAMES``), thrust (8),
        PWM (8) (offline: the thrust after dead time and lag).
    current_a : ndarray (steps, 8)
        Thruster currents, A.
    path : Path
        The mission's path.
    """

    metrics: dict
    record: np.ndarray
    current_a: np.ndarray
    path: GuidancePath

    def column(self, name: str) -> np.ndarray:
        """A diagnostics column by name (``DIAG_NAMES``)."""
        return self.record[:, _C_D + D[name]]

    @property
    def t(self) -> np.ndarray:
        return self.record[:, 0]

    @property
    def x(self) -> np.ndarray:
        return self.record[:, _C_X:_C_D]

    @property
    def thrust_n(self) -> np.ndarray:
        return self.record[:, _C_F:_C_PWM]

    @property
    def pwm_us(self) -> np.ndarray:
        return self.record[:, _C_PWM:_C_PWM + 8]


@njit(cache=True)
def _record(rec, k, t, x, thrust, outputs):
    """Row k of the record: t | x | diagnostics | thrust | PWM (one compiled call instead of
    five NumPy slice assignments)."""
    row = rec[k]
    row[0] = t
    for i in range(_NX):
        row[_C_X + i] = x[i]
    for i in range(_ND):
        row[_C_D + i] = outputs[i]
    for i in range(8):
        row[_C_F + i] = thrust[i]
        row[_C_PWM + i] = outputs[_ND + i]


def default_t_max(path: GuidancePath, start_ned=None) -> float:
    """Time budget of a mission flown from ``start_ned`` (:func:`.mission_budget.default_t_max`)."""
    return mission_budget.default_t_max(path, start_ned)


def run_offline(items: Sequence[MissionItem], home: Home = DEFAULT_HOME, vehicle=None,
                current_ned=(0.0, 0.0, 0.0), params: dict | None = None,
                allocation: str = "bounded", t_max_s: float | None = None, x0=None,
                dt: float = 0.01) -> RunResult:
    """Run a mission offline and measure it.

    Parameters
    ----------
    items : sequence of MissionItem
        The mission (as loaded by :mod:`~ruvifist_hil.mission_files`).
    home : Home
        Origin of the local NED frame.
    vehicle : sim.Vehicle, optional
        Default: the shipped RUVIFIST description.
    current_ned : 3 floats
        Constant ocean current, NED m/s.
    params : dict, optional
        Controller parameter overrides (:data:`~ruvifist_hil.control.DEFAULT_PARAMS`).
    allocation : {"bounded", "pinv"}
    t_max_s : float, optional
        Give up after this simulated time (default :func:`default_t_max`).
    x0 : array (13), optional
        Initial state; default at home, at the first waypoint's depth, level, facing north.
    dt : float
        Plant and control step, s.
    """
    import sim

    vehicle = vehicle if vehicle is not None else sim.load_vehicle()
    path = path_from_mission(items, home)
    controller = Controller.for_vehicle(path, vehicle, params=params, allocation=allocation)
    if x0 is None:
        x0 = sim.rest_state()
        x0[2] = path.ned[0, 2]
    plant = sim.Plant(vehicle, x0=x0, current_ned=current_ned, dt=dt)
    # warm up the compiled kernels (cache load, type dispatch) so that wall_s is the loop only
    controller.step(0.0, plant.x)
    controller.reset()
    sim.Plant(vehicle, x0=x0, dt=dt).step()
    t_max_s = default_t_max(path, x0[:3]) if t_max_s is None else float(t_max_s)
    n_max = int(math.ceil(t_max_s / dt)) + 1
    rec = np.empty((n_max, _N_COLS))
    reached: list[tuple[int, float]] = []
    step_c, step_p, set_pwm = controller.step, plant.step, plant.set_pwm
    i_reached, i_complete = D["reached_seq"], D["complete"]
    clock = time.perf_counter
    start = clock()
    k = 0
    outputs = controller.outputs  # diagnostics then PWM of the last step (a view)
    while k < n_max:
        t, x = k * dt, plant.x  # plant.t is steps * dt too
        pwm, diag = step_c(t, x)
        _record(rec, k, t, x, plant.thrust_n, outputs)  # state and thrust at t, before the step
        set_pwm(pwm)
        step_p()
        k += 1
        if diag[i_reached] >= 0:
            reached.append((int(diag[i_reached]), t))
            if diag[i_complete]:
                break
    wall_s = clock() - start
    rec = rec[:k]
    current = np.asarray(vehicle.t200.current_for_thrust_a(rec[:, _C_F:_C_PWM],
                                                           plant.voltage_v))
    metrics = metrics_of(rec, current, path, dt=dt, completed=controller.complete,
                         voltage_v=plant.voltage_v, reached=reached, params=controller.params,
                         wall_s=wall_s, allocation=allocation, current_ned=current_ned)
    return RunResult(metrics, rec, current, path)


#: The vehicle has reached its depth once |depth error| first comes within this, m; the steady
#: depth figures cover the record from then on (docs/control.md, "Steady-state depth error").
DEPTH_REACHED_M = 0.01


def metrics_of(record: np.ndarray, current_a: np.ndarray, path: GuidancePath, dt: float,
               completed: bool, voltage_v: float, reached: Sequence[tuple[int, float]] = (),
               params: dict | None = None, wall_s: float | None = None,
               allocation: str = "bounded", current_ned=(0.0, 0.0, 0.0),
               depth_reached_m: float = DEPTH_REACHED_M) -> dict:
    """The ``metrics.json`` dictionary of a record (layout of :attr:`RunResult.record`).

    Shared by the offline run and the controller process. ``wall_s`` is the compute time of the
    loop (``None`` if not measured: then ``real_time_factor`` is ``None`` too); energy is
    sum(I) V dt from the T200 current table. ``max_depth_error_m`` includes the dive to the
    mission depth; the ``*_steady_m`` figures start where the vehicle has reached it
    (:func:`steady_depth_metrics`).
    """
    steps = len(record)
    duration = steps * dt
    cross = record[:, _C_D + D["cross_track_m"]]
    depth_err = record[:, _C_D + D["depth_error_m"]]
    end = record[-1, _C_X:_C_D]
    final = path.ned[-1]
    return {
        "completed": bool(completed),
        "duration_s": round(duration, 6),
        "wall_s": None if wall_s is None else float(wall_s),
        "steps": steps,
        "real_time_factor": real_time_factor(duration, wall_s),
        "max_cross_track_m": float(np.max(np.abs(cross))),
        "rms_cross_track_m": float(np.sqrt(np.mean(cross ** 2))),
        "max_depth_error_m": float(np.max(np.abs(depth_err))),
        **steady_depth_metrics(record[:, 0], depth_err, depth_reached_m),
        "energy_wh": float(np.sum(current_a) * voltage_v * dt / 3600.0),
        "final_position_error_m": float(np.hypot(end[0] - final[0], end[1] - final[1])),
        "max_roll_deg": float(np.degrees(np.max(np.abs(record[:, _C_D + D["roll_rad"]])))),
        "max_pitch_deg": float(np.degrees(np.max(np.abs(record[:, _C_D + D["pitch_rad"]])))),
        "path_length_m": float(path.cumulative_m[-1]),
        "waypoints": len(path),
        "waypoints_reached": [{"seq": int(s), "t_s": round(float(tr), 6)} for s, tr in reached],
        "allocation": allocation,
        "current_ned_mps": [float(c) for c in current_ned],
        "voltage_v": float(voltage_v),
        "params": dict(params or {}),
    }


def real_time_factor(duration_s: float, wall_s: float | None) -> float | None:
    """Simulated time per wall time; ``None`` when the wall time was not measured (or is 0)."""
    if wall_s is None or not wall_s > 0.0:
        return None
    return duration_s / float(wall_s)


def depth_reached_index(depth_error_m: np.ndarray, tolerance_m: float = DEPTH_REACHED_M
                        ) -> int | None:
    """First step at which |depth error| <= ``tolerance_m`` (``None``: never)."""
    inside = np.flatnonzero(np.abs(depth_error_m) <= tolerance_m)
    return int(inside[0]) if inside.size else None


def steady_depth_metrics(t: np.ndarray, depth_error_m: np.ndarray,
                         tolerance_m: float = DEPTH_REACHED_M) -> dict:
    """Depth tracking once the vehicle has reached its depth: ``depth_reached_s`` (the time of
    :func:`depth_reached_index`), then the largest and the rms |depth error| from that step to
    the end (all ``None`` if it never came within ``tolerance_m``)."""
    k = depth_reached_index(depth_error_m, tolerance_m)
    steady = depth_error_m[k:] if k is not None else None
    return {
        "depth_reached_tolerance_m": float(tolerance_m),
        "depth_reached_s": None if k is None else round(float(t[k]), 6),
        "max_depth_error_steady_m": None if k is None else float(np.max(np.abs(steady))),
        "rms_depth_error_steady_m": None if k is None else float(np.sqrt(np.mean(steady ** 2))),
    }


# ---------------------------------------------------------------------------------- outputs
def _csv_header() -> list[str]:
    cols = ["t_s", "x_m", "y_m", "z_m", "q_eta", "q_eps1", "q_eps2", "q_eps3", "u_mps", "v_mps",
            "w_mps", "p_radps", "q_radps", "r_radps"]
    cols += [f"fcmd{name[1:]}" if name in {f"f{i}_n" for i in range(1, 9)} else name
             for name in DIAG_NAMES]
    cols += [f"thrust{i}_n" for i in range(1, 9)] + [f"pwm{i}_us" for i in range(1, 9)]
    cols += [f"current{i}_a" for i in range(1, 9)]
    return cols


def write_csv(result: RunResult, path: str | Path) -> None:
    """The time series, one row per control step (SI units; PWM in µs)."""
    data = np.hstack([result.record, result.current_a])
    np.savetxt(path, data, delimiter=",", header=",".join(_csv_header()), comments="",
               fmt="%.6g")


def write_plots(result: RunResult, out_dir: str | Path, title: str = "") -> list[Path]:
    """PNG plots like thesis figures 4.1-4.11; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    t, x = result.t, result.x
    ref_n, ref_e = result.column("ref_n_m"), result.column("ref_e_m")
    files = []

    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(result.path.ned[:, 1], result.path.ned[:, 0], "o--", ms=3, color="0.5",
            label="reference (waypoints)")
    ax.plot(x[:, 1], x[:, 0], color="C0", label="vehicle")
    ax.set_xlabel("East Y (m)")
    ax.set_ylabel("North X (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True)
    ax.legend()
    ax.set_title(f"{title} trajectories comparison".strip())
    files.append(out_dir / "xy.png")
    fig.savefig(files[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, ref, val, name in ((axes[0], ref_n, x[:, 0], "X north (m)"),
                               (axes[1], ref_e, x[:, 1], "Y east (m)")):
        ax.plot(t, ref, "--", color="0.5", label="reference")
        ax.plot(t, val, color="C0", label="vehicle")
        ax.set_ylabel(name)
        ax.grid(True)
    axes[0].legend()
    axes[2].plot(t, result.column("depth_ref_m"), "--", color="0.5")
    axes[2].plot(t, x[:, 2], color="C0")
    axes[2].set_ylabel("depth Z (m)")
    axes[2].invert_yaxis()
    axes[2].grid(True)
    axes[2].set_xlabel("time (s)")
    axes[0].set_title(f"{title} evolution of X and Y".strip())
    files.append(out_dir / "xy_time.png")
    fig.savefig(files[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for name, label in (("tau_x_n", "X"), ("tau_y_n", "Y"), ("tau_z_n", "Z")):
        axes[0].plot(t, result.column(name), label=label)
    for name, label in (("tau_k_nm", "K"), ("tau_m_nm", "M"), ("tau_n_nm", "N")):
        axes[1].plot(t, result.column(name), label=label)
    axes[0].set_ylabel("force (N)")
    axes[1].set_ylabel("moment (N m)")
    axes[1].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(True)
        ax.legend(ncol=3)
    axes[0].set_title(f"{title} propulsion: commanded forces and moments".strip())
    files.append(out_dir / "forces.png")
    fig.savefig(files[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for i in range(8):
        axes[0 if i < 4 else 1].plot(t, result.pwm_us[:, i], label=f"motor {i + 1}")
    axes[0].set_ylabel("horizontal ESC (µs)")
    axes[1].set_ylabel("vertical ESC (µs)")
    axes[1].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(True)
        ax.legend(ncol=4)
    axes[0].set_title(f"{title} motor commands".strip())
    files.append(out_dir / "motors.png")
    fig.savefig(files[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)
    return files


def write_outputs(result: RunResult, out_dir: str | Path, title: str = "",
                  plots: bool = True) -> Path:
    """``run.csv``, the plots and ``metrics.json`` into ``out_dir`` (created); returns it."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_csv(result, out_dir / "run.csv")
    if plots:
        write_plots(result, out_dir, title)
    (out_dir / "metrics.json").write_text(json.dumps(result.metrics, indent=2) + "\n")
    return out_dir
