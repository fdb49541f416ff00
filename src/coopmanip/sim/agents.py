"""The agents' side of the loop: failures, sensors, each controller in zero-order hold, saturation.

Each control period every working agent's controller is called with
``(t, q_i, qdot_i)`` of its own arm as its sensors report them and nothing
else; its command is saturated per joint at the run's limits (unless the run
asks for unclipped torques) and held until the next period. A failed agent
commands zero torque from its failure on.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..control.base import (
    AgentController,
    ControllerStop,
    ControlOutput,
    as_controller,
    law_rate,
    law_state,
    set_law_state,
)
from ..control.laws import schema_of
from ..control.schema import FUNNEL_OUTPUTS
from ..io.results import Event
from ..models.arm import SingularConfigurationError
from .config import AgentFailure, SimulationConfig
from .disturbances import Disturbance
from .integrate import Forcing
from .plant import PlantModel
from .sensors import Sensors

__all__ = ["AgentBank", "RunStop", "torque_limits", "make_forcing"]

log = logging.getLogger(__name__)


class RunStop(Exception):
    """The run cannot go on; ``event`` says why (recorded, then the run ends as ``status``)."""

    def __init__(self, event: Event, status: str):
        super().__init__(event.message)
        self.event, self.status = event, status


def torque_limits(plant: PlantModel, config: SimulationConfig) -> list[np.ndarray]:
    """Per-agent joint torque limits (N m): the configured ones, else the URDF efforts."""
    return [
        np.asarray(
            config.torque_limits[i] if config.torque_limits is not None else plant.arms[i].effort_limit, dtype=float
        )
        * np.ones(plant.arms[i].nv)
        for i in range(plant.n_agents)
    ]


@dataclass
class AgentBank:
    """Every agent's controller, sensors, held command and failure state."""

    plant: PlantModel
    controllers: Sequence[AgentController | Callable]
    config: SimulationConfig

    def __post_init__(self) -> None:
        N = self.plant.n_agents
        if len(self.controllers) != N:
            raise ValueError(f"simulate: {len(self.controllers)} controllers for {N} agents")
        self.agents: list[AgentController] = [as_controller(c) for c in self.controllers]
        self.limits = torque_limits(self.plant, self.config)
        self.sensors = Sensors(self.config.sensor, N)
        self.failed: list[str | None] = [None] * N
        self.pending: list[AgentFailure] = sorted(self.config.failures, key=lambda f: f.time)
        self.tau_cmd = [np.zeros(a.nv) for a in self.plant.arms]
        self.tau_applied = [np.zeros(a.nv) for a in self.plant.arms]
        self.internals: list[dict[str, np.ndarray]] = [{} for _ in range(N)]
        self.stats = [ControlStats(a.nv, law=law_attrs(c)) for a, c in zip(self.plant.arms, self.agents)]
        self._declared = [_declared_outputs(c) for c in self.agents]

    def failures_due(self, t: float) -> list[AgentFailure]:
        """Failures whose time has come at ``t`` (s); their agents command zero torque from now on."""
        due = []
        while self.pending and self.pending[0].time <= t + 1e-12:
            f = self.pending.pop(0)
            self.failed[f.agent] = f.mode
            self.tau_cmd[f.agent] = np.zeros(self.plant.arms[f.agent].nv)
            self.tau_applied[f.agent] = self.tau_cmd[f.agent]
            due.append(f)
        return due

    def control(self, t: float, q: np.ndarray, v: np.ndarray, start: bool = False) -> None:
        """One control instant: read, (``start``: initialize,) compute, saturate, hold.

        Raises :class:`RunStop` when a controller stops the run, meets a
        singular configuration or commands a non-finite torque.
        """
        p = self.plant
        for i, ctrl in enumerate(self.agents):
            if self.failed[i] is not None:
                continue
            qm, dqm = self.sensors.read(i, q[p.q_slices[i]], v[p.v_slices[i]])
            out = self._command(i, t, self._start_and_call, ctrl, t, qm, dqm, start)
            self._hold(i, out, record=True)

    def start_continuous(self, t: float, q: np.ndarray, v: np.ndarray) -> list[np.ndarray]:
        """Initialize every controller from the exact state at ``t`` and return their
        continuous states (:func:`~coopmanip.control.base.law_state`).

        Each is called once there (a law learns its sizes at its first call); the
        continuous loop then evaluates them with :meth:`evaluate`.
        """
        p, xs = self.plant, []
        for i, ctrl in enumerate(self.agents):
            qi, vi = q[p.q_slices[i]], v[p.v_slices[i]]
            self._command(i, t, self._start_and_call, ctrl, t, qi, vi, True)
            xs.append(law_state(ctrl))
        return xs

    def evaluate(
        self, t: float, q: np.ndarray, v: np.ndarray, xs: Sequence[np.ndarray], record: bool = False
    ) -> list[np.ndarray]:
        """Continuous-time control: every working agent's command at ``(t, q, v)`` with law
        states ``xs``, saturated and applied at once; returns the states' rates.

        ``record``: the point is an accepted one (the run's statistics and logged
        internals are taken from it); stage points of a step leave them alone.
        Raises :class:`RunStop` like :meth:`control`.
        """
        p, rates = self.plant, []
        for i, ctrl in enumerate(self.agents):
            if self.failed[i] is not None:
                rates.append(np.zeros_like(xs[i]))
                continue
            qi, vi = q[p.q_slices[i]], v[p.v_slices[i]]
            out, dx = self._command(i, t, law_rate, ctrl, t, qi, vi, xs[i])
            self._hold(i, out, record)
            rates.append(np.asarray(dx, dtype=float))
        return rates

    def set_law_states(self, xs: Sequence[np.ndarray]) -> None:
        """Give every controller its accepted continuous state."""
        for ctrl, x in zip(self.agents, xs):
            set_law_state(ctrl, x)

    @staticmethod
    def _start_and_call(ctrl: AgentController, t: float, qm: np.ndarray, dqm: np.ndarray, start: bool) -> ControlOutput:
        if start:
            ctrl.initialize(t, qm, dqm)
        return ctrl(t, qm, dqm)

    def _command(self, i: int, t: float, call: Callable, *args):
        """``call(*args)`` for agent ``i``, its stops and non-finite commands turned into :class:`RunStop`."""
        try:
            res = call(*args)
            out = res[0] if isinstance(res, tuple) else res
            if not np.all(np.isfinite(np.asarray(out.tau, dtype=float))):
                raise ControllerStop(f"agent {i}: non-finite torque command at t = {t:.4f} s", t, "tau_cmd")
            return res
        except ControllerStop as e:
            raise RunStop(Event(e.time, "controller_stop", str(e), i, e.value, e.quantity), "stopped") from e
        except SingularConfigurationError as e:
            raise RunStop(Event(t, "singular_configuration", f"agent {i}: {e} at t = {t:.4f} s", i), "stopped") from e

    def _hold(self, i: int, out: ControlOutput, record: bool) -> None:
        """Saturate agent ``i``'s command and apply it; ``record``: log its internals and statistics."""
        tc = np.asarray(out.tau, dtype=float)
        if record:
            declared = self._declared[i]
            if declared is not None:  # a built-in law logs what it declares, in order (once per agent)
                names = list(out.internals)
                if [n for n in declared if n in out.internals] != names:
                    raise RuntimeError(f"agent {i}: the law logs {names}, its declaration has {declared}")
                self._declared[i] = None
            self.internals[i] = dict(out.internals)
            self.stats[i].record(tc, self.limits[i], self.internals[i])
        self.tau_cmd[i] = tc
        self.tau_applied[i] = np.clip(tc, -self.limits[i], self.limits[i]) if self.config.saturate else tc


