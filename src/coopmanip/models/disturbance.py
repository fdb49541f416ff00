"""The paper's disturbance regressors ``delta_i``, ``delta_O`` (erratum 10, docs/conventions.md).

Shared by the plant (which applies ``d = delta dbar`` with the true ``dbar``)
and the adaptive controller (which knows ``delta`` and estimates ``dbar``).
Both are diagonal, so they are returned as their diagonals.
"""

from __future__ import annotations

import numpy as np

from ..conventions import representation_jacobian, rpy_from_matrix
from .task import TaskSpace

__all__ = ["paper_delta_agent", "paper_delta_object", "object_pose_norm"]


def paper_delta_agent(t: float, q_i: np.ndarray, dq_i: np.ndarray, omega: float, phase: float) -> np.ndarray:
    """Diagonal of ``delta_i(q_i, qdot_i, t) = diag(||q_i|| sin(w t + phi) 1 + qdot_i)``."""
    return np.linalg.norm(q_i) * np.sin(omega * t + phase) + dq_i


def object_pose_norm(
    task: TaskSpace, p_WO: np.ndarray, R_WO: np.ndarray, v_O: np.ndarray, which: str = "pose"
) -> float:
    """``||x_O||`` (``which="pose"``: position and roll-pitch-yaw) or ``||xdot_O||``
    (``"pose_rate"``: ``J_O(eta) v_O``), restricted to the task coordinates."""
    eta = rpy_from_matrix(R_WO)
    if which == "pose":
        x = np.concatenate((p_WO, eta))
    elif which == "pose_rate":
        x = representation_jacobian(eta) @ v_O
    else:
        raise ValueError(f"object_norm must be 'pose' or 'pose_rate', got {which!r}")
    return float(np.linalg.norm(task.vec(x)))


def paper_delta_object(t: float, x_norm: float, v_O_task: np.ndarray, omega: float, phase: float) -> np.ndarray:
    """Diagonal of ``delta_O = diag(||x_O|| sin(w t + phi) 1 + v_O)`` (task coordinates)."""
    return x_norm * np.sin(omega * t + phase) + v_O_task
