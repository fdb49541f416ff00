"""Scenario building blocks (pydantic, unknown keys rejected): poses, arms, object, trajectory,
distribution, disturbances, sensors, failures, simulation and outputs; each documented in docs/scenarios.md.

A spec that has a domain counterpart builds it by keyword (``to_domain()``),
and its validation is the domain object's own: a spec's validator builds the
domain object, so a rule is written once.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Annotated, ClassVar, Literal

import numpy as np
import pinocchio as pin
from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

from ..control.ppc import Funnel
from ..conventions import matrix_from_quat, matrix_from_rpy
from ..errors import InputError
from ..models.object import RigidObject, box, mass_problem, size_problem
from ..models.trajectory import ConstantPose, EulerSinusoid, MinimumJerkWaypoints, Trajectory
from ..sim.config import AgentFailure, SensorModel, SimulationConfig

__all__ = [
    "ScenarioError",
    "PoseSpec",
    "ArmTruthSpec",
    "ArmSpec",
    "InertiaSpec",
    "ObjectSpec",
    "DistributionSpec",
    "SinusoidSpec",
    "ConstantSpec",
    "WaypointsSpec",
    "TrajectorySpec",
    "FunnelSpec",
    "DisturbanceSpec",
    "SensorSpec",
    "FailureSpec",
    "SimulationSpec",
    "MIN_CONTROL_CALLS",
    "OutputSpec",
    "CheckSpec",
    "TRAJECTORY_KINDS",
]


class ScenarioError(InputError):
    """Bad scenario input: one line per problem, each naming the field and the fix."""


def _numbers(v) -> list[float]:
    """The numbers in a field's value (scalars, nested tuples and lists); not in nested specs."""
    if isinstance(v, bool) or v is None or isinstance(v, (str, BaseModel)):
        return []
    if isinstance(v, (int, float)):
        return [float(v)]
    if isinstance(v, (list, tuple)):
        return [x for e in v for x in _numbers(e)]
    return []


