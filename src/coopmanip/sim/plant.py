"""The "true world": N arms and the object as one Pinocchio model with weld constraints.

One kinematic tree holds every arm (joint names prefixed ``a<i>/``) and the
object as a free-flyer; each grasp is a 6-D rigid constraint
(``RigidConstraintModel(CONTACT_6D)``) between the frame ``X_EO`` rigidly
attached to end-effector ``E_i`` and the object frame ``O``. Forward dynamics
is Pinocchio's ``constraintDynamics``; the grasp wrenches are its constraint
forces. The plant is built from *true* parameters, which may differ from the
nominal ones the controllers know (:class:`ArmTruth`, the true object).

State: ``q`` (plant nq) and ``v`` (plant nv). Agent i's joints are
``q[plant.q_slices[i]]``; the object is ``q[plant.object_q]`` =
``[p_WO, quat_xyzw]`` (Pinocchio order) and ``v[plant.object_v]`` is the
*body* twist ``[R^T pdot_O; R^T omega_O]``. Use :func:`object_pose` and
:func:`object_twist` for world-frame values.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from scipy.linalg import cho_factor, cho_solve

from ..conventions import cross
from ..errors import InputError
from ..models.arm import ArmModel
from ..models.chain import solve_chain_state
from ..models.grasp import Grasp
from ..models.object import GRAVITY_W, RigidObject
from .blockwise import BlockwiseLayout, blockwise_dynamics, blockwise_layout, blockwise_projection
from .friction import StaticFriction, StickState, applied_torque, decide_stick_set, rest_velocity

__all__ = [
    "ArmTruth",
    "CHAIN_SOLVERS",
    "PlantModel",
    "PlantData",
    "PlantAcceleration",
    "build_plant",
    "true_arm",
    "object_pose",
    "object_twist",
    "consistent_state",
    "forward_dynamics",
    "constraint_residual",
    "project_to_constraints",
    "mechanical_energy",
    "begin_step",
]

log = logging.getLogger(__name__)

#: How :func:`forward_dynamics` and :func:`project_to_constraints` solve the chain
#: (:meth:`PlantModel.create_data`): arm by arm (:mod:`~coopmanip.sim.blockwise`, where
#: the chain allows it), or Pinocchio's KKT factorization of the whole chain.
CHAIN_SOLVERS = ("blockwise", "constraint_dynamics")


@dataclass(frozen=True)
class ArmTruth:
    """How a true arm differs from its nominal model.

    ``link_mass_scale`` scales each body's mass and rotational inertia (scalar
    or one per body, centre of mass unchanged). Joint friction torque is
    ``-viscous * qdot - coulomb * tanh(qdot / coulomb_smoothing)`` (N m), except at
    joints with ``static_friction > 0`` (N m, >= ``coulomb``): they stick and slip
    (:mod:`~coopmanip.sim.friction`, Coulomb level ``coulomb``, stick velocity
    ``stick_velocity`` in rad/s). ``armature`` replaces the rotor inertias (kg m^2) when given.
    """

    link_mass_scale: float | Sequence[float] = 1.0
    viscous_friction: float | Sequence[float] = 0.0
    coulomb_friction: float | Sequence[float] = 0.0
    coulomb_smoothing: float = 1e-3
    armature: Sequence[float] | None = None
    static_friction: float | Sequence[float] = 0.0
    stick_velocity: float = 0.01


@dataclass(frozen=True, eq=False)
class PlantModel:
    """Immutable plant description; create scratch space with :meth:`create_data`."""

    model: pin.Model
    arms: list[ArmModel]
    grasps: list[Grasp]
    obj: RigidObject
    q_slices: list[slice]
    v_slices: list[slice]
    object_joint: int
    object_q: slice
    object_v: slice
    ee_frames: list[int]
    constraints: list[pin.RigidConstraintModel]
    viscous: np.ndarray
    coulomb: np.ndarray
    coulomb_smoothing: np.ndarray
    baumgarte: tuple[float, float]
    #: stick-slip joints (:mod:`~coopmanip.sim.friction`), None when no joint has static friction
    static_friction: StaticFriction | None = None

    @property
    def n_agents(self) -> int:
        return len(self.arms)

    @property
    def planar(self) -> bool:
        return self.arms[0].task.dim < 6

    def chain_solver(self, requested: str) -> str:
        """The solver :meth:`create_data` uses for ``requested`` (one of :data:`CHAIN_SOLVERS`).

        ``"blockwise"`` needs a spatial chain of arms with at least 6 joints each;
        others keep ``"constraint_dynamics"``.
        """
        if requested not in CHAIN_SOLVERS:
            raise ValueError(f"chain solver {requested!r} unknown; use one of {', '.join(CHAIN_SOLVERS)}")
        if requested == "blockwise" and blockwise_layout(self) is None:
            return "constraint_dynamics"
        return requested

    def create_data(self, solver: str = "constraint_dynamics") -> PlantData:
        """Scratch space; ``solver`` chooses how the chain is solved (:meth:`chain_solver`).

        Both solvers give the same accelerations, grasp wrenches and projections
        to round-off (1e-14 relative, tests/sim/test_blockwise.py); in Python the
        block-wise one is the slower (many small calls), in C++ the faster.
        """
        # Planar arms leave the out-of-plane rows of the 6-D welds redundant (the
        # same three object coordinates held by every grasp): the constraint
        # Jacobian is rank-deficient and needs Pinocchio's proximal iterations
        # (mu > 0). Spatial chains are full rank and solved exactly in one pass.
        prox = (
            pin.ProximalSettings(1e-13, 1e-13, 1e-6, 50) if self.planar else pin.ProximalSettings(1e-12, 1e-12, 0.0, 1)
        )
        d = PlantData(self.model.createData(), [c.createData() for c in self.constraints], prox=prox)
        d.layout = blockwise_layout(self) if self.chain_solver(solver) == "blockwise" else None
        set_active_grasps(self, d, [True] * self.n_agents)
        return d


@dataclass(eq=False)
class PlantData:
    """Scratch space of the plant, with the currently active grasp constraints."""

    pin_data: pin.Data
    constraint_data: list[pin.RigidConstraintData]
    active: list[bool] = field(default_factory=list)
    # the active constraints, as constraintDynamics takes them (set by set_active_grasps)
    _cms: pin.StdVec_RigidConstraintModel = field(default_factory=pin.StdVec_RigidConstraintModel)
    _cds: pin.StdVec_RigidConstraintData = field(default_factory=pin.StdVec_RigidConstraintData)
    prox: pin.ProximalSettings = field(default_factory=lambda: pin.ProximalSettings(1e-12, 1e-12, 0.0, 1))
    #: set when the chain is solved block-wise (:mod:`~coopmanip.sim.blockwise`)
    layout: BlockwiseLayout | None = None
    #: block-wise chain solves so far, and how many of them fell back to constraintDynamics
    #: (an arm's block not positive definite: a singular arm); the loops report the first
    blockwise_solves: int = 0
    blockwise_fallbacks: int = 0
    #: the stick-slip joints' modes over the current step (:func:`begin_step`)
    stick: StickState = field(default_factory=StickState)


def set_active_grasps(plant: PlantModel, data: PlantData, active: Sequence[bool]) -> None:
    """Choose which grasp constraints act (an agent that lets go is removed)."""
    data.active = [bool(a) for a in active]
    cms, cds = pin.StdVec_RigidConstraintModel(), pin.StdVec_RigidConstraintData()
    for cm, cd, a in zip(plant.constraints, data.constraint_data, data.active):
        if a:
            cms.append(cm)
            cds.append(cd)
    data._cms, data._cds = cms, cds
    pin.initConstraintDynamics(plant.model, data.pin_data, cms, cds)


def true_arm(arm: ArmModel, truth: ArmTruth, index: int = 0) -> ArmModel:
    """A copy of ``arm`` with the true inertias (``link_mass_scale``) and armature.

    Friction is not part of the returned model (the plant adds it).
    """
    m = pin.Model(arm.model)
    nb = m.njoints - 1
    scale = np.broadcast_to(np.asarray(truth.link_mass_scale, dtype=float), (nb,))
    if np.any(scale <= 0):
        raise InputError(f"agent {index}: link_mass_scale must be positive")
    for j in range(1, m.njoints):
        I = m.inertias[j]
        m.inertias[j] = pin.Inertia(I.mass * scale[j - 1], I.lever, I.inertia * scale[j - 1])
    if truth.armature is not None:
        m.armature = np.asarray(truth.armature, dtype=float)
    return dataclasses.replace(arm, model=m)


def _per_dof(x, n: int, what: str) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(x, dtype=float), (n,)).copy()
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise InputError(f"{what} must be finite and non-negative")
    return arr


def _grasp_constraints(
    model: pin.Model, ee: Sequence[int], grasps: Sequence[Grasp], jo: int, baumgarte: tuple[float, float]
) -> list:
    """One 6-D weld per grasp: the end-effector frame ``ee[i]`` moved by ``X_EO`` onto the object joint ``jo``."""
    cms = []
    for i, (fid, g) in enumerate(zip(ee, grasps)):
        f = model.frames[fid]
        cm = pin.RigidConstraintModel(
            pin.ContactType.CONTACT_6D,
            model,
            f.parentJoint,
            f.placement * g.X_EO,
            jo,
            pin.SE3.Identity(),
            pin.ReferenceFrame.LOCAL,
        )
        cm.name = f"grasp{i}"
        bp = cm.m_baumgarte_parameters
        bp.Kp, bp.Kd = float(baumgarte[0]), float(baumgarte[1])
        cm.setBaumgarteCorrectorParameters(bp)
        cms.append(cm)
    return cms


def build_plant(
    arms: Sequence[ArmModel],
    grasps: Sequence[Grasp],
    obj: RigidObject,
    truths: Sequence[ArmTruth] | None = None,
    gravity_W: np.ndarray = GRAVITY_W,
    baumgarte: tuple[float, float] = (100.0, 20.0),
) -> PlantModel:
    """Assemble the plant from the arms (placed in the world), their grasps and the true object.

    ``baumgarte = (Kp, Kd)`` stabilizes the constraint drift between the
    projections of :func:`project_to_constraints` (1/s^2, 1/s).
    """
    if len(arms) != len(grasps):
        raise ValueError("build_plant: one grasp per arm")
    truths = list(truths) if truths is not None else [ArmTruth()] * len(arms)
    model = pin.Model()
    q_sl, v_sl, visc, coul, smooth, armature, static, vstick = [], [], [], [], [], [], [], []
    for i, (arm, tr) in enumerate(zip(arms, truths)):
        m = pin.Model(true_arm(arm, tr, i).model)
        for j in range(1, m.njoints):
            m.names[j] = f"a{i}/{m.names[j]}"
        for k in range(len(m.frames)):
            m.frames[k].name = f"a{i}/{m.frames[k].name}"
        q0, v0 = model.nq, model.nv
        model = pin.appendModel(model, m, 0, pin.SE3.Identity())
        q_sl.append(slice(q0, q0 + arm.nq))
        v_sl.append(slice(v0, v0 + arm.nv))
        visc.append(_per_dof(tr.viscous_friction, arm.nv, f"agent {i} viscous_friction"))
        coul.append(_per_dof(tr.coulomb_friction, arm.nv, f"agent {i} coulomb_friction"))
        static.append(_per_dof(tr.static_friction, arm.nv, f"agent {i} static_friction"))
        vstick.append(_per_dof(tr.stick_velocity, arm.nv, f"agent {i} stick_velocity"))
        if np.any((static[-1] > 0) & (static[-1] < coul[-1])):
            raise InputError(f"agent {i}: static_friction must be >= coulomb_friction at every joint that has it")
        smooth.append(np.full(arm.nv, float(tr.coulomb_smoothing)))
        armature.append(np.asarray(tr.armature if tr.armature is not None else arm.model.armature, dtype=float))
    # Frame indices shift while models are appended: look them up at the end.
    ee = [model.getFrameId(f"a{i}/{arm.ee_frame}") for i, arm in enumerate(arms)]
    jo = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "object")
    model.appendBodyToJoint(jo, obj.spatial_inertia(), pin.SE3.Identity())
    model.addBodyFrame("object", jo, pin.SE3.Identity(), 0)
    # appendModel does not carry armature over; the object has none.
    model.armature = np.concatenate(armature + [np.zeros(6)])
    model.gravity = pin.Motion(np.asarray(gravity_W, dtype=float), np.zeros(3))
    cms = _grasp_constraints(model, ee, grasps, jo, baumgarte)
    iq, iv = model.idx_qs[jo], model.idx_vs[jo]
    coulomb, sf = np.concatenate(coul), None
    if any(np.any(s > 0) for s in static):
        # The stick-slip joints' Coulomb level moves into their own model (not the tanh one).
        st = np.concatenate(static)
        if np.any(np.concatenate(vstick)[st > 0] <= 0):
            raise InputError("stick_velocity must be positive (rad/s) where static_friction is set")
        sf = StaticFriction(st, np.where(st > 0, coulomb, 0.0), np.concatenate(vstick))
        coulomb = np.where(st > 0, 0.0, coulomb)
    return PlantModel(
        model,
        list(arms),
        list(grasps),
        obj,
        q_sl,
        v_sl,
        jo,
        slice(iq, iq + 7),
        slice(iv, iv + 6),
        ee,
        cms,
        np.concatenate(visc),
        coulomb,
        np.concatenate(smooth),
        (float(baumgarte[0]), float(baumgarte[1])),
        sf,
    )


# --- object state in world terms ------------------------------------------------


def object_pose(plant: PlantModel, q: np.ndarray) -> pin.SE3:
    """``X_WO`` from the plant configuration."""
    return pin.XYZQUATToSE3(q[plant.object_q])


def object_twist(plant: PlantModel, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``[pdot_O; omega_O]`` in world axes from the free-flyer's body twist."""
    R = pin.Quaternion(q[plant.object_q][3:7]).matrix()
    nu = v[plant.object_v]
    return np.concatenate((R @ nu[:3], R @ nu[3:]))


