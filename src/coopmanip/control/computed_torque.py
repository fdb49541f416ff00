"""The computed-torque baseline (and where the paper's earlier PPC lives).

* The earlier PPC (the authors' previous work, as this paper uses it) is the
  same law with ``g_s = 1``, ``g_v = 200`` and no input-bound tuning:
  :func:`coopmanip.control.ppc.earlier_ppc_gains`.
* :class:`ComputedTorque`: exact inverse dynamics of the whole chain with a
  PD object-pose loop. With exact models the centralized law
  ``u = G_M^+ [M_O a + C_O v_O + g_O] + [M_i (J_Oi a + Jdot_Oi v_O) + C_i v_i + g_i]_i``
  gives ``G^T u = M~ a + C~ v_O + g~`` and splits exactly per agent, so it
  runs through the same per-agent protocol; it shows what perfect knowledge
  of the model (not of the disturbances) buys.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..models.arm import task_dynamics
from ..models.object import object_coriolis_matrix, object_gravity, object_mass_matrix
from .base import AgentContext, ControlOutput
from .common import AgentObserver, QuaternionTrack, quaternion_error
from .schema import Block, LawSchema, param

__all__ = ["ComputedTorqueGains", "ComputedTorque", "SCHEMA"]


@dataclass(frozen=True)
class ComputedTorqueGains:
    """PD gains on the object pose error (1/s^2, 1/s), scalars or 6-vectors ``[lin; ang]``."""

    K_p: float | Sequence[float] = param(
        100.0,
        kind="vector",
        size=6,
        unit="1/s^2",
        positive=True,
        tune=True,
        doc="stiffness of a = a_d - K_d (v_O - v_d) - K_p e, [lin; ang]",
    )
    K_d: float | Sequence[float] = param(
        20.0, kind="vector", size=6, unit="1/s", positive=True, tune=True, doc="damping of the same, [lin; ang]"
    )


class ComputedTorque:
    """Exact-model computed torque for square arms (see the module docstring).

    ``ctx.obj`` and ``ctx.arm`` must be the *true* models for this baseline to
    mean "perfect knowledge".
    """

    schema: LawSchema  # SCHEMA, set below

    def __init__(
        self, ctx: AgentContext, gains: ComputedTorqueGains = ComputedTorqueGains(), update_on_failure: bool = True
    ):
        if ctx.arm.is_redundant:
            raise InputError(
                f"agent {ctx.index} ({ctx.arm.name}): computed torque needs a square task Jacobian "
                "(as many joints as task coordinates); use PPC for redundant arms"
            )
        if ctx.trajectory is None:
            raise InputError(f"agent {ctx.index}: computed torque needs a desired trajectory")
        self.ctx, self.gains = ctx, gains
        self.observe = AgentObserver(ctx, update_on_failure)
        self.Kp = np.broadcast_to(np.asarray(gains.K_p, dtype=float), (6,)).copy()
        self.Kd = np.broadcast_to(np.asarray(gains.K_d, dtype=float), (6,)).copy()
        self.theta_O = ctx.obj.parameters()
        self.initialize(0.0, np.zeros(ctx.arm.nq), np.zeros(ctx.arm.nv))

    def initialize(self, t0: float, q0: np.ndarray, dq0: np.ndarray) -> None:
        """Restart the quaternion sign tracks (the first sample then picks the sign)."""
        self.zO, self.zd = QuaternionTrack(), QuaternionTrack()

    def __call__(self, t: float, q: np.ndarray, dq: np.ndarray) -> ControlOutput:
        c, arm = self.ctx, self.ctx.arm
        P = arm.task
        o = self.observe(t, q, dq)
        est, ds = o.est, o.desired
        assert ds is not None  # the constructor refused a context without a trajectory
        R = est.X_WO.rotation
        z_d = self.zd.update(ds.R)
        z_O = self.zO.update(R, reference=z_d if self.zO.z is None else None)
        e_z = quaternion_error(z_d, z_O)
        # e_eps ~ half the rotation vector from O to d: the factor 2 makes K_p act on angles.
        e = np.concatenate((est.X_WO.translation - ds.p, -2.0 * e_z[1:]))
        a = ds.a - self.Kd * (est.v_O - ds.v) - self.Kp * e
        f_O = (
            object_mass_matrix(self.theta_O, R) @ a
            + object_coriolis_matrix(self.theta_O, R, est.v_O) @ est.v_O
            + object_gravity(self.theta_O, R, c.gravity_W)
        )
        td = task_dynamics(arm, self.observe.data, q, dq)
        v_i = P.vec(est.J_O @ est.v_O)
        a_i = P.vec(est.J_O @ a + est.J_O_dot @ est.v_O)
        u = P.vec(o.J_M @ f_O) + td.M @ a_i + td.C @ v_i + td.g
        if o.internal is not None:
            u = u + P.vec(o.internal)
        return ControlOutput(td.J.T @ u, {"e": e, "u": u})


#: The computed-torque baseline's declaration (coopmanip.control.schema).
SCHEMA = LawSchema(
    kind="computed_torque",
    title="computed torque on the exact model (a baseline: perfect knowledge of arms and object)",
    gains=ComputedTorqueGains,
    outputs=(
        Block("e", 6, "m, rad", "pose error [p_O - p_d; -2 e_eps] (world)"),
        Block("u", "k", "N, N m", "end-effector wrench in task coordinates"),
    ),
    model="true",
    square_only=True,
    cxx="ComputedTorque",
    cxx_header="coopmanip/control/computed_torque.hpp",
)
ComputedTorque.schema = SCHEMA
