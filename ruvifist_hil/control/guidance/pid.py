"""PID (thesis 3.27) with derivative on measurement, output limits and conditional integration.

u = Kp e + Ki ∫e dt - Kd m', where m' is the rate of the measured quantity (so that de/dt = -m'
for a constant setpoint). Taking the derivative from the measurement avoids the kick when the
setpoint jumps (waypoint switching); the integral is frozen while the output is saturated in the
direction the error pushes (anti-windup).
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def pid_update(integ, i, kp, ki, kd, error, rate, dt, u_min, u_max):
    """One PID step; ``integ[i]`` holds ∫e dt and is updated in place. Returns u in [u_min, u_max].

    Parameters
    ----------
    integ : ndarray
        Integrator states; element ``i`` belongs to this loop.
    kp, ki, kd : float
        Gains of (3.27).
    error : float
        e = setpoint - measurement (angles already wrapped).
    rate : float
        Time derivative of the measurement.
    dt : float
        Time since the previous step, s (0 on the first step: no integration).
    u_min, u_max : float
        Output limits.
    """
    candidate = integ[i] + error * dt
    u = kp * error + ki * candidate - kd * rate
    if (u > u_max and error > 0.0) or (u < u_min and error < 0.0):
        u = kp * error + ki * integ[i] - kd * rate  # saturated and pushing further: freeze
    else:
        integ[i] = candidate
    return min(max(u, u_min), u_max)


class PID:
    """One PID loop (3.27) as an object, for use outside the compiled controller.

    Parameters
    ----------
    kp, ki, kd : float
        Gains (changeable at any time as attributes).
    u_min, u_max : float
        Output limits.
    """

    def __init__(self, kp: float, ki: float, kd: float, u_min: float = -np.inf,
                 u_max: float = np.inf) -> None:
        self.kp, self.ki, self.kd = float(kp), float(ki), float(kd)
        self.u_min, self.u_max = float(u_min), float(u_max)
        self._integ = np.zeros(1)

    @property
    def integral(self) -> float:
        """∫e dt so far."""
        return float(self._integ[0])

    def reset(self) -> None:
        self._integ[0] = 0.0

    def update(self, error: float, rate: float, dt: float) -> float:
        """Output for ``error`` (setpoint - measurement) and measurement rate ``rate``."""
        return pid_update(self._integ, 0, self.kp, self.ki, self.kd, float(error), float(rate),
                          float(dt), self.u_min, self.u_max)
