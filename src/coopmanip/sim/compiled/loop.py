"""The compiled implementation of the loop: the same sampled-data loop in C++ (``coopmanip_core``).

The Python code of :mod:`coopmanip.sim` is the reference; ``coopmanip_core``
(built from ``core/`` by ``make core``) runs the same plant, laws and loop
and is tested against it (``tests/core``). This module hands a run over to it.

What the C++ loop gets from here, computed once in Python:

* the plant (:func:`~coopmanip.sim.compiled.convert.plant_from_python`: the same Pinocchio
  model), one compiled law per agent (:func:`~coopmanip.sim.compiled.laws.compile_controller`:
  the controller's public fields, with the desired trajectory tabulated on the control grid)
  and the paper's disturbances (frequencies and phases);
* the sensor noise, drawn here chunk by chunk from the ``Sensors`` generator
  (``SensorModel.seed``) in its order: per control instant, per working agent,
  ``q`` then ``dq``;
* the distribution matrix of the logged internal wrench at ``R = I``
  (``G_M^+(R) = blkdiag(diag(R, R)) G_M^+(I) diag(R, R)^T``, exact for
  Moore-Penrose, equal shares, and Erhart-Hirche with isotropic ``J*``).

What it cannot run is refused by :func:`~coopmanip.sim.compiled.decision.decide` with a
one-line :class:`~coopmanip.errors.InputError`. Unlike the Python loop, the Python
controller objects are left in their initial state (the C++ laws carry the run's state).
"""

from __future__ import annotations

import logging
import math
import time as _time
from collections.abc import Callable, Sequence

import numpy as np

from ...io.results import AgentRecord, Event, SimulationResult
from ...models.grasp import LoadDistribution, distribution_matrix
from ...models.trajectory import sample_grid
from ..agents import ControlStats, law_attrs, torque_limits
from ..config import AgentFailure, SimulationConfig
from ..events import log_event
from ..recorder import agent_attrs, run_attrs
from .convert import forcing_from_python, plant_from_python
from .decision import decide
from .laws import compile_controller, continuous_table

__all__ = ["build_loop", "simulate_compiled", "loop_result"]

_log = logging.getLogger(__name__)


def _compile_laws(controllers: Sequence, config: SimulationConfig) -> list:
    """The compiled controllers (:class:`~coopmanip.sim.compiled.laws.CompiledController`)."""
    t_end = max(config.n_steps - 1, 0) * config.dt  # the last control instant is at most here
    out = []
    for c in controllers:
        desired = continuous_table(c) if config.control == "continuous" else None
        out.append(compile_controller(c, config.control_period, t_end, desired=desired))
    return out


def _distribution0(plant, distribution: LoadDistribution | None) -> np.ndarray:
    """``G_M^+`` at ``R = I`` (6N x 6) of the logged internal wrench (the Recorder's default:
    Moore-Penrose); the decision refused Erhart-Hirche with anisotropic ``J*``."""
    offsets = [g.p_EO_O for g in plant.grasps]
    N = plant.n_agents
    dist = distribution or LoadDistribution.create([1.0] * N, [1.0] * N, offsets, "moore_penrose")
    return np.asarray(distribution_matrix(dist, np.eye(3), offsets), dtype=float)


# --- sensor noise ------------------------------------------------------------------------


