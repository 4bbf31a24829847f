"""Allocation tau -> 8 forces (2.51)-(2.55) and force -> PWM (inverse of the T200 table)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from ruvifist_hil.control.allocation import PRIORITY_WEIGHT, Allocator, PwmMap, read_t200_csv

LO, HI = -4.069 * 9.80665, 5.245 * 9.80665  # 16 V limits of the table, N


@pytest.fixture(scope="module")
def bounded(tcm):
    return Allocator(tcm, LO, HI, "bounded")


def reference(tcm, tau):
    """lsq_linear with priority weights on the moment rows: the slow, general reference."""
    w = np.array([1.0, 1.0, 1.0, PRIORITY_WEIGHT, PRIORITY_WEIGHT, PRIORITY_WEIGHT])
    return lsq_linear(w[:, None] * tcm, w * tau, bounds=(LO, HI), tol=1e-12,
                      lsmr_tol="auto").x


def test_pinv_of_singular_tcm_solves_achievable_tau(tcm):
    # T T^T = diag(4, 0, 4, 0.18, 1.28, 0.64): (2.54) is singular, the SVD pinv is not.
    assert np.allclose(tcm @ tcm.T, np.diag([4, 0, 4, 0.18, 1.28, 0.64]))
    alloc = Allocator(tcm, LO, HI, "pinv")
    tau = np.array([20.0, 0.0, 12.2, 1.0, -2.0, 3.0])
    f = alloc.forces(tau)
    assert np.allclose(tcm @ f, tau, atol=1e-12)
    # hand-computed min-norm: F1 = X/4 + N/1.6, F5 = Z/4 - K/0.6, F7 = Z/4 - M/1.6
    assert f[0] == pytest.approx(20 / 4 + 3 / 1.6)
    assert f[4] == pytest.approx(12.2 / 4 - 1 / 0.6)
    assert f[6] == pytest.approx(12.2 / 4 + 2 / 1.6)


def test_bounded_equals_pinv_inside_the_limits(tcm, bounded):
    rng = np.random.default_rng(1)
    for _ in range(200):
        tau = rng.uniform(-1, 1, 6) * [60, 0, 60, 5, 10, 20]
        f_pinv = np.linalg.pinv(tcm) @ tau
        if LO <= f_pinv.min() and f_pinv.max() <= HI:
            assert np.allclose(bounded.forces(tau), f_pinv, atol=1e-9)


def test_bounded_delivers_every_achievable_tau_within_limits(tcm, bounded):
    rng = np.random.default_rng(2)
    for _ in range(300):
        f_true = rng.uniform(LO, HI, 8)
        tau = tcm @ f_true  # achievable by construction
        f = bounded.forces(tau)
        assert np.all(f >= LO - 1e-9) and np.all(f <= HI + 1e-9)
        assert np.allclose(tcm @ f, tau, atol=1e-9)


def test_bounded_matches_lsq_linear_when_saturated(tcm, bounded):
    rng = np.random.default_rng(3)
    for _ in range(100):
        tau = rng.uniform(-1, 1, 6) * [400, 0, 400, 40, 120, 120]
        f = bounded.forces(tau)
        ref = reference(tcm, tau)
        assert np.all(f >= LO - 1e-9) and np.all(f <= HI + 1e-9)
        # same delivered tau (lexicographic vs weight 1e3: agree to well under a newton)
        assert np.allclose(tcm @ f, tcm @ ref, atol=0.5)


def test_saturation_keeps_yaw_before_surge(tcm, bounded):
    # full surge and half of the yaw capacity: pinv + clipping loses yaw, bounded keeps it
    n_max = 0.4 * 2 * (HI - LO)
    tau = np.array([300.0, 0, 0, 0, 0, 0.5 * n_max])
    f = bounded.forces(tau)
    delivered = tcm @ f
    assert delivered[5] == pytest.approx(0.5 * n_max)
    assert delivered[0] == pytest.approx(2 * (HI - LO) - 0.5 * n_max / 0.4)
    clipped = Allocator(tcm, LO, HI, "pinv").forces(tau)
    assert (tcm @ clipped)[5] < 0.9 * 0.5 * n_max


def test_bounded_uses_the_whole_surge_capacity(tcm, bounded):
    # pinv gives each thruster X/4, so the reverse-running 3 and 4 clip first (39.9 < 51.4 N):
    # it delivers at most 4 x 39.9 N ahead; bounded shifts load to 1 and 2 and delivers 2 (hi - lo)
    tau = np.array([1000.0, 0, 0, 0, 0, 0])
    assert (tcm @ bounded.forces(tau))[0] == pytest.approx(2 * (HI - LO))
    assert (tcm @ Allocator(tcm, LO, HI, "pinv").forces(tau))[0] == pytest.approx(
        2 * HI - 2 * LO)  # pinv clips to the same corner here...
    tau = np.array([170.0, 0, 0, 0, 0, 0])  # ...but not for a demand that is achievable
    assert (tcm @ bounded.forces(tau))[0] == pytest.approx(170.0)
    assert (tcm @ Allocator(tcm, LO, HI, "pinv").forces(tau))[0] == pytest.approx(
        2 * 42.5 - 2 * LO)  # 3 and 4 clipped at -39.9 N: 165 N of the 170 N asked


def test_saturation_keeps_roll_pitch_before_heave(tcm, bounded):
    tau = np.array([0, 0, 500.0, 10.0, -30.0, 0])
    delivered = tcm @ bounded.forces(tau)
    assert delivered[3] == pytest.approx(10.0)
    assert delivered[4] == pytest.approx(-30.0)
    assert delivered[2] < 500.0
    assert delivered[2] == pytest.approx(
        (2 * HI - 10 / 0.3) + (2 * HI - 30 / 0.8))


def test_other_tcm_falls_back_to_lsq_linear(tcm):
    other = tcm.copy()
    other[1, 0] = 0.1  # thruster 1 toed in: no longer the RUVIFIST layout
    alloc = Allocator(other, LO, HI)
    assert alloc.arms is None
    tau = np.array([10.0, 0.5, 5.0, 0.0, 0.0, 1.0])
    assert np.allclose(other @ alloc.forces(tau), tau, atol=1e-6)


def test_allocator_rejects_bad_arguments(tcm):
    with pytest.raises(ValueError, match="method"):
        Allocator(tcm, LO, HI, "magic")
    with pytest.raises(ValueError, match="f_min < 0 < f_max"):
        Allocator(tcm, 1.0, HI)
    with pytest.raises(ValueError, match="6x8"):
        Allocator(tcm[:, :4], LO, HI)


def test_pwm_published_points(pwm_map_16v):
    m = pwm_map_16v
    assert m.f_max_n == pytest.approx(5.245 * 9.80665)
    assert m.f_min_n == pytest.approx(-4.069 * 9.80665, abs=0.01)
    assert m.deadband_us == (1472.0, 1528.0)
    assert m.pwm([0.0])[0] == 1500.0
    assert m.pwm([m.f_max_n, 1e3])[0] == 1900.0 and m.pwm([1e3])[0] == 1900.0
    assert m.pwm([m.f_min_n])[0] == 1100.0
    # 0.0408 kgf is the first non-zero forward point (1532 µs)
    assert m.pwm([0.0408 * 9.80665])[0] == pytest.approx(1532.0)
    # tiny forces land just outside the zero band, never inside it
    assert 1528.0 < m.pwm([1e-3])[0] < 1532.0
    assert 1468.0 < m.pwm([-1e-3])[0] < 1472.0


@pytest.mark.parametrize("voltage_v", [12.0, 16.0, 20.0])
def test_pwm_round_trip_through_the_table(voltage_v):
    volts, pwm, thrust = read_t200_csv()
    curve = thrust[list(volts).index(voltage_v)]
    m = PwmMap(pwm, curve)
    forces = np.linspace(m.f_min_n, m.f_max_n, 997)
    back = np.interp(m.pwm(forces), pwm, curve)  # the table read forwards (bilinear at fixed V)
    assert np.allclose(back, forces, atol=1e-9)
    # monotone: more force never means less PWM
    assert np.all(np.diff(m.pwm(forces)) >= 0)


def test_pwm_map_at_12v_skips_the_non_monotone_end():
    m = PwmMap.from_csv(12.0)
    assert m.f_min_n == pytest.approx(-2.9166 * 9.80665)
    assert m.pwm([m.f_min_n])[0] == 1104.0


def test_pwm_map_between_sheets_interpolates_voltage():
    m15 = PwmMap.from_csv(15.0)
    assert m15.f_max_n == pytest.approx(0.5 * (4.524 + 5.245) * 9.80665, abs=0.01)
    with pytest.raises(ValueError, match="outside"):
        PwmMap.from_csv(24.0)


def test_shipped_vehicle_uses_the_closed_form(tcm):
    import sim

    vehicle = sim.load_vehicle()
    assert np.array_equal(vehicle.tcm, tcm)
    alloc = Allocator(vehicle.tcm, vehicle.t200.max_reverse_n(vehicle.voltage_v),
                      vehicle.t200.max_forward_n(vehicle.voltage_v))
    assert alloc.arms == (0.4, 0.3, 0.8)
    m = PwmMap.from_t200(vehicle.t200, vehicle.voltage_v)
    assert (m.f_min_n, m.f_max_n) == pytest.approx((alloc.f_min_n, alloc.f_max_n))


# property checks over the whole achievable set and beyond it
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_force = st.floats(LO, HI, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(st.lists(_force, min_size=8, max_size=8))
def test_property_achievable_tau_is_delivered_exactly(tcm, forces):
    tau = tcm @ np.array(forces)
    f = Allocator(tcm, LO, HI).forces(tau)
    assert np.all(f >= LO - 1e-9) and np.all(f <= HI + 1e-9)
    assert np.allclose(tcm @ f, tau, atol=1e-8)
    # least norm among the exact solutions: never more than the forces that made tau
    assert f @ f <= np.dot(forces, forces) + 1e-6


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=6, max_size=6))
def test_property_any_tau_respects_limits_and_priorities(tcm, tau):
    tau = np.array(tau)
    f = Allocator(tcm, LO, HI).forces(tau)
    assert np.all(f >= LO - 1e-9) and np.all(f <= HI + 1e-9)
    delivered = tcm @ f
    span = HI - LO
    # the priority moments are delivered as far as each one's own range allows
    assert delivered[5] == pytest.approx(np.clip(tau[5], -0.8 * span, 0.8 * span), abs=1e-8)
    assert delivered[3] == pytest.approx(np.clip(tau[3], -0.3 * span, 0.3 * span), abs=1e-8)
    assert delivered[4] == pytest.approx(np.clip(tau[4], -0.8 * span, 0.8 * span), abs=1e-8)


_VOLTS, _PWM, _THRUST = read_t200_csv()


@settings(max_examples=300, deadline=None)
@given(st.floats(-39.9, 51.4, allow_nan=False))
def test_property_pwm_inverse_round_trip(pwm_map_16v, force):
    curve = _THRUST[list(_VOLTS).index(16.0)]
    back = np.interp(pwm_map_16v.pwm([force])[0], _PWM, curve)
    assert back == pytest.approx(force, abs=1e-9)
