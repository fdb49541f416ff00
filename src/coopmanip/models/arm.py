"""One robot arm on Pinocchio: kinematics, joint- and task-space dynamics, regressors.

Pinocchio's habit: an immutable :class:`ArmModel` and a scratch :class:`ArmData`,
and stateless functions of ``(arm, data, q, v, ...)``. Frames (Drake monogram):
``W`` world, ``B`` arm base, ``E`` end-effector. Twists are ``[linear; angular]``
in world-aligned axes, the linear part being the velocity of the frame origin
(Pinocchio's ``LOCAL_WORLD_ALIGNED``). Units: m, rad, s, kg, N, N m.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import InputError
from .robots import RobotDescription, describe_robot
from .task import TaskSpace

__all__ = [
    "ArmModel",
    "ArmData",
    "load_arm",
    "SingularConfigurationError",
    "IKResult",
    "TaskDynamics",
    "ee_placement",
    "ee_jacobian",
    "ee_jacobian_dot",
    "ee_twist",
    "mass_matrix",
    "coriolis_matrix",
    "gravity_torque",
    "inertial_parameters",
    "joint_regressor",
    "task_jacobian",
    "task_dynamics",
    "task_regressor",
    "inverse_kinematics",
    "CLOSURE_TOLERANCE",
    "OffTaskError",
    "off_task_error",
    "manipulability",
    "jacobian_condition",
    "nullspace_projector",
    "joint_label",
]

log = logging.getLogger(__name__)
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class SingularConfigurationError(ValueError):
    """Task-space terms asked for where the task Jacobian is (nearly) singular."""


@dataclass(frozen=True, eq=False)
class ArmModel:
    """An arm placed in the world. Read-only after construction.

    Attributes:
        name: example-robot-data name, ``planar_widowx`` or a URDF path.
        model: Pinocchio model with the base placement ``X_WB`` folded in, so
            every placement it computes is already in the world frame.
        ee_frame, ee_frame_id: end-effector frame ``E``.
        X_WB: base placement in the world.
        task: controlled task coordinates (spatial or planar).
        max_condition: task Jacobians with a larger (1-norm) condition number
            are refused as singular by the task-space functions.
    """

    name: str
    model: pin.Model
    ee_frame: str
    ee_frame_id: int
    X_WB: pin.SE3
    task: TaskSpace
    description: RobotDescription
    max_condition: float = 1e4

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    @property
    def nparams(self) -> int:
        """Size of :func:`inertial_parameters`: 10 per body, then one armature per degree of freedom."""
        return 10 * (self.model.njoints - 1) + self.model.nv

    @property
    def is_redundant(self) -> bool:
        return self.nv > self.task.dim

    @property
    def position_lower(self) -> np.ndarray:
        return np.array(self.model.lowerPositionLimit)

    @property
    def position_upper(self) -> np.ndarray:
        return np.array(self.model.upperPositionLimit)

    @property
    def velocity_limit(self) -> np.ndarray:
        """rad/s (or m/s) per joint, from the URDF."""
        return np.array(self.model.velocityLimit)

    @property
    def effort_limit(self) -> np.ndarray:
        """N m (or N) per joint, from the URDF."""
        return np.array(self.model.effortLimit)

    def home(self) -> np.ndarray:
        """A configuration away from singularities (IK warm start)."""
        if self.description.home is not None and len(self.description.home) == self.nq:
            return np.array(self.description.home, dtype=float)
        return pin.neutral(self.model)

    def create_data(self) -> ArmData:
        return ArmData(self.model.createData())


@dataclass(eq=False)
class ArmData:
    """Scratch space for one arm. Not shared between agents or threads."""

    pin_data: pin.Data


def _place_base(model: pin.Model, X_WB: pin.SE3) -> None:
    """Fold the base placement into the joints and frames attached to the universe."""
    for j in range(1, model.njoints):
        if model.parents[j] == 0:
            model.jointPlacements[j] = X_WB * model.jointPlacements[j]
    for f in model.frames:
        if f.parentJoint == 0 and f.name != "universe":
            f.placement = X_WB * f.placement


def load_arm(
    robot: str,
    X_WB: pin.SE3 | None = None,
    ee_frame: str | None = None,
    max_condition: float = 1e4,
) -> ArmModel:
    """Build an arm from a shipped robot name or a URDF path, placed at ``X_WB``."""
    desc = describe_robot(robot, ee_frame)
    model = pin.buildModelFromUrdf(str(desc.urdf))
    if desc.locked_joints:
        ids = [model.getJointId(n) for n in desc.locked_joints]
        model = pin.buildReducedModel(model, ids, pin.neutral(model))
    if desc.armature is not None:
        model.armature = np.array(desc.armature, dtype=float)
    X_WB = pin.SE3.Identity() if X_WB is None else X_WB
    _place_base(model, X_WB)
    if not model.existFrame(desc.ee_frame):
        raise InputError(
            f"ee_frame {desc.ee_frame!r} is not a frame of {robot!r}; give one of its link frames: "
            + ", ".join(f.name for f in model.frames if f.type == pin.FrameType.BODY and f.name != "universe")
        )
    # A URDF link and a fixed joint may share a name (Unitree's z1: "gripperStator"); the link is the frame.
    matches = [i for i, f in enumerate(model.frames) if f.name == desc.ee_frame]
    fid = next((i for i in matches if model.frames[i].type == pin.FrameType.BODY), matches[0])
    return ArmModel(desc.name, model, desc.ee_frame, fid, X_WB.copy(), desc.task, desc, max_condition)


# --- kinematics --------------------------------------------------------------


def ee_placement(arm: ArmModel, data: ArmData, q: np.ndarray) -> pin.SE3:
    """``X_WE``: end-effector pose in the world."""
    pin.framesForwardKinematics(arm.model, data.pin_data, q)
    return data.pin_data.oMf[arm.ee_frame_id].copy()


def ee_jacobian(arm: ArmModel, data: ArmData, q: np.ndarray) -> np.ndarray:
    """``J_WE_W`` (6 x nv): geometric Jacobian, ``[pdot_E; omega_E] = J qdot`` in world axes."""
    return pin.computeFrameJacobian(arm.model, data.pin_data, q, arm.ee_frame_id, LWA)


def ee_jacobian_dot(arm: ArmModel, data: ArmData, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``d/dt J_WE_W`` along ``qdot = v`` (6 x nv), world-aligned."""
    d = data.pin_data
    pin.computeJointJacobiansTimeVariation(arm.model, d, q, v)
    pin.updateFramePlacements(arm.model, d)
    return pin.getFrameJacobianTimeVariation(arm.model, d, arm.ee_frame_id, LWA)


