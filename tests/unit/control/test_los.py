"""LOS geometry (3.17)-(3.26) against hand-computed values."""
from __future__ import annotations

import math

import pytest

from ruvifist_hil.control.guidance import los, wrap_angle
from ruvifist_hil.control.guidance.los import sideslip


def test_errors_on_a_north_leg():
    # leg (0,0) -> (10,0): gamma_p = 0; vehicle at (3, 0.5): 3 m along, 0.5 m right (east)
    x_e, y_e, gamma, psi_d = los(3.0, 0.5, 0.0, 0.0, 10.0, 0.0, 1.0, 0.0)
    assert (x_e, y_e, gamma) == pytest.approx((3.0, 0.5, 0.0))
    assert psi_d == pytest.approx(math.atan(-0.5))  # steer left, back onto the leg


def test_errors_on_a_diagonal_leg():
    # leg (1,1) -> (4,4): gamma = 45 deg; point (1,3): dx=0, dy=2
    x_e, y_e, gamma, psi_d = los(1.0, 3.0, 1.0, 1.0, 4.0, 4.0, 2.0, 0.0)
    assert gamma == pytest.approx(math.pi / 4)
    assert x_e == pytest.approx(2 * math.sin(math.pi / 4))  # (3.20)
    assert y_e == pytest.approx(2 * math.cos(math.pi / 4))  # (3.21)
    assert psi_d == pytest.approx(math.pi / 4 + math.atan(-math.sqrt(2) / 2.0))


def test_thesis_lookahead_is_aggressive():
    # Delta_h = 0.05 m: 5 cm off the leg already asks for 45 degrees
    *_, psi_d = los(0.0, 0.05, 0.0, 0.0, 10.0, 0.0, 0.05, 0.0)
    assert psi_d == pytest.approx(-math.pi / 4)


def test_crab_angle_is_subtracted_with_corrected_argument_order():
    # (3.24) corrected: beta = atan2(v, u); u = 1, v = 0.2 (pushed to starboard)
    beta = sideslip(1.0, 0.2, 0.2)
    assert beta == pytest.approx(math.atan2(0.2, 1.0))
    *_, psi_d = los(0.0, 0.0, 0.0, 0.0, 10.0, 0.0, 1.0, beta)
    assert psi_d == pytest.approx(-math.atan2(0.2, 1.0))  # nose to port, course along the leg
    # at rest the floor on u keeps beta bounded instead of +-pi/2
    assert abs(sideslip(0.0, 0.05, 0.2)) == pytest.approx(math.atan2(0.05, 0.2))


def test_desired_heading_wraps_across_pi():
    # a south-going leg slightly off: gamma = pi, the correction crosses +-pi
    *_, gamma, psi_d = los(5.0, 0.1, 10.0, 0.0, 0.0, 0.0, 1.0, 0.0)
    assert gamma == pytest.approx(math.pi)
    assert -math.pi < psi_d <= math.pi
    assert psi_d == pytest.approx(wrap_angle(math.pi + math.atan(0.1)))


@pytest.mark.parametrize("angle, expected", [
    (math.pi, math.pi), (-math.pi, math.pi), (3 * math.pi / 2, -math.pi / 2),
    (-3 * math.pi / 2, math.pi / 2), (0.0, 0.0), (7 * math.pi, math.pi), (2 * math.pi, 0.0),
])
def test_wrap_angle_range_is_half_open(angle, expected):
    assert wrap_angle(angle) == pytest.approx(expected, abs=1e-12)
