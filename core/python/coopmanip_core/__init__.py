"""coopmanip_core: the compiled core of coopmanip (C++ on the `pin` wheel's Pinocchio).

Mirrors of the Python reference, same names and argument orders:

* per arm (``coopmanip.models.arm``): :class:`ArmModel`, :class:`ArmData`,
  :func:`ee_placement`, :func:`ee_jacobian`, :func:`ee_jacobian_dot`, :func:`ee_twist`,
  :func:`mass_matrix`, :func:`coriolis_matrix`, :func:`gravity_torque`,
  :func:`inertial_parameters`, :func:`joint_regressor`, :func:`task_jacobian`,
  :func:`task_dynamics`, :func:`task_regressor`;
* the plant (``coopmanip.sim.plant``, ``coopmanip.sim.integrate``): :class:`PlantModel`,
  :class:`PlantData`, :func:`set_active_grasps`, :func:`friction_torque`,
  :func:`forward_dynamics`, :func:`constraint_residual`, :func:`project_to_constraints`,
  :func:`step` (forcing: :class:`Forcing` with the held arm torques and the paper's
  :class:`PaperAgentDisturbance` / :class:`PaperObjectDisturbance`).

Build the C++ objects from the Python ones with :func:`arm_from_python`,
:func:`plant_from_python` and :func:`forcing_from_python`: the Pinocchio models travel
as ``pinocchio.Model.saveToString()``, so both sides run exactly the same model.

The extension links to the ``libpinocchio_default.so`` of the ``pin`` wheel it was
built against; that library carries no version in its name, so the exact ``pin``
version is recorded at build time and checked here.
"""

from __future__ import annotations

import pinocchio as _pin

from ._build_info import PIN_VERSION as _BUILT_PIN

if _pin.__version__ != _BUILT_PIN:
    raise ImportError(
        f"coopmanip_core was built against pin {_BUILT_PIN} but pinocchio {_pin.__version__} is installed; "
        "rebuild it (make core)"
    )

import numpy as _np

from . import _core
from ._core import (  # noqa: F401
    ArmData,
    ArmModel,
    Forcing,
    GraspConstraint,
    PaperAgentDisturbance,
    PaperObjectDisturbance,
    PlantAcceleration,
    PlantData,
    PlantModel,
    StepResult,
    TaskDynamics,
    constraint_residual,
    coriolis_matrix,
    ee_jacobian,
    ee_jacobian_dot,
    ee_twist,
    eval_forcing,
    forward_dynamics,
    friction_torque,
    gravity_torque,
    inertial_parameters,
    joint_regressor,
    mass_matrix,
    project_to_constraints,
    set_active_grasps,
    step,
    task_dynamics,
    task_jacobian,
    task_regressor,
)

__all__ = [
    "ArmData",
    "ArmModel",
    "Forcing",
    "GraspConstraint",
    "Loop",
    "PaperAgentDisturbance",
    "PaperObjectDisturbance",
    "PlantAcceleration",
    "PlantData",
    "PlantModel",
    "SingularConfigurationError",
    "StepResult",
    "TaskDynamics",
    "arm_from_python",
    "constraint_residual",
    "coriolis_matrix",
    "ee_jacobian",
    "ee_jacobian_dot",
    "ee_placement",
    "ee_twist",
    "eval_forcing",
    "forcing_from_python",
    "forward_dynamics",
    "friction_torque",
    "gravity_torque",
    "inertial_parameters",
    "joint_regressor",
    "mass_matrix",
    "plant_from_python",
    "project_to_constraints",
    "set_active_grasps",
    "step",
    "task_dynamics",
    "task_jacobian",
    "task_regressor",
]

__version__ = "0.1.0"
pin_version = _BUILT_PIN

# The C++ SingularConfigurationError is raised as coopmanip's own (a ValueError), so
# callers' `except SingularConfigurationError` keep working whichever side computes.
try:
    from coopmanip.models.arm import SingularConfigurationError as _Base
except ImportError:  # coopmanip_core can be used without coopmanip
    _Base = ValueError


class SingularConfigurationError(_Base):
    """Task-space terms asked for where the task Jacobian is (nearly) singular (from C++)."""


_core._register_exceptions(SingularConfigurationError, _np.linalg.LinAlgError)

# The whole sampled-data loop (module _loop; coopmanip.sim.compiled checks for `Loop`).
from .loop import Loop  # noqa: E402

