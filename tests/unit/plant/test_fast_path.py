"""The compiled kernels agree with the readable reference on random states."""
import numpy as np
from hypothesis import given, settings, strategies as st

from sim import dynamics, fast, integrator

floats = lambda lo, hi: st.floats(lo, hi, allow_nan=False)
vecs = lambda n, lo, hi: st.lists(floats(lo, hi), min_size=n, max_size=n).map(np.array)


def general_vehicle(ruvifist):
    """RUVIFIST with every term switched on: off-centre CG/CB, products of inertia, full M_A."""
    M_A = np.diag([3.0, 5.0, 8.0, 0.4, 1.2, 1.5])
    M_A[0, 4] = M_A[4, 0] = 0.3
    M_A[1, 5] = M_A[5, 1] = -0.2
    I_o = np.array([[3.85, -0.05, 0.1], [-0.05, 20.95, 0.2], [0.1, 0.2, 23.51]])
    return ruvifist.with_changes(r_g=np.array([0.01, -0.02, 0.03]), r_b=np.array([-0.01, 0.0, -0.02]),
                                 M_A=M_A, I_o=I_o)


@settings(max_examples=200, deadline=None)
@given(vecs(4, -1, 1).filter(lambda q: np.linalg.norm(q) > 0.1), vecs(6, -2, 2), vecs(8, -40, 50),
       vecs(3, -0.5, 0.5), vecs(3, -5, 5))
def test_compiled_derivative_equals_reference(ruvifist, q, nu, forces, current, pos):
    vehicle = general_vehicle(ruvifist)
    x = np.concatenate([pos, q / np.linalg.norm(q), nu])
    expected = dynamics.derivative(x, forces, vehicle, current)
    full = np.concatenate([x, forces])
    out = np.zeros(fast.WORK_COLS)
    fast.derivative(full, np.zeros(8), fast.pack(vehicle, current, lag=False), out)
    assert np.allclose(out[:13], expected, rtol=1e-11, atol=1e-11)


@settings(max_examples=50, deadline=None)
@given(vecs(6, -3, 3), vecs(8, -40, 50), vecs(3, -0.5, 0.5))
def test_compiled_step_equals_reference_step_including_sub_steps(ruvifist, nu, forces, current):
    vehicle = general_vehicle(ruvifist)
    x = np.concatenate([[0, 0, 0, 1.0, 0, 0, 0], nu])
    expected = integrator.reference_step(x.copy(), forces, vehicle, current, 0.01)
    full = np.concatenate([x, forces])
    assert fast.direct_steps(full, fast.pack(vehicle, current, lag=False), 0.01, 1, fast.new_work()) == 0
    assert np.allclose(full[:13], expected, rtol=1e-10, atol=1e-12)


def test_batch_mode_equals_single_vehicle_steps(ruvifist):
    rng = np.random.default_rng(7)
    n = 16
    X = np.zeros((n, fast.N_FULL))
    X[:, 3] = 1.0
    X[:, 7:13] = rng.uniform(-0.5, 0.5, (n, 6))
    PWM = rng.uniform(1100, 1900, (n, 8))
    P = np.stack([fast.pack(ruvifist, rng.uniform(-0.3, 0.3, 3)) for _ in range(n)])
    grid = np.ascontiguousarray(ruvifist.t200.at_voltage(16.0)[0])
    singles = X.copy()
    assert fast.batch_steps(X, PWM, grid, P, 0.01, 50) == 0
    work = fast.new_work()
    for k in range(n):
        F_ss = np.zeros(8)
        fast.steady_thrust(PWM[k], grid, F_ss)
        for _ in range(50):
            fast.step(singles[k], F_ss, P[k], 0.01, work)
    assert np.array_equal(X, singles)  # bit-identical: same kernel, deterministic
