"""The gravity-compensation baseline: each arm holds itself and its share of the object's weight."""

from __future__ import annotations

import numpy as np

from ..models.arm import gravity_torque
from ..models.object import object_gravity
from .base import AgentContext, ControlOutput
from .common import AgentObserver
from .schema import Block, LawSchema

__all__ = ["GravityCompensation", "SCHEMA"]


class GravityCompensation:
    """``tau = g_i(q) + J_i^T P (J_Mi g_O + internal term)``.

    Uses nominal models only, evaluated at the object orientation this agent
    computes from its own kinematics. A baseline and a test fixture: with
    exact models it holds the chain still.
    """

    schema: LawSchema  # SCHEMA, set below

    def __init__(self, ctx: AgentContext, update_on_failure: bool = True):
        self.ctx = ctx
        self.observe = AgentObserver(ctx, update_on_failure)
        self.theta_O = ctx.obj.parameters()

    def initialize(self, t0: float, q0: np.ndarray, dq0: np.ndarray) -> None:
        """Stateless: nothing to start."""

    def __call__(self, t: float, q: np.ndarray, dq: np.ndarray) -> ControlOutput:
        c, P = self.ctx, self.ctx.arm.task
        o = self.observe(t, q, dq)
        u = P.vec(o.J_M @ object_gravity(self.theta_O, o.est.X_WO.rotation, c.gravity_W))
        if o.internal is not None:
            u = u + P.vec(o.internal)
        tau = gravity_torque(c.arm, self.observe.data, q) + P.rows_of(o.est.J).T @ u
        return ControlOutput(tau, {"u": u})


#: The gravity-compensation baseline's declaration (coopmanip.control.schema).
SCHEMA = LawSchema(
    kind="gravity_compensation",
    title="gravity compensation of the arm and its share of the object (the floor)",
    outputs=(Block("u", "k", "N, N m", "end-effector wrench in task coordinates"),),
    needs_trajectory=False,
    cxx="GravityCompensation",
    cxx_header="coopmanip/control/gravity.hpp",
)
GravityCompensation.schema = SCHEMA
