"""The controller protocol and the offline data an agent may know.

Decentralization is structural: a controller is constructed from one
:class:`AgentContext` (its own nominal arm model and grasp, plus data that can
be sent to every agent before the run: load-distribution coefficients, every
agent's grasp offset ``p_EO_O``, the nominal object, the desired trajectory,
gains) and is then called with its own ``(t, q_i, qdot_i)`` only. The
simulation loop never hands it anything else.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Protocol, Sequence

import numpy as np

from ..models.arm import ArmModel, ee_placement, gravity_torque, task_jacobian
from ..models.grasp import Grasp, LoadDistribution, object_pose_from_ee
from ..models.object import GRAVITY_W, RigidObject, object_gravity

__all__ = ["ControlOutput", "AgentController", "ControllerStop", "AgentContext", "GravityCompensation"]


@dataclass(frozen=True)
class ControlOutput:
    """Commanded joint torques (N m, before saturation) and optional internals to log."""

    tau: np.ndarray
    internals: Mapping[str, np.ndarray] = field(default_factory=dict)


class AgentController(Protocol):
    def __call__(self, t: float, q: np.ndarray, dq: np.ndarray) -> ControlOutput | np.ndarray: ...


class ControllerStop(RuntimeError):
    """Raised by a controller that must not go on (e.g. a funnel left); the run stops and reports it.

    ``time`` (s), ``quantity`` (what failed, e.g. ``"e_s[pitch]"``) and ``value``
    are recorded in the run's events.
    """

    def __init__(self, message: str, time: float, quantity: str = "", value: float | None = None):
        super().__init__(message)
        self.time, self.quantity, self.value = time, quantity, value


@dataclass(frozen=True, eq=False)
class AgentContext:
    """Everything agent ``index`` may know offline.

    ``p_EO_O`` holds every agent's grasp offset in object axes (needed by the
    Erhart-Hirche distribution); ``failures`` lists (time, agent) events that
    were announced offline; ``internal_wrench_O`` (N x 6, optional) are desired
    internal wrenches at the grasp points in object axes (Remark "Internal forces").
    """

    index: int
    arm: ArmModel
    grasp: Grasp
    p_EO_O: Sequence[np.ndarray]
    distribution: LoadDistribution
    obj: RigidObject
    gravity_W: np.ndarray = field(default_factory=lambda: GRAVITY_W.copy())
    trajectory: Any = None
    gains: Mapping[str, Any] = field(default_factory=dict)
    failures: Sequence[tuple[float, int]] = ()
    internal_wrench_O: np.ndarray | None = None


class GravityCompensation:
    """Holds the arm and its share of the object's weight: ``tau = g_i(q) + J_i^T P J_Mi g_O``.

    Uses nominal models only, evaluated at the object orientation this agent
    computes from its own kinematics. A baseline and a test fixture: with
    exact models it holds the chain still.
    """

    def __init__(self, ctx: AgentContext, update_on_failure: bool = True):
        from .common import AgentDistribution  # common imports this module

        self.ctx = ctx
        self.data = ctx.arm.create_data()
        self.theta_O = ctx.obj.parameters()
        self.dist = AgentDistribution(ctx.index, ctx.distribution, ctx.p_EO_O, ctx.failures, update_on_failure)

    def __call__(self, t: float, q: np.ndarray, dq: np.ndarray) -> ControlOutput:
        c, arm, d = self.ctx, self.ctx.arm, self.data
        X_WO = object_pose_from_ee(ee_placement(arm, d, q), c.grasp)
        R = X_WO.rotation
        J_M = self.dist.block(t, R)
        u = arm.task.vec(J_M @ object_gravity(self.theta_O, R, c.gravity_W))
        if c.internal_wrench_O is not None:
            from .baselines import internal_wrench_term

            u = u + arm.task.vec(internal_wrench_term(c.index, self.dist.all_blocks(t, R), R, c.p_EO_O,
                                                      c.internal_wrench_O))
        tau = gravity_torque(arm, d, q) + task_jacobian(arm, d, q).T @ u
        return ControlOutput(tau, {"u": u})
