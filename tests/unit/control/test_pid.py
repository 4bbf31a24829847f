"""PID (3.27): terms, derivative on measurement, anti-windup, limits, heading wrap."""
from __future__ import annotations

import math

import pytest

from ruvifist_hil.control.guidance import PID, wrap_angle


def test_terms_against_hand_values():
    pid = PID(35.0, 0.10, 20.0)  # table 3.1, X position
    u = pid.update(error=2.0, rate=0.5, dt=0.01)
    # 35*2 + 0.1*(2*0.01) - 20*0.5
    assert u == pytest.approx(70.0 + 0.002 - 10.0)
    assert pid.integral == pytest.approx(0.02)


def test_derivative_is_on_the_measurement():
    pid = PID(1.0, 0.0, 5.0)
    # a setpoint jump changes the error but not the measured rate: no derivative kick
    assert pid.update(1.0, 0.0, 0.01) == pytest.approx(1.0)
    assert pid.update(10.0, 0.0, 0.01) == pytest.approx(10.0)


def test_output_limits_and_anti_windup():
    pid = PID(10.0, 5.0, 0.0, u_min=-20.0, u_max=20.0)
    for _ in range(1000):  # 10 s of a large error: saturated at +20 all along
        assert pid.update(5.0, 0.0, 0.01) == 20.0
    assert pid.integral == 0.0  # frozen while saturated and pushing further
    # the error reverses: the output leaves saturation at once (no wound-up integral)
    assert pid.update(-1.0, 0.0, 0.01) == pytest.approx(-10.0 + 5.0 * -0.01)


def test_integral_runs_below_saturation_and_unwinds():
    pid = PID(1.0, 1.0, 0.0, u_min=-10, u_max=10)
    for _ in range(100):
        pid.update(1.0, 0.0, 0.01)
    assert pid.integral == pytest.approx(1.0)
    u = pid.update(-0.5, 0.0, 0.01)
    assert u == pytest.approx(-0.5 + (1.0 - 0.005))


def test_yaw_error_wraps_at_pi():
    pid = PID(80.0, 0.15, 35.0)  # table 3.1, yaw
    psi_d, psi = math.radians(179.0), math.radians(-179.0)
    e = wrap_angle(psi_d - psi)
    assert e == pytest.approx(math.radians(-2.0))  # 2 deg the short way, not 358
    assert pid.update(e, 0.0, 0.01) < 0.0
    assert wrap_angle(math.radians(-179.0) - math.radians(179.0)) == pytest.approx(
        math.radians(2.0))
