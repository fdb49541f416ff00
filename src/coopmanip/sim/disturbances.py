"""Unmodelled disturbances acting on the true plant.

The paper writes them on the left-hand side of the dynamics,
``M_i vdot_i + ... + d_i = u_i - f_i`` and ``M_O vdot_O + ... + d_O = f_O``,
so the plant applies ``-J_i^T d_i`` to agent i's joints and ``-d_O`` to the
object (task coordinates of the scenario, lifted to 6-D for planar tasks).

Paper models (simulation section; erratum 10 (docs/conventions.md)), read as diagonal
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

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

from ..models.arm import task_jacobian
from ..models.disturbance import object_pose_norm, paper_delta_agent, paper_delta_object
from .plant import PlantModel, object_pose, object_twist

__all__ = [
    "Disturbance",
    "PaperAgentDisturbance",
    "PaperObjectDisturbance",
    "FunctionDisturbance",
]


class Disturbance(Protocol):
    """Adds generalized forces to the plant at ``(t, q, v)`` (plant state)."""

    def joint_torque(self, plant: PlantModel, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray | None:
        """Applied torque on the plant's joints (plant nv; object entries ignored), N m."""

    def object_wrench(self, plant: PlantModel, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray | None:
        """Applied wrench on the object at ``O``, world axes ``[N; N m]``."""


@dataclass(frozen=True)
class PaperAgentDisturbance:
    """The paper's ``d_i`` on agent ``agent``; ``dbar`` has one entry per task coordinate."""

    agent: int
    dbar: np.ndarray | Sequence[float]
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
        if self.agent not in self._scratch:
            self._scratch[self.agent] = arm.create_data()
        data = self._scratch[self.agent]
        J = task_jacobian(arm, data, qi)
        out = np.zeros(plant.model.nv)
        out[plant.v_slices[self.agent]] = -J.T @ d_i
        return out

    def object_wrench(self, plant, t, q, v):
        return None


@dataclass(frozen=True)
class PaperObjectDisturbance:
    """The paper's ``d_O``; ``dbar`` has one entry per task coordinate."""

    dbar: np.ndarray | Sequence[float]
    omega: float
    phase: float
    object_norm: Literal["pose", "pose_rate"] = "pose"

    def joint_torque(self, plant, t, q, v):
        return None

    def object_wrench(self, plant, t, q, v):
        task = plant.arms[0].task
        X = object_pose(plant, q)
        vO = object_twist(plant, q, v)
        xn = object_pose_norm(task, X.translation, X.rotation, vO, self.object_norm)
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
