"""Closed-chain states: arm configurations and velocities consistent with an object motion."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import InputError
from .arm import CLOSURE_TOLERANCE, ArmData, ArmModel, IKResult, inverse_kinematics, off_task_error, task_jacobian
from .grasp import Grasp, grasp_jacobian

__all__ = ["ChainInfeasibleError", "ChainState", "solve_chain_state"]


class ChainInfeasibleError(InputError):
    """Some arm cannot reach its grasp on the object at the asked pose."""


@dataclass(frozen=True)
class ChainState:
    """Joint positions and velocities of every agent for one object pose and twist."""

    q: list[np.ndarray]
    v: list[np.ndarray]
    ik: list[IKResult]


def solve_chain_state(
    arms: Sequence[ArmModel],
    datas: Sequence[ArmData],
    grasps: Sequence[Grasp],
    X_WO: pin.SE3,
    v_O: np.ndarray | None = None,
    q0: Sequence[np.ndarray | None] | None = None,
    tol: float = 1e-11,
) -> ChainState:
    """IK of every arm onto ``X_WE = X_WO X_EO^-1``, then ``qdot_i = J_i^+ J_Oi v_O``.

    ``v_O`` is the object twist ``[pdot_O; omega_O]`` (world, 6-vector; zero by
    default). For a redundant arm the minimum-norm joint velocity is used.
    Raises :class:`ChainInfeasibleError` naming the agent that cannot reach, or whose grasp
    misses in the coordinates its task does not control (a planar arm's grasp out of its
    plane: :func:`~coopmanip.models.arm.off_task_error`), by more than
    :data:`~coopmanip.models.arm.CLOSURE_TOLERANCE`.
    """
    v_O = np.zeros(6) if v_O is None else np.asarray(v_O, dtype=float)
    q0 = [None] * len(arms) if q0 is None else list(q0)
    qs, vs, iks = [], [], []
    for i, (arm, data, grasp) in enumerate(zip(arms, datas, grasps)):
        target = X_WO * grasp.X_OE
        res = inverse_kinematics(arm, data, target, q0[i], tol=tol)
        if not res.success:
            raise ChainInfeasibleError(
                f"agent {i} ({arm.name}): cannot reach its grasp at the object pose "
                f"({res.message}); move its base closer or change the grasp"
            )
        miss = off_task_error(arm, data, res.q, target)
        if not miss.closes:
            raise ChainInfeasibleError(
                f"agent {i} ({arm.name}): its grasp cannot be closed at the object pose: the end effector is "
                f"{miss.describe()}, outside the {arm.task.name} coordinates the arm moves in (more than "
                f"{CLOSURE_TOLERANCE:g} m or rad); put the grasp and the object in the arm's plane of motion "
                "(arms[].grasp, trajectory, initial) or use a spatial arm"
            )
        J = task_jacobian(arm, data, res.q)
        p_EO_W = X_WO.rotation @ grasp.p_EO_O
        v_E = arm.task.vec(grasp_jacobian(p_EO_W) @ v_O)
        qs.append(res.q)
        vs.append(np.linalg.pinv(J) @ v_E)
        iks.append(res)
    return ChainState(qs, vs, iks)
