"""Offline closed loop: plant and controller in lockstep in one process, plus its outputs.

:func:`run_offline` steps ``sim.Plant`` and :class:`~ruvifist_hil.control.controller.Controller` at the
plant's ``dt`` (100 Hz) until the mission completes or ``t_max_s`` passes, recording every step.
:func:`write_outputs` writes the CSV time series, the PNG plots (like thesis figures 4.1-4.11, plus
the tracking errors) and ``metrics.json``.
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

from ruvifist_hil.mission import budget as mission_budget
from ruvifist_hil.control.controller import D, DIAG_NAMES, Controller
from ruvifist_hil.mission.geo import DEFAULT_HOME, Home
from ruvifist_hil.control.guidance.path import Path as GuidancePath
from ruvifist_hil.control.guidance.path import path_from_mission
from ruvifist_hil.mission.items import MissionItem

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


def run_offline(items: Sequence[MissionItem], home: Home = DEFAULT_HOME, vehicle=None,
                current_ned=(0.0, 0.0, 0.0), params: dict | None = None,
                allocation: str = "bounded", t_max_s: float | None = None, x0=None,
                dt: float = 0.01, should_stop=None) -> RunResult:
    """Run a mission offline and measure it.

    Parameters
    ----------
    items : sequence of MissionItem
        The mission (as loaded by :mod:`~ruvifist_hil.mission.files`).
    home : Home
        Origin of the local NED frame.
    vehicle : sim.Vehicle, optional
        Default: the shipped RUVIFIST description.
    current_ned : 3 floats
        Constant ocean current, NED m/s.
    params : dict, optional
        Controller parameter overrides (:data:`~ruvifist_hil.control.controller.DEFAULT_PARAMS`).
    allocation : {"bounded", "pinv"}
    t_max_s : float, optional
        Give up after this simulated time (default :func:`.mission.budget.default_t_max`).
    x0 : array (13), optional
        Initial state; default at home, at the first waypoint's depth (afloat if that is above
        the vehicle's draft), level, facing north.
    dt : float
        Plant and control step, s.
    should_stop : callable, optional
        Asked every 1000 steps; True ends the run there (Ctrl-C): the result is what was flown.

    ``metrics["stop_reason"]`` says why the run ended: every waypoint reached, the budget (which
    waypoint, how far left), or an interruption.
    """
    import sim

    vehicle = vehicle if vehicle is not None else sim.load_vehicle()
    path = path_from_mission(items, home)
    controller = Controller.for_vehicle(path, vehicle, params=params, allocation=allocation)
    if x0 is None:  # at the first waypoint's depth, or afloat if that is shallower
        x0 = sim.floating_state(vehicle)
        x0[2] = max(x0[2], path.ned[0, 2])
    plant = sim.Plant(vehicle, x0=x0, current_ned=current_ned, dt=dt)
    # warm up the compiled kernels (cache load, type dispatch) so that wall_s is the loop only
    controller.step(0.0, plant.x)
    controller.reset()
    sim.Plant(vehicle, x0=x0, dt=dt).step()
    t_max_s = mission_budget.default_t_max(path, x0[:3]) if t_max_s is None else float(t_max_s)
    return fly(controller, plant, path, t_max_s, dt, allocation, current_ned, should_stop)[0]


#: Why :func:`fly` stopped a case whose plant could not go on (``on_failure``: ``"row"``).
DIVERGED = "the plant cannot be integrated (more than the RK4 sub-steps allowed, or not finite)"
BAD_PWM = "an ESC command is not a number"


def fly(controller: Controller, plant, path: GuidancePath, t_max_s: float, dt: float, allocation: str,
        current_ned, should_stop=None, on_failure: str = "raise") -> tuple[RunResult, str | None]:
    """The offline loop: ``controller`` flies ``plant`` along ``path`` for at most ``t_max_s``.

    Returns ``(result, failure)``. A plant that cannot go on (``SimulationDiverged``, a
    non-finite ESC command) raises, or with ``on_failure="row"`` (a campaign's case) ends the run
    there: ``failure`` and ``metrics["stop_reason"]`` say why and when, else ``failure`` is None.
    """
    import sim

    n_max = int(math.ceil(t_max_s / dt)) + 1
    rec = np.empty((n_max, _N_COLS))
    reached: list[tuple[int, float]] = []
    step_c, step_p, set_pwm = controller.step, plant.step, plant.set_pwm
    i_reached, i_complete = D["reached_seq"], D["complete"]
    clock = time.perf_counter
    failure = None
    start = clock()
    k = 0
    outputs = controller.outputs  # diagnostics then PWM of the last step (a view)
    while k < n_max:
        t, x = k * dt, plant.x  # plant.t is steps * dt too
        pwm, diag = step_c(t, x)
        _record(rec, k, t, x, plant.thrust_n, outputs)  # state and thrust at t, before the step
        try:
            set_pwm(pwm)
            step_p()
        except (sim.SimulationDiverged, ValueError) as exc:  # ValueError: a non-finite ESC command
            if on_failure != "row":
                raise
            why = DIVERGED if isinstance(exc, sim.SimulationDiverged) else BAD_PWM
            failure = f"diverged at t = {t:.2f} s: {why}"
            k += 1
            break
        k += 1
        if diag[i_reached] >= 0:
            reached.append((int(diag[i_reached]), t))
            if diag[i_complete]:
                break
        if should_stop is not None and k % 1000 == 0 and should_stop():
            break
    wall_s = clock() - start
    rec = rec[:k]
    current = np.asarray(plant.vehicle.t200.current_for_thrust_a(rec[:, _C_F:_C_PWM], plant.voltage_v))
    metrics = metrics_of(rec, current, path, dt=dt, completed=controller.complete,
                         voltage_v=plant.voltage_v, reached=reached, params=controller.params,
                         wall_s=wall_s, allocation=allocation, current_ned=current_ned)
    if failure:
        metrics["stop_reason"] = failure
    elif controller.complete:
        metrics["stop_reason"] = f"all {len(path)} waypoints reached"
    elif k >= n_max:
        k_target = path.index_of_seq(controller.current_seq)
        metrics["stop_reason"] = mission_budget.out_of_time(path, t_max_s, k_target, plant.x[:3])
    else:
        metrics["stop_reason"] = f"interrupted after {k * dt:.1f} s simulated"
    metrics["t_max_s"] = t_max_s
    return RunResult(metrics, rec, current, path), failure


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
        # of the body origin, m down: afloat it is the draft (0.069 m for RUVIFIST), never < 0 in water
        "min_depth_m": float(np.min(record[:, _C_X + 2])),
        "max_depth_m": float(np.max(record[:, _C_X + 2])),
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


# Plots: one function per figure, each returning a matplotlib Figure (no pyplot state). Legends
# sit right of the axes, where they cannot cover a curve.
_LEGEND = dict(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize="small")
#: Line styles of the four motors of a panel: curves that coincide (the vertical thrusters of a
#: level vehicle) still show all four.
_MOTOR_STYLES = ("-", "--", "-.", ":")
#: The depth panel of xy_time.png spans at least this, m: millimetres of depth error (drawn in
#: errors.png) do not look like excursions.
_DEPTH_SPAN_M = 0.2


def _time_figure(rows: int, height: float, title: str, title_pad: float = 6.0):
    """A figure of ``rows`` panels against a shared time axis."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, height))
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    for ax in axes:
        ax.grid(True)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(title, pad=title_pad)
    return fig, axes


def figure_xy(result: RunResult, title: str = ""):
    """Path in the horizontal plane against the waypoints (thesis figs 4.2, 4.4, 4.8, 4.10)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 6))
    ax = fig.subplots()
    ax.plot(result.path.ned[:, 1], result.path.ned[:, 0], "o--", ms=3, color="0.5",
            label="reference (waypoints)")
    ax.plot(result.x[:, 1], result.x[:, 0], color="C0", label="vehicle")
    ax.set_xlabel("East Y (m)")
    ax.set_ylabel("North X (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True)
    ax.legend(**_LEGEND)
    ax.set_title(f"{title} trajectories comparison".strip())
    return fig


#: The depth plot shows the sea surface when the run comes this close to it, m.
_SURFACE_SHOWN_M = 1.0


def figure_xy_time(result: RunResult, title: str = ""):
    """North, east and depth against time with their references (figs 4.1, 4.3, 4.7, 4.9)."""
    t, x = result.t, result.x
    fig, axes = _time_figure(3, 7, f"{title} evolution of X and Y".strip())
    for ax, ref, val, name in ((axes[0], result.column("ref_n_m"), x[:, 0], "X north (m)"),
                               (axes[1], result.column("ref_e_m"), x[:, 1], "Y east (m)")):
        ax.plot(t, ref, "--", color="0.5", label="reference\n(path point abreast)")
        ax.plot(t, val, color="C0", label="vehicle")
        ax.set_ylabel(name)
    z_ref = result.column("depth_ref_m")
    axes[2].plot(t, z_ref, "--", color="0.5", label="reference\n(depth of the leg)")
    axes[2].plot(t, x[:, 2], color="C0", label="vehicle")
    lo, hi = min(z_ref.min(), x[:, 2].min()), max(z_ref.max(), x[:, 2].max())
    if hi - lo < _DEPTH_SPAN_M:
        mid = 0.5 * (lo + hi)
        axes[2].set_ylim(mid - 0.5 * _DEPTH_SPAN_M, mid + 0.5 * _DEPTH_SPAN_M)
    if lo < _SURFACE_SHOWN_M:  # near the surface: show it, and the air above it
        bottom_y, top_y = axes[2].get_ylim()
        top_y = max(top_y, hi)
        bottom_y = min(bottom_y, -0.1 * max(top_y, 0.5))
        axes[2].axhspan(bottom_y, 0.0, color="lightskyblue", alpha=0.25, lw=0)
        axes[2].axhline(0.0, color="darkcyan", lw=1.2, ls="-.", label="sea surface")
        axes[2].set_ylim(bottom_y, top_y)
    axes[2].invert_yaxis()  # down is down
    axes[2].set_ylabel("depth Z (m)")
    for ax in axes:
        ax.legend(**_LEGEND)
    return fig


def figure_forces(result: RunResult, title: str = ""):
    """Commanded forces X Y Z and moments K M N (figs 4.5, 4.6, 4.11)."""
    fig, axes = _time_figure(2, 6, f"{title} propulsion: commanded forces and moments".strip())
    for name, label in (("tau_x_n", "X"), ("tau_y_n", "Y"), ("tau_z_n", "Z")):
        axes[0].plot(result.t, result.column(name), label=label)
    for name, label in (("tau_k_nm", "K"), ("tau_m_nm", "M"), ("tau_n_nm", "N")):
        axes[1].plot(result.t, result.column(name), label=label)
    axes[0].set_ylabel("force (N)")
    axes[1].set_ylabel("moment (N m)")
    for ax in axes:
        ax.legend(**_LEGEND)
    return fig


def figure_motors(result: RunResult, title: str = ""):
    """The 8 ESC commands, horizontal thrusters 1-4 and vertical 5-8 (the motor actuation of
    §4.1-4.2)."""
    fig, axes = _time_figure(2, 6, f"{title} motor commands".strip())
    for i in range(8):
        axes[i // 4].plot(result.t, result.pwm_us[:, i], _MOTOR_STYLES[i % 4],
                          color=f"C{i % 4}", label=f"motor {i + 1}")
    axes[0].set_ylabel("horizontal ESC (µs)")
    axes[1].set_ylabel("vertical ESC (µs)")
    for ax in axes:
        ax.legend(**_LEGEND)
    return fig


def _mark_waypoints(axes, result: RunResult) -> None:
    """A dotted line at each waypoint-reached step, its sequence number above the top panel."""
    t, seq = result.t, result.column("reached_seq")
    for k in np.flatnonzero(seq >= 0):
        for ax in axes:
            ax.axvline(t[k], color="0.6", lw=0.7, ls=":")
        axes[0].text(t[k], 1.02, str(int(seq[k])), fontsize=6, color="0.35", ha="center",
                     va="bottom", transform=axes[0].get_xaxis_transform())


def _depth_error_axis(ax, e_z: np.ndarray, tolerance_m: float) -> None:
    """Linear while the error stays small; with a dive from the surface, symlog (linear within
    the tolerance) so that the steady error stays readable next to the metres of the dive."""
    if np.max(np.abs(e_z)) > 10.0 * tolerance_m:
        ax.set_yscale("symlog", linthresh=tolerance_m)
        ax.set_ylabel(f"depth error (m)\nsymlog, linear ±{tolerance_m:g}")
    else:
        ax.set_ylabel("depth error (m)")


def figure_errors(result: RunResult, title: str = "",
                  depth_reached_m: float = DEPTH_REACHED_M):
    """What to read first when a run goes wrong (no thesis figure): cross-track error (3.21),
    heading against the LOS desired heading (3.25) and depth error against time, with the
    waypoint-reached steps and the step the vehicle reached its depth (the steady metrics)."""
    t = result.t
    # (the title pad leaves room for the waypoint numbers above the top panel)
    fig, axes = _time_figure(3, 7.5, f"{title} tracking errors".strip(), title_pad=14.0)
    axes[0].axhline(0.0, color="0.5", lw=0.8)
    axes[0].plot(t, result.column("cross_track_m"), color="C0", label="cross-track y_e\n(3.21)")
    axes[0].set_ylabel("cross-track (m)\n+ right of the leg")
    yaw = np.unwrap(result.column("yaw_rad"))
    psi_d = yaw + result.column("heading_error_rad")  # the same turns as yaw: no 360° jumps
    axes[1].plot(t, np.degrees(psi_d), "--", color="0.5", label="desired ψ_d\n(LOS, 3.25)")
    axes[1].plot(t, np.degrees(yaw), color="C0", label="vehicle ψ")
    axes[1].set_ylabel("heading (deg)")
    e_z = result.column("depth_error_m")
    axes[2].axhline(0.0, color="0.5", lw=0.8)
    axes[2].plot(t, e_z, color="C0", label="z_ref − z\n(+: too shallow)")
    _depth_error_axis(axes[2], e_z, depth_reached_m)
    k = depth_reached_index(e_z, depth_reached_m)
    if k is not None:
        axes[2].axvline(t[k], color="C3", ls="--", lw=1.0,
                        label=f"depth reached\n(|error| ≤ {depth_reached_m:g} m)")
    _mark_waypoints(axes, result)
    axes[0].plot([], [], color="0.6", lw=0.7, ls=":", label="waypoint reached\n(seq above)")
    for ax in axes:
        ax.legend(**_LEGEND)
    return fig


#: The PNG files :func:`write_plots` writes and the function drawing each.
PLOTS = {"xy.png": figure_xy, "xy_time.png": figure_xy_time, "forces.png": figure_forces,
         "motors.png": figure_motors, "errors.png": figure_errors}


def write_plots(result: RunResult, out_dir: str | Path, title: str = "") -> list[Path]:
    """The PNG plots of :data:`PLOTS` into ``out_dir``; returns the files written."""
    files = []
    for name, figure in PLOTS.items():
        files.append(Path(out_dir) / name)
        figure(result, title).savefig(files[-1], dpi=110, bbox_inches="tight")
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
