"""Decentralized Cartesian impedance: the baseline a practitioner would try first.

Each arm is a task-space spring-damper pulling its own end effector to its own grasp
target, the desired object pose carried through its grasp, plus its share of the nominal
object's weight; no force/torque sensing and no model of the object's inertia (cf.
Caccavale, Chiacchio, Marino, Villani, "Six-DOF impedance control of dual-arm cooperative
manipulators", IEEE/ASME T-Mech 2008, here with each arm's impedance computed from its own
joints only). Agent i, world axes, twists and wrenches ``[linear; angular]``:

    X_WEd = X_WOd X_OE,   v_Ed = [pdot_d + omega_d x (p_Ed - p_d); omega_d]
    e = [p_Ed - p_E; log3(R_Ed R_E^T)],   w = K e + D (v_Ed - J_i qdot_i)
    u_i = P (w + J_Mi g_O(R_O) + internal term),   tau_i = g_i(q_i) + J_i^T u_i

``R_O`` is the object orientation the agent infers from its own kinematics, ``g_O`` the
nominal object's weight (as :class:`~coopmanip.control.gravity.GravityCompensation`), ``K``
and ``D`` diagonal (6-vectors). With the arms' own weight and the object's compensated,
the steady error under a constant desired pose is zero for the nominal model; a wrong
payload leaves ``e = K^-1`` (the unmodelled share), and fast motions lag by the inertia the
law ignores: what the paper's laws are compared against.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import InputError
from ..models.arm import gravity_torque
from ..models.object import object_gravity
from .base import AgentContext, ControlOutput
from .common import AgentObserver
from .schema import Block, LawSchema, param

__all__ = ["ImpedanceGains", "ImpedanceController", "SCHEMA"]


@dataclass(frozen=True)
class ImpedanceGains:
    """Diagonal stiffness and damping of each end effector's spring-damper, ``[lin; ang]``."""

    K: float | Sequence[float] = param(
        (1500.0, 1500.0, 1500.0, 150.0, 150.0, 150.0),
        kind="vector",
        size=6,
        unit="N/m, N m/rad",
        positive=True,
        tune=True,
        doc="end-effector stiffness, [x, y, z, rotation about x, y, z] (world)",
    )
    D: float | Sequence[float] = param(
        (100.0, 100.0, 100.0, 10.0, 10.0, 10.0),
        kind="vector",
        size=6,
        unit="N s/m, N m s/rad",
        positive=True,
        tune=True,
        doc="end-effector damping, same axes",
    )


class ImpedanceController:
    """Agent controller implementing the decentralized impedance law (module docstring)."""

    schema: LawSchema  # SCHEMA, set below

    def __init__(self, ctx: AgentContext, gains: ImpedanceGains = ImpedanceGains(), update_on_failure: bool = True):
        if ctx.trajectory is None:
            raise InputError(f"agent {ctx.index}: the impedance controller needs a desired trajectory")
        self.ctx, self.gains = ctx, gains
        self.observe = AgentObserver(ctx, update_on_failure)
        self.K = np.broadcast_to(np.asarray(gains.K, dtype=float), (6,)).copy()
        self.D = np.broadcast_to(np.asarray(gains.D, dtype=float), (6,)).copy()
        self.X_OE = ctx.grasp.X_EO.inverse()
        self.theta_O = ctx.obj.parameters()

    def initialize(self, t0: float, q0: np.ndarray, dq0: np.ndarray) -> None:
        """Stateless: nothing to start."""

    def __call__(self, t: float, q: np.ndarray, dq: np.ndarray) -> ControlOutput:
        c, P = self.ctx, self.ctx.arm.task
        o = self.observe(t, q, dq)
        est, ds = o.est, o.desired
        assert ds is not None  # the constructor refused a context without a trajectory
        X_WE = est.X_WO * self.X_OE
        X_WEd = pin.SE3(ds.R, ds.p) * self.X_OE
        w_d = ds.v[3:]
        v_Ed = np.concatenate((ds.v[:3] + np.cross(w_d, X_WEd.translation - ds.p), w_d))
        e = np.concatenate((X_WEd.translation - X_WE.translation, pin.log3(X_WEd.rotation @ X_WE.rotation.T)))
        w = self.K * e + self.D * (v_Ed - est.J @ dq)
        w = w + o.J_M @ object_gravity(self.theta_O, est.X_WO.rotation, c.gravity_W)
        u = P.vec(w)
        if o.internal is not None:
            u = u + P.vec(o.internal)
        tau = gravity_torque(c.arm, self.observe.data, q) + P.rows_of(est.J).T @ u
        return ControlOutput(tau, {"e": e, "u": u})


#: The impedance baseline's declaration (coopmanip.control.schema).
SCHEMA = LawSchema(
    kind="impedance",
    title="decentralized Cartesian impedance to each arm's grasp target (a baseline)",
    gains=ImpedanceGains,
    outputs=(
        Block("e", 6, "m, rad", "end-effector pose error [p_Ed - p_E; log3(R_Ed R_E^T)] (world)"),
        Block("u", "k", "N, N m", "end-effector wrench in task coordinates"),
    ),
    cxx="ImpedanceController",
    cxx_header="coopmanip/control/impedance.hpp",
)
ImpedanceController.schema = SCHEMA
