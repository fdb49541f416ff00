"""Block-wise solution of the closed chain: the plant's dynamics and projection arm by arm.

The plant's joint-space inertia is block-diagonal (every arm hangs from the
world, the object is a free-flyer) and each weld couples one arm with the
object only. So the constraint system that ``constraintDynamics`` factors as
one sparse KKT matrix,

    M_i a_i = b_i + A_i^T f_i,   M_O a_O = b_O + sum_i B_i^T f_i,   A_i a_i + B_i a_O = r_i

(``b = tau - nle``; ``f_i`` the weld force in the weld frame ``c1`` (the frame
``X_EO`` on end-effector ``E_i``); ``r_i`` the weld's acceleration target with
Pinocchio's Baumgarte terms), is solved arm by arm: with
``D_i = A_i M_i^-1 A_i^T`` (6 x 6) and ``e_i = r_i - A_i M_i^-1 b_i``,

    (M_O + sum_i B_i^T D_i^-1 B_i) a_O = b_O + sum_i B_i^T D_i^-1 e_i
    f_i = D_i^-1 (e_i - B_i a_O),   a_i = M_i^-1 (b_i + A_i^T f_i).

The cost is linear in the number of arms, where the KKT factorization's dense
constraint block grows faster (measured in ``benchmarks/realtime.py``). The
equations, the Baumgarte terms and the sign conventions are those of
Pinocchio's ``constraintDynamics`` for LOCAL ``CONTACT_6D`` welds; the tests
hold the two against each other. The projection's ``J_c J_c^T =
blockdiag(A_i A_i^T) + B B^T`` is inverted the same way (Woodbury on the
object block). Mirror of ``core/src/blockwise.cpp``.

Planar chains (the welds' out-of-plane rows are redundant) and arms with
fewer than 6 joints are not eligible: :mod:`~coopmanip.sim.plant` keeps
``constraintDynamics`` for them, and falls back to it where an arm's block is
not positive definite (a singular arm).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

__all__ = ["BlockwiseLayout", "blockwise_layout", "blockwise_dynamics", "blockwise_projection"]


@dataclass(frozen=True)
class BlockwiseLayout:
    """Where each arm sits in the plant: its velocity columns and those that do not move its weld.

    ``off_support[i]``: arm-local columns of joints outside the support of the
    grasp joint (e.g. fingers), zero columns of ``A_i``.
    """

    v_slices: list[slice]
    off_support: list[np.ndarray]


def blockwise_layout(plant) -> BlockwiseLayout | None:
    """The layout of an eligible plant (spatial task, every arm >= 6 joints), else ``None``."""
    if plant.planar or any(a.nv < 6 for a in plant.arms):
        return None
    m = plant.model
    off = []
    for sl, cm in zip(plant.v_slices, plant.constraints):
        support = set(m.supports[cm.joint1_id])
        cols = [
            c - sl.start
            for j in range(1, m.njoints)
            if j not in support
            for c in range(m.idx_vs[j], m.idx_vs[j] + m.nvs[j])
            if sl.start <= c < sl.stop
        ]
        off.append(np.asarray(cols, dtype=int))
    return BlockwiseLayout(list(plant.v_slices), off)


def _weld_jacobians(plant, layout: BlockwiseLayout, d: pin.Data, active) -> list[tuple | None]:
    """``(oMc1, A_i, B_i)`` per active grasp from ``d.oMi`` and the world joint Jacobian ``d.J``.

    Pinocchio's LOCAL CONTACT_6D Jacobian is ``Ad(oMc1^-1) (oJ_1 - oJ_2)``:
    ``A_i`` on the arm's columns, ``B_i`` on the object's.
    """
    out: list[tuple | None] = []
    for i, cm in enumerate(plant.constraints):
        if not active[i]:
            out.append(None)
            continue
        oMc1 = d.oMi[cm.joint1_id] * cm.joint1_placement
        Ad = oMc1.toActionMatrixInverse()
        A = Ad @ d.J[:, layout.v_slices[i]]
        A[:, layout.off_support[i]] = 0.0
        B = -Ad @ d.J[:, plant.object_v]
        out.append((oMc1, A, B))
    return out


def blockwise_dynamics(plant, layout: BlockwiseLayout, data, q, v, tau):
    """Constrained accelerations and weld forces, or ``None`` where a block is not positive definite.

    ``tau`` (nv): the total generalized force (friction and the object's body
    wrench included). Returns ``(a, forces)``: ``a`` (nv) and one 6-vector per
    active grasp, Pinocchio's ``contact_force`` (``[force; moment]`` in the
    weld frame, on the arm side).
    """
    try:
        return _blockwise_dynamics(plant, layout, data, q, v, tau)
    except np.linalg.LinAlgError:  # a block positive definite to Cholesky but singular to LU: at a singularity
        return None


def _blockwise_dynamics(plant, layout: BlockwiseLayout, data, q, v, tau):
    """The solve itself (:func:`blockwise_dynamics`)."""
    m, d = plant.model, data.pin_data
    pin.crba(m, d, q, pin.Convention.WORLD)  # M (upper triangle, with armature), oMi, J
    pin.nonLinearEffects(m, d, q, v)  # nle, local v and a_gf (velocity terms minus gravity)
    welds = _weld_jacobians(plant, layout, d, data.active)
    M = np.triu(d.M) + np.triu(d.M, 1).T
    nle = d.nle
    g = m.gravity.vector

    def o_v(j):  # world spatial velocity of joint j (constraintDynamics' ov)
        return d.oMi[j].act(d.v[j])

    def o_a(j):  # world velocity-product acceleration, no gravity (constraintDynamics' oa)
        return pin.Motion(d.oMi[j].act(d.a_gf[j]).vector + g)

    jo, ov = plant.object_joint, plant.object_v
    ov_O, oa_O = o_v(jo), o_a(jo)
    S = M[ov, ov].copy()
    s = tau[ov] - nle[ov]
    arms: list[tuple[np.ndarray, tuple | None]] = []
    for i, sl in enumerate(layout.v_slices):
        b = tau[sl] - nle[sl]
        if not data.active[i]:
            arms.append((np.linalg.solve(M[sl, sl], b), None))
            continue
        cm = plant.constraints[i]
        weld = welds[i]
        assert weld is not None  # active
        oMc1, A, B = weld
        oMc2 = d.oMi[cm.joint2_id] * cm.joint2_placement
        c1Mc2 = oMc1.actInv(oMc2)
        vc1 = oMc1.actInv(o_v(cm.joint1_id))
        vc2_in_1 = c1Mc2.act(oMc2.actInv(ov_O))
        v_err = vc1 - vc2_in_1
        drift1 = oMc1.actInv(o_a(cm.joint1_id)) + v_err.cross(vc2_in_1)
        drift2 = oMc1.actInv(oa_O)
        bp = cm.m_baumgarte_parameters
        rhs = (drift2 - drift1).vector + bp.Kp * pin.log6(c1Mc2).vector - bp.Kd * v_err.vector
        X = np.linalg.solve(M[sl, sl], np.column_stack((b, A.T)))  # [M^-1 b, M^-1 A^T]
        Minv_b, Minv_At = X[:, 0], X[:, 1:]
        D = A @ Minv_At
        if not _positive_definite(D):
            return None
        Y = np.linalg.solve(D, np.column_stack((B, rhs - A @ Minv_b)))  # [D^-1 B, D^-1 e]
        Dinv_B, Dinv_e = Y[:, :6], Y[:, 6]
        S += B.T @ Dinv_B
        s += B.T @ Dinv_e
        arms.append((Minv_b, (Minv_At, Dinv_B, Dinv_e)))
    if not _positive_definite(S):
        return None
    a_O = np.linalg.solve(S, s)
    a = np.empty(m.nv)
    a[ov] = a_O
    forces: list[np.ndarray] = []
    for sl, (Minv_b, weld) in zip(layout.v_slices, arms):
        if weld is None:
            a[sl] = Minv_b
            continue
        Minv_At, Dinv_B, Dinv_e = weld
        f = Dinv_e - Dinv_B @ a_O
        a[sl] = Minv_b + Minv_At @ f
        forces.append(f)
    return a, forces


def _positive_definite(X: np.ndarray) -> bool:
    """Whether a Cholesky factor exists (the C++ mirror's LLT succeeds)."""
    try:
        np.linalg.cholesky(X)
    except np.linalg.LinAlgError:
        return False
    return True


def _projection_factors(plant, layout: BlockwiseLayout, data, q):
    """Weld Jacobian blocks and the factors of ``J_c J_c^T + ridge`` at ``q``.

    The ridge is :func:`~coopmanip.sim.plant.project_to_constraints`'
    ``1e-12 max(1, tr(J_c J_c^T) / m)`` on the whole diagonal, which lands on
    the ``A_i A_i^T`` blocks alone.
    """
    m, d = plant.model, data.pin_data
    pin.computeJointJacobians(m, d, q)
    welds = _weld_jacobians(plant, layout, d, data.active)
    act = [w for w in welds if w is not None]
    trace = sum(float(np.sum(A * A) + np.sum(B * B)) for _, A, B in act)
    ridge = 1e-12 * max(1.0, trace / (6 * len(act)))
    S = np.eye(6)
    blocks = []
    for _, A, B in act:
        D = A @ A.T + ridge * np.eye(6)
        if not _positive_definite(D):
            raise np.linalg.LinAlgError("project_to_constraints: J_c J_c^T is not positive definite")
        Dinv_B = np.linalg.solve(D, B)
        S += B.T @ Dinv_B
        blocks.append((A, B, D, Dinv_B))
    return blocks, S


def _projection_step(plant, layout: BlockwiseLayout, data, factors, r: np.ndarray) -> np.ndarray:
    """``J_c^T (J_c J_c^T)^-1 r``: the object's step ``z = S^-1 sum B_i^T D_i^-1 r_i``, the arms' ``A_i^T x_i``."""
    blocks, S = factors
    Dinv_r = [np.linalg.solve(D, r[6 * k : 6 * k + 6]) for k, (_, _, D, _) in enumerate(blocks)]
    z = np.linalg.solve(S, sum(B.T @ x for (_, B, _, _), x in zip(blocks, Dinv_r)))
    dq = np.zeros(plant.model.nv)
    dq[plant.object_v] = z
    active = [sl for sl, a in zip(layout.v_slices, data.active) if a]
    for sl, (A, _, _, Dinv_B), x in zip(active, blocks, Dinv_r):
        dq[sl] = A.T @ (x - Dinv_B @ z)
    return dq


def blockwise_projection(plant, layout: BlockwiseLayout, data, q, v, residuals, tol: float, max_iter: int):
    """:func:`~coopmanip.sim.plant.project_to_constraints`, block-wise: the same iteration, tolerance and ridge.

    ``residuals(q)`` is the stacked ``log6`` of the active grasps' errors.
    """
    factors = None
    for _ in range(max_iter):
        r = residuals(q)
        if np.abs(r).max() < tol:
            break
        factors = _projection_factors(plant, layout, data, q)
        q = pin.integrate(plant.model, q, _projection_step(plant, layout, data, factors, r))
    # The velocity projection reuses the last factorization, as the dense projection.
    if factors is None:
        factors = _projection_factors(plant, layout, data, q)
    blocks = factors[0]
    active = [sl for sl, a in zip(layout.v_slices, data.active) if a]
    Jv = np.concatenate([A @ v[sl] + B @ v[plant.object_v] for sl, (A, B, _, _) in zip(active, blocks)])
    return q, v - _projection_step(plant, layout, data, factors, Jv)
