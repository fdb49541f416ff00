"""Unmodelled disturbances acting on the true plant.

The paper writes them on the left-hand side of the dynamics,
``M_i vdot_i + ... + d_i = u_i - f_i`` and ``M_O vdot_O + ... + d_O = f_O``,
so the plant applies ``-J_i^T d_i`` to agent i's joints and ``-d_O`` to the
object (task coordinates of the scenario, lifted to 6-D for planar tasks).

Paper models (simulation section; NOTES.md item 10), read as diagonal
regressors times constant unknown vectors ``dbar``:

    d_i = (||q_i|| sin(w_i t + phi_i) 1 + qdot_i) (.) dbar_i          (task dim)
    d_O = (||x_O|| sin(w_O t + phi_O) 1 + v_O) (.) dbar_O

Deviation (docs/deviations.md): the paper's ``d_O`` uses ``||xdot_O||``,
which with Euler-angle rates is unbounded at pitch pi/2 -- exactly where the
adaptive scenario's desired pitch goes. The default ``object_norm="pose"``
uses ``||x_O||`` (position and wrapped roll-pitch-yaw), the analogue of the
agents' ``||q_i||``; ``object_norm="pose_rate"`` gives the literal form.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Literal, Protocol, Sequence

import numpy as np

from ..conventions import representation_jacobian, rpy_from_matrix
from ..models.arm import task_jacobian
from .plant import PlantModel, object_pose, object_twist

__all__ = [
    "Disturbance",
    "PaperAgentDisturbance",
    "PaperObjectDisturbance",
    "FunctionDisturbance",
    "paper_delta_agent",
    "paper_delta_object",
]


class Disturbance(Protocol):
    """Adds generalized forces to the plant at ``(t, q, v)`` (plant state)."""

    def joint_torque(self, plant: PlantModel, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray | None:
        """Applied torque on the plant's joints (plant nv; object entries ignored), N m."""

    def object_wrench(self, plant: PlantModel, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray | None:
        """Applied wrench on the object at ``O``, world axes ``[N; N m]``."""


def paper_delta_agent(t: float, q_i: np.ndarray, dq_i: np.ndarray, omega: float, phase: float) -> np.ndarray:
    """Diagonal of the paper's ``delta_i(q_i, qdot_i, t)``: ``||q_i|| sin(w t + phi) + qdot_i``."""
    return np.linalg.norm(q_i) * np.sin(omega * t + phase) + dq_i


def paper_delta_object(
    t: float, x_norm: float, v_O_task: np.ndarray, omega: float, phase: float
) -> np.ndarray:
    """Diagonal of the paper's ``delta_O``: ``||x|| sin(w t + phi) + v_O`` (task coordinates)."""
    return x_norm * np.sin(omega * t + phase) + v_O_task


@dataclass(frozen=True)
class PaperAgentDisturbance:
    """The paper's ``d_i`` on agent ``agent``; ``dbar`` has one entry per task coordinate."""

    agent: int
    dbar: Sequence[float]
    omega: float
    phase: float
    _scratch: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def joint_torque(self, plant, t, q, v):
        arm = plant.arms[self.agent]
        qi, vi = q[plant.q_slices[self.agent]], v[plant.v_slices[self.agent]]
        if arm.nv != arm.task.dim:
            raise ValueError(
                f"agent {self.agent}: the paper's disturbance model needs as many joints as task "
                "coordinates; give a user disturbance function for redundant arms"
            )
        d_i = paper_delta_agent(t, qi, vi, self.omega, self.phase) * np.asarray(self.dbar, dtype=float)
        data = self._scratch.setdefault(id(plant), arm.create_data())
        J = task_jacobian(arm, data, qi)
        out = np.zeros(plant.model.nv)
        out[plant.v_slices[self.agent]] = -J.T @ d_i
        return out

    def object_wrench(self, plant, t, q, v):
        return None


@dataclass(frozen=True)
class PaperObjectDisturbance:
    """The paper's ``d_O``; ``dbar`` has one entry per task coordinate."""

    dbar: Sequence[float]
    omega: float
    phase: float
    object_norm: Literal["pose", "pose_rate"] = "pose"

    def joint_torque(self, plant, t, q, v):
        return None

    def object_wrench(self, plant, t, q, v):
        task = plant.arms[0].task
        X = object_pose(plant, q)
        vO = object_twist(plant, q, v)
        if self.object_norm == "pose":
            x = np.concatenate((X.translation, rpy_from_matrix(X.rotation)))
        else:
            x = representation_jacobian(rpy_from_matrix(X.rotation)) @ vO
        xn = float(np.linalg.norm(task.vec(x)))
        d_O = paper_delta_object(t, xn, task.vec(vO), self.omega, self.phase) * np.asarray(self.dbar, dtype=float)
        return -task.lift(d_O)


@dataclass(frozen=True)
class FunctionDisturbance:
    """User-given functions of ``(t, q, v)`` (plant state) for joint torques and/or the object wrench."""

    joint: Callable[[float, np.ndarray, np.ndarray], np.ndarray] | None = None
    obj: Callable[[float, np.ndarray, np.ndarray], np.ndarray] | None = None

    def joint_torque(self, plant, t, q, v):
        return None if self.joint is None else np.asarray(self.joint(t, q, v), dtype=float)

    def object_wrench(self, plant, t, q, v):
        return None if self.obj is None else np.asarray(self.obj(t, q, v), dtype=float)
