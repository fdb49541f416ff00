"""What a run records: preallocated logs at the logged steps, finished into a :class:`SimulationResult`."""

from __future__ import annotations

from collections import deque

import numpy as np

from ..conventions import quat_from_matrix, quat_wxyz_from_xyzw
from ..io.results import AgentRecord, Event, SimulationResult
from ..models.grasp import LoadDistribution, distribution_matrix, grasp_matrix, internal_wrench_projector
from ..models.trajectory import Trajectory
from .agents import AgentBank, ControlStats
from .config import TAIL_PERIODS, SimulationConfig
from .engines import Engine, EngineStep
from .plant import PlantData, PlantModel, constraint_residual, object_pose, object_twist

__all__ = ["Recorder", "agent_attrs", "joint_names", "run_attrs", "TAIL_PERIODS"]


def joint_names(model) -> list[str]:
    """The names of a Pinocchio model's velocity coordinates, in order (the URDF joint names;
    a joint with several coordinates gets ``name[k]``)."""
    out: list[str] = []
    for j in range(1, model.njoints):
        nv = model.nvs[j]
        out += [model.names[j]] if nv == 1 else [f"{model.names[j]}[{k}]" for k in range(nv)]
    return out


def agent_attrs(plant: PlantModel, i: int, limit: np.ndarray, stats: ControlStats | None = None) -> dict:
    """Agent ``i``'s attributes in a result: robot, frames, base and grasp poses, torque limits,
    joint names and position limits (rad or m, from the URDF), and what it commanded over
    every control call (``control_*``, :class:`~coopmanip.sim.agents.ControlStats`)."""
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
        "joint_names": ",".join(joint_names(arm.model)),
        "position_lower": arm.position_lower,
        "position_upper": arm.position_upper,
    } | (stats.attrs() if stats is not None else {})


def run_attrs(plant: PlantModel, config: SimulationConfig, wall_s: float, backend: str, implementation: str) -> dict:
    """A result's root attributes: wall time, planned duration, steps, scheme, engine, implementation,
    task coordinates."""
    return {
        "wall_time_s": wall_s,
        "duration_s": float(config.duration),
        "dt": config.dt,
        "control": config.control,
        "control_period_s": config.control_period if config.control == "sampled" else 0.0,
        "scheme": config.scheme,
        "backend": backend,
        "implementation": implementation,
        "implementation_reason": config.implementation_reason,
        "chain_solver": plant.chain_solver(config.solver()) if backend == "pinocchio" else "",
        "drift_tolerance": float(config.drift_tolerance),
        "task_coordinates": ",".join(plant.arms[0].task.coordinate_names),
    } | (
        {"integrator": config.integrator, "rtol": config.rtol, "atol": config.atol}
        if config.control == "continuous"
        else {}
    )


