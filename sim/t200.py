"""Blue Robotics T200 steady-state map from the published performance table.

Bilinear interpolation in PWM and supply voltage of ``data/t200_performance.csv`` (Blue Robotics,
T200 Public Performance Data 10-20 V, September 2019; see ``data/README.md``). The deadband and the
~78 % reverse/forward asymmetry are in the data, not in a formula. Thrust is returned in newtons
(the table's kgf are converted once, here).
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

G0 = 9.80665  # standard gravity: 1 kgf = 9.80665 N
PWM_MIN_US, PWM_NEUTRAL_US, PWM_MAX_US = 1100.0, 1500.0, 1900.0
_CACHE_MAX = 64  # per-voltage interpolations kept


@dataclass(frozen=True, eq=False)  # numpy fields: compare by identity
class T200Table:
    """Thrust and current of one T200 as functions of ESC pulse width and supply voltage."""

    voltages_v: np.ndarray  # (nv,)
    pwm_grid: np.ndarray  # (np,), µs, uniform
    thrust_grid_n: np.ndarray  # (nv, np)
    current_grid_a: np.ndarray  # (nv, np)

    @classmethod
    def from_csv(cls, path: str | Path) -> "T200Table":
        path = Path(path)
        try:
            with path.open(newline="") as fh:
                rows = list(csv.DictReader(fh))
        except OSError as exc:
            raise ValueError(f"cannot read the T200 table {path}: {exc.strerror}") from None
        try:
            v = np.array([float(r["voltage_V"]) for r in rows])
            pwm = np.array([float(r["pwm_us"]) for r in rows])
            thrust = np.array([float(r["thrust_kgf"]) for r in rows]) * G0
            current = np.array([float(r["current_A"]) for r in rows])
        except (KeyError, ValueError) as exc:
            raise ValueError(f"{path}: expected columns voltage_V, pwm_us, thrust_kgf, current_A ({exc})") from None
        volts = np.unique(v)
        grid = np.unique(pwm)
        if len(rows) != len(volts) * len(grid):
            raise ValueError(f"{path}: expected a full grid of {len(volts)} voltages x {len(grid)} PWM values")
        order = np.lexsort((pwm, v))
        shape = (len(volts), len(grid))
        return cls(volts, grid, thrust[order].reshape(shape), current[order].reshape(shape))

    def __post_init__(self) -> None:
        # per-voltage interpolations, computed once (the sim asks at every step)
        object.__setattr__(self, "_cache", {})

    @property
    def v_min(self) -> float:
        return float(self.voltages_v[0])

    @property
    def v_max(self) -> float:
        return float(self.voltages_v[-1])

    def at_voltage(self, voltage_v: float) -> tuple[np.ndarray, np.ndarray]:
        """(thrust_n, current_a) over ``pwm_grid``, interpolated linearly in voltage (clamped)."""
        key = ("grid", float(voltage_v))
        hit = self._cache.get(key)
        if hit is None:
            if len(self._cache) > _CACHE_MAX:  # a slowly varying voltage (battery sag) must not grow it
                self._cache.clear()
            v = float(np.clip(voltage_v, self.v_min, self.v_max))
            i = int(np.clip(np.searchsorted(self.voltages_v, v) - 1, 0, len(self.voltages_v) - 2))
            w = (v - self.voltages_v[i]) / (self.voltages_v[i + 1] - self.voltages_v[i])
            thrust = (1 - w) * self.thrust_grid_n[i] + w * self.thrust_grid_n[i + 1]
            current = (1 - w) * self.current_grid_a[i] + w * self.current_grid_a[i + 1]
            thrust.setflags(write=False)
            current.setflags(write=False)
            hit = self._cache[key] = (thrust, current)
        return hit

    def thrust_n(self, pwm_us, voltage_v: float):
        """Steady bollard thrust (N) for pulse widths in µs, saturated at 1100/1900 µs."""
        thrust, _ = self.at_voltage(voltage_v)
        return np.interp(np.clip(pwm_us, PWM_MIN_US, PWM_MAX_US), self.pwm_grid, thrust)

    def current_a(self, pwm_us, voltage_v: float):
        """Electrical current (A) drawn at a steady pulse width."""
        _, current = self.at_voltage(voltage_v)
        return np.interp(np.clip(pwm_us, PWM_MIN_US, PWM_MAX_US), self.pwm_grid, current)

    def max_forward_n(self, voltage_v: float) -> float:
        return float(self.thrust_n(PWM_MAX_US, voltage_v))

    def max_reverse_n(self, voltage_v: float) -> float:
        """Largest reverse thrust, a negative number of newtons."""
        thrust, _ = self.at_voltage(voltage_v)
        return float(thrust.min())

    def current_branches(self, voltage_v: float):
        """(fwd_thrust, fwd_current, rev_thrust, rev_current): the tables current_for_thrust_a
        interpolates (the reverse branch from neutral outwards, as |thrust|)."""
        key = ("branches", float(voltage_v))
        hit = self._cache.get(key)
        if hit is None:
            thrust, current = self.at_voltage(voltage_v)
            fwd = self.pwm_grid > PWM_NEUTRAL_US
            rev = self.pwm_grid < PWM_NEUTRAL_US
            hit = self._cache[key] = (thrust[fwd], current[fwd], -thrust[rev][::-1], current[rev][::-1])
        return hit

    def current_for_thrust_a(self, thrust_n, voltage_v: float):
        """Current drawn while delivering a thrust (N): the table's current against its thrust.

        Used for the lagged, actual thruster force: the rotor, not the command, draws current.
        Forward and reverse branches are interpolated separately (thrust is monotone on each).
        """
        fwd_thrust, fwd_current, rev_thrust, rev_current = self.current_branches(voltage_v)
        f = np.asarray(thrust_n, dtype=float)
        i_fwd = np.interp(f, fwd_thrust, fwd_current, left=0.0)
        i_rev = np.interp(-f, rev_thrust, rev_current, left=0.0)
        return np.where(f > 0, i_fwd, np.where(f < 0, i_rev, 0.0))