def ee_twist(arm: ArmModel, data: ArmData, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``[pdot_E; omega_E]`` in world axes (m/s, rad/s)."""
    return ee_jacobian(arm, data, q) @ v


# --- joint-space dynamics ----------------------------------------------------


def mass_matrix(arm: ArmModel, data: ArmData, q: np.ndarray) -> np.ndarray:
    """Joint-space inertia ``M(q)`` (symmetric, armature included)."""
    M = pin.crba(arm.model, data.pin_data, q)
    return np.triu(M) + np.triu(M, 1).T


def coriolis_matrix(arm: ArmModel, data: ArmData, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Christoffel-form ``C(q, qdot)``: ``Mdot - 2C`` is skew-symmetric."""
    return pin.computeCoriolisMatrix(arm.model, data.pin_data, q, v).copy()


def gravity_torque(arm: ArmModel, data: ArmData, q: np.ndarray) -> np.ndarray:
    """``g(q)`` (N m), with the model's gravity vector (default -9.81 z)."""
    return pin.computeGeneralizedGravity(arm.model, data.pin_data, q).copy()


def inertial_parameters(arm: ArmModel) -> np.ndarray:
    """``theta``: 10 parameters per body (Pinocchio order, about the joint frame),
    then one armature (reflected rotor inertia) per degree of freedom."""
    m = arm.model
    body = [m.inertias[j].toDynamicParameters() for j in range(1, m.njoints)]
    return np.concatenate(body + [np.array(m.armature)])


def joint_regressor(
    arm: ArmModel, data: ArmData, q: np.ndarray, v: np.ndarray, v_r: np.ndarray, a_r: np.ndarray
) -> np.ndarray:
    """Slotine-Li regressor ``Y`` with ``Y theta = M a_r + C(q, v) v_r + g``.

    Polarization of Pinocchio's RNEA regressor (erratum 5, docs/conventions.md): the
    Christoffel term is the symmetric bilinear form of ``v -> C(q, v) v``, so
    ``C(q, v) v_r = 1/4 [c(v + v_r) - c(v - v_r)]``; gravity cancels in the
    difference. Armature columns are ``diag(a_r)``, which Pinocchio's
    regressor leaves out.
    """
    m, d = arm.model, data.pin_data
    zero = np.zeros(arm.nv)
    Y_a = pin.computeJointTorqueRegressor(m, d, q, zero, a_r).copy()
    Y_p = pin.computeJointTorqueRegressor(m, d, q, v + v_r, zero).copy()
    Y_m = pin.computeJointTorqueRegressor(m, d, q, v - v_r, zero)
    Y = Y_a + 0.25 * (Y_p - Y_m)
    return np.hstack((Y, np.diag(a_r)))


# --- task space --------------------------------------------------------------


def task_jacobian(arm: ArmModel, data: ArmData, q: np.ndarray) -> np.ndarray:
    """``P J_WE_W`` (k x nv) with the arm's task selection ``P``."""
    return arm.task.rows_of(ee_jacobian(arm, data, q))


def jacobian_condition(arm: ArmModel, data: ArmData, q: np.ndarray) -> float:
    """2-norm condition number of the task Jacobian (inf when rank-deficient)."""
    s = np.linalg.svd(task_jacobian(arm, data, q), compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")


def manipulability(arm: ArmModel, data: ArmData, q: np.ndarray) -> float:
    """Yoshikawa's ``sqrt(det(J J^T))`` of the task Jacobian."""
    J = task_jacobian(arm, data, q)
    return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))


