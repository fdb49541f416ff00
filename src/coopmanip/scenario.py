"""Scenario files: TOML validated by pydantic (unknown keys rejected). Every field is
documented in docs/scenarios.md.

``load_scenario(name_or_path)`` returns a :class:`Scenario`; any problem is a
:class:`ScenarioError` whose message is one line naming the field and the fix.
"""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal, Union

import numpy as np
import pinocchio as pin
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .conventions import matrix_from_quat, matrix_from_rpy

__all__ = [
    "ScenarioError",
    "Scenario",
    "PoseSpec",
    "load_scenario",
    "parse_scenario",
    "builtin_scenarios",
    "scenario_text",
]


class ScenarioError(ValueError):
    """Bad scenario input; ``str(e)`` is one line naming the field and the fix."""


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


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

    _fin = field_validator("position", "rpy", "rpy_deg", "quat_wxyz", "rotation")(lambda v: v if v is None else _finite(v))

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
    joint ``viscous_friction`` (N m s/rad), ``coulomb_friction`` (N m), ``armature`` (kg m^2)."""

    link_mass_scale: float | list[float] = 1.0
    viscous_friction: float | list[float] = 0.0
    coulomb_friction: float | list[float] = 0.0
    armature: list[float] | None = None

    @field_validator("link_mass_scale")
    @classmethod
    def _pos(cls, v):
        _finite(v)
        if np.any(np.asarray(v) <= 0):
            raise ValueError("must be positive")
        return v

    @field_validator("viscous_friction", "coulomb_friction")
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
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ValueError("must be a positive number of kg")
        return v

    @field_validator("size")
    @classmethod
    def _size(cls, v):
        if v is not None and not all(math.isfinite(s) and s > 0 for s in v):
            raise ValueError("must be three positive lengths in m")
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
        return self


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


class ConstantSpec(_Spec):
    kind: Literal["constant"]
    position: Vec3
    rpy: Vec3 = (0.0, 0.0, 0.0)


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


TrajectorySpec = Annotated[Union[SinusoidSpec, ConstantSpec, WaypointsSpec], Field(discriminator="kind")]


class FunnelSpec(_Spec):
    """``rho(t) = (base + value) exp(-decay t) + rho_inf``; ``start`` = given | abs | norm."""

    value: float
    decay: float
    rho_inf: float
    start: Literal["given", "abs", "norm"] = "given"

    @model_validator(mode="after")
    def _pos(self):
        if not (self.decay > 0 and self.rho_inf > 0 and self.value >= 0):
            raise ValueError("decay and rho_inf must be positive and value non-negative")
        return self


class _ControllerCommon(_Spec):
    update_on_failure: bool = True
    internal_wrench: list[Vec6] | None = None


class AdaptiveSpec(_ControllerCommon):
    kind: Literal["adaptive"]
    k_p: float | Vec3 = 1.0
    k_zeta: float | Vec3 = 1.0
    K_v: float | list[float] = 1.0
    gamma_i: float = 1.0
    gamma_O: float = 1.0
    beta_i: float = 1.0
    beta_O: float = 1.0
    error: Literal["quaternion", "unwinding_free"] = "quaternion"
    delta: Literal["none", "paper"] = "none"
    quaternion_sign: Literal["nearest", "canonical"] = "nearest"


class PPCSpec(_ControllerCommon):
    kind: Literal["ppc"]
    g_s: float
    g_v: float
    funnels_s: FunnelSpec | list[FunnelSpec]
    funnels_v: FunnelSpec | list[FunnelSpec]
    pitch_horizon: float | None = None
    k_posture: float = 10.0
    k_damping: float = 2.0


class ComputedTorqueSpec(_ControllerCommon):
    """Exact-model computed torque (it is given the true arm and object models)."""

    kind: Literal["computed_torque"]
    K_p: float | Vec6 = 100.0
    K_d: float | Vec6 = 20.0


class GravityCompensationSpec(_ControllerCommon):
    kind: Literal["gravity_compensation"]


ControllerSpec = Annotated[
    Union[AdaptiveSpec, PPCSpec, ComputedTorqueSpec, GravityCompensationSpec], Field(discriminator="kind")
]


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


class FailureSpec(_Spec):
    """Agent ``agent`` fails at ``time`` (s): ``limp`` or ``release``; ``announced``
    tells the survivors offline (they then recompute J_Mi)."""

    agent: int
    time: float
    mode: Literal["limp", "release"] = "limp"
    announced: bool = True


class SimulationSpec(_Spec):
    """``duration`` (s), integration ``dt`` (s), ``control_rate`` (Hz, default 1/dt),
    ``torque_limit``: "urdf", one number (N m, all joints), or one list per agent;
    ``saturate`` = false records the limit but does not clip (the paper's
    comparison PPC). ``log_every``: record every n-th step, and every step while
    ``t < log_dense_until`` (s). ``backend``: the physics engine, "pinocchio"
    (the exact plant) or "mujoco" (the same scene in MuJoCo, soft welds)."""

    duration: float
    dt: float = 1e-3
    control_rate: float | None = None
    scheme: Literal["rk4", "semi_implicit_euler"] = "rk4"
    torque_limit: Literal["urdf"] | float | list[list[float]] = "urdf"
    saturate: bool = True
    disturbances: DisturbanceSpec = DisturbanceSpec()
    sensor: SensorSpec = SensorSpec()
    failures: list[FailureSpec] = []
    log_every: int = 1
    log_dense_until: float = 0.0
    drift_tolerance: float = 1e-6
    backend: Literal["pinocchio", "mujoco"] = "pinocchio"

    @field_validator("duration", "dt")
    @classmethod
    def _positive(cls, v):
        if not (math.isfinite(v) and v > 0):
            raise ValueError("must be a positive number of seconds")
        return v

    @field_validator("log_every")
    @classmethod
    def _log(cls, v):
        if v < 1:
            raise ValueError("must be a positive integer")
        return v


class OutputSpec(_Spec):
    """``figures``: which figure set to draw (auto picks from the controller),
    ``compare_with``: a built-in scenario whose result is overlaid (PPC figures)."""

    figures: Literal["auto", "adaptive", "ppc", "experiment", "generic", "none"] = "auto"
    compare_with: str | None = None


class Scenario(_Spec):
    """A whole experiment: arms, object, distribution, trajectory, controller, simulation, outputs."""

    name: str
    description: str = ""
    deviations: list[str] = []
    object: ObjectSpec
    arms: list[ArmSpec] = Field(min_length=1)
    distribution: DistributionSpec = DistributionSpec()
    trajectory: TrajectorySpec
    initial: PoseSpec | None = None
    controller: ControllerSpec
    simulation: SimulationSpec
    outputs: OutputSpec = OutputSpec()

    @model_validator(mode="after")
    def _sizes(self):
        n = len(self.arms)
        d = self.distribution
        if d.m_star is not None and len(d.m_star) != n:
            raise ValueError(f"distribution.m_star needs {n} entries (one per arm)")
        if d.J_star is not None and len(d.J_star) != n:
            raise ValueError(f"distribution.J_star needs {n} entries (one per arm)")
        for f in self.simulation.failures:
            if not 0 <= f.agent < n:
                raise ValueError(f"simulation.failures: agent {f.agent} does not exist (0..{n - 1})")
        return self


# --- loading ---------------------------------------------------------------------

_BUILTIN = "coopmanip.scenarios"


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package."""
    root = resources.files(_BUILTIN)
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def scenario_text(name_or_path: str) -> tuple[str, str]:
    """``(text, source)`` of a built-in scenario name or a TOML path."""
    if name_or_path in builtin_scenarios():
        return (resources.files(_BUILTIN) / f"{name_or_path}.toml").read_text(), f"built-in {name_or_path}"
    p = Path(name_or_path)
    if not p.is_file():
        raise ScenarioError(
            f"scenario {name_or_path!r}: neither a built-in name ({', '.join(builtin_scenarios())}) "
            "nor an existing TOML file; check the spelling or the path"
        )
    try:
        return p.read_text(), str(p)
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"scenario {name_or_path!r}: cannot read it ({e}); fix the file's permissions or encoding")


