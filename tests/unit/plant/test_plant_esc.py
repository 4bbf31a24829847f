"""The plant behind its ESCs: dead time, first-order lag, saturation, current, determinism."""
import numpy as np
import pytest

import sim
from sim.t200 import G0


@pytest.fixture
def plant(ruvifist):
    deep = sim.rest_state()
    deep[2] = 50.0  # well under the surface (tests/unit/plant/test_surface.py covers it)
    return sim.Plant(ruvifist, x0=deep, dt=0.01)


def test_thrust_starts_after_the_dead_time_and_follows_a_first_order_lag(plant, ruvifist):
    dead, tau = ruvifist.dead_time_s, ruvifist.time_constant_s
    plant.set_pwm([1900] * 8)
    plant.step(int(round(dead / plant.dt)))
    assert np.all(plant.thrust_n == 0.0)  # nothing reaches the propeller during the dead time
    plant.step(int(round(tau / plant.dt)))
    f_ss = ruvifist.t200.max_forward_n(16.0)
    assert plant.thrust_n == pytest.approx(np.full(8, f_ss * (1 - np.exp(-1))), rel=1e-6)
    plant.step(300)
    assert plant.thrust_n == pytest.approx(np.full(8, 5.245 * G0), rel=1e-6)
    assert plant.current_a == pytest.approx(np.full(8, 23.83), abs=0.01)


def test_commands_saturate_and_nan_is_refused(plant):
    plant.set_pwm([2500, 900, 1500, 1500, 1500, 1500, 1500, 1500])
    assert list(plant.pwm_us[:2]) == [1900.0, 1100.0]
    with pytest.raises(ValueError, match=r"thruster\(s\) \[3\] is not a number"):
        plant.set_pwm([1500, 1500, float("nan"), 1500, 1500, 1500, 1500, 1500])
    assert plant.pwm_us[2] == 1500.0  # previous good command kept
    with pytest.raises(ValueError, match="expected 8 ESC commands"):
        plant.set_pwm([1500] * 6)


def test_neutral_pwm_leaves_only_buoyancy(plant, ruvifist):
    plant.step(500)
    assert np.all(plant.thrust_n == 0.0)
    assert plant.x[9] == pytest.approx(-0.0161, abs=1e-4)  # rising at the terminal speed
    assert plant.t == pytest.approx(5.0)


def test_surge_command_moves_forward_with_thrusters_3_and_4_reversed(plant):
    plant.set_pwm([1700, 1700, 1300, 1300, 1500, 1500, 1500, 1500])
    plant.step(1000)
    assert plant.x[7] > 0.3 and plant.x[0] > 2.0
    assert abs(plant.x[12]) < 1e-6  # ~no yaw: forward and reverse thrust differ, but symmetrically


def test_two_plants_fed_the_same_commands_are_bit_identical(ruvifist):
    a, b = sim.Plant(ruvifist), sim.Plant(ruvifist)
    rng = np.random.default_rng(1)
    for _ in range(200):
        cmd = rng.uniform(1100, 1900, 8)
        a.set_pwm(cmd)
        b.set_pwm(cmd)
        a.step(3)
        b.step(3)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.thrust_n, b.thrust_n)


def test_supply_voltage_scales_thrust(ruvifist):
    low, high = sim.Plant(ruvifist), sim.Plant(ruvifist)
    low.set_voltage(12.0)
    for p in (low, high):
        p.set_pwm([1900] * 8)
        p.step(300)
    assert low.thrust_n[0] / G0 == pytest.approx(3.714, abs=1e-3)
    assert high.thrust_n[0] / G0 == pytest.approx(5.245, abs=1e-3)
    with pytest.raises(ValueError, match="outside the T200 table"):
        low.set_voltage(30.0)


def test_current_is_applied_and_changeable(plant, neutral):
    p = sim.Plant(neutral)
    p.current_ned = (0.0, 0.2, 0.0)
    p.step(6000)
    assert p.x[1] > 8.0  # carried east
    with pytest.raises(ValueError, match="3 finite numbers"):
        p.current_ned = (0.0, float("nan"), 0.0)


def test_divergence_raises_and_keeps_the_last_good_state(ruvifist):
    x0 = sim.rest_state()
    x0[9] = 1e9
    p = sim.Plant(ruvifist, x0=x0)
    with pytest.raises(sim.SimulationDiverged, match="last good"):
        p.step(5)
    assert np.all(np.isfinite(p.x)) and p.x[9] == 1e9 and p.t == 0.0


def test_body_acceleration_matches_finite_difference(plant):
    plant.set_pwm([1800, 1600, 1400, 1200, 1650, 1550, 1450, 1350])
    plant.step(100)
    a = plant.nu_dot
    v0 = plant.x[7:13].copy()
    plant.step(1)
    v1 = plant.x[7:13].copy()
    plant.step(1)
    # centred difference around the middle state is close to its acceleration
    assert np.allclose((plant.x[7:13] - v0) / 0.02, a, rtol=0.05, atol=1e-3) or \
        np.allclose((v1 - v0) / 0.01, a, rtol=0.05, atol=1e-3)
