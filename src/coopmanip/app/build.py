"""From a validated :class:`~coopmanip.app.scenario.Scenario` to the objects of a run:
nominal and true models, the plant, one controller per agent, the initial
state and the simulation settings ("scenario in, result out")."""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..control.adaptive import PaperDelta
from ..control.base import AgentContext, AgentController
from ..control.laws import LawSetup
from ..errors import InputError
from ..models.arm import ArmModel, inertial_parameters, load_arm
from ..models.grasp import CentroidConditionError, Grasp, LoadDistribution
from ..models.object import RigidObject
from ..models.trajectory import Trajectory
from ..sim.compiled import Decision, decide
from ..sim.config import SimulationConfig
from ..sim.disturbances import Disturbance, PaperAgentDisturbance, PaperObjectDisturbance
from ..sim.plant import ArmTruth, PlantModel, build_plant, consistent_state, true_arm
from .scenario import Scenario, ScenarioError
from .specs import DisturbanceSpec

__all__ = ["RunSetup", "build_run"]

log = logging.getLogger(__name__)


@dataclass(eq=False)
class RunSetup:
    """Everything a run needs, built from one scenario (``text``: its TOML, kept with the results), and
    the :class:`~coopmanip.sim.compiled.Decision` of which implementation runs it."""

    scenario: Scenario
    text: str
    arms: list[ArmModel]
    grasps: list[Grasp]
    obj_true: RigidObject
    obj_nominal: RigidObject
    distribution: LoadDistribution
    trajectory: Trajectory
    plant: PlantModel
    q0: np.ndarray
    v0: np.ndarray
    X_WO0: pin.SE3
    controllers: list[AgentController]
    config: SimulationConfig
    disturbances: list[Disturbance]
    torque_limits: list[np.ndarray]
    true_params: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    decision: Decision | None = None


def _limits(scn: Scenario, arms: list[ArmModel]) -> list[np.ndarray]:
    tl = scn.simulation.torque_limit
    if tl == "urdf":
        return [a.effort_limit for a in arms]
    if isinstance(tl, (int, float)):
        if not tl > 0:
            raise ScenarioError('simulation.torque_limit: must be positive (N m) or "urdf"')
        return [np.full(a.nv, float(tl)) for a in arms]
    if len(tl) != len(arms) or any(len(l) != a.nv for l, a in zip(tl, arms)):
        raise ScenarioError('simulation.torque_limit: one list per arm with one limit per joint, a number, or "urdf"')
    return [np.asarray(l, float) for l in tl]


@dataclass(frozen=True)
class _Disturbances:
    """The plant's disturbances, the agents' knowledge of their structure, and the true ``dbar``."""

    plant: list[Disturbance]
    deltas: list[PaperDelta | None]
    truth: dict


def _disturbances(spec: DisturbanceSpec, n: int, k: int) -> _Disturbances:
    """The paper's ``d_i, d_O`` (frequencies and phases drawn from ``spec.seed`` unless given)."""
    if spec.kind != "paper":
        return _Disturbances([], [None] * n, {})
    rng = np.random.default_rng(spec.seed)
    w_i = np.asarray(spec.omega_agent if spec.omega_agent is not None else rng.uniform(0, 1, n))
    p_i = np.asarray(spec.phase_agent if spec.phase_agent is not None else rng.uniform(0, 1, n))
    w_O = spec.omega_object if spec.omega_object is not None else float(rng.uniform(0, 1))
    p_O = spec.phase_object if spec.phase_object is not None else float(rng.uniform(0, 1))
    dbar_i = np.broadcast_to(np.asarray(spec.dbar_agent, float), (k,))
    dbar_O = np.broadcast_to(np.asarray(spec.dbar_object, float), (k,))
    plant: list[Disturbance] = [PaperAgentDisturbance(i, dbar_i, float(w_i[i]), float(p_i[i])) for i in range(n)]
    plant.append(PaperObjectDisturbance(dbar_O, w_O, p_O, spec.object_norm))
    deltas: list[PaperDelta | None] = [
        PaperDelta(float(w_i[i]), float(p_i[i]), w_O, p_O, spec.object_norm) for i in range(n)
    ]
    return _Disturbances(plant, deltas, {"dbar_i": [dbar_i.copy() for _ in range(n)], "dbar_O": dbar_O.copy()})


def _load_arms(scn: Scenario) -> tuple[list[ArmModel], list[Grasp], list[ArmTruth]]:
    """The nominal arms, their grasps and how the true arms differ; one task space for all."""
    arms = []
    for i, a in enumerate(scn.arms):
        try:
            arms.append(load_arm(a.robot, a.base.se3(), a.ee_frame))
        except ValueError as e:  # UnknownRobotError, a URDF without the named frame
            raise ScenarioError(f"arms[{i}].robot: {e}") from None
        arm = arms[-1]
        if arm.nv < arm.task.dim:
            raise ScenarioError(
                f"arms[{i}].robot: {arm.name} has {arm.nv} joints, too few for its {arm.task.dim}-D task "
                f"({arm.task.name}): it cannot follow an arbitrary object motion; use an arm with at least "
                f"{arm.task.dim} joints (a URDF path always gets the 6-D spatial task) or a shipped planar robot"
            )
    if any(a.task.rows != arms[0].task.rows for a in arms):
        raise ScenarioError("arms: all arms must share one task space (do not mix planar and spatial arms)")
    grasps = [Grasp(a.grasp.se3().inverse()) for a in scn.arms]
    truths = [
        ArmTruth(
            a.truth.link_mass_scale,
            a.truth.viscous_friction,
            a.truth.coulomb_friction,
            armature=a.truth.armature,
            static_friction=a.truth.static_friction,
            stick_velocity=a.truth.stick_velocity,
        )
        for a in scn.arms
    ]
    return arms, grasps, truths


