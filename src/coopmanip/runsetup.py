"""From a validated :class:`~coopmanip.scenario.Scenario` to the objects of a run:
nominal and true models, the plant, one controller per agent, the initial
state and the simulation settings ("scenario in, result out")."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from .control.adaptive import AdaptiveController, AdaptiveGains, PaperDelta
from .control.base import AgentContext, GravityCompensation
from .control.baselines import ComputedTorque, ComputedTorqueGains
from .control.ppc import Funnel, PPCController, PPCGains
from .models.arm import ArmModel, inertial_parameters, load_arm
from .models.grasp import Grasp, LoadDistribution
from .models.object import RigidObject, box
from .scenario import InertiaSpec, ObjectSpec, Scenario, ScenarioError
from .sim.disturbances import PaperAgentDisturbance, PaperObjectDisturbance
from .sim.plant import ArmTruth, PlantModel, build_plant, consistent_state, true_arm
from .sim.runner import AgentFailure, SensorModel, SimulationConfig
from .trajectory import ConstantPose, EulerSinusoid, MinimumJerkWaypoints

__all__ = ["RunSetup", "build_run", "make_object", "make_trajectory"]

log = logging.getLogger(__name__)


@dataclass(eq=False)
class RunSetup:
    """Everything a run needs, built from one scenario."""

    scenario: Scenario
    text: str
    arms: list[ArmModel]
    grasps: list[Grasp]
    obj_true: RigidObject
    obj_nominal: RigidObject
    distribution: LoadDistribution
    trajectory: Any
    plant: PlantModel
    q0: np.ndarray
    v0: np.ndarray
    X_WO0: pin.SE3
    controllers: list
    config: SimulationConfig
    disturbances: list
    torque_limits: list[np.ndarray]
    true_params: dict = field(default_factory=dict)


def make_object(spec: ObjectSpec | InertiaSpec, base: RigidObject | None = None, name: str = "object") -> RigidObject:
    mass = spec.mass if spec.mass is not None else base.mass
    com = np.asarray(spec.com, float) if spec.com is not None else (base.com if base is not None else np.zeros(3))
    size = spec.size if spec.size is not None else (base.size if base is not None else None)
    if spec.inertia is not None:
        return RigidObject(mass, np.asarray(spec.inertia, float), com, name, size)
    if size is not None:
        b = box(size, mass, name)
        return RigidObject(b.mass, b.inertia, com, name, b.size)
    return RigidObject(mass, base.inertia, com, name, base.size)


def make_trajectory(spec):
    if spec.kind == "sinusoid":
        return EulerSinusoid(np.array(spec.offset), np.array(spec.amplitude), np.array(spec.omega), np.array(spec.phase))
    if spec.kind == "constant":
        return ConstantPose(np.array(spec.position), np.array(spec.rpy))
    return MinimumJerkWaypoints(tuple(spec.times), tuple(map(tuple, spec.positions)), tuple(map(tuple, spec.rpy)))


def _per_coordinate(x, k: int, what: str) -> list:
    xs = list(x) if isinstance(x, (list, tuple)) else [x] * k
    if len(xs) != k:
        raise ScenarioError(f"{what}: give one entry per task coordinate ({k}) or a single one for all")
    return xs


def _limits(scn: Scenario, arms: list[ArmModel]) -> list[np.ndarray]:
    tl = scn.simulation.torque_limit
    if tl == "urdf":
        return [a.effort_limit for a in arms]
    if isinstance(tl, (int, float)):
        if not tl > 0:
            raise ScenarioError("simulation.torque_limit: must be positive (N m) or \"urdf\"")
        return [np.full(a.nv, float(tl)) for a in arms]
    if len(tl) != len(arms) or any(len(l) != a.nv for l, a in zip(tl, arms)):
        raise ScenarioError("simulation.torque_limit: one list per arm with one limit per joint, a number, or \"urdf\"")
    return [np.asarray(l, float) for l in tl]


def build_run(scn: Scenario, text: str = "") -> RunSetup:
    """Build the run; model-level problems raise ValueError subclasses with one-line messages."""
    n = len(scn.arms)
    arms, grasps, truths = [], [], []
    for i, a in enumerate(scn.arms):
        try:
            arms.append(load_arm(a.robot, a.base.se3(), a.ee_frame))
        except ValueError as e:
            raise ScenarioError(f"arms[{i}].robot: {e}") from None
        grasps.append(Grasp(a.grasp.se3().inverse()))
        truths.append(ArmTruth(a.truth.link_mass_scale, a.truth.viscous_friction, a.truth.coulomb_friction,
                               armature=a.truth.armature))
    task = arms[0].task
    if any(a.task.rows != task.rows for a in arms):
        raise ScenarioError("arms: all arms must share one task space (do not mix planar and spatial arms)")
    obj_true = make_object(scn.object, name="object")
    obj_nom = make_object(scn.object.nominal, obj_true, "object (nominal)") if scn.object.nominal else obj_true
    offs = [g.p_EO_O for g in grasps]
    d = scn.distribution
    distribution = LoadDistribution.create(d.m_star or [1.0] * n, d.J_star or [1.0] * n, offs, d.method)
    traj = make_trajectory(scn.trajectory)
    X_WO0 = scn.initial.se3() if scn.initial is not None else traj.sample(0.0).X
    plant = build_plant(arms, grasps, obj_true, truths)
    q0, v0 = consistent_state(plant, X_WO0, None, [a.q0 for a in scn.arms])

    sim = scn.simulation
    dist_spec = sim.disturbances
    disturbances, deltas = [], [None] * n
    if dist_spec.kind == "paper":
        rng = np.random.default_rng(dist_spec.seed)
        w_i = np.asarray(dist_spec.omega_agent if dist_spec.omega_agent is not None else rng.uniform(0, 1, n))
        p_i = np.asarray(dist_spec.phase_agent if dist_spec.phase_agent is not None else rng.uniform(0, 1, n))
        w_O = dist_spec.omega_object if dist_spec.omega_object is not None else float(rng.uniform(0, 1))
        p_O = dist_spec.phase_object if dist_spec.phase_object is not None else float(rng.uniform(0, 1))
        k = task.dim
        dbar_i = np.broadcast_to(np.asarray(dist_spec.dbar_agent, float), (k,))
        dbar_O = np.broadcast_to(np.asarray(dist_spec.dbar_object, float), (k,))
        disturbances = [PaperAgentDisturbance(i, dbar_i, float(w_i[i]), float(p_i[i])) for i in range(n)]
        disturbances.append(PaperObjectDisturbance(dbar_O, w_O, p_O, dist_spec.object_norm))
        deltas = [PaperDelta(float(w_i[i]), float(p_i[i]), w_O, p_O, dist_spec.object_norm) for i in range(n)]
        true_d = {"dbar_i": [dbar_i.copy() for _ in range(n)], "dbar_O": dbar_O.copy()}
    else:
        true_d = {}
    limits = _limits(scn, arms)
    failures_announced = [(f.time, f.agent) for f in sim.failures if f.announced]
    c = scn.controller
    f_int = np.asarray(c.internal_wrench, float) if c.internal_wrench is not None else None
    if f_int is not None and f_int.shape != (n, 6):
        raise ScenarioError(f"controller.internal_wrench: give {n} rows of 6 numbers (object axes, N and N m)")

    controllers = []
    for i, (arm, g) in enumerate(zip(arms, grasps)):
        ctx = AgentContext(i, arm, g, offs, distribution, obj_nom, trajectory=traj,
                           failures=failures_announced, internal_wrench_O=f_int)
        if c.kind == "adaptive":
            gains = AdaptiveGains(c.k_p, c.k_zeta, c.K_v, c.gamma_i, c.gamma_O, c.beta_i, c.beta_O, c.error,
                                  deltas[i] if c.delta == "paper" else None, None, c.quaternion_sign)
            if c.delta == "paper" and deltas[i] is None:
                raise ScenarioError("controller.delta = \"paper\" needs simulation.disturbances.kind = \"paper\" "
                                    "(the controller knows the disturbance structure)")
            controllers.append(AdaptiveController(ctx, gains, update_on_failure=c.update_on_failure))
        elif c.kind == "ppc":
            k = task.dim
            fs = [Funnel(f.value, f.decay, f.rho_inf, f.start) for f in _per_coordinate(c.funnels_s, k, "controller.funnels_s")]
            fv = [Funnel(f.value, f.decay, f.rho_inf, f.start) for f in _per_coordinate(c.funnels_v, k, "controller.funnels_v")]
            horizon = c.pitch_horizon if c.pitch_horizon is not None else sim.duration
            controllers.append(PPCController(ctx, PPCGains(c.g_s, c.g_v, fs, fv, horizon, c.k_posture, c.k_damping),
                                             c.update_on_failure))
        elif c.kind == "computed_torque":
            true_ctx = AgentContext(i, true_arm(arm, truths[i], i), g, offs, distribution, obj_true,
                                    trajectory=traj, failures=failures_announced, internal_wrench_O=f_int)
            controllers.append(ComputedTorque(true_ctx, ComputedTorqueGains(c.K_p, c.K_d), c.update_on_failure))
        else:
            controllers.append(GravityCompensation(ctx, c.update_on_failure))

    config = SimulationConfig(
        sim.duration, sim.dt, sim.control_rate, sim.scheme, True, limits,
        SensorModel(sim.sensor.noise_q_std, sim.sensor.noise_dq_std, sim.sensor.encoder_resolution,
                    sim.sensor.delay_samples, sim.sensor.seed),
        [AgentFailure(f.agent, f.time, f.mode) for f in sim.failures], sim.log_every, sim.drift_tolerance,
        sim.saturate, sim.log_dense_until, backend=sim.backend,
    )
    try:
        config.validate(plant)
    except ValueError as e:
        raise ScenarioError(f"simulation: {e}") from None
    true_params = {"theta_i": [inertial_parameters(true_arm(a, t, i)) for i, (a, t) in enumerate(zip(arms, truths))],
                   "theta_O": obj_true.parameters(), **true_d}
    return RunSetup(scn, text, arms, grasps, obj_true, obj_nom, distribution, traj, plant, q0, v0, X_WO0,
                    controllers, config, disturbances, limits, true_params)
