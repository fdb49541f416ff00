"""Continuous-time control: the controllers evaluated inside the integrator, at every stage.

The paper's simulations ran in MATLAB with the control law inside the ODE's
right-hand side; a digital controller instead holds its command over a
control period (:mod:`coopmanip.sim.runner`). With ``SimulationConfig.control
= "continuous"`` the closed loop is one ODE in

    y = [dq, v, x_1, ..., x_N]      y' = [v, a(q (+) dq, v, tau), x_1', ..., x_N']

where ``dq`` (plant nv) is the tangent-space increment from the step's start
configuration ``q`` (``q (+) dq``: Pinocchio's ``integrate``; the object's
quaternion stays unit-norm; as in :mod:`coopmanip.sim.integrate`, the map
neglects the ``O(h^2 |omega x omega'|)`` term of the rotation's exponential
inside one step), ``a`` the closed chain's accelerations under the saturated
commands ``tau_i(t, q_i, qdot_i, x_i)`` of every agent plus the disturbances,
and ``x_i`` agent i's own continuous state (the adaptive estimates; empty for a
static law), :class:`~coopmanip.control.base.ContinuousLaw`. Each agent still
sees its own ``(t, q_i, qdot_i)`` only, now exactly (ideal sensors).

Integrators (``SimulationConfig.integrator``):

* ``"dopri5"``: Dormand-Prince 5(4), SciPy's ``RK45`` tableau (MATLAB's
  ode45), with SciPy's step-size rule: a step is accepted when the RMS of
  ``err_j / (atol + rtol max(|y_j|, |y+_j|))`` is at most 1, the next step is
  ``h min(10, max(0.2, 0.9 err^-1/5))``. Seven evaluations per accepted
  step: the stage at the accepted point is evaluated afresh after the
  projection (its torques and internals are what is logged). Steps end on the
  logging grid (``dt``) and at announced failure times exactly.
* ``"radau"``, ``"bdf"``: SciPy's implicit ``solve_ivp`` methods (MATLAB's
  ode15s family) on the same right-hand side, over each grid interval from a
  fresh chart at its start (the finite-difference Jacobian is rebuilt there).
  For loops too stiff for an explicit pair; Python implementation only.

After every accepted step (``dopri5``) or grid interval (implicit methods)
the state is projected onto the closed-chain manifold, as in the sampled loop.

A controller that stops (a funnel left) at a stage inside a step does not end
the run at once: the stage lies off the solution by the step's error, so the
step is retried at a quarter of its size down to ``STOP_RESOLUTION``; the stop
is the run's when it comes at an accepted point or at a step of that size.
Statistics over every control call (:class:`~coopmanip.sim.agents.ControlStats`)
are taken at every accepted point (every grid point for the implicit methods).
"""

from __future__ import annotations

import logging
import time as _time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.integrate import RK45, solve_ivp

from ..control.base import law_state
from ..io.results import SimulationResult
from ..models.grasp import LoadDistribution
from ..models.trajectory import Trajectory
from .agents import AgentBank, RunStop, make_forcing
from .config import SimulationConfig
from .disturbances import Disturbance
from .engines import EngineStep, PinocchioEngine
from .events import EventLog
from .plant import PlantAcceleration, PlantModel, forward_dynamics, project_to_constraints
from .recorder import Recorder

__all__ = ["simulate_continuous", "STOP_RESOLUTION", "ContinuousStats"]

log = logging.getLogger(__name__)

#: Step size (s) below which a controller stop at a stage is the run's stop.
STOP_RESOLUTION = 1e-7


@dataclass
class ContinuousStats:
    """The integrator's work: accepted and rejected steps, right-hand-side evaluations, step sizes (s)."""

    accepted: int = 0
    rejected: int = 0
    evaluations: int = 0
    h_min: float = float("inf")
    h_max: float = 0.0

    def attrs(self) -> dict:
        return {
            "continuous_steps": self.accepted,
            "continuous_rejected": self.rejected,
            "continuous_evaluations": self.evaluations,
            "continuous_h_min": self.h_min if self.accepted else float("nan"),
            "continuous_h_max": self.h_max if self.accepted else float("nan"),
        }

    def summary(self) -> str:
        return (
            f"{self.accepted} steps, {self.rejected} rejected, {self.evaluations} evaluations, "
            f"h in [{self.h_min:.3g}, {self.h_max:.3g}] s"
        )