def nullspace_projector(arm: ArmModel, data: ArmData, q: np.ndarray) -> np.ndarray:
    """``I - J^+ J`` (nv x nv): joint motions that leave the task twist unchanged.

    Torques ``(I - J^T J^{+T}) tau_0`` = ``N^T tau_0`` do no work on the task.
    """
    J = task_jacobian(arm, data, q)
    return np.eye(arm.nv) - np.linalg.pinv(J) @ J


def _square_inverse(arm: ArmModel, J: np.ndarray) -> np.ndarray:
    """``J^-1``, refusing redundant arms and (near-)singular configurations."""
    if J.shape[0] != J.shape[1]:
        raise SingularConfigurationError(
            f"{arm.name}: task-space terms need as many joints ({arm.nv}) as task coordinates "
            f"({arm.task.dim}); use the joint-space terms and nullspace_projector for redundant arms"
        )
    try:
        Ji = np.linalg.inv(J)
    except np.linalg.LinAlgError:
        Ji = None
    # 1-norm condition number: as telling as the 2-norm one near a
    # singularity (they differ by at most a factor n) and needs no SVD.
    cond = np.inf if Ji is None else np.linalg.norm(J, 1) * np.linalg.norm(Ji, 1)
    if not cond < arm.max_condition:
        raise SingularConfigurationError(
            f"{arm.name}: task Jacobian condition number {cond:.3g} exceeds {arm.max_condition:.3g} "
            "(kinematic singularity); move the arm base or the grasp away from it"
        )
    assert Ji is not None  # a failed inverse has cond = inf and was refused above
    return Ji


@dataclass(frozen=True)
class TaskDynamics:
    """Task-space terms ``M_i vdot + C_i v + g_i = u_i`` of a square (non-redundant) arm.

    ``J``, ``Jdot`` are the task Jacobian and its time derivative; ``M``, ``C``,
    ``g`` satisfy ``Mdot - 2C`` skew, with ``C = J^-T (C_q - M_q J^-1 Jdot) J^-1``.
    """

    J: np.ndarray
    Jdot: np.ndarray
    J_inv: np.ndarray
    M: np.ndarray
    C: np.ndarray
    g: np.ndarray


def task_dynamics(arm: ArmModel, data: ArmData, q: np.ndarray, v: np.ndarray) -> TaskDynamics:
    """Task-space ``M_i, C_i, g_i`` at ``(q, v)``; refuses singular or redundant arms."""
    J = task_jacobian(arm, data, q)
    Ji = _square_inverse(arm, J)
    Jd = arm.task.rows_of(ee_jacobian_dot(arm, data, q, v))
    Mq = mass_matrix(arm, data, q)
    Cq = coriolis_matrix(arm, data, q, v)
    gq = gravity_torque(arm, data, q)
    M = Ji.T @ Mq @ Ji
    C = Ji.T @ (Cq - Mq @ Ji @ Jd) @ Ji
    return TaskDynamics(J, Jd, Ji, 0.5 * (M + M.T), C, Ji.T @ gq)


