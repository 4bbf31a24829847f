"""Quaternion kinematics against scipy's rotations and the algebra they must satisfy."""
import numpy as np
from hypothesis import given, strategies as st
from scipy.spatial.transform import Rotation

from sim.kinematics import euler_from_quat, quat_from_euler, quat_rate_matrix, rotation, smtrx

finite = st.floats(-1.0, 1.0, allow_nan=False)
quats = st.tuples(finite, finite, finite, finite).map(np.array).filter(
    lambda q: np.linalg.norm(q) > 0.1).map(lambda q: q / np.linalg.norm(q))
vec3 = st.tuples(*(st.floats(-5, 5, allow_nan=False),) * 3).map(np.array)


@given(quats)
def test_rotation_is_orthonormal_with_det_one(q):
    R = rotation(q)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0, atol=1e-12)


@given(quats)
def test_rotation_matches_scipy_body_to_ned(q):
    # scipy stores quaternions scalar last; from_quat(...).as_matrix() rotates body into world.
    expected = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()
    assert np.allclose(rotation(q), expected, atol=1e-12)


@given(quats, vec3)
def test_quaternion_rate_preserves_norm_and_matches_quaternion_product(q, w):
    qdot = quat_rate_matrix(q) @ w
    assert abs(q @ qdot) < 1e-12  # d/dt |q|^2 = 2 q·q̇ = 0
    # q̇ = ½ q ⊗ [0, ω] (Hamilton product)
    eta, eps = q[0], q[1:]
    expected = 0.5 * np.concatenate([[-eps @ w], eta * w + np.cross(eps, w)])
    assert np.allclose(qdot, expected, atol=1e-12)


@given(vec3, vec3)
def test_skew_matrix_is_cross_product(a, b):
    assert np.allclose(smtrx(a) @ b, np.cross(a, b))
    assert np.allclose(smtrx(a), -smtrx(a).T)


@given(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))
def test_euler_round_trip_and_scipy_zyx(phi, theta, psi):
    q = quat_from_euler(phi, theta, psi)
    assert np.isclose(np.linalg.norm(q), 1.0)
    expected = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()
    assert np.allclose(rotation(q), expected, atol=1e-12)
    assert np.allclose(euler_from_quat(q), (phi, theta, psi), atol=1e-7)


def test_nose_of_a_yawed_vehicle_points_along_heading():
    # ṗ = R v: a body-x velocity of a vehicle yawed by ψ moves it along (cos ψ, sin ψ) in NED
    psi = 0.7
    R = rotation(quat_from_euler(0.0, 0.0, psi))
    assert np.allclose(R @ np.array([1.0, 0, 0]), [np.cos(psi), np.sin(psi), 0.0])