class _SensorNoise:
    """The noise of :class:`~coopmanip.sim.sensors.Sensors`, drawn ahead for the control
    instants of each chunk: the same generator, the same order (per control instant, per
    working agent in order, ``q`` then ``dq``), the same values (``normal(0, s)`` is
    ``s * standard_normal()``, draw by draw)."""

    def __init__(self, config: SimulationConfig, plant, failures: Sequence[AgentFailure], width: int, offsets):
        s = config.sensor
        self.sq, self.sdq = float(s.noise_q_std), float(s.noise_dq_std)
        self.on = self.sq > 0 or self.sdq > 0
        self.rng = np.random.default_rng(s.seed)
        self.every, self.dt, self.width, self.offsets = config.control_every, config.dt, width, list(offsets)
        self.sizes = [(a.nq, a.nv) for a in plant.arms]
        # The first control instant at which each agent no longer reads (AgentBank.failures_due:
        # failed at step k once a failure's time <= k dt + 1e-12), or None.
        self.off_from: list[int | None] = [None] * plant.n_agents
        for f in failures:
            if math.isnan(f.time) or f.time == math.inf:
                break  # never due, and it holds the queue (AgentBank.pending) behind it
            c = self._first_instant(f.time)
            cur = self.off_from[f.agent]
            self.off_from[f.agent] = c if cur is None else min(cur, c)
        self.next = 0  # the first control instant not drawn yet

    def _failed_at(self, time: float, c: int) -> bool:
        return time <= (c * self.every) * self.dt + 1e-12

    def _first_instant(self, time: float) -> int:
        if time == -math.inf:
            return 0
        T = self.every * self.dt
        c = max(0, int(math.floor((time - 1e-12) / T)) - 2)
        while not self._failed_at(time, c):
            c += 1
        return c

    def _working(self, c: int) -> list[int]:
        return [i for i, o in enumerate(self.off_from) if o is None or c < o]

    def provide(self, loop, k0: int, n: int) -> None:
        """Hand the loop the noise of the control instants among steps ``k0 .. k0 + n - 1``."""
        if not self.on or n <= 0:
            return
        c0, c1 = -(-k0 // self.every), (k0 + n - 1) // self.every  # instants c0..c1
        if c1 < c0:
            return
        if c0 != self.next:
            raise RuntimeError(f"sensor noise drawn out of order (instant {c0}, expected {self.next})")
        rows = np.zeros((c1 - c0 + 1, self.width))
        bounds = sorted({c0, c1 + 1} | {o for o in self.off_from if o is not None and c0 < o <= c1})
        for a, b in zip(bounds[:-1], bounds[1:]):  # instants a..b-1 share one set of working agents
            W = self._working(a)
            per = sum(nq * (self.sq > 0) + nv * (self.sdq > 0) for nq, nv in (self.sizes[i] for i in W))
            if per == 0:
                continue
            z = self.rng.standard_normal((b - a) * per).reshape(b - a, per)
            p = 0
            for i in W:
                nq, nv, off = *self.sizes[i], self.offsets[i]
                if self.sq > 0:
                    rows[a - c0 : b - c0, off : off + nq] = self.sq * z[:, p : p + nq]
                    p += nq
                if self.sdq > 0:
                    rows[a - c0 : b - c0, off + nq : off + nq + nv] = self.sdq * z[:, p : p + nv]
                    p += nv
        loop.set_noise(c0, rows)
        self.next = c1 + 1


# --- the run -------------------------------------------------------------------------------


def build_loop(
    plant, controllers, q0, v0, config: SimulationConfig, disturbances=(), distribution=None, external: bool = False
):
    """``(loop, noise, limits)``: the ``coopmanip_core.Loop`` of a run, the provider of its
    sensor noise (``noise.provide(loop, k, n)`` before ``loop.run(n)`` from step ``k``) and the
    per-agent torque limits; refuses what the compiled loop cannot run (:class:`InputError`,
    :func:`~coopmanip.sim.compiled.decision.decide`). ``external``: the agents' commands come
    from outside the loop (``Loop.readings`` / ``set_command``; coopmanip.ros2), the laws built
    here only give the layout of their outputs."""
    config.validate(plant)
    N = plant.n_agents
    if len(controllers) != N:
        raise ValueError(f"simulate: {len(controllers)} controllers for {N} agents")
    decide(
        "compiled", controllers, plant, disturbances, distribution, config.backend, config.control, config.integrator
    )
    import coopmanip_core as cc

    compiled = _compile_laws(controllers, config)
    forcing = forcing_from_python(plant, disturbances)
    D0 = _distribution0(plant, distribution)
    limits = torque_limits(plant, config)
    failures = sorted(config.failures, key=lambda f: f.time)  # AgentBank.pending
    s = config.sensor
    loop = cc.Loop(
        plant_from_python(plant, config.solver()),
        [c.law for c in compiled],
        np.array(q0, dtype=float),
        np.array(v0, dtype=float),
        dt=config.dt,
        control_every=config.control_every,
        n_steps=config.n_steps,
        torque_limits=limits,
        distribution0=D0,
        scheme=config.scheme,
        project=config.project,
        saturate=config.saturate,
        log_every=config.log_every,
        log_dense_until=config.log_dense_until,
        drift_tolerance=config.drift_tolerance,
        failures=[(f.time, f.agent, f.mode) for f in failures],
        disturbances=forcing,
        noise_q=s.noise_q_std > 0,
        noise_dq=s.noise_dq_std > 0,
        encoder_resolution=s.encoder_resolution,
        delay_samples=s.delay_samples,
        continuous=config.control == "continuous",
        rtol=config.rtol,
        atol=config.atol,
        external=external,
    )
    return loop, _SensorNoise(config, plant, failures, loop.noise_width, loop.noise_offset), limits


def simulate_compiled(
    plant,
    controllers,
    q0,
    v0,
    config: SimulationConfig,
    disturbances=(),
    trajectory=None,
    distribution: LoadDistribution | None = None,
    scenario: str = "",
    progress: Callable[[float], None] | None = None,
) -> SimulationResult:
    """:func:`~coopmanip.sim.runner.simulate` in the compiled core (same arguments, same result,
    ``attrs["implementation"] = "compiled"``). A :class:`KeyboardInterrupt` is seen between chunks
    (at most 1000 steps; in continuous time also at most 1000 integrator steps, ``kStepsPerRun``)
    and ends the run as ``status = "interrupted"`` with the steps done so far."""
    loop, noise, limits = build_loop(plant, controllers, q0, v0, config, disturbances, distribution)
    n_steps = config.n_steps

    # Chunks: progress every 100 steps as the Python loop; else ~0.1 s of run between
    # returns to Python (Ctrl-C is seen there).
    chunk = 100 if progress is not None else 1000
    reported = 0
    status = None  # the loop's own
    wall0 = _time.perf_counter()
    try:
        while not loop.ended:
            n = max(1, min(chunk, n_steps - loop.k))
            noise.provide(loop, loop.k, n)
            loop.run(n)
            evs = loop.events
            for e in evs[reported:]:
                log_event(_event(e))
            reported = len(evs)
            if progress is not None and not loop.ended:
                progress(loop.k / n_steps)
    except KeyboardInterrupt:  # seen between chunks: the logs hold every finished step
        status = "interrupted"
        _log.warning("simulation interrupted at step %d of %d", loop.k, n_steps)
    wall = _time.perf_counter() - wall0
    if progress is not None and status is None:
        progress(1.0)
    return loop_result(plant, loop, config, trajectory, scenario, wall, limits, controllers, status)


def _event(e) -> Event:
    return Event(e.time, e.kind, e.message, e.agent, e.value, e.quantity)


def _stats(plant, L, controllers) -> list[ControlStats]:
    """Each agent's statistics over every control call, as the Python loop's AgentBank keeps them."""
    out = []
    for arm, a, ctrl in zip(plant.arms, L["agents"], controllers):
        c = a["control_stats"]
        out.append(
            ControlStats(
                arm.nv,
                int(c["calls"]),
                np.asarray(c["tau_cmd_peak"], dtype=float),
                int(c["saturated"]),
                float(c["funnel_ratio_max"]),
                float(c["velocity_funnel_ratio_max"]),
                law=law_attrs(ctrl),
            )
        )
    return out


def _in_time_order(L: dict) -> dict:
    """The loop's logs with every row in time order: a stopped run appends the kept steps of its
    last control periods after the logged rows (Recorder._log_tail); the quaternion's sign
    continuity is redone over the merged rows."""
    t = L["time"]
    if t.size < 2 or np.all(np.diff(t) > 0):
        return L
    order = np.argsort(t, kind="stable")
    out = {k: (v[order] if isinstance(v, np.ndarray) else v) for k, v in L.items()}
    rows = lambda v: v[order] if isinstance(v, np.ndarray) and v.ndim >= 1 and len(v) == len(t) else v  # noqa: E731
    out["agents"] = [
        {k: ({n: rows(x) for n, x in v.items()} if k == "controller" else rows(v)) for k, v in a.items()}
        for a in L["agents"]
    ]
    z = out["quat_wxyz"]
    for k in range(1, len(z)):
        if z[k] @ z[k - 1] < 0:
            z[k] = -z[k]
    return out


def loop_result(
    plant,
    loop,
    config: SimulationConfig,
    trajectory,
    scenario: str,
    wall: float,
    limits,
    controllers,
    status: str | None = None,
) -> SimulationResult:
    """The :class:`SimulationResult` of :meth:`Recorder.finish` from the loop's logs (``status``
    replaces the loop's own, e.g. ``"interrupted"``)."""
    L = _in_time_order(loop.logs())
    t = L["time"]
    T = len(t)
    pd, quatd, twistd = np.full((T, 3), np.nan), np.full((T, 4), np.nan), np.full((T, 6), np.nan)
    if trajectory is not None and T:
        g = sample_grid(trajectory, t)
        pd, quatd, twistd = g.p, g.quat, g.v
    agents = [
        AgentRecord(
            a["q"], a["dq"], a["tau_cmd"], a["tau"], a["wrench"], a["controller"], agent_attrs(plant, i, lim, stats)
        )
        for i, (a, lim, stats) in enumerate(zip(L["agents"], limits, _stats(plant, L, controllers)))
    ]
    attrs = run_attrs(plant, config, wall, "pinocchio", "compiled")
    attrs |= {"blockwise_solves": loop.data.blockwise_solves, "blockwise_fallbacks": loop.data.blockwise_fallbacks}
    if config.control == "continuous":
        attrs |= loop.continuous_stats
    return SimulationResult(
        t,
        L["position"],
        L["quat_wxyz"],
        L["twist"],
        pd,
        quatd,
        twistd,
        agents,
        L["internal_wrench"],
        L["constraint_residual"],
        loop.status if status is None else status,
        [_event(e) for e in loop.events],
        scenario,
        attrs,
    )
