"""Pieces every agent controller shares: what one agent observes of the object
from its own joints (:class:`AgentObserver`), quaternion bookkeeping, the
(failure-aware) load distribution, the internal-wrench term and the
redundancy term."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from ..conventions import quat_conjugate, quat_from_matrix, quat_product, skew
from ..models.arm import ArmData, ArmModel, ee_jacobian, ee_placement, nullspace_projector
from ..models.grasp import (
    CentroidConditionError,
    Grasp,
    LoadDistribution,
    centroid_weights,
    check_centroid_condition,
    distribution_blocks,
    grasp_jacobian,
    grasp_jacobian_dot,
    object_pose_from_ee,
    object_twist_from_ee,
)

if TYPE_CHECKING:
    from ..models.trajectory import DesiredState
    from .base import AgentContext

__all__ = [
    "Observation",
    "AgentObserver",
    "internal_wrench_term",
    "ObjectEstimate",
    "estimate_object",
    "QuaternionTrack",
    "quaternion_error",
    "quaternion_error_rate",
    "AgentDistribution",
    "redundancy_torque",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ObjectEstimate:
    """What one agent infers about the object from its own ``(q_i, qdot_i)``.

    ``X_WO`` pose, ``v_O`` twist ``[pdot; omega]`` (world, 6-D), ``p_EO_W``
    (O from E, world axes), ``J`` (6 x n) its end-effector Jacobian and
    ``J_O``, ``J_O_dot`` the 6x6 grasp Jacobian and its derivative.
    """

    X_WO: pin.SE3
    v_O: np.ndarray
    p_EO_W: np.ndarray
    J: np.ndarray
    J_O: np.ndarray
    J_O_dot: np.ndarray


def estimate_object(arm: ArmModel, data: ArmData, grasp: Grasp, q: np.ndarray, dq: np.ndarray) -> ObjectEstimate:
    X_WE = ee_placement(arm, data, q)
    X_WO = object_pose_from_ee(X_WE, grasp)
    J = ee_jacobian(arm, data, q)
    p = X_WO.rotation @ grasp.p_EO_O
    v_O = object_twist_from_ee(J @ dq, p)
    return ObjectEstimate(X_WO, v_O, p, J, grasp_jacobian(p), grasp_jacobian_dot(p, v_O[3:]))


class QuaternionTrack:
    """A quaternion kept continuous in sign along a run.

    ``z`` and ``-z`` are one rotation; the controllers' errors are not
    invariant under that flip, so each agent keeps its own sequence
    continuous. The first sample is canonical (``w >= 0``) unless a
    reference is given, in which case the sign nearest the reference is taken.
    """

    def __init__(self) -> None:
        self.z: np.ndarray | None = None

    def update(self, R: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        z = quat_from_matrix(R)
        ref = self.z if self.z is not None else reference
        if ref is not None and z @ ref < 0:
            z = -z
        self.z = z
        return z


def quaternion_error(z_d: np.ndarray, z_O: np.ndarray) -> np.ndarray:
    """``e_zeta = z_d (x) z_O^+ = [e_phi, e_eps]`` (paper eq. quat_error)."""
    return quat_product(z_d, quat_conjugate(z_O))


def quaternion_error_rate(e_zeta: np.ndarray, omega_O: np.ndarray, omega_d: np.ndarray) -> np.ndarray:
    """``[e_phi_dot, e_eps_dot]`` from eq. (error_dynamics) with world-frame rates."""
    e_phi, e_eps = e_zeta[0], e_zeta[1:]
    e_w = omega_O - omega_d
    phid = 0.5 * e_eps @ e_w
    epsd = -0.5 * (e_phi * np.eye(3) + skew(e_eps)) @ e_w - skew(e_eps) @ omega_d
    return np.concatenate(([phid], epsd))


class AgentDistribution:
    """Agent ``index``'s load-distribution block ``J_Mi``, aware of announced failures.

    After an announced failure time the agent recomputes its block over the
    surviving agents (the paper's Remark on decentralization): Erhart-Hirche
    with the same ``m*`` if the centroid condition still holds, else with
    weights from :func:`centroid_weights`, else Moore-Penrose.
    """

    def __init__(
        self,
        index: int,
        distribution: LoadDistribution,
        p_EO_O: Sequence[np.ndarray],
        failures: Sequence[tuple[float, int]] = (),
        update_on_failure: bool = True,
    ):
        self.index = index
        self.base = distribution
        self.p = [np.asarray(p, dtype=float) for p in p_EO_O]
        self.failures = sorted(failures) if update_on_failure else []
        self._cache: dict = {}

    def _for(self, failed: frozenset) -> tuple[LoadDistribution, list[int]]:
        if failed not in self._cache:
            alive = [j for j in range(len(self.p)) if j not in failed]
            d = self.base
            if not failed:
                self._cache[failed] = (d, alive)
                return self._cache[failed]
            m = d.m_star[alive]
            Js = d.J_star[alive]
            offs = [self.p[j] for j in alive]
            method = d.method
            if method == "erhart_hirche":
                try:
                    check_centroid_condition(m, offs, d.tol)
                except CentroidConditionError:
                    try:
                        m = centroid_weights(offs) * float(np.mean(m))
                        log.info("agent %d: new m* %s after failures %s", self.index, m, sorted(failed))
                    except CentroidConditionError:
                        method = "moore_penrose"
                        log.info("agent %d: Moore-Penrose shares after failures %s", self.index, sorted(failed))
            self._cache[failed] = (LoadDistribution.create(m, Js, offs, method, d.tol), alive)
        return self._cache[failed]

    def _object_frame_block(self, failed: frozenset) -> np.ndarray | None:
        """``B_i`` with ``J_Mi(R) = diag(R, R) B_i diag(R, R)^T``, when that holds.

        With every ``J*_i`` a multiple of I3 all terms of ``J_Mi`` turn with the
        object (``S(R p) = R S(p) R^T``), so the block is computed once in object
        axes; this is ~10x cheaper per control step than rebuilding it.
        """
        key = ("object-frame", failed)
        if key not in self._cache:
            dist, alive = self._for(failed)
            iso = all(np.allclose(J, J[0, 0] * np.eye(3)) for J in dist.J_star)
            self._cache[key] = (
                distribution_blocks(dist, np.eye(3), [self.p[j] for j in alive])[alive.index(self.index)]
                if iso
                else None
            )
        return self._cache[key]

    def block(self, t: float, R_WO: np.ndarray) -> np.ndarray:
        """``J_Mi`` (6x6) at time ``t`` (s) and object orientation ``R_WO``."""
        failed = frozenset(j for (tf, j) in self.failures if tf <= t + 1e-12)
        if self.index in failed:
            return np.zeros((6, 6))
        B = self._object_frame_block(failed)
        if B is not None:
            out = np.empty((6, 6))
            out[:3, :3] = R_WO @ B[:3, :3] @ R_WO.T
            out[:3, 3:] = R_WO @ B[:3, 3:] @ R_WO.T
            out[3:, :3] = R_WO @ B[3:, :3] @ R_WO.T
            out[3:, 3:] = R_WO @ B[3:, 3:] @ R_WO.T
            return out
        dist, alive = self._for(failed)
        return distribution_blocks(dist, R_WO, [self.p[j] for j in alive])[alive.index(self.index)]

    def all_blocks(self, t: float, R_WO: np.ndarray) -> list[np.ndarray]:
        """Every agent's block (zeros for failed ones); used for the internal-wrench term."""
        failed = frozenset(j for (tf, j) in self.failures if tf <= t + 1e-12)
        dist, alive = self._for(failed)
        blocks = distribution_blocks(dist, R_WO, [self.p[j] for j in alive])
        out = [np.zeros((6, 6)) for _ in self.p]
        for k, j in enumerate(alive):
            out[j] = blocks[k]
        return out


def internal_wrench_term(
    index: int,
    blocks: Sequence[np.ndarray],
    R_WO: np.ndarray,
    p_EO_O: Sequence[np.ndarray],
    f_int_O: np.ndarray,
) -> np.ndarray:
    """Agent ``index``'s share of ``(I_6N - G_M^+ G^T) f_int,d`` (6-D, world axes).

    The paper's Remark "Internal forces" (erratum 9 of the reading notes:
    the projector is ``I - G_M^+ G^T``). ``f_int_O`` (N x 6): desired wrench
    of each agent on the object at its grasp point, in object axes (so a
    squeeze turns with the object). ``blocks``: every agent's ``J_Mj`` at ``R_WO``.
    """
    f_W = [np.concatenate((R_WO @ f[:3], R_WO @ f[3:])) for f in np.asarray(f_int_O, dtype=float)]
    net = sum(grasp_jacobian(R_WO @ p).T @ f for p, f in zip(p_EO_O, f_W))
    return f_W[index] - blocks[index] @ net


@dataclass(frozen=True)
class Observation:
    """What agent i knows at ``t`` from its own ``(q_i, qdot_i)`` and its offline data.

    ``est``: its object estimate; ``desired``: the desired state at ``t``
    (``None`` without a trajectory); ``J_M``: its load-distribution block
    (6x6, world axes, failure-aware); ``internal``: its share of the desired
    internal wrench (6-D, world axes) or ``None`` when none is asked for.
    """

    est: ObjectEstimate
    desired: DesiredState | None
    J_M: np.ndarray
    internal: np.ndarray | None


class AgentObserver:
    """The observation every controller starts from, computed once per call.

    Built from the agent's :class:`~coopmanip.control.base.AgentContext`; owns
    the agent's scratch :class:`~coopmanip.models.arm.ArmData` (``data``) and
    its :class:`AgentDistribution` (``dist``).
    """

    def __init__(self, ctx: AgentContext, update_on_failure: bool = True):
        self.ctx = ctx
        self.data = ctx.arm.create_data()
        self.dist = AgentDistribution(ctx.index, ctx.distribution, ctx.p_EO_O, ctx.failures, update_on_failure)

    def __call__(self, t: float, q: np.ndarray, dq: np.ndarray) -> Observation:
        c = self.ctx
        est = estimate_object(c.arm, self.data, c.grasp, q, dq)
        R = est.X_WO.rotation
        ds = c.trajectory.sample(t) if c.trajectory is not None else None
        internal = None
        if c.internal_wrench_O is not None:
            internal = internal_wrench_term(c.index, self.dist.all_blocks(t, R), R, c.p_EO_O, c.internal_wrench_O)
        return Observation(est, ds, self.dist.block(t, R), internal)


def redundancy_torque(
    arm: ArmModel,
    data: ArmData,
    q: np.ndarray,
    dq: np.ndarray,
    k_posture: float,
    k_damping: float,
    q_posture: np.ndarray | None = None,
) -> np.ndarray:
    """Null-space torque ``N^T tau_0``, ``tau_0 = -k_posture (q - q_posture) - k_damping qdot``.

    Zero for square arms. ``N^T = I - J^T J^{+T}`` does no work on the task twist.
    """
    if not arm.is_redundant:
        return np.zeros(arm.nv)
    qp = arm.home() if q_posture is None else q_posture
    tau0 = -k_posture * pin.difference(arm.model, qp, q) - k_damping * dq
    return nullspace_projector(arm, data, q).T @ tau0