def task_regressor(
    arm: ArmModel,
    data: ArmData,
    q: np.ndarray,
    v: np.ndarray,
    v_r: np.ndarray,
    a_r: np.ndarray,
) -> np.ndarray:
    """Task-space Slotine-Li regressor ``Y_i`` (k x p): ``Y_i theta = M_i a_r + C_i v_r + g_i``.

    ``v_r``, ``a_r`` are task-space reference twist and its derivative;
    ``Y_i = J^-T Y_SL(q, v, qdot_r, qddot_r)`` with ``qdot_r = J^-1 v_r`` and
    ``qddot_r = J^-1 (a_r - Jdot qdot_r)`` (erratum 5, docs/conventions.md).
    """
    J = task_jacobian(arm, data, q)
    Ji = _square_inverse(arm, J)
    Jd = arm.task.rows_of(ee_jacobian_dot(arm, data, q, v))
    qd_r = Ji @ v_r
    qdd_r = Ji @ (a_r - Jd @ qd_r)
    return Ji.T @ joint_regressor(arm, data, q, v, qd_r, qdd_r)


# --- inverse kinematics ------------------------------------------------------


@dataclass(frozen=True)
class IKResult:
    """Outcome of :func:`inverse_kinematics`.

    ``error`` is the norm of the remaining task error (m and rad mixed, task
    coordinates only); ``success`` means ``error < tol`` within the joint limits.
    """

    q: np.ndarray
    success: bool
    error: float
    iterations: int
    message: str = ""


def _pose_error_W(X_WE: pin.SE3, X_target: pin.SE3) -> np.ndarray:
    """``[p_target - p; log3(R_target R^T)]`` in world axes."""
    ep = X_target.translation - X_WE.translation
    er = pin.log3(X_target.rotation @ X_WE.rotation.T)
    return np.concatenate((ep, er))


#: A grasp whose end-effector pose the arm misses by more than this (m or rad) in the coordinates
#: its task does not control cannot be closed: the plant's weld would start open by as much
#: (the Pinocchio plant's default drift tolerance, :data:`~coopmanip.sim.config.DRIFT_TOLERANCE`).
CLOSURE_TOLERANCE = 1e-6


@dataclass(frozen=True)
class OffTaskError:
    """How far the end effector at ``q`` is from a target pose in the coordinates its task
    space does not control (a planar arm's y, roll and yaw; nothing for a spatial arm):
    ``position`` (m) and ``angle`` (rad), world axes, and ``worst``, the name of the largest
    component (``"y"``, ``"roll"``, ...; ``""`` when there is none)."""

    position: float
    angle: float
    worst: str = ""

    @property
    def closes(self) -> bool:
        """Whether the grasp closes to within :data:`CLOSURE_TOLERANCE`."""
        return self.position <= CLOSURE_TOLERANCE and self.angle <= CLOSURE_TOLERANCE

    def describe(self) -> str:
        """``"0.3 m in y"``-style text of the miss (for messages)."""
        if self.worst in ("x", "y", "z"):
            return f"{self.position:.3g} m off in {self.worst}"
        return f"{self.angle:.3g} rad off in {self.worst}" if self.worst else "closed"


def off_task_error(arm: ArmModel, data: ArmData, q: np.ndarray, X_target: pin.SE3) -> OffTaskError:
    """The end effector's miss of ``X_target`` at ``q`` outside the arm's task coordinates.

    :func:`inverse_kinematics` matches the task coordinates only, so a planar arm "reaches"
    a grasp 0.3 m out of its plane; the rigid grasp then cannot close. World axes, like the
    task coordinates themselves (``TaskSpace``): ``[p_target - p; log3(R_target R^T)]``.
    """
    e = _pose_error_W(ee_placement(arm, data, q), X_target)
    free = np.ones(6, dtype=bool)
    free[list(arm.task.rows)] = False
    e = np.where(free, e, 0.0)
    if not np.any(free):
        return OffTaskError(0.0, 0.0)
    k = int(np.argmax(np.abs(e)))  # (m against rad: the largest miss names the message)
    names = ("x", "y", "z", "roll", "pitch", "yaw")
    return OffTaskError(float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:])), names[k] if e[k] != 0 else "")


