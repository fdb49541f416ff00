"""Grasp kinematics and load distributions (errata 1, 2 and 9, docs/conventions.md)."""

import numpy as np
import pinocchio as pin
import pytest

from coopmanip.conventions import skew
from coopmanip.models import arm as A
from coopmanip.models.chain import solve_chain_state
from coopmanip.models.grasp import (
    CentroidConditionError,
    Grasp,
    LoadDistribution,
    centroid_weights,
    check_centroid_condition,
    distribution_blocks,
    distribution_matrix,
    grasp_jacobian,
    grasp_matrix,
    internal_wrench_projector,
    object_pose_from_ee,
    object_twist_from_ee,
    satisfying_weights,
)


def random_grasp_set(rng, n):
    m = rng.uniform(0.3, 2.0, n)
    P = rng.normal(size=(n, 3)) * 0.3
    P -= (m[:, None] * P).sum(0) / m.sum()  # put the CoM at the weighted centroid
    Js = []
    for _ in range(n):
        B = rng.normal(size=(3, 3))
        Js.append(B @ B.T + 0.1 * np.eye(3))
    return m, Js, list(P)


@pytest.mark.parametrize("n", [2, 3, 4, 6])
@pytest.mark.parametrize("method", ["erhart_hirche", "moore_penrose", "equal"])
def test_distribution_is_a_right_inverse_of_G_transpose(rng, n, method):
    worst = 0.0
    for _ in range(20):
        m, Js, P = random_grasp_set(rng, n)
        dist = LoadDistribution.create(m, Js, P, method)
        R = pin.exp3(rng.normal(size=3))
        G = grasp_matrix([R @ p for p in P])
        worst = max(worst, np.abs(G.T @ distribution_matrix(dist, R, P) - np.eye(6)).max())
    assert worst < 1e-12


def test_printed_block_order_is_wrong(rng):
    """Erratum 1: m* [J*_O]^-1 S(p) instead of m* S(p) [J*_O]^-1 breaks G^T G_M^+ = I."""
    m, Js, P = random_grasp_set(rng, 4)
    dist = LoadDistribution.create(m, Js, P)
    R = pin.exp3(rng.normal(size=3))
    blocks = distribution_blocks(dist, R, P)
    J_O = sum(Js) - sum(mi * skew(R @ p) @ skew(R @ p) for mi, p in zip(m, P))
    wrong = []
    for B, mi, p in zip(blocks, m, P):
        W = B.copy()
        W[:3, 3:] = mi * np.linalg.inv(J_O) @ skew(R @ p)
        wrong.append(W)
    G = grasp_matrix([R @ p for p in P])
    assert np.abs(G.T @ np.vstack(wrong) - np.eye(6)).max() > 1e-2


def test_erhart_hirche_is_the_weighted_pseudo_inverse(rng):
    """Independent identity: G_M^+ = W G (G^T W G)^-1 with W = blkdiag(m*_i I3, J*_i)."""
    for _ in range(10):
        m, Js, P = random_grasp_set(rng, 4)
        dist = LoadDistribution.create(m, Js, P)
        R = pin.exp3(rng.normal(size=3))
        G = grasp_matrix([R @ p for p in P])
        W = np.zeros((24, 24))
        for i in range(4):
            W[6 * i : 6 * i + 3, 6 * i : 6 * i + 3] = m[i] * np.eye(3)
            W[6 * i + 3 : 6 * i + 6, 6 * i + 3 : 6 * i + 6] = Js[i]
        assert np.allclose(distribution_matrix(dist, R, P), W @ G @ np.linalg.inv(G.T @ W @ G), atol=1e-12)


def test_internal_projector_annihilates_G_transpose(rng):
    for method in ("erhart_hirche", "moore_penrose", "equal"):
        m, Js, P = random_grasp_set(rng, 4)
        dist = LoadDistribution.create(m, Js, P, method)
        R = pin.exp3(rng.normal(size=3))
        G = grasp_matrix([R @ p for p in P])
        Pi = internal_wrench_projector(G, distribution_matrix(dist, R, P))
        assert np.abs(G.T @ Pi).max() < 1e-12
        assert np.allclose(Pi @ Pi, Pi, atol=1e-12)  # a projector
        assert np.linalg.matrix_rank(Pi, tol=1e-9) == 18


def test_centroid_condition_refused(rng):
    # Two grasps along x, 0.2 m and 0.1 m from the centre of mass: equal weights violate it.
    m, Js = [1.0, 1.0], [np.eye(3), np.eye(3)]
    P = [np.array([-0.2, 0.0, 0.0]), np.array([0.1, 0.0, 0.0])]
    with pytest.raises(CentroidConditionError, match="centroid.*centre of mass"):
        LoadDistribution.create(m, Js, P)
    # Moore-Penrose does not need the condition.
    LoadDistribution.create(m, Js, P, "moore_penrose")
    # Weights can be chosen so that it holds.
    w = centroid_weights(P)
    assert np.allclose(w, [0.6, 1.2])
    LoadDistribution.create(w, Js, P)