def consistent_state(
    plant: PlantModel,
    X_WO: pin.SE3,
    v_O: np.ndarray | None = None,
    q0: Sequence[np.ndarray | None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Plant ``(q, v)`` with every grasp closed at object pose ``X_WO`` and twist ``v_O`` (world)."""
    v_O = np.zeros(6) if v_O is None else np.asarray(v_O, dtype=float)
    datas = [a.create_data() for a in plant.arms]
    st = solve_chain_state(plant.arms, datas, plant.grasps, X_WO, v_O, q0)
    q = np.zeros(plant.model.nq)
    v = np.zeros(plant.model.nv)
    for i in range(plant.n_agents):
        q[plant.q_slices[i]] = st.q[i]
        v[plant.v_slices[i]] = st.v[i]
    q[plant.object_q] = pin.SE3ToXYZQUAT(X_WO)
    R = X_WO.rotation
    v[plant.object_v] = np.concatenate((R.T @ v_O[:3], R.T @ v_O[3:]))
    return q, v


# --- dynamics ---------------------------------------------------------------------


@dataclass(frozen=True)
class PlantAcceleration:
    """Result of :func:`forward_dynamics`.

    ``a``: plant joint accelerations (nv). ``wrench_O``: (N, 6) wrench of each
    grasp on the object at ``O``, world axes ``[force; moment]``. ``wrench_E``:
    (N, 6) the paper's ``f_i``, the same wrench referred to the grasp point
    ``E_i`` (``wrench_O = J_Oi^T wrench_E``). Rows of released grasps are zero.
    """

    a: np.ndarray
    wrench_O: np.ndarray
    wrench_E: np.ndarray


def friction_torque(plant: PlantModel, v: np.ndarray) -> np.ndarray:
    """Joint friction of the true arms (N m), zero on the object's free-flyer."""
    out = np.zeros(plant.model.nv)
    n = plant.object_v.start
    vv = v[:n]
    out[:n] = -plant.viscous * vv - plant.coulomb * np.tanh(vv / plant.coulomb_smoothing)
    return out


def _generalized_force(plant: PlantModel, q, v, tau, object_wrench_W) -> tuple[np.ndarray, np.ndarray]:
    """The plant's generalized force (arm torques plus friction, the object's body wrench) and ``R_WO``."""
    t = np.array(tau, dtype=float)
    t += friction_torque(plant, v)
    R = pin.Quaternion(q[plant.object_q][3:7]).matrix()
    if object_wrench_W is not None:
        # A free-flyer's generalized force is the body wrench at its origin in local axes.
        t[plant.object_v] = np.concatenate((R.T @ object_wrench_W[:3], R.T @ object_wrench_W[3:]))
    else:
        t[plant.object_v] = 0.0
    return t, R


def _solve(plant: PlantModel, data: PlantData, q, v, t) -> tuple[np.ndarray, list]:
    """The chain's accelerations and grasp multipliers under generalized force ``t``."""
    # The block-wise solve falls back to Pinocchio's KKT factorization where an arm's
    # block is not positive definite (a singular arm); counted, so that it is never silent.
    solved = None
    if data.layout is not None:
        solved = blockwise_dynamics(plant, data.layout, data, q, v, t)
        data.blockwise_solves += 1
        data.blockwise_fallbacks += solved is None
    if solved is None:
        a = pin.constraintDynamics(plant.model, data.pin_data, q, v, t, data._cms, data._cds, data.prox)
        return np.array(a), [cd.contact_force.vector for cd in data._cds]
    return solved


def _chain(plant: PlantModel, data: PlantData, q, v):
    """``(solve, operators)`` of the chain at ``(q, v)`` for :mod:`~coopmanip.sim.friction`."""

    def operators() -> tuple[np.ndarray, np.ndarray]:
        M = pin.crba(plant.model, data.pin_data, q)  # upper triangle, armature included
        M = np.triu(M) + np.triu(M, 1).T
        Jc = _constraint_jacobian(plant, data, q) if len(data._cms) else np.zeros((0, plant.model.nv))
        return M, Jc

    return (lambda t: _solve(plant, data, q, v, t)[0]), operators


def begin_step(
    plant: PlantModel, data: PlantData, q: np.ndarray, v: np.ndarray, tau: np.ndarray, object_wrench_W=None
) -> np.ndarray:
    """At an integration step's start: decide which stick-slip joints stay at rest over the step
    (:func:`~coopmanip.sim.friction.decide_stick_set`, into ``data.stick``) and return ``v`` with
    their velocities at zero (:func:`~coopmanip.sim.friction.rest_velocity`). ``v`` itself when the
    plant has no static friction."""
    if plant.static_friction is None:
        return v
    t, _ = _generalized_force(plant, q, v, tau, object_wrench_W)
    solve, operators = _chain(plant, data, q, v)
    ops: list = []  # M and J_c at q, computed once, when needed

    def once() -> tuple[np.ndarray, np.ndarray]:
        if not ops:
            ops.extend(operators())
        return ops[0], ops[1]

    L = decide_stick_set(plant.static_friction, data.stick, v, t, solve, once)
    return rest_velocity(*once(), L, v) if len(L) else v


def forward_dynamics(
    plant: PlantModel,
    data: PlantData,
    q: np.ndarray,
    v: np.ndarray,
    tau: np.ndarray,
    object_wrench_W: np.ndarray | None = None,
    wrenches: bool = True,
) -> PlantAcceleration:
    """Constrained forward dynamics.

    ``tau`` (plant nv): joint torques of the arms (the object's 6 entries are
    ignored and replaced by ``object_wrench_W``, an external wrench at ``O``
    in world axes, e.g. minus the paper's ``d_O``). Joint friction is added.
    ``wrenches=False`` skips the grasp wrenches (zeros), e.g. in inner RK stages.
    """
    t, R = _generalized_force(plant, q, v, tau, object_wrench_W)
    if plant.static_friction is not None:  # stick-slip joints: sliding, or held at rest (sim/friction.py)
        t = applied_torque(plant.static_friction, data.stick, v, t, *_chain(plant, data, q, v))
    a, lams = _solve(plant, data, q, v, t)
    N = plant.n_agents
    wO = np.zeros((N, 6))
    wE = np.zeros((N, 6))
    if not wrenches:
        return PlantAcceleration(np.array(a), wO, wE)
    k = 0
    for i in range(N):
        if not data.active[i]:
            continue
        lam = lams[k]  # on the arm side, in the object frame at O: [force; moment]
        k += 1
        wO[i, :3] = -(R @ lam[:3])
        wO[i, 3:] = -(R @ lam[3:])
        # wrench_O = J_Oi^T wrench_E  <=>  same force, moment n_E = n_O + p_EO_W x F.
        p_EO_W = R @ plant.grasps[i].p_EO_O
        wE[i, :3] = wO[i, :3]
        wE[i, 3:] = wO[i, 3:] + cross(p_EO_W, wO[i, :3])
    return PlantAcceleration(np.array(a), wO, wE)


def _constraint_jacobian(plant: PlantModel, data: PlantData, q: np.ndarray) -> np.ndarray:
    m, d = plant.model, data.pin_data
    pin.computeJointJacobians(m, d, q)
    for cm, cd in zip(data._cms, data._cds):
        cm.calc(m, d, cd)
    return pin.getConstraintsJacobian(m, d, data._cms, data._cds)


def _grasp_errors(plant: PlantModel, data: PlantData, q: np.ndarray, kinematics: bool = True) -> list[pin.SE3]:
    m, d = plant.model, data.pin_data
    if kinematics:
        pin.forwardKinematics(m, d, q)
    out = []
    for cm, a in zip(plant.constraints, data.active):
        if a:
            out.append((d.oMi[cm.joint1_id] * cm.joint1_placement).actInv(d.oMi[cm.joint2_id] * cm.joint2_placement))
    return out


def constraint_residual(plant: PlantModel, data: PlantData, q: np.ndarray) -> tuple[float, float]:
    """Worst grasp error over active grasps: (position in m, rotation angle in rad)."""
    errs = _grasp_errors(plant, data, q)
    if not errs:
        return 0.0, 0.0
    pos = max(float(np.linalg.norm(e.translation)) for e in errs)
    rot = max(float(np.linalg.norm(pin.log3(e.rotation))) for e in errs)
    return pos, rot


def _factor(Jc: np.ndarray):
    # The tiny ridge only matters for rank-deficient (planar) Jacobians, whose
    # redundant rows it resolves in the least-squares sense.
    JJ = Jc @ Jc.T
    return cho_factor(JJ + 1e-12 * max(1.0, float(np.trace(JJ)) / len(JJ)) * np.eye(len(JJ)))


def project_to_constraints(
    plant: PlantModel,
    data: PlantData,
    q: np.ndarray,
    v: np.ndarray,
    tol: float = 1e-12,
    max_iter: int = 3,
) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton projection of ``q`` onto the closed-chain manifold, then ``v`` onto ``J_c v = 0``.

    ``d/dt log6(c1Mc2) = -J_c v`` for Pinocchio's constraint Jacobian, so the
    position step is ``dq = J_c^+ r`` (minimum norm). The velocity step removes
    the constraint-violating part, ``v <- v - J_c^+ J_c v``.
    """
    if not any(data.active):
        return q, v
    if data.layout is not None:

        def residuals(qq: np.ndarray) -> np.ndarray:
            return np.concatenate([pin.log6(e).vector for e in _grasp_errors(plant, data, qq)])

        return blockwise_projection(plant, data.layout, data, q, v, residuals, tol, max_iter)
    Jc = cho = None
    for _ in range(max_iter):
        errs = _grasp_errors(plant, data, q)
        r = np.concatenate([pin.log6(e).vector for e in errs])
        if np.abs(r).max() < tol:
            break
        Jc = _constraint_jacobian(plant, data, q)
        cho = _factor(Jc)
        q = pin.integrate(plant.model, q, Jc.T @ cho_solve(cho, r))
    # The velocity projection reuses the last factorization: after a step of
    # size ~1e-9 the Jacobian changes by far less than the tolerance.
    if Jc is None:
        Jc = _constraint_jacobian(plant, data, q)
        cho = _factor(Jc)
    v = v - Jc.T @ cho_solve(cho, Jc @ v)
    return q, v


def mechanical_energy(plant: PlantModel, data: PlantData, q: np.ndarray, v: np.ndarray) -> float:
    """Kinetic (Pinocchio's includes the rotor armature) plus gravitational potential energy (J)."""
    m, d = plant.model, data.pin_data
    return float(pin.computeKineticEnergy(m, d, q, v) + pin.computePotentialEnergy(m, d, q))
