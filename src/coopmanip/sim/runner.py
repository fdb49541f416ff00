"""The sampled-data loop: per-agent controllers in zero-order hold on the exact plant.

Each control period every working agent's controller is called with
``(t, q_i, qdot_i)`` of its own arm as its sensors report them (optional
noise, encoder quantization, one-sample delay) and nothing else. Commands
are saturated per joint at the run's limits and held until the next period.
The plant integrates at ``dt`` underneath. Failures, funnels left, drift and
non-finite states are recorded as events with time and value; none is
silent.

Engines (``SimulationConfig.backend``). The loop is one and the same for
both; only the per-step physics is behind the small :class:`Engine`
interface (``step(t, q, v, h, forcing)`` and ``release(agent)``), and the
state ``(q, v)`` the loop, the sensors, the logging and the disturbances see
is always in the Pinocchio plant's layout.

* ``"pinocchio"`` (:class:`PinocchioEngine`): the exact plant,
  :func:`~coopmanip.sim.integrate.step` (rigid welds, RK4 or semi-implicit
  Euler, projection onto the closed-chain manifold); ``forcing`` is evaluated
  at every RK4 stage.
* ``"mujoco"`` (:class:`MujocoEngine`): the same scene rebuilt by
  :func:`~coopmanip.sim.mujoco_scene.build_mujoco` (soft welds, MuJoCo's RK4,
  viscous friction as joint damping, no Coulomb friction), converted at the
  engine's boundary by :mod:`~coopmanip.sim.mujoco_scene`. ``forcing`` is
  evaluated **once per step, at its start**: MuJoCo's RK4 holds
  ``qfrc_applied`` over the step. The controllers' torques are held over a
  control period anyway; state-dependent disturbances are thereby applied
  as a zero-order hold at ``dt`` (a first-order difference to the plant,
  O(dt |d forcing / dt|)). No projection (``project`` is ignored: MuJoCo's
  welds are stabilized by their own spring-damper), so the logged
  constraint residual measures the soft welds' opening, typically
  ``|R f| timeconst^2`` (1e-8 to 1e-6 m; raise ``drift_tolerance`` if the
  drift event is unwanted). Grasp wrenches are MuJoCo's weld forces at the
  start of each step.
"""

from __future__ import annotations

import logging
import time as _time
from dataclasses import dataclass, field
from typing import Callable, Literal, Protocol, Sequence

import numpy as np

from ..control.base import ControllerStop, ControlOutput
from ..conventions import quat_from_matrix, quat_wxyz_from_xyzw
from ..models.arm import SingularConfigurationError
from ..models.grasp import LoadDistribution, distribution_matrix, grasp_matrix, internal_wrench_projector
from ..results import AgentRecord, Event, SimulationResult
from .disturbances import Disturbance
from .integrate import SCHEMES, Forcing, step
from .plant import PlantData, PlantModel, constraint_residual, object_pose, object_twist, set_active_grasps

__all__ = [
    "AgentFailure",
    "SensorModel",
    "SimulationConfig",
    "simulate",
    "BACKENDS",
    "Engine",
    "EngineStep",
    "PinocchioEngine",
    "MujocoEngine",
    "make_engine",
]

#: Physics engines a run can use (``SimulationConfig.backend``).
BACKENDS = ("pinocchio", "mujoco")

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AgentFailure:
    """Agent ``agent`` fails at ``time`` (s): ``limp`` (zero torque, still grasping)
    or ``release`` (zero torque and its grasp constraint removed)."""

    agent: int
    time: float
    mode: Literal["limp", "release"] = "limp"


@dataclass(frozen=True)
class SensorModel:
    """Joint sensors: Gaussian noise (rad, rad/s), encoder resolution (rad, 0 = ideal),
    ``delay_samples`` control periods of delay (0 or 1), ``seed`` for the noise."""

    noise_q_std: float = 0.0
    noise_dq_std: float = 0.0
    encoder_resolution: float = 0.0
    delay_samples: int = 0
    seed: int = 0


