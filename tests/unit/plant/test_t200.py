"""T200 steady map against the published Blue Robotics numbers."""
import numpy as np
import pytest

from sim.t200 import G0


@pytest.fixture(scope="module")
def t200(ruvifist):
    return ruvifist.t200


def kgf(t200, pwm, volts):
    return t200.thrust_n(pwm, volts) / G0


def test_full_forward_and_reverse_at_16_volts(t200):
    assert kgf(t200, 1900, 16.0) == pytest.approx(5.245, abs=1e-4)
    assert kgf(t200, 1100, 16.0) == pytest.approx(-4.069, abs=1e-3)


def test_deadband_at_16_volts_is_zero_thrust_from_1472_to_1528(t200):
    band = np.arange(1472, 1529, 1.0)
    assert np.all(t200.thrust_n(band, 16.0) == 0.0)
    assert kgf(t200, 1468, 16.0) < 0 < kgf(t200, 1532, 16.0)


def test_reverse_is_about_78_percent_of_forward(t200):
    for volts in (12.0, 16.0):
        ratio = -t200.max_reverse_n(volts) / t200.max_forward_n(volts)
        assert ratio == pytest.approx(0.78, abs=0.01)


def test_saturates_outside_1100_1900(t200):
    assert t200.thrust_n(2100, 16.0) == t200.thrust_n(1900, 16.0)
    assert t200.thrust_n(900, 16.0) == t200.thrust_n(1100, 16.0)


def test_voltage_interpolation_lies_between_the_measured_sheets(t200):
    at14, at15, at16 = (t200.max_forward_n(v) for v in (14.0, 15.0, 16.0))
    assert at15 == pytest.approx(0.5 * (at14 + at16))
    assert kgf(t200, 1900, 12.0) == pytest.approx(3.714, abs=1e-3)


def test_thrust_rises_with_pwm_within_the_measurement_noise(t200):
    # The published data wiggles by up to 0.133 N between neighbouring points (12 V at 1892 µs,
    # 18 V at 1128 µs): an inverse map must not assume strict monotonicity.
    for volts in (10.0, 12.0, 14.0, 16.0, 18.0, 20.0):
        thrust = t200.thrust_n(np.arange(1100, 1901, 4.0), volts)
        assert np.all(np.diff(thrust) >= -0.15)
        assert thrust[0] < 0 < thrust[-1]


def test_current_follows_the_table_at_steady_thrust(t200):
    assert t200.current_for_thrust_a(t200.max_forward_n(16.0), 16.0) == pytest.approx(23.83, abs=0.01)
    assert t200.current_for_thrust_a(t200.thrust_n(1100, 16.0), 16.0) == pytest.approx(24.30, abs=0.01)
    assert t200.current_for_thrust_a(0.0, 16.0) == 0.0
    # a mid command: current at the thrust of 1700 µs equals the table current at 1700 µs
    f = t200.thrust_n(1700, 16.0)
    assert t200.current_for_thrust_a(f, 16.0) == pytest.approx(t200.current_a(1700, 16.0), rel=1e-6)
