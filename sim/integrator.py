"""Fixed-step RK4 with quaternion renormalisation and stiffness-aware sub-stepping.

The quadratic damping makes the model stiff at high rates: explicit RK4 is stable for a real
eigenvalue λ only while dt·|λ| < 2.785, and here |λ_i| ≈ (D_lin,i + 2 D_quad,i |ν_r,i|) / M_ii
(the diagonal of ∂ν̇/∂ν). At dt = 0.01 s that limit is crossed near 0.7 rad/s of pitch rate,
so every step is split into the smallest number of equal sub-steps that keeps dt_sub·|λ|max
below :data:`STABILITY_MARGIN` (thruster-driven motion needs one; a hard kick needs a few). The
result is still a deterministic fixed-step scheme, and a state that still goes non-finite raises
:class:`SimulationDiverged` instead of returning NaN.
"""
from __future__ import annotations

import math

import numpy as np

#: dt·|λ| kept below this: RK4 is stable up to 2.785 but only accurate (amplification 0.375
#: against e^-1 = 0.368) near 1.
STABILITY_MARGIN = 1.0
#: More sub-steps than this in one step means the parameters, not the motion, are wrong.
MAX_SUBSTEPS = 10_000


class SimulationDiverged(RuntimeError):
    """The state became non-finite or needs an absurd number of sub-steps."""


def fastest_rate(nu_r: np.ndarray, vehicle, lag_rate: float = 0.0) -> float:
    """Estimate of the largest |λ| (1/s) of the damping (and thruster-lag) dynamics."""
    diag_M = np.diag(vehicle.M)
    lam = (vehicle.D_lin + 2.0 * vehicle.D_quad * np.abs(nu_r)) / diag_M
    return max(float(lam.max()), lag_rate)


def substeps(rate: float, dt: float) -> int:
    """Number of equal sub-steps that keeps RK4 stable for eigenvalue magnitude ``rate``."""
    n = max(1, math.ceil(dt * rate / STABILITY_MARGIN))
    if n > MAX_SUBSTEPS or not math.isfinite(rate):
        raise SimulationDiverged(
            f"the state needs {n if math.isfinite(rate) else 'infinitely many'} RK4 sub-steps of "
            f"dt={dt} s (fastest damping rate {rate:.3g} 1/s): velocities are unphysical or the "
            "damping/inertia parameters are inconsistent")
    return n


def rk4(f, x: np.ndarray, dt: float) -> np.ndarray:
    """One classical Runge-Kutta step of ẋ = f(x)."""
    k1 = f(x)
    k2 = f(x + 0.5 * dt * k1)
    k3 = f(x + 0.5 * dt * k2)
    k4 = f(x + dt * k3)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def normalise_quaternion(x: np.ndarray) -> None:
    """Project the quaternion x[3:7] back onto the unit sphere, in place."""
    x[3:7] /= np.linalg.norm(x[3:7])


def check_finite(x: np.ndarray, t: float) -> None:
    if not np.all(np.isfinite(x)):
        raise SimulationDiverged(f"state is not finite at t = {t:.3f} s: {x.tolist()}")


def reference_step(x: np.ndarray, forces: np.ndarray, vehicle, current_ned, dt: float,
                   bottom_depth_m: float | None = None) -> np.ndarray:
    """One plant step of the 13-state rigid body under constant thruster ``forces`` (8, N).

    Same rule as the compiled path: sub-steps from the damping rate, RK4, renormalised q.
    """
    from . import surface
    from .dynamics import derivative  # local: integrator stays model-agnostic for rk4()

    current = np.asarray(current_ned, dtype=float)
    R_T_c = _body_current(x[3:7], current)
    nu_r = x[7:13] - np.concatenate([R_T_c, np.zeros(3)])
    n = substeps(max(fastest_rate(nu_r, vehicle), surface.contact_rate(x, vehicle, bottom_depth_m)), dt)
    h = dt / n
    for _ in range(n):
        x = rk4(lambda s: derivative(s, forces, vehicle, current, bottom_depth_m), x, h)
    normalise_quaternion(x)
    return x


def _body_current(q: np.ndarray, current_ned: np.ndarray) -> np.ndarray:
    from .kinematics import rotation

    return rotation(q).T @ current_ned