def inverse_kinematics(
    arm: ArmModel,
    data: ArmData,
    X_target: pin.SE3,
    q0: np.ndarray | None = None,
    tol: float = 1e-10,
    max_iter: int = 1000,
    damping: float = 1e-6,
) -> IKResult:
    """Damped least-squares Newton iteration on SE(3) for ``X_WE = X_target``.

    Only the task coordinates are matched (for a planar arm: x, z and pitch).
    Warm-started at ``q0`` (default: the robot's home). Steps are taken with
    ``pin.integrate`` and kept inside the URDF joint limits: a joint at a
    limit whose step points outward is frozen for that step and the step is
    solved with the others (an active set), so that the iteration does not
    stall on a clipped limit. It stops when the error is below ``tol``, after
    ``max_iter`` iterations, or when 50 iterations in a row reduce the error
    by less than 1e-3 of itself. On failure ``message`` says what blocks it:
    the joints at their limits (1-based, with their URDF names) and the
    target's distance from the first joint against the arm's reach (m).
    """
    q = arm.home() if q0 is None else np.array(q0, dtype=float)
    lo, hi = arm.position_lower, arm.position_upper
    bounded = np.isfinite(lo) & np.isfinite(hi) & (hi > lo)
    if arm.nq == arm.nv:
        q[bounded] = np.clip(q[bounded], lo[bounded], hi[bounded])
    P = arm.task.P
    err = np.inf
    best, stall = np.inf, 0
    it = 0
    for it in range(1, max_iter + 1):
        X = ee_placement(arm, data, q)
        e = P @ _pose_error_W(X, X_target)
        err = float(np.linalg.norm(e))
        if err < tol:
            return IKResult(q, True, err, it)
        if err < best * (1 - 1e-3):
            best, stall = err, 0
        else:
            stall += 1
            if stall >= 50:
                break
        J = task_jacobian(arm, data, q)
        free = np.ones(arm.nv, dtype=bool)
        for _ in range(arm.nv):
            Jf = J[:, free]
            dq = np.zeros(arm.nv)
            dq[free] = Jf.T @ np.linalg.solve(Jf @ Jf.T + damping * np.eye(J.shape[0]), e)
            if arm.nq != arm.nv:
                break
            out = bounded & free & (((q <= lo) & (dq < 0)) | ((q >= hi) & (dq > 0)))
            if not np.any(out) or np.count_nonzero(free & ~out) == 0:
                break
            free &= ~out
        step = np.linalg.norm(dq)
        if step > 0.5:
            dq *= 0.5 / step
        q = pin.integrate(arm.model, q, dq)
        q[bounded] = np.clip(q[bounded], lo[bounded], hi[bounded])
    return IKResult(q, False, err, it, _ik_blocker(arm, data, q, X_target, err, it))


def joint_label(arm: ArmModel, k: int) -> str:
    """``"joint 4 (panda_joint4)"``: 1-based joint number and its URDF name, for the ``k``-th
    velocity coordinate (0-based)."""
    m = arm.model
    for j in range(1, m.njoints):
        if m.idx_vs[j] <= k < m.idx_vs[j] + m.nvs[j]:
            return f"joint {k + 1} ({m.names[j]})"
    return f"joint {k + 1}"


def _reach(arm: ArmModel) -> float:
    """An upper bound (m) of the end-effector's distance from the first joint: the sum of the link offsets."""
    m = arm.model
    r = sum(float(np.linalg.norm(m.jointPlacements[j].translation)) for j in range(2, m.njoints))
    return r + float(np.linalg.norm(m.frames[arm.ee_frame_id].placement.translation))


def _ik_blocker(arm: ArmModel, data: ArmData, q: np.ndarray, X_target: pin.SE3, err: float, it: int) -> str:
    """What keeps :func:`inverse_kinematics` from the target: joints at limits, or the distance."""
    lo, hi = arm.position_lower, arm.position_upper
    parts = []
    if arm.nq == arm.nv:
        tol = 1e-9
        for k in range(arm.nv):
            if np.isfinite(lo[k]) and q[k] <= lo[k] + tol:
                parts.append(f"{joint_label(arm, k)} at its lower limit {lo[k]:.4g} rad")
            elif np.isfinite(hi[k]) and q[k] >= hi[k] - tol:
                parts.append(f"{joint_label(arm, k)} at its upper limit {hi[k]:.4g} rad")
    pin.forwardKinematics(arm.model, data.pin_data, q)
    shoulder = data.pin_data.oMi[1].translation if arm.model.njoints > 1 else arm.X_WB.translation
    dist = float(np.linalg.norm(X_target.translation - shoulder))
    reach = _reach(arm)
    if dist > reach:
        parts.append(f"the target is {dist:.3f} m from the first joint, beyond the arm's reach of {reach:.3f} m")
    why = "; ".join(parts) if parts else f"the target is {dist:.3f} m from the first joint (reach {reach:.3f} m)"
    return f"IK stopped at task error {err:.3g} after {it} iterations: {why}"
