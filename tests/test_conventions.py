"""Quaternion algebra, rotation representations and the paper's J_O norms."""

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from coopmanip import conventions as cv


def rand_quat(rng):
    return cv.quat_normalize(rng.normal(size=4))


def test_quaternion_product_composes_rotations(rng):
    for _ in range(50):
        z1, z2, z3 = rand_quat(rng), rand_quat(rng), rand_quat(rng)
        R12 = cv.matrix_from_quat(cv.quat_product(z1, z2))
        assert np.allclose(R12, cv.matrix_from_quat(z1) @ cv.matrix_from_quat(z2), atol=1e-14)
        lhs = cv.quat_product(cv.quat_product(z1, z2), z3)
        assert np.allclose(lhs, cv.quat_product(z1, cv.quat_product(z2, z3)), atol=1e-15)
        ident = cv.quat_product(z1, cv.quat_conjugate(z1))
        assert np.allclose(ident, [1, 0, 0, 0], atol=1e-15)
        assert np.isclose(np.linalg.norm(cv.quat_product(z1, z2)), 1.0, atol=1e-15)


def test_E_is_an_isometry_and_gives_world_frame_rates(rng):
    for _ in range(20):
        z = rand_quat(rng)
        E = cv.quat_E(z)
        assert np.allclose(E.T @ E, np.eye(3), atol=1e-15)
        w = rng.normal(size=3)
        # R(t) = exp(S(w) t) R0 is a rotation with world-frame angular velocity w.
        h = 1e-6
        R0 = cv.matrix_from_quat(z)
        zp = cv.quat_from_matrix(pin.exp3(w * h) @ R0)
        zm = cv.quat_from_matrix(pin.exp3(-w * h) @ R0)
        zp, zm = (zp if zp @ z > 0 else -zp), (zm if zm @ z > 0 else -zm)
        zdot_fd = (zp - zm) / (2 * h)
        assert np.allclose(cv.quat_derivative(z, w), zdot_fd, atol=1e-9)
        assert np.allclose(2 * E.T @ cv.quat_derivative(z, w), w, atol=1e-14)


def test_quaternion_orders_at_the_boundary():
    # 90 deg about z: ours/MuJoCo [w, x, y, z], Pinocchio/SciPy [x, y, z, w].
    z = np.array([np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)])
    assert np.allclose(cv.quat_to_pin(z).coeffs(), [0, 0, np.sqrt(0.5), np.sqrt(0.5)])
    assert np.allclose(Rotation.from_quat(cv.quat_xyzw_from_wxyz(z)).as_rotvec(), [0, 0, np.pi / 2])
    assert np.allclose(cv.quat_from_pin(pin.Quaternion(pin.utils.rotate("z", np.pi / 2))), z)
    assert np.allclose(cv.quat_from_mujoco(cv.quat_to_mujoco(z)), z)
    assert np.allclose(cv.twist_lin_ang_from_ang_lin([1, 2, 3, 4, 5, 6]), [4, 5, 6, 1, 2, 3])


def Rx(a):
    return pin.utils.rotate("x", a)


def Ry(a):
    return pin.utils.rotate("y", a)


def Rz(a):
    return pin.utils.rotate("z", a)


def test_rpy_is_z_y_x_and_round_trips(rng):
    for _ in range(200):
        eta = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-1.5, 1.5), rng.uniform(-np.pi, np.pi)])
        R = cv.matrix_from_rpy(eta)
        assert np.allclose(R, Rz(eta[2]) @ Ry(eta[1]) @ Rx(eta[0]), atol=1e-14)
        assert np.allclose(cv.rpy_from_matrix(R), eta, atol=1e-12)
        z = cv.quat_from_rpy(eta)
        assert np.allclose(cv.rpy_from_quat(z), eta, atol=1e-12)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_rpy_round_trip_near_gimbal_lock(rng, sign):
    for off in (1e-3, 5e-4, 1e-5):
        for _ in range(20):
            eta = np.array([rng.uniform(-3, 3), sign * (np.pi / 2 - off), rng.uniform(-3, 3)])
            R = cv.matrix_from_rpy(eta)
            back = cv.rpy_from_matrix(R)
            # The matrix round trip is exact; the angles lose about eps/off.
            assert np.allclose(cv.matrix_from_rpy(back), R, atol=1e-13)
            assert np.allclose(back, eta, atol=1e-15 / off * 100)
    # Exactly at the lock only the matrix is defined; it must still round-trip.
    R = cv.matrix_from_rpy([0.3, sign * np.pi / 2, -0.2])
    assert np.allclose(cv.matrix_from_rpy(cv.rpy_from_matrix(R)), R, atol=1e-12)


def test_euler_rate_matrix_maps_rpy_rates_to_world_omega(rng):
    for _ in range(20):
        eta = np.array([rng.uniform(-3, 3), rng.uniform(-1.4, 1.4), rng.uniform(-3, 3)])
        deta = rng.normal(size=3)
        h = 1e-6
        Rd = (cv.matrix_from_rpy(eta + h * deta) - cv.matrix_from_rpy(eta - h * deta)) / (2 * h)
        W = Rd @ cv.matrix_from_rpy(eta).T
        omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
        assert np.allclose(cv.euler_rate_matrix(eta) @ deta, omega, atol=1e-8)


def test_paper_J_O_norms(rng):
    """||J_O|| = sqrt((|s|+1)/(1-s^2)), ||J_O^-1|| = sqrt(1+|s|) (the paper drops the abs; docs/conventions.md)."""
    for th in np.concatenate((rng.uniform(-1.5, 1.5, 50), [0.0, 1.2, -1.2])):
        eta = np.array([rng.uniform(-3, 3), th, rng.uniform(-3, 3)])
        J = cv.representation_jacobian(eta)
        s = abs(np.sin(th))
        assert np.isclose(np.linalg.norm(J, 2), np.sqrt((s + 1) / (1 - s * s)), rtol=1e-10)
        assert np.isclose(np.linalg.norm(np.linalg.inv(J), 2), np.sqrt(1 + s), rtol=1e-10)
    # The printed formula without |.| is wrong for negative pitch.
    J = cv.representation_jacobian(np.array([0.0, -1.0, 0.0]))
    assert not np.isclose(np.linalg.norm(np.linalg.inv(J), 2), np.sqrt(1 + np.sin(-1.0)))
    with pytest.raises(ValueError, match="representation singularity"):
        cv.representation_jacobian(np.array([0.0, np.pi / 2, 0.0]))


def test_wrap_angle():
    a = np.array([np.pi, -np.pi, 3 * np.pi, 0.0, -3.5, 7.0, np.pi + 1e-9])
    w = cv.wrap_angle(a)
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    assert np.isclose(w[1], np.pi)  # (-pi, pi]: -pi maps to +pi
    assert np.allclose(np.cos(w), np.cos(a)) and np.allclose(np.sin(w), np.sin(a))
    # The paper's desired roll -pi + 0.25 cos(0.5 t) (erratum 6, docs/conventions.md).
    e = cv.wrap_angle(-np.pi - (-np.pi + 0.25 * np.cos(0.3)))
    assert np.isclose(e, -0.25 * np.cos(0.3))
    assert np.isclose(cv.wrap_angle(np.pi - (-np.pi + 0.1)), -0.1)