@dataclass(frozen=True)
class SimulationConfig:
    """Run settings.

    ``dt`` integration step (s); ``control_rate`` (Hz, default ``1/dt``) must
    make the control period a whole number of steps. ``torque_limits``: one
    array per agent (N m); default the URDF effort limits. ``log_every``:
    record every n-th step (every step while ``t < log_dense_until``, s). ``drift_tolerance``: a constraint residual above
    it (m or rad) is reported. ``saturate=False`` records the limits but applies
    the commands unclipped (the paper's comparison PPC ignores input bounds).
    ``backend``: the physics engine, ``"pinocchio"`` (the exact plant) or
    ``"mujoco"`` (see the module docstring; RK4 only, no Coulomb friction).
    """

    duration: float
    dt: float = 1e-3
    control_rate: float | None = None
    scheme: str = "rk4"
    project: bool = True
    torque_limits: Sequence[np.ndarray] | None = None
    sensor: SensorModel = field(default_factory=SensorModel)
    failures: Sequence[AgentFailure] = ()
    log_every: int = 1
    drift_tolerance: float = 1e-6
    saturate: bool = True
    log_dense_until: float = 0.0
    backend: str = "pinocchio"

    def control_every(self) -> int:
        rate = self.control_rate if self.control_rate is not None else 1.0 / self.dt
        n = int(round(1.0 / (rate * self.dt)))
        if n < 1 or abs(n * self.dt * rate - 1.0) > 1e-9:
            raise ValueError(
                f"control_rate {rate:g} Hz is not a whole number of integration steps of {self.dt:g} s; "
                f"choose dt = 1/({rate:g} k) s for an integer k"
            )
        return n

    def validate(self, plant: PlantModel) -> None:
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ValueError("duration must be a positive number of seconds")
        if not (np.isfinite(self.dt) and 0 < self.dt <= 0.1):
            raise ValueError("dt must be in (0, 0.1] s")
        if self.scheme not in SCHEMES:
            raise ValueError(f"scheme must be one of {', '.join(SCHEMES)}")
        if self.sensor.delay_samples not in (0, 1):
            raise ValueError("sensor.delay_samples must be 0 or 1")
        if self.torque_limits is not None and len(self.torque_limits) != plant.n_agents:
            raise ValueError("torque_limits: one array per agent")
        for f in self.failures:
            if not 0 <= f.agent < plant.n_agents or f.mode not in ("limp", "release"):
                raise ValueError(f"failure {f}: agent index out of range or mode not limp/release")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, not {self.backend!r}")
        if self.backend == "mujoco":
            if self.scheme != "rk4":
                raise ValueError('backend "mujoco" integrates with MuJoCo\'s RK4 only; use scheme = "rk4"')
            if np.any(plant.coulomb != 0):
                raise ValueError('backend "mujoco" models no Coulomb joint friction; set the arms\' '
                                 'truth.coulomb_friction to 0 or use backend = "pinocchio"')
        self.control_every()


