"""The plant as the simulator steps it: rigid body + eight T200s behind their ESCs.

ESC chain per thruster (shared/data/t200_notes.md): PWM command -> dead time (a queue of whole
steps) -> steady T200 thrust at the supply voltage (bilinear in the Blue Robotics table) ->
first-order lag on thrust -> τ = T F (2.51). The thrust states are part of the integrated state.
Stepping is done by the compiled kernels of ``sim/fast.py``.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from . import fast, surface
from .integrator import SimulationDiverged
from .t200 import PWM_NEUTRAL_US
from .vehicle import Vehicle, load_vehicle

N_THRUSTERS = fast.N_THR


def rest_state() -> np.ndarray:
    """x = [0 0 0, 1 0 0 0, 0 0 0 0 0 0]: at the origin, level, facing north, at rest."""
    x = np.zeros(fast.N_BODY)
    x[3] = 1.0
    return x


def floating_state(vehicle: Vehicle) -> np.ndarray:
    """Level, facing north, at rest and afloat at its draft (:func:`rest_state` without a hull).

    A vehicle that does not float (W >= B) starts awash: the top of its hull at the surface.
    """
    x = rest_state()
    hull = vehicle.hull
    if hull is not None:
        x[2] = (surface.floating_draft(vehicle) if vehicle.W < vehicle.B
                else -(hull.center_m[2] - hull.height_m / 2))
    return x


class Plant:
    """RUVIFIST in the water, stepped at a fixed ``dt``.

    Parameters
    ----------
    vehicle : Vehicle, optional
        Validated vehicle description; default the shipped RUVIFIST YAML.
    x0 : array (13), optional
        Initial ``[x, y, z, qη, qε1, qε2, qε3, u, v, w, p, q, r]``; default :func:`floating_state`.
    current_ned : 3 floats
        Constant irrotational ocean current in NED, m/s.
    dt : float
        Step, s (the thruster dead time is rounded to whole steps).
    """

    def __init__(self, vehicle: Vehicle | None = None, x0=None, current_ned=(0.0, 0.0, 0.0),
                 dt: float = 0.01) -> None:
        if not dt > 0.0:
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        self.vehicle = vehicle if vehicle is not None else load_vehicle()
        self.dt = float(dt)
        delay_steps = int(round(self.vehicle.dead_time_s / self.dt))
        t200 = self.vehicle.t200
        self._buf = fast.new_buffer(fast.pack(self.vehicle, current_ned, lag=True),
                                    t200.at_voltage(self.vehicle.voltage_v)[0], delay_steps, self.dt)
        # views into the one buffer the compiled kernel steps
        self._x = self._buf[fast.O_X:fast.O_X + fast.N_FULL]
        self._pwm = self._buf[fast.O_PWM:fast.O_PWM + N_THRUSTERS]
        self._p = self._buf[fast.O_P:fast.O_P + fast.P_SIZE]
        self._grid = self._buf[fast.O_GRID:fast.O_GRID + len(t200.pwm_grid)]
        self._ring = self._buf[fast.O_GRID + len(t200.pwm_grid):]
        self.set_voltage(self.vehicle.voltage_v)
        self.reset(x0)

    # ------------------------------------------------------------------ state
    def reset(self, x0=None) -> None:
        """Back to ``x0`` at t = 0 with thrusters stopped and the ESC queue at neutral."""
        x0 = floating_state(self.vehicle) if x0 is None else np.asarray(x0, dtype=float)
        if x0.shape != (fast.N_BODY,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"initial state must be 13 finite numbers [x y z qη qε1 qε2 qε3 u v w p q r], got {x0!r}")
        norm = np.linalg.norm(x0[3:7])
        if norm < 1e-9:
            raise ValueError("initial quaternion is zero; a unit quaternion is expected (e.g. [1, 0, 0, 0])")
        self._x[:] = 0.0
        self._x[:fast.N_BODY] = x0
        self._x[3:7] /= norm
        self._pwm[:] = PWM_NEUTRAL_US
        self._ring[:] = PWM_NEUTRAL_US
        self._buf[fast.H_HEAD] = 0
        self.steps = 0

    @property
    def t(self) -> float:
        """Simulated time, s (steps x dt, so it does not drift)."""
        return self.steps * self.dt

    @property
    def x(self) -> np.ndarray:
        """Rigid-body state (13,), a view: read it, do not write it."""
        return self._x[:fast.N_BODY]

    @property
    def thrust_n(self) -> np.ndarray:
        """Actual thruster forces after dead time and lag, N (8,)."""
        return self._x[fast.N_BODY:]

    @property
    def pwm_us(self) -> np.ndarray:
        """ESC commands being applied, µs (8,)."""
        return self._pwm

    @property
    def current_a(self) -> np.ndarray:
        """Electrical current of each thruster at its actual thrust, A (8,)."""
        return self.vehicle.t200.current_for_thrust_a(self.thrust_n, self.voltage_v)

    @property
    def nu_dot(self) -> np.ndarray:
        """Body acceleration [u̇ v̇ ẇ ṗ q̇ ṙ] at the current state (6,)."""
        out = np.zeros(fast.WORK_COLS)
        fast.derivative(self._x, np.zeros(N_THRUSTERS), self._p, out)
        return out[7:13].copy()

    @property
    def bottom_depth_m(self) -> float | None:
        """Depth of the sea floor, m, or None (no floor)."""
        depth = self._p[fast.P_BOTTOM]
        return float(depth) if depth > 0.0 else None

    @bottom_depth_m.setter
    def bottom_depth_m(self, value: float | None) -> None:
        if value is not None and not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"sea-floor depth must be a positive number of metres (or none), got {value!r}")
        if value is not None and self.vehicle.hull is None:
            raise ValueError(f"{self.vehicle.name} has no 'hull' in its YAML: a sea floor needs the hull's corners")
        self._p[fast.P_BOTTOM] = 0.0 if value is None else float(value)

    @property
    def on_bottom(self) -> bool:
        """True while a hull corner touches the sea floor."""
        bottom = self.bottom_depth_m
        if bottom is None:
            return False
        return bool(surface.depth_of(self.x, self.vehicle.hull.corners()).max() > bottom)

    @property
    def altitude_m(self) -> float | None:
        """Height of the hull's lowest corner above the sea floor, m (None without a floor)."""
        bottom = self.bottom_depth_m
        if bottom is None:
            return None
        return float(bottom - surface.depth_of(self.x, self.vehicle.hull.corners()).max())

    @property
    def current_ned(self) -> np.ndarray:
        return self._p[fast.P_CUR:fast.P_CUR + 3].copy()

    @current_ned.setter
    def current_ned(self, value) -> None:
        value = np.asarray(value, dtype=float)
        if value.shape != (3,) or not np.all(np.isfinite(value)):
            raise ValueError(f"current must be 3 finite numbers (north, east, down m/s), got {value!r}")
        self._p[fast.P_CUR:fast.P_CUR + 3] = value

    # ------------------------------------------------------------------ inputs
    def set_voltage(self, voltage_v: float) -> None:
        """Supply voltage of the thrusters, V (within the T200 table, 10-20 V)."""
        t200 = self.vehicle.t200
        if not t200.v_min <= voltage_v <= t200.v_max:
            raise ValueError(f"supply voltage {voltage_v!r} V is outside the T200 table ({t200.v_min:g}-{t200.v_max:g} V)")
        self.voltage_v = float(voltage_v)
        self._grid[:] = t200.at_voltage(self.voltage_v)[0]

    def set_pwm(self, pwm_us: Sequence[float]) -> None:
        """Command the eight ESCs, µs; saturated at 1100/1900 µs like the Basic ESC.

        A non-finite command raises ValueError and leaves the previous commands in force.
        """
        pwm = pwm_us
        if not (type(pwm) is np.ndarray and pwm.dtype == np.float64 and pwm.shape == (N_THRUSTERS,)):
            pwm = np.asarray(pwm_us, dtype=float)
            if pwm.shape != (N_THRUSTERS,):
                raise ValueError(f"expected {N_THRUSTERS} ESC commands, got shape {pwm.shape}")
        bad = fast.set_pwm(self._buf, pwm)  # compiled: the numpy checks cost ~12 µs per call
        if bad >= 0:
            bad_list = [int(i) + 1 for i in np.flatnonzero(~np.isfinite(pwm))]
            raise ValueError(f"ESC command of thruster(s) {bad_list} is not a number: {pwm.tolist()}")

    # ------------------------------------------------------------------ time
    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps of ``dt`` with the current command."""
        if fast.advance(self._buf, n) < 0:
            self.steps += int(self._buf[fast.H_DONE])
            raise SimulationDiverged(
                f"the plant cannot be integrated at t = {self.t:.3f} s (state kept at the last good "
                f"step): {self.x.tolist()}")
        self.steps += n
