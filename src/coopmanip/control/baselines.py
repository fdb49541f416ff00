"""Baselines the paper compares to, and the internal-wrench term of its Remark.

* The earlier PPC (the authors' previous work, as this paper uses it) is the
  same law with ``g_s = 1``, ``g_v = 200`` and no input-bound tuning:
  :func:`coopmanip.control.ppc.earlier_ppc_gains`.
* :class:`ComputedTorque`: exact inverse dynamics of the whole chain with a
  PD object-pose loop. With exact models the centralized law
  ``u = G_M^+ [M_O a + C_O v_O + g_O] + [M_i (J_Oi a + Jdot_Oi v_O) + C_i v_i + g_i]_i``
  gives ``G^T u = M~ a + C~ v_O + g~`` and splits exactly per agent, so it
  runs through the same per-agent protocol; it shows what perfect knowledge
  of the model (not of the disturbances) buys.
* :func:`internal_wrench_term`: agent i's block of ``(I_6N - G_M^+ G^T) f_int,d``
  (NOTES.md item 9), from offline desired internal wrenches.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..models.arm import task_dynamics
from ..models.grasp import grasp_jacobian
from ..models.object import object_coriolis_matrix, object_gravity, object_mass_matrix
from .base import AgentContext, ControlOutput
from .common import AgentDistribution, QuaternionTrack, estimate_object, quaternion_error

__all__ = ["ComputedTorqueGains", "ComputedTorque", "internal_wrench_term"]


def internal_wrench_term(
    index: int, blocks: Sequence[np.ndarray], R_WO: np.ndarray, p_EO_O: Sequence[np.ndarray],
    f_int_O: np.ndarray,
) -> np.ndarray:
    """Agent ``index``'s share of ``(I - G_M^+ G^T) f_int,d`` (6-D, world axes).

    ``f_int_O`` (N x 6): desired wrench of each agent on the object at its
    grasp point, in object axes (so a squeeze turns with the object).
    ``blocks``: every agent's ``J_Mj`` at ``R_WO``.
    """
    f_W = [np.concatenate((R_WO @ f[:3], R_WO @ f[3:])) for f in np.asarray(f_int_O, dtype=float)]
    net = sum(grasp_jacobian(R_WO @ p).T @ f for p, f in zip(p_EO_O, f_W))
    return f_W[index] - blocks[index] @ net


@dataclass(frozen=True)
class ComputedTorqueGains:
    """PD gains on the object pose error (1/s^2, 1/s), scalars or 6-vectors ``[lin; ang]``."""

    K_p: float | Sequence[float] = 100.0
    K_d: float | Sequence[float] = 20.0


class ComputedTorque:
    """Exact-model computed torque for square arms (see the module docstring).

    ``ctx.obj`` and ``ctx.arm`` must be the *true* models for this baseline to
    mean "perfect knowledge".
    """

    def __init__(self, ctx: AgentContext, gains: ComputedTorqueGains = ComputedTorqueGains(),
                 update_on_failure: bool = True):
        if ctx.arm.is_redundant:
            raise ValueError(f"agent {ctx.index}: computed torque here needs a square task Jacobian")
        if ctx.trajectory is None:
            raise ValueError(f"agent {ctx.index}: computed torque needs a desired trajectory")
        self.ctx = ctx
        self.data = ctx.arm.create_data()
        self.Kp = np.broadcast_to(np.asarray(gains.K_p, dtype=float), (6,)).copy()
        self.Kd = np.broadcast_to(np.asarray(gains.K_d, dtype=float), (6,)).copy()
        self.theta_O = ctx.obj.parameters()
        self.dist = AgentDistribution(ctx.index, ctx.distribution, ctx.p_EO_O, ctx.failures, update_on_failure)
        self.zO, self.zd = QuaternionTrack(), QuaternionTrack()

    def __call__(self, t: float, q: np.ndarray, dq: np.ndarray) -> ControlOutput:
        c, arm, d = self.ctx, self.ctx.arm, self.data
        P = arm.task
        est = estimate_object(arm, d, c.grasp, q, dq)
        ds = c.trajectory.sample(t)
        R = est.X_WO.rotation
        z_d = self.zd.update(ds.R)
        z_O = self.zO.update(R, reference=z_d if self.zO.z is None else None)
        e_z = quaternion_error(z_d, z_O)
        # e_eps ~ half the rotation vector from O to d: the factor 2 makes K_p act on angles.
        e = np.concatenate((est.X_WO.translation - ds.p, -2.0 * e_z[1:]))
        a = ds.a - self.Kd * (est.v_O - ds.v) - self.Kp * e
        f_O = (object_mass_matrix(self.theta_O, R) @ a + object_coriolis_matrix(self.theta_O, R, est.v_O) @ est.v_O
               + object_gravity(self.theta_O, R, c.gravity_W))
        J_M = self.dist.block(t, R)
        td = task_dynamics(arm, d, q, dq)
        v_i = P.vec(est.J_O @ est.v_O)
        a_i = P.vec(est.J_O @ a + est.J_O_dot @ est.v_O)
        u = P.vec(J_M @ f_O) + td.M @ a_i + td.C @ v_i + td.g
        if c.internal_wrench_O is not None:
            u = u + P.vec(internal_wrench_term(c.index, self.dist.all_blocks(t, R), R, c.p_EO_O, c.internal_wrench_O))
        return ControlOutput(td.J.T @ u, {"e": e, "u": u})
