"""The RUVIFIST plant: 6-DOF Fossen model in quaternions, eight T200 thrusters, ocean current.

Pure physics (``dynamics``, ``kinematics``, ``t200``, ``integrator``, ``fast``) is kept apart from
the simulator process (``server``), which adds the MAVLink face.
"""
from __future__ import annotations

import numpy as np

from . import fast, integrator
from .integrator import SimulationDiverged
from .plant import Plant, floating_state, rest_state
from .vehicle import Vehicle, VehicleConfigError, load_vehicle

__all__ = ["Plant", "SimulationDiverged", "Vehicle", "VehicleConfigError", "load_vehicle",
           "floating_state", "rest_state", "simulate"]


def simulate(x0, thrust_n, current_ned=(0.0, 0.0, 0.0), t_end: float = 20.0, sample_dt: float = 1.0,
             dt: float = 0.01, vehicle: Vehicle | None = None) -> np.ndarray:
    """Open-loop run under constant thruster forces: the model's validation entry.

    Parameters
    ----------
    x0 : array (13)
        ``[x, y, z, qη, qε1, qε2, qε3, u, v, w, p, q, r]``, NED m, unit quaternion body->NED,
        body velocities m/s and rad/s.
    thrust_n : array (8)
        Constant force of each thruster, N, applied directly (no ESC, dead time or lag).
    current_ned : 3 floats
        Constant ocean current in NED, m/s.
    t_end, sample_dt, dt : float
        Duration, output interval and integration step, s; ``sample_dt`` must be a whole number
        of steps and ``t_end`` a whole number of samples.
    vehicle : Vehicle, optional
        Default: the shipped RUVIFIST description.

    Returns
    -------
    ndarray (n, 13)
        The state at t = 0, sample_dt, ..., t_end.
    """
    vehicle = vehicle if vehicle is not None else load_vehicle()
    x0 = np.asarray(x0, dtype=float)
    thrust = np.asarray(thrust_n, dtype=float)
    if x0.shape != (fast.N_BODY,) or not np.all(np.isfinite(x0)):
        raise ValueError(f"x0 must be 13 finite numbers, got {x0!r}")
    if thrust.shape != (fast.N_THR,) or not np.all(np.isfinite(thrust)):
        raise ValueError(f"thrust_n must be 8 finite forces in N, got {thrust!r}")
    per_sample = round(sample_dt / dt)
    n_samples = round(t_end / sample_dt)
    if per_sample < 1 or abs(per_sample * dt - sample_dt) > 1e-9 * max(1.0, sample_dt):
        raise ValueError(f"sample_dt={sample_dt} s is not a whole number of steps of dt={dt} s")
    if n_samples < 0 or abs(n_samples * sample_dt - t_end) > 1e-9 * max(1.0, t_end):
        raise ValueError(f"t_end={t_end} s is not a whole number of samples of {sample_dt} s")
    buf = fast.new_buffer(fast.pack(vehicle, current_ned, lag=False), np.zeros(2), 0, dt, direct=True)
    x = buf[fast.O_X:fast.O_X + fast.N_FULL]
    x[:fast.N_BODY] = x0
    x[3:7] /= np.linalg.norm(x[3:7])
    x[fast.N_BODY:] = thrust
    out = np.empty((n_samples + 1, fast.N_BODY))
    out[0] = x[:fast.N_BODY]
    for k in range(1, n_samples + 1):
        if fast.advance(buf, per_sample) < 0:
            raise SimulationDiverged(
                f"open-loop run diverged before t = {k * sample_dt:g} s: the state needs more than "
                f"{integrator.MAX_SUBSTEPS} RK4 sub-steps per step or became non-finite "
                f"(last good state {x[:fast.N_BODY].tolist()})")
        out[k] = x[:fast.N_BODY]
    return out