class _Rhs:
    """``y' = f(t, y)`` of the closed loop from a chart at ``q0`` (see the module docstring)."""

    def __init__(self, plant: PlantModel, bank: AgentBank, data, disturbances: Sequence[Disturbance]):
        self.plant, self.bank, self.data = plant, bank, data
        self.forcing = make_forcing(plant, bank, disturbances)
        self.nv = plant.model.nv
        self.sizes = [0] * plant.n_agents
        self.stats = ContinuousStats()
        self.q0 = np.zeros(plant.model.nq)

    def pack(self, dq: np.ndarray, v: np.ndarray, xs: Sequence[np.ndarray]) -> np.ndarray:
        self.sizes = [x.size for x in xs]
        return np.concatenate([dq, v, *xs])

    def split(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
        nv = self.nv
        xs, k = [], 2 * nv
        for n in self.sizes:
            xs.append(y[k : k + n])
            k += n
        return y[:nv], y[nv : 2 * nv], xs

    def __call__(
        self, t: float, y: np.ndarray, record: bool = False, wrenches: bool = False
    ) -> tuple[np.ndarray, PlantAcceleration]:
        """``(f(t, y), the plant's acceleration there)``; raises :class:`RunStop` from a controller."""
        dq, v, xs = self.split(y)
        q = pin.integrate(self.plant.model, self.q0, dq)
        rates = self.bank.evaluate(t, q, v, xs, record=record)
        tau, w = self.forcing(t, q, v)
        acc = forward_dynamics(self.plant, self.data, q, v, tau, w, wrenches=wrenches)
        self.stats.evaluations += 1
        return np.concatenate([v, acc.a, *rates]), acc


def _error_norm(err: np.ndarray, y0: np.ndarray, y1: np.ndarray, rtol: float, atol: float) -> float:
    scale = atol + rtol * np.maximum(np.abs(y0), np.abs(y1))
    return float(np.sqrt(np.mean((err / scale) ** 2))) if err.size else 0.0


@dataclass
class _Step:
    """One accepted step: the state at its end (unprojected) and the size taken."""

    y: np.ndarray
    h: float


def _dopri_step(f: _Rhs, t: float, y0: np.ndarray, k0: np.ndarray, h: float, cfg: SimulationConfig):
    """One Dormand-Prince attempt: ``(_Step, error norm)``; a stage's :class:`RunStop` propagates."""
    A, B, C, E = RK45.A, RK45.B, RK45.C, RK45.E
    K = np.zeros((7, y0.size))
    K[0] = k0
    for s in range(1, 6):
        K[s] = f(t + C[s] * h, y0 + h * (A[s, :s] @ K[:s]))[0]
    y1 = y0 + h * (B @ K[:6])
    K[6] = f(t + h, y1)[0]
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(y1))):
        return _Step(y1, h), float("inf")
    return _Step(y1, h), _error_norm(h * (E @ K), y0, y1, cfg.rtol, cfg.atol)


class _Integrator:
    """Advances the loop's state ``(q, v, xs)`` from one accepted point to a target time."""

    def __init__(self, f: _Rhs, config: SimulationConfig):
        self.f, self.cfg = f, config
        self.h = config.dt  # the first trial step

    def advance(self, t: float, t1: float, q, v, xs, k0: np.ndarray):
        """From the accepted point ``t`` (``k0 = f(t, y)``) to ``t1``, one accepted step or
        (implicit methods) the whole interval: ``(t, q, v, xs)`` at its end, projected."""
        f, plant = self.f, self.f.plant
        f.q0 = q
        y0 = f.pack(np.zeros(plant.model.nv), v, xs)
        if self.cfg.integrator == "dopri5":
            step, t_end = self._dopri(t, t1, y0, k0)
        else:
            step, t_end = self._implicit(t, t1, y0)
        dq, v1, xs1 = f.split(step.y)
        q1, v1 = project_to_constraints(plant, f.data, pin.integrate(plant.model, q, dq), np.array(v1))
        f.stats.accepted += 1
        f.stats.h_min, f.stats.h_max = min(f.stats.h_min, step.h), max(f.stats.h_max, step.h)
        return t_end, q1, v1, [np.array(x) for x in xs1]

    def _dopri(self, t: float, t1: float, y0: np.ndarray, k0: np.ndarray) -> tuple[_Step, float]:
        span = t1 - t
        while True:
            h = min(self.h, span)
            if span - h <= 1e-9 * span:  # no sliver left before t1 (rounding of t + h)
                h = span
            if h < 1e-14 * max(1.0, abs(t)):
                raise FloatingPointError(f"step size underflow ({h:.3g} s) at t = {t:.6f} s")
            try:
                step, err = _dopri_step(self.f, t, y0, k0, h, self.cfg)
            except RunStop:
                if h <= STOP_RESOLUTION:
                    raise
                self.h = h / 4.0  # the stage lay off the solution: retry closer
                self.f.stats.rejected += 1
                continue
            factor = 0.9 * err ** (-0.2) if err > 0 else 10.0
            if err <= 1.0:
                clamped = h < self.h
                h_next = h * min(10.0, max(0.2, factor))
                self.h = min(max(h_next, self.h) if clamped else h_next, self.cfg.dt)
                return step, (t1 if h == span else t + h)
            self.h = h * max(0.2, factor)
            self.f.stats.rejected += 1

    def _implicit(self, t: float, t1: float, y0: np.ndarray) -> tuple[_Step, float]:
        stop: list[RunStop] = []

        def fun(ts: float, y: np.ndarray) -> np.ndarray:
            try:
                return self.f(ts, y)[0]
            except RunStop as e:  # Newton lands off the solution: let SciPy shrink the step
                stop[:] = [e]
                return np.full(y.size, np.nan)

        method = {"radau": "Radau", "bdf": "BDF"}[self.cfg.integrator]
        sol = solve_ivp(
            fun, (t, t1), y0, method=method, rtol=self.cfg.rtol, atol=self.cfg.atol, first_step=min(self.h, t1 - t)
        )
        if not sol.success:
            if stop:
                raise stop[0]
            raise FloatingPointError(f"{method} failed at t = {sol.t[-1]:.6f} s: {sol.message}")
        steps = np.diff(sol.t)
        self.f.stats.accepted += max(steps.size - 1, 0)
        self.h = float(steps[-1]) if steps.size else self.h
        return _Step(sol.y[:, -1], float(np.min(steps)) if steps.size else t1 - t), t1