class _Spec(BaseModel):
    """Base of every scenario spec: unknown keys rejected, immutable, and every number finite.

    ``positive_fields`` / ``nonnegative_fields`` name the fields (gains, ...) whose
    numbers must be > 0 / >= 0. Number types are strict when a scenario file is
    parsed (:func:`~coopmanip.app.scenario.parse_scenario`): no text or boolean
    becomes a number; an integer is accepted where a float is expected.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)
    positive_fields: ClassVar[frozenset[str]] = frozenset()
    nonnegative_fields: ClassVar[frozenset[str]] = frozenset()

    @field_validator("*", mode="after")
    @classmethod
    def _finite_numbers(cls, v, info: ValidationInfo):
        xs = _numbers(v)
        if not all(math.isfinite(x) for x in xs):
            raise ValueError("must be finite numbers (no NaN or inf)")
        if info.field_name in cls.positive_fields and not all(x > 0 for x in xs):
            raise ValueError("must be positive (a gain or rate > 0)")
        if info.field_name in cls.nonnegative_fields and not all(x >= 0 for x in xs):
            raise ValueError("must be non-negative (>= 0)")
        return v


def _finite(v):
    arr = np.asarray(v, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError("must be finite numbers (no NaN or inf)")
    return v


Vec3 = tuple[float, float, float]
Vec6 = tuple[float, float, float, float, float, float]


class PoseSpec(_Spec):
    """A pose: ``position`` (m) and at most one of ``rpy`` (rad, R = Rz Ry Rx),
    ``rpy_deg`` (degrees), ``quat_wxyz`` or ``rotation`` (3x3, rows)."""

    position: Vec3 = (0.0, 0.0, 0.0)
    rpy: Vec3 | None = None
    rpy_deg: Vec3 | None = None
    quat_wxyz: tuple[float, float, float, float] | None = None
    rotation: tuple[Vec3, Vec3, Vec3] | None = None

    _fin = field_validator("position", "rpy", "rpy_deg", "quat_wxyz", "rotation")(
        lambda v: v if v is None else _finite(v)
    )

    @model_validator(mode="after")
    def _one_orientation(self):
        given = [k for k in ("rpy", "rpy_deg", "quat_wxyz", "rotation") if getattr(self, k) is not None]
        if len(given) > 1:
            raise ValueError(f"give one orientation, not {' and '.join(given)}")
        if self.quat_wxyz is not None and np.linalg.norm(self.quat_wxyz) < 1e-9:
            raise ValueError("quat_wxyz must not be zero")
        if self.rotation is not None:
            R = np.asarray(self.rotation, dtype=float)
            if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
                raise ValueError("rotation must be a proper rotation matrix (orthonormal, det +1)")
        return self

    def rotation_matrix(self) -> np.ndarray:
        if self.rpy is not None:
            return matrix_from_rpy(np.asarray(self.rpy))
        if self.rpy_deg is not None:
            return matrix_from_rpy(np.deg2rad(self.rpy_deg))
        if self.quat_wxyz is not None:
            return matrix_from_quat(np.asarray(self.quat_wxyz))
        if self.rotation is not None:
            R = np.asarray(self.rotation, dtype=float)
            U, _, Vt = np.linalg.svd(R)  # re-orthonormalize rounding in the file
            return U @ Vt
        return np.eye(3)

    def se3(self) -> pin.SE3:
        return pin.SE3(self.rotation_matrix(), np.asarray(self.position, dtype=float))


class ArmTruthSpec(_Spec):
    """How the true arm differs from its URDF: ``link_mass_scale`` (scalar or per body),
    joint ``viscous_friction`` (N m s/rad), ``coulomb_friction`` (N m), ``armature`` (kg m^2);
    ``static_friction`` (N m, >= coulomb_friction where set): those joints stick and slip
    (sim/friction.py), at rest below ``stick_velocity`` (rad/s)."""

    positive_fields = frozenset({"stick_velocity"})
    nonnegative_fields = frozenset({"armature"})
    link_mass_scale: float | list[float] = 1.0
    viscous_friction: float | list[float] = 0.0
    coulomb_friction: float | list[float] = 0.0
    armature: list[float] | None = None
    static_friction: float | list[float] = 0.0
    stick_velocity: float = 0.01

    @field_validator("link_mass_scale")
    @classmethod
    def _pos(cls, v):
        _finite(v)
        if np.any(np.asarray(v) <= 0) or np.any(np.asarray(v) > 1e3):
            raise ValueError("must be within (0, 1000] (a factor on the URDF's link masses; 1000x is a typo)")
        return v

    @field_validator("viscous_friction", "coulomb_friction", "static_friction")
    @classmethod
    def _nonneg(cls, v):
        _finite(v)
        if np.any(np.asarray(v) < 0):
            raise ValueError("must be non-negative")
        return v


class ArmSpec(_Spec):
    """One agent: ``robot`` (example-robot-data name, ``planar_widowx`` or a URDF path),
    ``ee_frame``, ``base`` pose in the world, ``grasp`` = the end-effector pose in
    the object frame (X_OE: grasp point and orientation on the object), ``q0``
    (IK warm start, rad), ``truth``."""

    robot: str
    ee_frame: str | None = None
    base: PoseSpec = PoseSpec()
    grasp: PoseSpec
    q0: list[float] | None = None
    truth: ArmTruthSpec = ArmTruthSpec()


class InertiaSpec(_Spec):
    mass: float | None = None
    size: Vec3 | None = None
    inertia: tuple[Vec3, Vec3, Vec3] | None = None
    com: Vec3 | None = None

    @field_validator("mass")
    @classmethod
    def _mass(cls, v):
        why = mass_problem(v) if v is not None else None
        if why is not None:
            raise ValueError(why)
        return v

    @field_validator("size")
    @classmethod
    def _size(cls, v):
        why = size_problem(v) if v is not None else None
        if why is not None:
            raise ValueError(why)
        return v

    _fin = field_validator("inertia", "com")(lambda v: v if v is None else _finite(v))


class ObjectSpec(InertiaSpec):
    """The true object: ``shape = "box"`` with ``size`` (m) and ``mass`` (kg), or
    an explicit ``inertia`` (kg m^2, about the centre of mass) and optional
    ``com`` offset (m, object axes). ``nominal`` overrides what the controllers
    believe (same fields; unset ones are the true values)."""

    shape: Literal["box"] = "box"
    nominal: InertiaSpec | None = None

    @model_validator(mode="after")
    def _complete(self):
        if self.mass is None:
            raise ValueError("mass is required (kg)")
        if self.size is None and self.inertia is None:
            raise ValueError("give size (box) or inertia")
        self.nominal_domain(self.to_domain())  # the rigid-body rules (inertia, com), written once there
        return self

    def to_domain(self) -> RigidObject:
        """The true object."""
        return _rigid_object(self, None, "object")

    def nominal_domain(self, true: RigidObject) -> RigidObject:
        """What the controllers believe: ``nominal``'s fields over the true object's."""
        return _rigid_object(self.nominal, true, "object (nominal)") if self.nominal is not None else true


def _rigid_object(spec: InertiaSpec, base: RigidObject | None, name: str) -> RigidObject:
    # base is None only for the true object, whose ObjectSpec validator requires
    # mass and one of size or inertia: the fall-backs on base are then not reached.
    if spec.mass is not None:
        mass = spec.mass
    else:
        assert base is not None, "ObjectSpec requires mass"
        mass = base.mass
    com = np.asarray(spec.com, float) if spec.com is not None else (base.com if base is not None else np.zeros(3))
    size = spec.size if spec.size is not None else (base.size if base is not None else None)
    if spec.inertia is not None:
        return RigidObject(mass, np.asarray(spec.inertia, float), com, name, size)
    if size is not None:
        b = box(size, mass, name)
        return RigidObject(b.mass, b.inertia, com, name, b.size)
    assert base is not None, "ObjectSpec requires size or inertia"
    return RigidObject(mass, base.inertia, com, name, base.size)


class DistributionSpec(_Spec):
    """Load distribution: ``method`` and the Erhart-Hirche coefficients ``m_star``
    (one per agent) and ``J_star`` (scalars times I3); default all ones."""

    method: Literal["erhart_hirche", "moore_penrose", "equal"] = "erhart_hirche"
    m_star: list[float] | None = None
    J_star: list[float] | None = None


class SinusoidSpec(_Spec):
    """``x_k(t) = offset + amplitude sin(omega t + phase)`` for [x, y, z, roll, pitch, yaw]."""

    kind: Literal["sinusoid"]
    offset: Vec6
    amplitude: Vec6
    omega: Vec6
    phase: Vec6 = (0.0,) * 6

    _fin = field_validator("offset", "amplitude", "omega", "phase")(lambda v: _finite(v))

    def to_domain(self) -> Trajectory:
        return EulerSinusoid(
            np.array(self.offset), np.array(self.amplitude), np.array(self.omega), np.array(self.phase)
        )


class ConstantSpec(_Spec):
    kind: Literal["constant"]
    position: Vec3
    rpy: Vec3 = (0.0, 0.0, 0.0)

    def to_domain(self) -> Trajectory:
        return ConstantPose(np.array(self.position), np.array(self.rpy))


class WaypointsSpec(_Spec):
    """Rest-to-rest minimum-jerk segments through ``positions`` (m) and ``rpy`` (rad) at ``times`` (s)."""

    kind: Literal["waypoints"]
    times: list[float]
    positions: list[Vec3]
    rpy: list[Vec3]

    @model_validator(mode="after")
    def _check(self):
        n = len(self.times)
        if n < 2 or len(self.positions) != n or len(self.rpy) != n:
            raise ValueError("times, positions and rpy need the same length, at least 2")
        if np.any(np.diff(self.times) <= 0):
            raise ValueError("times must be strictly increasing")
        return self

    def to_domain(self) -> Trajectory:
        return MinimumJerkWaypoints(
            tuple(self.times),
            tuple((x, y, z) for x, y, z in self.positions),
            tuple((r, p, y) for r, p, y in self.rpy),
        )


TrajectorySpec = Annotated[SinusoidSpec | ConstantSpec | WaypointsSpec, Field(discriminator="kind")]
_TRAJECTORIES = typing.get_args(typing.get_args(TrajectorySpec)[0])
#: The ``trajectory.kind`` tags.
TRAJECTORY_KINDS = tuple(typing.get_args(c.model_fields["kind"].annotation)[0] for c in _TRAJECTORIES)


class FunnelSpec(_Spec):
    """``rho(t) = (base + value) exp(-decay t) + rho_inf``; ``start`` = given | abs | norm."""

    value: float
    decay: float
    rho_inf: float
    start: Literal["given", "abs", "norm"] = "given"

    @model_validator(mode="after")
    def _valid(self):
        self.to_domain()
        return self

    def to_domain(self) -> Funnel:
        return Funnel(**self.model_dump())


class DisturbanceSpec(_Spec):
    """``kind = "paper"``: d_i = (||q_i|| sin(w_i t + phi_i) + qdot_i) dbar_agent and
    d_O = (||x_O|| sin(w_O t + phi_O) + v_O) dbar_object, with w, phi drawn uniformly
    in (0, 1) from ``seed`` unless given; ``object_norm`` = pose | pose_rate."""

    kind: Literal["none", "paper"] = "none"
    seed: int = 0
    dbar_agent: float | list[float] = 0.0
    dbar_object: float | list[float] = 0.0
    omega_agent: list[float] | None = None
    phase_agent: list[float] | None = None
    omega_object: float | None = None
    phase_object: float | None = None
    object_norm: Literal["pose", "pose_rate"] = "pose"


class SensorSpec(_Spec):
    noise_q_std: float = 0.0
    noise_dq_std: float = 0.0
    encoder_resolution: float = 0.0
    delay_samples: Literal[0, 1] = 0
    seed: int = 0

    @field_validator("delay_samples", mode="before")
    @classmethod
    def _not_bool(cls, v):
        if isinstance(v, bool):  # True == 1 would pass the literal
            raise ValueError("give 0 or 1 (a number of samples), not true/false")
        return v

    @model_validator(mode="after")
    def _valid(self):
        self.to_domain()
        return self

    def to_domain(self) -> SensorModel:
        return SensorModel(**self.model_dump())


class FailureSpec(_Spec):
    """Agent ``agent`` fails at ``time`` (s): ``limp`` or ``release``; ``announced``
    tells the survivors offline (they then recompute J_Mi)."""

    agent: int
    time: float
    mode: Literal["limp", "release"] = "limp"
    announced: bool = True

    def to_domain(self) -> AgentFailure:
        return AgentFailure(self.agent, self.time, self.mode)


#: The fewest control calls a sampled run may make: with fewer, the first command is held for
#: most of the run and the loop is open (``control_rate = 0.1`` Hz in a 0.5 s run calls once).
MIN_CONTROL_CALLS = 5


def _enough_control_calls(config: SimulationConfig) -> None:
    if config.control != "sampled":
        return
    every = config.control_every
    calls = -(-config.n_steps // every)
    if calls < MIN_CONTROL_CALLS:
        rate = 1.0 / (every * config.dt)
        need = MIN_CONTROL_CALLS / config.duration
        raise InputError(
            f"control_rate {rate:.4g} Hz makes {calls} control call(s) in {config.duration:g} s, fewer than the "
            f"{MIN_CONTROL_CALLS} a closed loop needs (the first command would be held, open loop); give "
            f"control_rate >= {need:.3g} Hz or a longer duration"
        )


class SimulationSpec(_Spec):
    """``duration`` (s), integration ``dt`` (s), ``control_rate`` (Hz, default 1/dt),
    ``torque_limit``: "urdf", one number (N m, all joints), or one list per agent;
    ``saturate`` = false records the limit but does not clip (the paper's
    comparison PPC). ``log_every``: record every n-th step, and every step while
    ``t < log_dense_until`` (s). ``backend``: the physics engine, "pinocchio"
    (the exact plant) or "mujoco" (the same scene in MuJoCo, soft welds).
    ``chain_solver``: how the Pinocchio plant solves the closed chain,
    "blockwise" or "constraint_dynamics" (the same results to round-off;
    default: each implementation's faster one, docs/plant.md). ``control``:
    "sampled" (zero-order hold at ``control_rate``) or "continuous" (the
    controllers inside an adaptive ``integrator``, "dopri5", "radau" or "bdf",
    under the error tolerances ``rtol``, ``atol``; ``dt`` is then the logging
    grid; docs/plant.md, "Continuous-time control")."""

    positive_fields = frozenset({"control_rate", "drift_tolerance"})
    nonnegative_fields = frozenset({"log_dense_until"})
    duration: float
    dt: float = 1e-3
    control_rate: float | None = None
    scheme: Literal["rk4", "rk3", "semi_implicit_euler"] = "rk4"
    torque_limit: Literal["urdf"] | float | list[list[float]] = "urdf"
    saturate: bool = True
    disturbances: DisturbanceSpec = DisturbanceSpec()
    sensor: SensorSpec = SensorSpec()
    failures: list[FailureSpec] = []
    log_every: int = 1
    log_dense_until: float = 0.0
    drift_tolerance: float | None = None
    backend: Literal["pinocchio", "mujoco"] = "pinocchio"
    implementation: Literal["compiled", "python"] | None = None
    chain_solver: Literal["blockwise", "constraint_dynamics"] | None = None
    control: Literal["sampled", "continuous"] = "sampled"
    integrator: Literal["dopri5", "radau", "bdf"] = "dopri5"
    rtol: float = 1e-6
    atol: float = 1e-8

    @model_validator(mode="after")
    def _valid(self):
        self.to_domain()
        return self

    def to_domain(
        self, torque_limits: list[np.ndarray] | None = None, implementation: str | None = None, reason: str = ""
    ) -> SimulationConfig:
        """The loop's settings, with per-agent ``torque_limits`` (N m) and the ``implementation``
        the caller decided (:func:`coopmanip.sim.compiled.decide`) with its ``reason``."""
        same = {f.name for f in dataclasses.fields(SimulationConfig)} & set(type(self).model_fields)
        config = SimulationConfig(
            **{
                k: getattr(self, k)
                for k in same
                if k not in ("sensor", "failures", "implementation") and getattr(self, k) is not None
            },
            implementation=implementation or self.implementation or "python",
            implementation_reason=reason,
            sensor=self.sensor.to_domain(),
            failures=[f.to_domain() for f in self.failures],
            torque_limits=torque_limits,
        )
        _enough_control_calls(config)
        return config


class CheckSpec(_Spec):
    """What ``coopmanip check`` (and every run) enforces beyond the schema: ``collision_margin``
    (m), the smallest distance allowed between two collision bodies along the desired
    trajectory, and ``collisions`` = "refuse" (a problem: the run does not start) or "warn"
    (listed as warnings; for scenarios that knowingly ignore collisions, with a deviation
    saying so)."""

    positive_fields = frozenset({"collision_margin"})
    collision_margin: float = 0.01
    collisions: Literal["refuse", "warn"] = "refuse"


class OutputSpec(_Spec):
    """``figures``: which figure set to draw (auto picks from the controller)."""

    figures: Literal["auto", "adaptive", "ppc", "experiment", "generic", "none"] = "auto"