class Recorder:
    """Logs of one run, ``T`` rows preallocated from the configuration's logging rule, plus the
    unlogged steps of the last :data:`TAIL_PERIODS` control periods, logged when the run stops.

    Per logged step: the object pose (quaternion kept continuous in sign),
    twist, the desired motion (NaN without a trajectory), the constraint
    residual, the internal part of the grasp wrenches (under ``distribution``,
    default Moore-Penrose) and per agent its joints, commanded and applied
    torques, grasp wrench and controller internals.
    """

    def __init__(
        self,
        plant: PlantModel,
        data: PlantData,
        config: SimulationConfig,
        trajectory: Trajectory | None,
        distribution: LoadDistribution | None,
    ):
        N = plant.n_agents
        self.plant, self.data, self.trajectory = plant, data, trajectory
        self.offsets = [g.p_EO_O for g in plant.grasps]
        self.distribution = distribution or LoadDistribution.create([1.0] * N, [1.0] * N, self.offsets, "moore_penrose")
        T = config.logged_rows()
        self.T, self.n = T, 0
        self.time = np.zeros(T)
        self.p, self.quat, self.twist = np.zeros((T, 3)), np.zeros((T, 4)), np.zeros((T, 6))
        self.pd, self.quatd, self.twistd = np.full((T, 3), np.nan), np.full((T, 4), np.nan), np.full((T, 6), np.nan)
        self.fint, self.res = np.zeros((T, 6 * N)), np.zeros(T)
        self.agents = [
            {k: np.zeros((T, a.nv)) for k in ("q", "dq", "tau_cmd", "tau")} | {"wrench": np.zeros((T, 6))}
            for a in plant.arms
        ]
        self.internals: list[dict[str, np.ndarray]] = [{} for _ in range(N)]
        self.tail: deque = deque(maxlen=config.tail_steps())

    def record(self, t: float, q: np.ndarray, v: np.ndarray, step: EngineStep, bank: AgentBank) -> float:
        """Log the state at ``t`` (s) with the step's grasp wrenches; returns the constraint residual."""
        res = self._write(self.n, t, q, v, step.wrench_E, bank.tau_cmd, bank.tau_applied, bank.internals)
        self.n += 1
        return res

    def keep(self, t: float, q: np.ndarray, v: np.ndarray, step: EngineStep, bank: AgentBank) -> None:
        """Remember an unlogged step among the last :data:`TAIL_PERIODS` control periods (references
        only: the loop makes new arrays every step and every control call), logged if the run stops."""
        self.tail.append((t, q, v, step.wrench_E, list(bank.tau_cmd), list(bank.tau_applied), list(bank.internals)))

    def _write(self, k: int, t: float, q: np.ndarray, v: np.ndarray, wrench_E, tau_cmd, tau, internals) -> float:
        plant = self.plant
        X = object_pose(plant, q)
        self.time[k] = t
        self.p[k] = X.translation
        z = quat_wxyz_from_xyzw(q[plant.object_q][3:7])
        if k > 0 and z @ self.quat[k - 1] < 0:  # z and -z are one rotation
            z = -z
        self.quat[k] = z
        self.twist[k] = object_twist(plant, q, v)
        if self.trajectory is not None:
            ds = self.trajectory.sample(t)
            self.pd[k], self.quatd[k], self.twistd[k] = ds.p, ds.quat, ds.v
        pos, rot = constraint_residual(plant, self.data, q)
        self.res[k] = max(pos, rot)
        R = X.rotation
        G = grasp_matrix([R @ p for p in self.offsets])
        Pi = internal_wrench_projector(G, distribution_matrix(self.distribution, R, self.offsets))
        self.fint[k] = Pi @ wrench_E.reshape(-1)
        for i, a in enumerate(self.agents):
            a["q"][k] = q[plant.q_slices[i]]
            a["dq"][k] = v[plant.v_slices[i]]
            a["tau_cmd"][k] = tau_cmd[i]
            a["tau"][k] = tau[i]
            a["wrench"][k] = wrench_E[i]
            for name, val in internals[i].items():
                val = np.asarray(val, dtype=float)
                if name not in self.internals[i]:
                    self.internals[i][name] = np.full((self.T,) + val.shape, np.nan)
                self.internals[i][name][k] = val
        return float(self.res[k])

    def _log_tail(self) -> None:
        """Log the kept steps (the run stopped): rows appended, then every row in time order, the
        quaternion's sign continuity redone over them."""
        extra = list(self.tail)
        if not extra:
            return
        n, m = self.n, len(extra)
        grow = lambda x: np.concatenate((x[:n], np.full((m,) + x.shape[1:], np.nan)))  # noqa: E731
        for name in ("time", "p", "quat", "twist", "pd", "quatd", "twistd", "fint", "res"):
            setattr(self, name, grow(getattr(self, name)))
        for a, internals in zip(self.agents, self.internals):
            for key in list(a):
                a[key] = grow(a[key])
            for key in list(internals):
                internals[key] = grow(internals[key])
        self.T = n + m
        for j, (t, q, v, wE, tc, ta, ints) in enumerate(extra):
            self._write(n + j, t, q, v, wE, tc, ta, ints)
        self.n = n + m
        order = np.argsort(self.time, kind="stable")
        for name in ("time", "p", "quat", "twist", "pd", "quatd", "twistd", "fint", "res"):
            setattr(self, name, getattr(self, name)[order])
        for a, internals in zip(self.agents, self.internals):
            for key in list(a):
                a[key] = a[key][order]
            for key in list(internals):
                internals[key] = internals[key][order]
        for k in range(1, self.n):
            if self.quat[k] @ self.quat[k - 1] < 0:
                self.quat[k] = -self.quat[k]
        self.tail.clear()

    def finish(
        self,
        status: str,
        events: list[Event],
        scenario: str,
        wall_s: float,
        engine: Engine,
        config: SimulationConfig,
        limits: list[np.ndarray],
        stats: list[ControlStats] | None = None,
    ) -> SimulationResult:
        """The result over the rows recorded so far (a stopped run keeps what it logged, and every
        step of its last :data:`TAIL_PERIODS` control periods), with each agent's statistics over
        every control call (``stats``)."""
        if status in ("stopped", "diverged"):
            self._log_tail()
        n = self.n
        agents = [
            AgentRecord(
                a["q"][:n],
                a["dq"][:n],
                a["tau_cmd"][:n],
                a["tau"][:n],
                a["wrench"][:n],
                {k: v[:n] for k, v in self.internals[i].items()},
                agent_attrs(self.plant, i, limits[i], stats[i] if stats is not None else None),
            )
            for i, a in enumerate(self.agents)
        ]
        attrs = run_attrs(self.plant, config, wall_s, engine.name, "python") | engine.versions
        attrs |= {"blockwise_solves": self.data.blockwise_solves, "blockwise_fallbacks": self.data.blockwise_fallbacks}
        return SimulationResult(
            self.time[:n],
            self.p[:n],
            self.quat[:n],
            self.twist[:n],
            self.pd[:n],
            self.quatd[:n],
            self.twistd[:n],
            agents,
            self.fint[:n],
            self.res[:n],
            status,
            events,
            scenario,
            attrs,
        )