# Agent bundles for C++ loops without Python, and the installed example programs (bundle.py).
__all__ += ["example_program", "export_agent_bundle"]
from .bundle import example_program, export_agent_bundle  # noqa: E402


def ee_placement(arm: ArmModel, data: ArmData, q) -> _pin.SE3:
    """``X_WE`` as a ``pinocchio.SE3`` (the C++ function returns the 4x4 matrix)."""
    return _pin.SE3(_core.ee_placement(arm, data, q))


# --- glue: C++ objects from the Python reference's objects ---------------------------


def arm_from_python(arm) -> ArmModel:
    """C++ :class:`ArmModel` from a ``coopmanip.models.arm.ArmModel`` (same Pinocchio model)."""
    return ArmModel(
        arm.model.saveToString(),
        int(arm.ee_frame_id),
        [int(r) for r in arm.task.rows],
        arm.task.name,
        float(arm.max_condition),
        str(arm.name),
    )


def plant_from_python(plant, solver: str = "blockwise") -> PlantModel:
    """C++ :class:`PlantModel` from a ``coopmanip.sim.plant.PlantModel``.

    ``solver``: ``"blockwise"`` (arm by arm, where the chain allows it; see
    ``PlantModel.blockwise``) or ``"constraint_dynamics"`` (Pinocchio's KKT
    factorization), as ``coopmanip.sim.plant.PlantModel.create_data``.
    The multibody model travels as ``saveToString()``; the grasp welds as their joint
    ids, placements and Baumgarte gains read from the Python constraint models.
    """
    cons = []
    for cm in plant.constraints:
        if cm.type != _pin.ContactType.CONTACT_6D or cm.reference_frame != _pin.ReferenceFrame.LOCAL:
            raise ValueError("plant_from_python: only CONTACT_6D grasp welds in the LOCAL frame are supported")
        bp = cm.m_baumgarte_parameters
        cons.append(
            GraspConstraint(
                int(cm.joint1_id),
                _np.asarray(cm.joint1_placement.homogeneous),
                int(cm.joint2_id),
                _np.asarray(cm.joint2_placement.homogeneous),
                float(bp.Kp),
                float(bp.Kd),
                str(cm.name),
            )
        )
    return PlantModel(
        plant.model.saveToString(),
        [arm_from_python(a) for a in plant.arms],
        [_np.asarray(g.p_EO_O, dtype=float) for g in plant.grasps],
        [s.start for s in plant.q_slices],
        [s.start for s in plant.v_slices],
        int(plant.object_joint),
        plant.object_q.start,
        plant.object_v.start,
        [int(f) for f in plant.ee_frames],
        cons,
        _np.asarray(plant.viscous, dtype=float),
        _np.asarray(plant.coulomb, dtype=float),
        _np.asarray(plant.coulomb_smoothing, dtype=float),
        plant.chain_solver(solver) == "blockwise",
    )


def forcing_from_python(plant, disturbances=(), tau_held=None) -> Forcing:
    """C++ :class:`Forcing` from the Python plant, a sequence of disturbances and the held
    arm torques (plant nv, object entries ignored; zeros when ``None``).

    Only the paper's ``PaperAgentDisturbance`` and ``PaperObjectDisturbance`` have a C++
    form; anything else (``FunctionDisturbance``) raises ``TypeError``.
    """
    from coopmanip.sim.disturbances import PaperAgentDisturbance as PyAgent
    from coopmanip.sim.disturbances import PaperObjectDisturbance as PyObject

    k = plant.arms[0].task.dim
    agents, objects = [], []
    for d in disturbances:
        if not isinstance(d, (PyAgent, PyObject)):
            raise TypeError(f"{type(d).__name__} has no C++ form; only the paper's disturbances do")
        dbar = _np.broadcast_to(_np.asarray(d.dbar, dtype=float), (k,)).copy()
        if isinstance(d, PyAgent):
            agents.append(PaperAgentDisturbance(int(d.agent), dbar, float(d.omega), float(d.phase)))
        else:
            objects.append(PaperObjectDisturbance(dbar, float(d.omega), float(d.phase), str(d.object_norm)))
    tau = _np.zeros(plant.model.nv) if tau_held is None else _np.asarray(tau_held, dtype=float)
    return Forcing(tau, agents, objects)
