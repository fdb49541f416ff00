"""Object Newton-Euler terms: skew symmetry, regressor and agreement with Pinocchio."""

import numpy as np
import pinocchio as pin
import pytest

from coopmanip.conventions import skew
from coopmanip.models.object import (
    GRAVITY_W,
    RigidObject,
    box,
    object_coriolis_matrix,
    object_gravity,
    object_mass_matrix,
    object_regressor,
)


def random_object(rng, offset=True):
    # A rotated box of random size: physical by construction.
    b = box(tuple(rng.uniform(0.05, 0.5, 3)), rng.uniform(0.5, 3.0))
    R = pin.exp3(rng.normal(size=3))
    return RigidObject(b.mass, R @ b.inertia @ R.T, rng.normal(size=3) * 0.05 if offset else np.zeros(3))


def test_box_inertia():
    b = box((0.4, 0.2, 0.1), 3.0)
    assert np.allclose(np.diag(b.inertia), 3.0 / 12 * np.array([0.05, 0.17, 0.2]))
    th = b.parameters()
    assert th[0] == 3.0 and np.allclose(th[1:4], 0)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_bad_mass_refused(bad):
    with pytest.raises(ValueError, match="mass"):
        box((0.1, 0.1, 0.1), bad)


def test_unphysical_inertia_refused():
    with pytest.raises(ValueError, match="inertia"):
        RigidObject(1.0, np.diag([1.0, 1.0, 3.0]))


def test_mass_matrix_and_skew_symmetry(rng):
    worst = 0.0
    for _ in range(20):
        th = random_object(rng).parameters()
        R = pin.exp3(rng.normal(size=3))
        v = rng.normal(size=6)
        M = object_mass_matrix(th, R)
        assert np.allclose(M, M.T) and np.linalg.eigvalsh(M)[0] > 0
        h = 1e-6
        w = v[3:]
        Md = (object_mass_matrix(th, pin.exp3(w * h) @ R) - object_mass_matrix(th, pin.exp3(-w * h) @ R)) / (2 * h)
        N = Md - 2 * object_coriolis_matrix(th, R, v)
        worst = max(worst, np.abs(N + N.T).max())
    assert worst < 1e-8


def test_newton_euler_matches_pinocchio_free_flyer(rng):
    """Two algorithms: our world-frame terms against RNEA on a free-flyer body."""
    for _ in range(20):
        obj = random_object(rng)
        model = pin.Model()
        jid = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "ff")
        model.appendBodyToJoint(jid, obj.spatial_inertia(), pin.SE3.Identity())
        data = model.createData()
        R, p = pin.exp3(rng.normal(size=3)), rng.normal(size=3)
        pdot, w, pdd, wd = (rng.normal(size=3) for _ in range(4))
        q = pin.SE3ToXYZQUAT(pin.SE3(R, p))
        nu = np.concatenate((R.T @ pdot, R.T @ w))  # body twist
        nud = np.concatenate((R.T @ (pdd - np.cross(w, pdot)), R.T @ wd))
        tau = pin.rnea(model, data, q, nu, nud)
        wrench_W = np.concatenate((R @ tau[:3], R @ tau[3:]))
        th = obj.parameters()
        v, a = np.concatenate((pdot, w)), np.concatenate((pdd, wd))
        ours = object_mass_matrix(th, R) @ a + object_coriolis_matrix(th, R, v) @ v + object_gravity(th, R)
        assert np.allclose(ours, wrench_W, atol=1e-11)


def test_regressor(rng):
    for _ in range(20):
        th = random_object(rng).parameters()
        R = pin.exp3(rng.normal(size=3))
        v, vr, ar = rng.normal(size=6), rng.normal(size=6), rng.normal(size=6)
        Y = object_regressor(R, v, vr, ar)
        rhs = object_mass_matrix(th, R) @ ar + object_coriolis_matrix(th, R, v) @ vr + object_gravity(th, R)
        assert np.abs(Y @ th - rhs).max() < 1e-12


def test_centred_object_has_the_papers_terms(rng):
    obj = box((0.3, 0.2, 0.1), 1.5)
    R = pin.exp3(rng.normal(size=3))
    M = object_mass_matrix(obj.parameters(), R)
    assert np.allclose(M[:3, 3:], 0) and np.allclose(M[3:, 3:], R @ obj.inertia @ R.T)
    w = rng.normal(size=3)
    C = object_coriolis_matrix(obj.parameters(), R, np.concatenate((np.zeros(3), w)))
    assert np.allclose(C[3:, 3:], skew(w) @ R @ obj.inertia @ R.T)
    assert np.allclose(object_gravity(obj.parameters(), R), [0, 0, 1.5 * 9.81, 0, 0, 0])
    assert np.allclose(GRAVITY_W, [0, 0, -9.81])
