"""The 6-DOF model against analytic cases and the invariants of Fossen's equations."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import sim
from sim import dynamics
from sim.kinematics import euler_from_quat, quat_from_euler, rotation



#: Deep enough that the free surface (tests/unit/plant/test_surface.py) plays no part: the ch. 2 model.
DEEP = 50.0


def state(pos=(0, 0, DEEP), q=(1, 0, 0, 0), nu=(0, 0, 0, 0, 0, 0)):
    return np.array([*pos, *q, *nu], dtype=float)

SURGE = np.array([20.0, 20.0, -20.0, -20.0, 0, 0, 0, 0])  # 80 N of X, no yaw moment


def kinetic_energy(vehicle, x):
    nu = x[7:13]
    return 0.5 * nu @ vehicle.M @ nu


def test_steady_surge_speed_is_root_of_damping_balance(ruvifist):
    # X = |Xu| u + |Xu|u|| u^2 with X = 80 N (EQUATIONS reference numbers)
    u_expected = max(np.roots([130.76, 13.1, -80.0]).real)
    rows = sim.simulate(state(), SURGE, t_end=80.0, sample_dt=5.0)
    assert rows[-1, 7] == pytest.approx(u_expected, abs=1e-4)
    assert np.allclose(rows[-1, [8, 10, 11, 12]], 0.0, atol=1e-12)  # no sway, roll, pitch, yaw


def test_free_rise_at_terminal_heave_speed_from_net_buoyancy(ruvifist):
    net = ruvifist.B - ruvifist.W  # 12.2 N upward
    w_expected = -max(np.roots([6537.9, 653.8, -net]).real)  # up is negative z
    rows = sim.simulate(state(), np.zeros(8), t_end=5.0, sample_dt=1.0)
    assert w_expected == pytest.approx(-0.0161, abs=1e-4)
    assert rows[-1, 9] == pytest.approx(w_expected, abs=1e-6)
    assert rows[-1, 2] < rows[0, 2]  # it has risen


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-0.8, 0.8), min_size=6, max_size=6),
       st.tuples(st.floats(-1, 1), st.floats(-0.6, 0.6), st.floats(-3, 3)))
def test_kinetic_energy_never_increases_without_thrust_current_or_net_buoyancy(neutral, nu, euler):
    x0 = state(q=quat_from_euler(*euler), nu=nu)
    rows = sim.simulate(x0, np.zeros(8), t_end=4.0, sample_dt=0.05, vehicle=neutral)
    energy = np.array([kinetic_energy(neutral, r) for r in rows])
    assert np.all(np.diff(energy) <= 1e-12 * max(1.0, energy[0]))
    assert energy[-1] < energy[0] or energy[0] == 0.0


def test_quaternion_stays_unit_over_a_long_tumbling_run(ruvifist):
    thrust = np.array([30.0, -10.0, 5.0, -25.0, 20.0, -15.0, 10.0, -5.0])
    rows = sim.simulate(state(nu=(0.3, 0, 0, 0.5, 0.4, 0.8)), thrust, t_end=600.0, sample_dt=0.5)
    norms = np.linalg.norm(rows[:, 3:7], axis=1)
    assert np.max(np.abs(norms - 1.0)) < 1e-9
    assert np.ptp(rows[:, 3]) > 0.5  # it really did rotate


def test_drift_converges_to_the_current(neutral):
    current = np.array([0.2, -0.1, 0.05])
    x0 = state(q=quat_from_euler(0.0, 0.0, 1.0))
    rows = sim.simulate(x0, np.zeros(8), current_ned=current, t_end=120.0, sample_dt=1.0, vehicle=neutral)
    x = rows[-1]
    ned_velocity = rotation(x[3:7]) @ x[7:10]
    assert np.allclose(ned_velocity, current, atol=1e-4)
    assert np.allclose(x[10:13], 0.0, atol=1e-9)


def test_current_changes_nothing_relative_to_the_water(neutral):
    # Galilean check: with the current, motion relative to the moving water is the same motion.
    current = np.array([0.3, 0.2, 0.0])
    thrust = np.array([15.0, 5.0, -15.0, -5.0, 0, 0, 0, 0])  # surge and a turn
    x0_still = state()
    x0_moving = state(nu=(*current, 0, 0, 0))  # starting at rest in the water
    still = sim.simulate(x0_still, thrust, t_end=10.0, sample_dt=10.0, vehicle=neutral)
    moving = sim.simulate(x0_moving, thrust, current_ned=current, t_end=10.0, sample_dt=10.0, vehicle=neutral)
    assert np.allclose(moving[-1, :3] - current * 10.0, still[-1, :3], atol=1e-3)
    assert np.allclose(moving[-1, 3:7], still[-1, 3:7], atol=1e-6)


def test_yaw_turns_are_mirror_images(ruvifist):
    left = np.array([10.0, 25.0, -25.0, -10.0, 0, 0, 0, 0])  # N = -12 N m
    right = np.array([25.0, 10.0, -10.0, -25.0, 0, 0, 0, 0])  # N = +12 N m
    a = sim.simulate(state(), left, t_end=20.0)
    b = sim.simulate(state(), right, t_end=20.0)
    assert np.allclose(a[:, 0], b[:, 0], atol=1e-12)  # same northing
    assert np.allclose(a[:, 1], -b[:, 1], atol=1e-12)  # mirrored easting
    assert np.allclose(a[:, 12], -b[:, 12], atol=1e-12)  # opposite yaw rate
    assert np.allclose(a[:, 8], -b[:, 8], atol=1e-12)  # opposite sway (Coriolis m u r)
    assert abs(a[-1, 1]) > 1.0


def test_rk4_is_fourth_order(neutral):
    x0 = state(nu=(0.4, 0.0, 0.1, 0.1, 0.05, 0.3))
    thrust = np.array([20.0, 10.0, -5.0, -15.0, 4.0, -2.0, 3.0, 1.0])
    run = lambda dt: sim.simulate(x0, thrust, t_end=2.0, sample_dt=2.0, dt=dt, vehicle=neutral)[-1]
    reference = run(0.000625)
    e1 = np.linalg.norm(run(0.01) - reference)
    e2 = np.linalg.norm(run(0.005) - reference)
    assert 14.0 < e1 / e2 < 19.0  # 2^4 = 16


def test_a_hard_pitch_kick_is_sub_stepped_not_nan(ruvifist):
    # RK4 at 0.01 s alone diverges above ~1.15 rad/s of pitch rate; 8 rad/s must still be right.
    x0 = state(nu=(0, 0, 0, 0, 8.0, 0))
    coarse = sim.simulate(x0, np.zeros(8), t_end=1.0, sample_dt=0.01, dt=0.01)
    fine = sim.simulate(x0, np.zeros(8), t_end=1.0, sample_dt=0.01, dt=0.0002)
    assert np.all(np.isfinite(coarse))
    assert np.allclose(coarse, fine, atol=1e-4)


def test_an_unphysical_state_raises_instead_of_returning_nan():
    with pytest.raises(sim.SimulationDiverged, match="sub-steps per step"):
        sim.simulate(state(nu=(0, 0, 1e9, 0, 0, 0)), np.zeros(8), t_end=1.0)


def test_rise_along_the_nose_when_pitched_up_vertical(ruvifist):
    # At θ = 90° buoyancy acts along body x (low damping): faster rise than level (EQUATIONS notes)
    x0 = state(q=quat_from_euler(0.0, np.pi / 2 - 1e-6, 0.0))
    rows = sim.simulate(x0, np.zeros(8), t_end=20.0)
    level = sim.simulate(state(), np.zeros(8), t_end=20.0)
    assert rows[-1, 2] - DEEP < 10 * (level[-1, 2] - DEEP) < 0


# ---------------------------------------------------------------- terms of the model
vec = lambda n, lo=-1.0, hi=1.0: st.lists(st.floats(lo, hi), min_size=n, max_size=n).map(np.array)


@given(vec(6), vec(3, -0.2, 0.2))
def test_coriolis_matrices_do_no_work(nu, r_g):
    I_o = np.array([[4.0, -0.1, 0.2], [-0.1, 20.0, 0.3], [0.2, 0.3, 23.0]])
    M_A = np.diag([0.5, 2.0, 3.0, 0.1, 0.4, 0.6])
    C_RB = dynamics.coriolis_rigid_body(nu, 90.0, r_g, I_o)
    C_A = dynamics.coriolis_added_mass(nu, M_A)
    assert np.allclose(C_RB, -C_RB.T)
    assert np.allclose(C_A, -C_A.T)  # the thesis text says C_A = C_Aᵀ; skew is right


@given(vec(6), vec(3, -0.2, 0.2))
def test_rigid_body_coriolis_equals_newton_euler(nu, r_g):
    m, I_o = 90.0, np.diag([3.85, 20.95, 23.51])
    v, w = nu[:3], nu[3:]
    newton_euler = np.concatenate([m * np.cross(w, v) + m * np.cross(w, np.cross(w, r_g)),
                                   np.cross(w, I_o @ w) + m * np.cross(r_g, np.cross(w, v))])
    assert np.allclose(dynamics.coriolis_rigid_body(nu, m, I_o=I_o, r_g=r_g) @ nu, newton_euler)


@given(st.floats(-3, 3), st.floats(-1.5, 1.5), st.floats(-3, 3), vec(3, -0.1, 0.1), vec(3, -0.1, 0.1))
def test_restoring_forces_match_fossen_euler_angle_form(phi, theta, psi, r_g, r_b):
    W, B = 882.9, 895.1
    (xg, yg, zg), (xb, yb, zb) = r_g, r_b
    s, c = np.sin, np.cos
    expected = np.array([  # Fossen (2021) (4.6), Euler angles
        (W - B) * s(theta),
        -(W - B) * c(theta) * s(phi),
        -(W - B) * c(theta) * c(phi),
        -(yg * W - yb * B) * c(theta) * c(phi) + (zg * W - zb * B) * c(theta) * s(phi),
        (zg * W - zb * B) * s(theta) + (xg * W - xb * B) * c(theta) * c(phi),
        -(xg * W - xb * B) * c(theta) * s(phi) - (yg * W - yb * B) * s(theta),
    ])
    R = rotation(quat_from_euler(phi, theta, psi))
    assert np.allclose(dynamics.restoring(R, W, B, r_g, r_b), expected, atol=1e-9)


def test_a_low_centre_of_gravity_rights_the_vehicle(ruvifist):
    # z_G = 5 cm below CO: pitch restoring 44 N m/rad against 418 N m s/rad: τ ≈ 9.5 s
    stable = ruvifist.with_changes(r_g=np.array([0.0, 0.0, 0.05]), B=ruvifist.W)
    x0 = state(q=quat_from_euler(0.4, 0.2, 0.0))
    rows = sim.simulate(x0, np.zeros(8), t_end=120.0, vehicle=stable)
    phi, theta, _ = euler_from_quat(rows[-1, 3:7])
    assert abs(phi) < 1e-3 and abs(theta) < 1e-3
    flat = sim.simulate(x0, np.zeros(8), t_end=120.0, vehicle=ruvifist.with_changes(B=ruvifist.W))
    assert np.allclose(flat[-1, 3:7], x0[3:7], atol=1e-9)  # r_G = r_B = 0: neutrally stable


def test_simulate_returns_rows_at_each_sample_time():
    rows = sim.simulate(state(), np.zeros(8), t_end=3.0, sample_dt=0.5)
    assert rows.shape == (7, 13)
    assert np.array_equal(rows[0], state())
    with pytest.raises(ValueError, match="whole number of steps"):
        sim.simulate(state(), np.zeros(8), t_end=1.0, sample_dt=0.015)
    with pytest.raises(ValueError, match="thrust_n"):
        sim.simulate(state(), np.zeros(7))