def _distribution(scn: Scenario, offs: list[np.ndarray]) -> LoadDistribution:
    """The load distribution; a refusal names the ``[distribution]`` field and a fix that works for
    this layout: weights that satisfy the centroid condition, or (when no positive ones exist)
    other grasps or a method without the condition."""
    d, n = scn.distribution, len(offs)
    try:
        return LoadDistribution.create(d.m_star or [1.0] * n, d.J_star or [1.0] * n, offs, d.method)
    except CentroidConditionError as e:
        field = "distribution.m_star" + ("" if d.m_star else " (left out: all 1)")
        if e.weights is not None:
            fix = f"give m_star = [{', '.join(map(repr, e.weights.tolist()))}] in [distribution], or move the grasps"
        else:
            fix = (
                "no positive m_star satisfies it for these grasps (the centre of mass is not strictly inside "
                "their convex hull): move the grasps (arms[].grasp) around it, or give "
                'method = "moore_penrose" in [distribution] (no centroid condition)'
            )
        raise ScenarioError(
            f'{field}: {e.finding} for Erhart-Hirche sharing (method = "erhart_hirche"); {fix}'
        ) from None
    except InputError as e:
        raise ScenarioError(f"distribution: {e.problems[0].removeprefix('load distribution: ')}") from None


def _decision(sim, agents, plant, plant_forcing, distribution, controllers: bool) -> tuple[Decision, list[str]]:
    """Which implementation runs and why, with the warning a run without the core prints."""
    if not controllers:
        return Decision("python", "the scene only (no controllers built)"), []
    decision = decide(
        sim.implementation, agents, plant, plant_forcing, distribution, sim.backend, sim.control, sim.integrator
    )
    warnings = []
    if decision.missing == ("the core",):  # the install lacks it: a warning, as every such run says
        warnings.append(f"running the Python implementation: {decision.reason}")
    elif sim.implementation is None and decision.implementation == "python":
        log.info("running the Python implementation: %s", decision.reason)
    return decision, warnings


def build_run(scn: Scenario, text: str = "", folder: str | Path | None = None, controllers: bool = True) -> RunSetup:
    """Build the run; user-level problems raise :class:`~coopmanip.errors.InputError` with one-line messages.

    ``folder``: the scenario file's folder, where a user's law (``controller.factory``) is looked up first.
    ``controllers=False`` builds the scene without the agents' controllers (to draw or render a
    result: a user's law need not be found then); the run then has no implementation decision."""
    n = len(scn.arms)
    arms, grasps, truths = _load_arms(scn)
    obj_true = scn.object.to_domain()
    obj_nom = scn.object.nominal_domain(obj_true)
    offs = [g.p_EO_O for g in grasps]
    distribution = _distribution(scn, offs)
    traj = scn.trajectory.to_domain()
    X_WO0 = scn.initial.se3() if scn.initial is not None else traj.sample(0.0).X
    plant = build_plant(arms, grasps, obj_true, truths)
    q0_guess = [np.asarray(a.q0, dtype=float) if a.q0 is not None else None for a in scn.arms]
    q0, v0 = consistent_state(plant, X_WO0, None, q0_guess)

    sim = scn.simulation
    dist = _disturbances(sim.disturbances, n, arms[0].task.dim)
    limits = _limits(scn, arms)
    announced = [(f.time, f.agent) for f in sim.failures if f.announced]
    c = scn.controller
    f_int = np.asarray(c.internal_wrench, float) if c.internal_wrench is not None else None
    if f_int is not None and f_int.shape != (n, 6):
        raise ScenarioError(f"controller.internal_wrench: give {n} rows of 6 numbers (object axes, N and N m)")

    def context(i: int, arm: ArmModel, obj: RigidObject) -> AgentContext:
        return AgentContext(
            i, arm, grasps[i], offs, distribution, obj, trajectory=traj, failures=announced, internal_wrench_O=f_int
        )

    def true_context(i: int, arm: ArmModel) -> AgentContext:
        return context(i, true_arm(arm, truths[i], i), obj_true)

    folder = Path(folder) if folder is not None else None
    agents = [
        c.build(
            LawSetup(context(i, arm, obj_nom), functools.partial(true_context, i, arm), dist.deltas[i], sim.duration),
            folder,
        )
        for i, arm in enumerate(arms)
        if controllers
    ]
    decision, warnings = _decision(sim, agents, plant, dist.plant, distribution, controllers)
    config = sim.to_domain(limits, decision.implementation, decision.reason)
    try:
        config.validate(plant)
    except ValueError as e:
        raise ScenarioError(f"simulation: {e}") from None
    true_params = {
        "theta_i": [inertial_parameters(true_arm(a, t, i)) for i, (a, t) in enumerate(zip(arms, truths))],
        "theta_O": obj_true.parameters(),
        **dist.truth,
    }
    return RunSetup(
        scn,
        text,
        arms,
        grasps,
        obj_true,
        obj_nom,
        distribution,
        traj,
        plant,
        q0,
        v0,
        X_WO0,
        agents,
        config,
        dist.plant,
        limits,
        true_params,
        warnings,
        decision,
    )
