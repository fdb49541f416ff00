"""coopmanip_core: the compiled core of coopmanip (C++ on the `pin` wheel's Pinocchio), as thin
bindings. It imports nothing from coopmanip: the conversion from coopmanip's Python objects
lives in ``coopmanip.sim.compiled``.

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

* the control laws (module ``_laws``: every compiled law, ``_laws.LAWS`` by kind, each built
  from an ``AgentContext`` and a dict of its parameters) and the whole loop (:class:`Loop`).

The Pinocchio models travel as ``pinocchio.Model.saveToString()``, so both sides run exactly
the same model.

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
    "constraint_residual",
    "coriolis_matrix",
    "ee_jacobian",
    "ee_jacobian_dot",
    "ee_placement",
    "ee_twist",
    "eval_forcing",
    "forward_dynamics",
    "friction_torque",
    "gravity_torque",
    "inertial_parameters",
    "joint_regressor",
    "mass_matrix",
    "project_to_constraints",
    "set_active_grasps",
    "step",
    "task_dynamics",
    "task_jacobian",
    "task_regressor",
]

__version__ = "0.1.0"
pin_version = _BUILT_PIN



class SingularConfigurationError(ValueError):
    """Task-space terms asked for where the task Jacobian is (nearly) singular (from C++)."""


def use_exceptions(singular: type[BaseException], linalg: type[BaseException]) -> None:
    """The Python exception types the C++ code raises for a singular configuration and a failed
    factorization (a host library passes its own, so that its ``except`` clauses catch them;
    by default :class:`SingularConfigurationError` and ``numpy.linalg.LinAlgError``)."""
    _core._register_exceptions(singular, linalg)


use_exceptions(SingularConfigurationError, _np.linalg.LinAlgError)

# The whole sampled-data loop (module _loop).
from .loop import Loop  # noqa: E402

# Agent bundle files (bundle.py) and the installed example programs.
from .bundle import BUNDLE_FORMAT, BundleWriter, example_program, read_agent_arrays, write_bundle  # noqa: E402

__all__ += ["BUNDLE_FORMAT", "BundleWriter", "example_program", "read_agent_arrays", "use_exceptions", "write_bundle"]


def ee_placement(arm: ArmModel, data: ArmData, q) -> _pin.SE3:
    """``X_WE`` as a ``pinocchio.SE3`` (the C++ function returns the 4x4 matrix)."""
    return _pin.SE3(_core.ee_placement(arm, data, q))