class _Sensors:
    def __init__(self, cfg: SensorModel, n_agents: int):
        self.cfg = cfg
        self.rng = np.random.default_rng(cfg.seed)
        self.prev: list[tuple[np.ndarray, np.ndarray] | None] = [None] * n_agents

    def read(self, i: int, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = self.cfg
        qm, dqm = q.copy(), dq.copy()
        if c.noise_q_std > 0:
            qm += self.rng.normal(0.0, c.noise_q_std, q.shape)
        if c.noise_dq_std > 0:
            dqm += self.rng.normal(0.0, c.noise_dq_std, dq.shape)
        if c.encoder_resolution > 0:
            qm = np.round(qm / c.encoder_resolution) * c.encoder_resolution
        if c.delay_samples == 0:
            return qm, dqm
        out = self.prev[i] if self.prev[i] is not None else (qm, dqm)
        self.prev[i] = (qm, dqm)
        return out


# --- engines ------------------------------------------------------------------------


@dataclass(frozen=True)
class EngineStep:
    """One engine step: the plant-layout state at ``t + h`` and the grasp wrenches.

    ``wrench_E``: (N, 6) the paper's ``f_i`` (world axes, at the grasp point)
    at the *start* of the step; zero rows for released grasps.
    """

    q: np.ndarray
    v: np.ndarray
    wrench_E: np.ndarray


class Engine(Protocol):
    """The per-step physics behind :func:`simulate`.

    ``step(t, q, v, h, forcing)`` advances the plant-layout state by ``h``
    under ``forcing(t, q, v) -> (tau (plant nv), object wrench at O in world
    or None)`` and raises ``FloatingPointError`` (or ``ValueError``,
    ``LinAlgError``) on a non-finite state. ``release(agent)`` removes that
    agent's grasp from the dynamics and from the plant data's active set
    (which the logged constraint residual uses).
    """

    name: str

    def step(self, t: float, q: np.ndarray, v: np.ndarray, h: float, forcing: Forcing) -> EngineStep: ...

    def release(self, agent: int) -> None: ...


class PinocchioEngine:
    """The exact plant: :func:`~coopmanip.sim.integrate.step` on ``data``."""

    name = "pinocchio"

    def __init__(self, plant: PlantModel, data: PlantData, scheme: str = "rk4", project: bool = True):
        self.plant, self.data, self.scheme, self.project = plant, data, scheme, project

    def step(self, t, q, v, h, forcing) -> EngineStep:
        r = step(self.plant, self.data, t, q, v, h, forcing, self.scheme, self.project)
        return EngineStep(r.q, r.v, r.acc.wrench_E)

    def release(self, agent: int) -> None:
        set_active_grasps(self.plant, self.data, [a and j != agent for j, a in enumerate(self.data.active)])


class MujocoEngine:
    """The plant's scene in MuJoCo (:func:`~coopmanip.sim.mujoco_scene.build_mujoco`, time step ``dt``).

    Per step: the plant state is written into ``MjData`` (``set_state``), the
    forcing evaluated at the step's start goes into ``qfrc_applied``
    (``apply_forces``: arm and disturbance joint torques on the hinges, the
    object wrench on the free joint), ``mj_forward`` gives the weld forces
    (``grasp_wrenches``), ``mj_RungeKutta(4)`` advances (the RK4 integrator of
    ``mj_step`` after its ``mj_forward``, without ``mj_step``'s checks that
    silently reset a non-finite state to ``qpos0``; non-finite states are
    reported by the loop instead) and ``get_state`` converts back.
    ``data`` (plant data) only keeps the active grasp set for the residual.
    """

    name = "mujoco"

    def __init__(self, plant: PlantModel, data: PlantData, dt: float):
        import mujoco

        from .mujoco_scene import build_mujoco

        self._mujoco = mujoco
        self.plant, self.data = plant, data
        self.scene = build_mujoco(plant, timestep=dt, viscous_friction=True)
        self.mj = self.scene.create_data()
        self.offsets = [g.p_EO_O for g in plant.grasps]
        for i, a in enumerate(data.active):
            self.mj.eq_active[self.scene.welds[i]] = 1 if a else 0

    def step(self, t, q, v, h, forcing) -> EngineStep:
        from .mujoco_scene import apply_forces, get_state, grasp_wrenches, set_state

        mj, m, sc = self._mujoco, self.scene.model, self.scene
        if abs(h - m.opt.timestep) > 1e-12 * m.opt.timestep:
            raise ValueError(f"MujocoEngine: step {h:g} s differs from the scene's time step {m.opt.timestep:g} s")
        d = self.mj
        tau, w = forcing(t, q, v)
        set_state(sc, d, q, v)
        d.time = t
        apply_forces(sc, d, q, tau, w)
        mj.mj_forward(m, d)
        _, wE = grasp_wrenches(sc, d, self.offsets)
        mj.mj_RungeKutta(m, d, 4)
        q1, v1 = get_state(sc, d)
        if not (np.all(np.isfinite(q1)) and np.all(np.isfinite(v1))):
            raise FloatingPointError(f"non-finite MuJoCo state after the step from t = {t:.6f} s")
        return EngineStep(q1, v1, wE)

    def release(self, agent: int) -> None:
        self.mj.eq_active[self.scene.welds[agent]] = 0
        set_active_grasps(self.plant, self.data, [a and j != agent for j, a in enumerate(self.data.active)])


def make_engine(plant: PlantModel, data: PlantData, config: SimulationConfig) -> Engine:
    """The engine of ``config.backend`` on ``plant`` (``data``: the loop's plant data)."""
    if config.backend == "pinocchio":
        return PinocchioEngine(plant, data, config.scheme, config.project)
    if config.backend == "mujoco":
        return MujocoEngine(plant, data, config.dt)
    raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, not {config.backend!r}")


def _agent_attrs(plant: PlantModel, i: int, limit: np.ndarray) -> dict:
    arm, g = plant.arms[i], plant.grasps[i]
    return {
        "robot": arm.name,
        "ee_frame": arm.ee_frame,
        "base_position": np.array(arm.X_WB.translation),
        "base_quat_wxyz": quat_from_matrix(arm.X_WB.rotation),
        "grasp_position": np.array(g.X_EO.translation),
        "grasp_quat_wxyz": quat_from_matrix(g.X_EO.rotation),
        "torque_limit": np.asarray(limit, dtype=float),
        "urdf_effort_limit": arm.effort_limit,
    }


def simulate(
    plant: PlantModel,
    controllers: Sequence[Callable[[float, np.ndarray, np.ndarray], ControlOutput | np.ndarray]],
    q0: np.ndarray,
    v0: np.ndarray,
    config: SimulationConfig,
    disturbances: Sequence[Disturbance] = (),
    trajectory=None,
    distribution: LoadDistribution | None = None,
    scenario: str = "",
    progress: Callable[[float], None] | None = None,
) -> SimulationResult:
    """Run the closed loop from plant state ``(q0, v0)`` and return the logged result.

    ``controllers[i]`` is agent i's controller. ``trajectory`` (optional,
    ``sample(t)``) is logged as the desired motion. ``distribution`` defines the
    internal wrench that is logged (default Moore-Penrose).
    """
    config.validate(plant)
    N = plant.n_agents
    if len(controllers) != N:
        raise ValueError(f"simulate: {len(controllers)} controllers for {N} agents")
    data = plant.create_data()
    engine = make_engine(plant, data, config)
    dt = config.dt
    n_steps = int(round(config.duration / dt))
    ctrl_every = config.control_every()
    limits = [
        np.asarray(config.torque_limits[i] if config.torque_limits is not None else plant.arms[i].effort_limit,
                   dtype=float) * np.ones(plant.arms[i].nv)
        for i in range(N)
    ]
    offsets = [g.p_EO_O for g in plant.grasps]
    if distribution is None:
        distribution = LoadDistribution.create([1.0] * N, [1.0] * N, offsets, "moore_penrose")
    sensors = _Sensors(config.sensor, N)
    failed = [None] * N  # None or mode
    pending = sorted(config.failures, key=lambda f: f.time)

    def logged(k: int) -> bool:
        return k % config.log_every == 0 or k * dt < config.log_dense_until

    T = sum(1 for k in range(n_steps) if logged(k))
    L = {
        "time": np.zeros(T),
        "p": np.zeros((T, 3)),
        "quat": np.zeros((T, 4)),
        "twist": np.zeros((T, 6)),
        "pd": np.full((T, 3), np.nan),
        "quatd": np.full((T, 4), np.nan),
        "twistd": np.full((T, 6), np.nan),
        "fint": np.zeros((T, 6 * N)),
        "res": np.zeros(T),
    }
    A = [
        {k: np.zeros((T, plant.arms[i].nv)) for k in ("q", "dq", "tau_cmd", "tau")} | {"wrench": np.zeros((T, 6))}
        for i in range(N)
    ]
    internals: list[dict[str, np.ndarray]] = [{} for _ in range(N)]
    latest_int: list[dict[str, np.ndarray]] = [{} for _ in range(N)]
    events: list[Event] = []
    status = "completed"
    tau_cmd = [np.zeros(plant.arms[i].nv) for i in range(N)]
    tau_app = [np.zeros(plant.arms[i].nv) for i in range(N)]
    drifting = False

    def forcing(t, q, v):
        tau = np.zeros(plant.model.nv)
        for i in range(N):
            tau[plant.v_slices[i]] = tau_app[i]
        w = None
        for dist in disturbances:
            jt = dist.joint_torque(plant, t, q, v)
            if jt is not None:
                tau[: plant.object_v.start] += jt[: plant.object_v.start]
            ow = dist.object_wrench(plant, t, q, v)
            if ow is not None:
                w = ow if w is None else w + ow
        return tau, w

    q, v = np.array(q0, dtype=float), np.array(v0, dtype=float)
    wall0 = _time.perf_counter()
    k_log = 0
    k = 0
    for k in range(n_steps):
        t = k * dt
        while pending and pending[0].time <= t + 1e-12:
            f = pending.pop(0)
            failed[f.agent] = f.mode
            tau_cmd[f.agent] = np.zeros(plant.arms[f.agent].nv)
            tau_app[f.agent] = tau_cmd[f.agent]
            if f.mode == "release":
                engine.release(f.agent)
            msg = f"agent {f.agent} failed ({f.mode}) at t = {t:.4f} s"
            log.warning(msg)
            events.append(Event(t, "agent_failure", msg, f.agent))
        if k % ctrl_every == 0:
            try:
                for i in range(N):
                    if failed[i] is not None:  # zero torque since the failure
                        continue
                    qm, dqm = sensors.read(i, q[plant.q_slices[i]], v[plant.v_slices[i]])
                    out = controllers[i](t, qm, dqm)
                    if isinstance(out, ControlOutput):
                        tc, latest_int[i] = np.asarray(out.tau, dtype=float), dict(out.internals)
                    else:
                        tc = np.asarray(out, dtype=float)
                    if not np.all(np.isfinite(tc)):
                        raise ControllerStop(f"agent {i}: non-finite torque command at t = {t:.4f} s", t, "tau_cmd")
                    tau_cmd[i] = tc
                    tau_app[i] = np.clip(tc, -limits[i], limits[i]) if config.saturate else tc
            except ControllerStop as e:
                events.append(Event(e.time, "controller_stop", str(e), i, e.value, e.quantity))
                log.error("run stopped: %s", e)
                status = "stopped"
                break
            except SingularConfigurationError as e:
                msg = f"agent {i}: {e} at t = {t:.4f} s"
                events.append(Event(t, "singular_configuration", msg, i))
                log.error("run stopped: %s", msg)
                status = "stopped"
                break
        try:
            res = engine.step(t, q, v, dt, forcing)
        except (FloatingPointError, ValueError, np.linalg.LinAlgError) as e:
            msg = f"non-finite plant state at t = {t + dt:.4f} s ({e})"
            log.error(msg)
            events.append(Event(t + dt, "non_finite", msg))
            status = "diverged"
            break
        if logged(k):
            X = object_pose(plant, q)
            L["time"][k_log] = t
            L["p"][k_log] = X.translation
            z = quat_wxyz_from_xyzw(q[plant.object_q][3:7])
            # Keep the logged quaternion continuous in sign (z and -z are one rotation).
            if k_log > 0 and z @ L["quat"][k_log - 1] < 0:
                z = -z
            L["quat"][k_log] = z
            L["twist"][k_log] = object_twist(plant, q, v)
            if trajectory is not None:
                ds = trajectory.sample(t)
                L["pd"][k_log], L["quatd"][k_log], L["twistd"][k_log] = ds.p, ds.quat, ds.v
            pos, rot = constraint_residual(plant, data, q)
            L["res"][k_log] = max(pos, rot)
            if L["res"][k_log] > config.drift_tolerance and not drifting:
                drifting = True
                msg = f"constraint residual {L['res'][k_log]:.3g} exceeds {config.drift_tolerance:g} at t = {t:.4f} s"
                log.warning(msg)
                events.append(Event(t, "constraint_drift", msg, -1, float(L["res"][k_log])))
            R = X.rotation
            G = grasp_matrix([R @ p for p in offsets])
            Pi = internal_wrench_projector(G, distribution_matrix(distribution, R, offsets))
            L["fint"][k_log] = Pi @ res.wrench_E.reshape(-1)
            for i in range(N):
                a = A[i]
                a["q"][k_log] = q[plant.q_slices[i]]
                a["dq"][k_log] = v[plant.v_slices[i]]
                a["tau_cmd"][k_log] = tau_cmd[i]
                a["tau"][k_log] = tau_app[i]
                a["wrench"][k_log] = res.wrench_E[i]
                for name, val in latest_int[i].items():
                    val = np.asarray(val, dtype=float)
                    if name not in internals[i]:
                        internals[i][name] = np.full((T,) + val.shape, np.nan)
                    internals[i][name][k_log] = val
            k_log += 1
        q, v = res.q, res.v
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            msg = f"non-finite plant state at t = {t + dt:.4f} s"
            log.error(msg)
            events.append(Event(t + dt, "non_finite", msg))
            status = "diverged"
            break
        if progress is not None and k % 100 == 0:
            progress((k + 1) / n_steps)
    wall = _time.perf_counter() - wall0
    if progress is not None:
        progress(1.0)
    n = k_log
    agents = [
        AgentRecord(
            A[i]["q"][:n], A[i]["dq"][:n], A[i]["tau_cmd"][:n], A[i]["tau"][:n], A[i]["wrench"][:n],
            {k2: v2[:n] for k2, v2 in internals[i].items()}, _agent_attrs(plant, i, limits[i]),
        )
        for i in range(N)
    ]
    return SimulationResult(
        L["time"][:n], L["p"][:n], L["quat"][:n], L["twist"][:n], L["pd"][:n], L["quatd"][:n], L["twistd"][:n],
        agents, L["fint"][:n], L["res"][:n], status, events, scenario,
        {"wall_time_s": wall, "dt": dt, "control_period_s": ctrl_every * dt, "scheme": config.scheme,
         "backend": engine.name} | _engine_versions(engine),
    )


def _engine_versions(engine: Engine) -> dict:
    if isinstance(engine, MujocoEngine):
        return {"mujoco_version": engine._mujoco.__version__}
    return {}