def test_centroid_weights_refuse_com_outside_grasps():
    P = [np.array([0.2, 0.0, 0.0]), np.array([0.3, 0.0, 0.0])]
    with pytest.raises(CentroidConditionError):
        centroid_weights(P)


def test_the_refusal_offers_weights_that_satisfy_the_condition_as_written():
    """The error's weights keep the mean of the given m* and, written with their few digits,
    satisfy the condition to the check's own 1e-9 m; its message gives the offset in mm."""
    P = [np.array([-0.2, 0.0, 0.0]), np.array([0.1, 0.0, 0.0])]
    with pytest.raises(CentroidConditionError) as e:
        check_centroid_condition([2.0, 2.0], P)
    # equal weights: the centroid of the grasp points (0.2, 0, 0) and (-0.1, 0, 0) is 50 mm along +x
    assert "50 mm from the object's centre of mass (at [50, 0, 0] mm" in str(e.value)
    assert np.allclose(e.value.offset, [0.05, 0.0, 0.0], atol=1e-15)
    w = e.value.weights
    assert w.mean() == pytest.approx(2.0, rel=1e-8) and w[1] == pytest.approx(2 * w[0], rel=1e-8)
    assert f"m* = [{', '.join(map(repr, w.tolist()))}]" in str(e.value)
    check_centroid_condition([float(repr(x)) for x in w.tolist()], P)  # what the message says, read back


def test_positive_weights_are_found_where_least_squares_gives_a_negative_one():
    """Five grasps (m) with the centre of mass strictly inside their hull, where the weights closest
    to all ones have a negative entry: the linear programme still finds positive ones."""
    P = [[0.13, 0.06, 0.0], [-0.22, 0.01, 0.0], [0.07, 0.1, 0.0], [-0.06, 0.18, 0.0], [-0.13, -0.07, 0.0]]
    with pytest.raises(CentroidConditionError):
        centroid_weights(P)
    w = satisfying_weights(P)
    assert w is not None and w.min() > 0 and w.mean() == pytest.approx(1.0, rel=1e-8)
    check_centroid_condition(w, P)


def test_no_weights_when_the_centre_of_mass_is_on_the_hulls_boundary_or_outside():
    """On a segment between two of three grasps (weight 0 for the third) or beside a pair of grasps:
    no positive weights exist, and the error says so instead of naming weights."""
    beside = [np.array([0.2, 0.0, 0.0]), np.array([0.3, 0.0, 0.0])]
    edge = [np.array([-0.0675, 0.0, 0.0]), np.array([0.0675, 0.0, 0.0]), np.array([0.0, 0.1, 0.0])]
    for P in (beside, edge):
        assert satisfying_weights(P) is None
        with pytest.raises(CentroidConditionError, match="no positive weights") as e:
            check_centroid_condition(np.ones(len(P)), P)
        assert e.value.weights is None


def test_object_twist_inverts_grasp_jacobian(rng):
    for _ in range(10):
        p = rng.normal(size=3)
        v_O = rng.normal(size=6)
        assert np.allclose(object_twist_from_ee(grasp_jacobian(p) @ v_O, p), v_O, atol=1e-14)
        assert np.linalg.norm(grasp_jacobian(p), 2) <= np.linalg.norm(p) + 1 + 1e-12  # eq. (J_O_i bound)


@pytest.mark.parametrize("layout", ["four_ur5", "two_planar"])
def test_every_agent_sees_the_same_object(request, rng, layout):
    arms, grasps, obj, X_WO = request.getfixturevalue(layout)
    datas = [a.create_data() for a in arms]
    v_O = rng.normal(size=6)
    if arms[0].task.dim == 3:
        v_O = arms[0].task.lift(arms[0].task.vec(v_O))
    st = solve_chain_state(arms, datas, grasps, X_WO, v_O)
    for arm, d, g, q, v in zip(arms, datas, grasps, st.q, st.v):
        X_WE = A.ee_placement(arm, d, q)
        X = object_pose_from_ee(X_WE, g)
        assert np.allclose(X.homogeneous, X_WO.homogeneous, atol=1e-10)
        vo = object_twist_from_ee(A.ee_jacobian(arm, d, q) @ v, X_WE.rotation @ g.X_EO.translation)
        assert np.allclose(vo, v_O, atol=1e-9)


def test_grasp_from_object_point():
    R = pin.utils.rotate("x", 0.4)
    g = Grasp.from_object_point(np.array([0.1, 0.2, 0.3]), R)
    assert np.allclose(g.X_OE.translation, [0.1, 0.2, 0.3])
    assert np.allclose(g.p_EO_O, [-0.1, -0.2, -0.3])
