"""The paper's coupled dynamics ``M~ vdot_O + C~ v_O + g~ = G^T u`` (eq. "coupled dynamics").

    M~ = M_O + G^T M G,   C~ = C_O + G^T C G + G^T M Gdot,   g~ = g_O + G^T g

with the agents' task-space terms ``M, C, g`` (block-diagonal) and the grasp
matrix ``G``. All in the scenario's task coordinates (6-D, or x-z-pitch for
planar arms); Lemma 1 (``Mdot~ - 2 C~`` skew) is checked in the tests.
This is a whole-system model for analysis and tests; controllers never see it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..models.arm import ArmData, ArmModel, ee_jacobian, ee_placement, task_dynamics
from ..models.grasp import Grasp, grasp_jacobian, grasp_jacobian_dot, object_pose_from_ee, object_twist_from_ee
from ..models.object import GRAVITY_W, RigidObject, object_coriolis_matrix, object_gravity, object_mass_matrix

__all__ = ["AgentState", "CoupledDynamics", "coupled_dynamics"]


@dataclass(frozen=True, eq=False)
class AgentState:
    """One agent in the chain: its arm, scratch data, grasp and joint state."""

    arm: ArmModel
    data: ArmData
    grasp: Grasp
    q: np.ndarray
    v: np.ndarray


@dataclass(frozen=True)
class CoupledDynamics:
    """Whole-chain terms in task coordinates (k = 6 spatial, 3 planar).

    ``X_WO``, ``v_O`` are computed by agent 0's kinematics; ``G`` is (kN x k).
    """

    M: np.ndarray
    C: np.ndarray
    g: np.ndarray
    G: np.ndarray
    X_WO: pin.SE3
    v_O: np.ndarray


def coupled_dynamics(
    agents: Sequence[AgentState],
    obj_params: np.ndarray | RigidObject,
    gravity_W: np.ndarray = GRAVITY_W,
) -> CoupledDynamics:
    """``M~, C~, g~`` at a closed-chain state (consistent ``q_i``, ``qdot_i``)."""
    theta = obj_params.parameters() if isinstance(obj_params, RigidObject) else np.asarray(obj_params)
    task = agents[0].arm.task
    if any(a.arm.task.rows != task.rows for a in agents):
        raise ValueError("all agents of one chain must share a task space")
    a0 = agents[0]
    X_WE0 = ee_placement(a0.arm, a0.data, a0.q)
    X_WO = object_pose_from_ee(X_WE0, a0.grasp)
    R = X_WO.rotation
    v_O = object_twist_from_ee(ee_jacobian(a0.arm, a0.data, a0.q) @ a0.v, R @ a0.grasp.p_EO_O)
    M = task.mat(object_mass_matrix(theta, R))
    C = task.mat(object_coriolis_matrix(theta, R, v_O))
    g = task.vec(object_gravity(theta, R, gravity_W))
    blocks = []
    for a in agents:
        X_WE = ee_placement(a.arm, a.data, a.q)
        p_EO_W = X_WE.rotation @ a.grasp.X_EO.translation
        Jo = task.mat(grasp_jacobian(p_EO_W))
        Jod = task.mat(grasp_jacobian_dot(p_EO_W, v_O[3:]))
        td = task_dynamics(a.arm, a.data, a.q, a.v)
        M = M + Jo.T @ td.M @ Jo
        C = C + Jo.T @ (td.C @ Jo + td.M @ Jod)
        g = g + Jo.T @ td.g
        blocks.append(Jo)
    return CoupledDynamics(0.5 * (M + M.T), C, g, np.vstack(blocks), X_WO, task.vec(v_O))
