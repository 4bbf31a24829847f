"""Manual-control microservice: MANUAL_CONTROL from a ground station joystick in MANUAL mode.

Axes follow ArduSub (what QGC's joystick sends to a submarine): ``x`` surge and ``r`` yaw in
[-1000, 1000], ``z`` throttle in [0, 1000] with 500 = no heave (above 500 = up). The demand is a
generalised force ``tau = [X, 0, Z, 0, 0, N]`` scaled by the full-scale values below, allocated
to the eight thrusters with the controller's allocator (:mod:`ruvifist_hil.control.allocation`) and
mapped to PWM with the vehicle's own T200 table (its YAML's) at the supply voltage. Without a new MANUAL_CONTROL for
:data:`TIMEOUT_S` the output returns to neutral.
"""
from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.message import Out, Peer

HANDLES = frozenset({mavlink.MAVLINK_MSG_ID_MANUAL_CONTROL})

TIMEOUT_S = 0.5
FULL_SURGE_N = 30.0
FULL_HEAVE_N = 30.0
FULL_YAW_NM = 6.0


def tau_from_axes(x: int, z: int, r: int) -> np.ndarray:
    """Generalised force demanded by joystick axes (ArduSub convention), SI."""
    clip = lambda v, lo, hi: max(lo, min(hi, v))  # noqa: E731
    surge = clip(x, -1000, 1000) / 1000.0
    yaw = clip(r, -1000, 1000) / 1000.0
    up = (clip(z, 0, 1000) - 500) / 500.0
    return np.array([surge * FULL_SURGE_N, 0.0, -up * FULL_HEAVE_N, 0.0, 0.0, yaw * FULL_YAW_NM])


class ManualControlService:
    """Keeps the latest joystick demand; :meth:`pwm` turns it into ESC commands."""

    handles = HANDLES

    def __init__(self, tcm, voltage_v: float = 16.0, t200=None) -> None:
        self.tcm = np.asarray(tcm, dtype=float)
        self.t200 = t200  # the plant's T200 table (sim.t200.T200Table); None: the packaged CSV
        self.tau: np.ndarray | None = None
        self.last_rx_s: float | None = None
        self._voltage = None
        self.set_voltage(voltage_v)

    def set_voltage(self, voltage_v: float) -> None:
        from ruvifist_hil.control.allocation import Allocator, PwmMap  # the controller's own allocation

        if voltage_v == self._voltage:
            return
        self._voltage = voltage_v
        self.pwm_map = PwmMap.from_t200(self.t200, voltage_v) if self.t200 is not None else PwmMap.from_csv(voltage_v)
        self.allocator = Allocator(self.tcm, self.pwm_map.f_min_n, self.pwm_map.f_max_n)

    def handle(self, msg, peer: Peer, now: float) -> list[Out]:
        self.tau = tau_from_axes(msg.x, msg.z, msg.r)
        self.last_rx_s = now
        return []

    def pwm(self, now: float) -> np.ndarray | None:
        """ESC commands for the latest demand, or None if none arrived within the timeout."""
        if self.tau is None or self.last_rx_s is None or now - self.last_rx_s > TIMEOUT_S:
            return None
        return self.pwm_map.pwm(self.allocator.forces(self.tau))