def law_attrs(controller) -> dict:
    """What a result records of an agent's law: ``controller_law`` (its kind, or ``custom``) and,
    for a declared law, ``controller_outputs`` (JSON: output name -> [size, unit, meaning])."""
    schema = schema_of(controller)
    if schema is None:
        factory = getattr(controller, "factory", None)
        return {"controller_law": "custom" if factory else type(controller).__name__} | (
            {"controller_factory": str(factory)} if factory else {}
        )
    outputs = {b.name: [str(b.size), b.unit, b.doc] for b in schema.outputs}
    return {"controller_law": schema.kind, "controller_outputs": json.dumps(outputs)}


def _declared_outputs(controller) -> list[str] | None:
    schema = schema_of(controller)
    return [b.name for b in schema.outputs] if schema is not None else None


def _keep_max(current: float, internals: dict, e: str, rho: str) -> float:
    """``max(current, max |e| / rho)`` when the law reports that funnel (NaN: none yet)."""
    if e not in internals or rho not in internals:
        return current
    r = float(np.max(np.abs(internals[e]) / internals[rho]))
    return r if np.isnan(current) else max(current, r)


@dataclass
class ControlStats:
    """What one agent commanded over *every* control call, not only the logged ones.

    ``calls``: control calls made; ``tau_cmd_peak`` (nv, N m): the largest
    ``|tau_cmd|`` per joint; ``saturated``: joint commands beyond the torque
    limit (over ``calls * nv``); ``funnel_ratio_max`` / ``velocity_funnel_ratio_max``:
    the largest ``|e_s| / rho_s`` and ``|e_v| / rho_v`` a PPC law reported
    (NaN for laws without funnels); ``clipped_calls``: calls at which a PPC law with
    ``on_funnel_exit = "clip"`` clipped a ratio ``xi`` (its internals ``xi_clipped``).
    The call that stops a run (a funnel left, a non-finite command) is not counted:
    its value is the stop event's. ``law``: what the result records of the law (:func:`law_attrs`).
    """

    nv: int
    calls: int = 0
    tau_cmd_peak: np.ndarray = field(default_factory=lambda: np.zeros(0))
    saturated: int = 0
    funnel_ratio_max: float = float("nan")
    velocity_funnel_ratio_max: float = float("nan")
    clipped_calls: int = 0
    law: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.tau_cmd_peak.size == 0:
            self.tau_cmd_peak = np.zeros(self.nv)

    def record(self, tau_cmd: np.ndarray, limit: np.ndarray, internals: dict) -> None:
        a = np.abs(tau_cmd)
        self.calls += 1
        np.maximum(self.tau_cmd_peak, a, out=self.tau_cmd_peak)
        self.saturated += int(np.count_nonzero(a > limit))
        (e_s, rho_s), (e_v, rho_v) = FUNNEL_OUTPUTS
        self.funnel_ratio_max = _keep_max(self.funnel_ratio_max, internals, e_s, rho_s)
        self.velocity_funnel_ratio_max = _keep_max(self.velocity_funnel_ratio_max, internals, e_v, rho_v)
        if "xi_clipped" in internals and np.any(internals["xi_clipped"] > 0):
            self.clipped_calls += 1

    def attrs(self) -> dict:
        """The result's per-agent attributes ``control_*``."""
        return {
            "control_calls": int(self.calls),
            "control_tau_cmd_peak": np.array(self.tau_cmd_peak, dtype=float),
            "control_saturated": int(self.saturated),
            "control_funnel_ratio_max": float(self.funnel_ratio_max),
            "control_velocity_funnel_ratio_max": float(self.velocity_funnel_ratio_max),
            "control_clipped_calls": int(self.clipped_calls),
        } | self.law


def make_forcing(plant: PlantModel, bank: AgentBank, disturbances: Sequence[Disturbance]) -> Forcing:
    """``forcing(t, q, v)``: the held, saturated arm torques plus the disturbances at ``(t, q, v)``."""
    n_arm = plant.object_v.start

    def forcing(t: float, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        tau = np.zeros(plant.model.nv)
        for i in range(plant.n_agents):
            tau[plant.v_slices[i]] = bank.tau_applied[i]
        w = None
        for dist in disturbances:
            jt = dist.joint_torque(plant, t, q, v)
            if jt is not None:
                tau[:n_arm] += jt[:n_arm]
            ow = dist.object_wrench(plant, t, q, v)
            if ow is not None:
                w = ow if w is None else w + ow
        return tau, w

    return forcing