def _apply_failures(bank: AgentBank, engine: PinocchioEngine, events: EventLog, t: float) -> None:
    """The failures due by ``t``: a released grasp leaves the plant; each is an event."""
    for fl in bank.failures_due(t):
        if fl.mode == "release":
            engine.release(fl.agent)
        events.failure(fl, t)


def simulate_continuous(
    plant: PlantModel,
    controllers: Sequence,
    q0: np.ndarray,
    v0: np.ndarray,
    config: SimulationConfig,
    disturbances: Sequence[Disturbance] = (),
    trajectory: Trajectory | None = None,
    distribution: LoadDistribution | None = None,
    scenario: str = "",
    progress: Callable[[float], None] | None = None,
) -> SimulationResult:
    """:func:`~coopmanip.sim.runner.simulate` with continuous-time control (module docstring).

    Logged on the grid ``k dt`` (``config.logged(k)``), ``k < n_steps``, as the
    sampled loop; the result's attributes add the integrator's work
    (:class:`ContinuousStats`).
    """
    bank = AgentBank(plant, controllers, config)
    data = plant.create_data(config.solver())
    engine = PinocchioEngine(plant, data, config)
    rec = Recorder(plant, data, config, trajectory, distribution)
    events = EventLog(config.drift_tolerance)
    f = _Rhs(plant, bank, data, disturbances)
    integ = _Integrator(f, config)
    dt, n = config.dt, config.n_steps
    q, v = np.array(q0, dtype=float), np.array(v0, dtype=float)
    status, t, k = "completed", 0.0, 0
    wall0 = _time.perf_counter()
    try:
        _apply_failures(bank, engine, events, 0.0)
        xs = bank.start_continuous(0.0, q, v)
        while k < n:
            on_grid = t == k * dt
            f.q0 = q
            y = f.pack(np.zeros(plant.model.nv), v, xs)
            k0, acc = f(t, y, record=True, wrenches=on_grid and config.logged(k))
            if on_grid:
                if config.logged(k):
                    events.residual(t, rec.record(t, q, v, EngineStep(q, v, acc.wrench_E), bank))
                if progress is not None and k % 100 == 0:
                    progress((k + 1) / n)
                k += 1
            t_fail = bank.pending[0].time if bank.pending else np.inf
            t1 = min(k * dt, t_fail) if t_fail > t + 1e-12 else k * dt
            t, q, v, xs = integ.advance(t, t1, q, v, xs, k0)
            events.solver_fallback(t, data.blockwise_fallbacks)
            if t == t1 and t1 != t_fail:
                t = k * dt  # exactly on the grid
            bank.set_law_states(xs)
            xs = [law_state(c) for c in bank.agents]  # their boxes applied
            if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
                events.non_finite(t)
                status = "diverged"
                break
            _apply_failures(bank, engine, events, t)
    except RunStop as e:
        events.stop(e.event)
        status = e.status
    except (FloatingPointError, np.linalg.LinAlgError) as e:
        events.non_finite(t, str(e))
        status = "diverged"
    except KeyboardInterrupt:
        status = "interrupted"
        log.warning("simulation interrupted; %d logged samples kept", rec.n)
    wall = _time.perf_counter() - wall0
    if progress is not None and status != "interrupted":
        progress(1.0)
    s = f.stats
    log.info("continuous (%s): %s", config.integrator, s.summary())
    result = rec.finish(status, events.events, scenario, wall, engine, config, bank.limits, bank.stats)
    result.attrs.update(s.attrs())
    return result