def _loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in ("sinusoid", "constant", "waypoints", "adaptive", "ppc", "computed_torque",
                      "gravity_compensation") or "[" in str(part):
            continue  # discriminated-union tags and type annotations add noise
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


def _hint(err: dict) -> str:
    t = err["type"]
    if t == "extra_forbidden":
        return "remove it or check its spelling (unknown keys are rejected)"
    if t == "missing":
        return "add it"
    if t.endswith("_parsing") or t.endswith("_type") or t == "tuple_type":
        return f"give a value of the right type ({err['msg'].lower()})"
    if t == "union_tag_invalid" or t == "literal_error":
        return err["msg"].replace("Input should be", "use")
    if t == "too_short" or t == "too_long":
        return err["msg"]
    return err["msg"].replace("Value error, ", "")


def parse_scenario(text: str, source: str = "scenario") -> "Scenario":
    """Validate TOML ``text``; raises :class:`ScenarioError` with one line."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{source}: malformed TOML ({e}); fix the syntax at that line")
    try:
        return Scenario.model_validate(data)
    except ValidationError as e:
        err = e.errors()[0]
        more = f" (and {e.error_count() - 1} more problems)" if e.error_count() > 1 else ""
        raise ScenarioError(f"{source}: {_loc(err['loc'])}: {_hint(err)}{more}") from None


def load_scenario(name_or_path: str) -> tuple["Scenario", str]:
    """``(scenario, text)`` for a built-in name or a TOML path."""
    text, source = scenario_text(name_or_path)
    return parse_scenario(text, source), text
