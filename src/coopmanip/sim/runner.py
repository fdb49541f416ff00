"""The sampled-data loop: per-agent controllers in zero-order hold on a physics engine.

One loop, small named parts: :class:`~coopmanip.sim.agents.AgentBank`
(failures, sensors, controllers, saturation), an engine from
:mod:`~coopmanip.sim.engines` (the exact Pinocchio plant or MuJoCo),
:class:`~coopmanip.sim.recorder.Recorder` (preallocated logs, the result) and
:class:`~coopmanip.sim.events.EventLog`. The plant integrates at ``dt``;
controllers run every ``control_every`` steps (one ``control_period``). Failures, funnels left,
drift and non-finite states are recorded as events with time and value;
none is silent.
"""

from __future__ import annotations

import logging
import time as _time
from collections.abc import Callable, Sequence

import numpy as np

from ..control.base import AgentController
from ..io.results import SimulationResult
from ..models.grasp import LoadDistribution
from ..models.trajectory import Trajectory
from .agents import AgentBank, RunStop, make_forcing
from .config import SimulationConfig
from .disturbances import Disturbance
from .engines import make_engine
from .events import EventLog, qualify
from .plant import PlantModel
from .recorder import Recorder

__all__ = ["simulate"]

log = logging.getLogger(__name__)


def simulate(
    plant: PlantModel,
    controllers: Sequence[AgentController | Callable],
    q0: np.ndarray,
    v0: np.ndarray,
    config: SimulationConfig,
    disturbances: Sequence[Disturbance] = (),
    trajectory: Trajectory | None = None,
    distribution: LoadDistribution | None = None,
    scenario: str = "",
    progress: Callable[[float], None] | None = None,
) -> SimulationResult:
    """Run the closed loop from plant state ``(q0, v0)`` and return the logged result.

    ``controllers[i]`` is agent i's controller (a plain ``f(t, q, dq)`` is
    wrapped); each is initialized with its first sensor reading. ``trajectory``
    is logged as the desired motion; ``distribution`` defines the logged
    internal wrench (default Moore-Penrose). ``progress(fraction)`` is called
    every 100 steps.

    ``config.control = "continuous"`` evaluates the controllers inside an adaptive
    integrator instead (:mod:`coopmanip.sim.continuous`).

    A :class:`KeyboardInterrupt` (Ctrl-C; the CLI turns SIGTERM into one)
    during the loop ends it: the result holds the steps logged so far, with
    ``status = "interrupted"``.

    Whatever ran it, the result is held against the physics
    (:func:`~coopmanip.sim.events.qualify`): a constraint residual above
    ``drift_tolerance`` or an internal wrench beyond what the arms can exert is an
    event, and such a run ends ``"unphysical"``, not ``"completed"``.
    """
    config.validate(plant)
    if config.implementation == "compiled":
        from .compiled import simulate_compiled

        res = simulate_compiled(
            plant, controllers, q0, v0, config, disturbances, trajectory, distribution, scenario, progress
        )
    elif config.control == "continuous":
        from .continuous import simulate_continuous

        res = simulate_continuous(
            plant, controllers, q0, v0, config, disturbances, trajectory, distribution, scenario, progress
        )
    else:
        res = _sampled(plant, controllers, q0, v0, config, disturbances, trajectory, distribution, scenario, progress)
    return qualify(res, plant, config)


def _sampled(
    plant: PlantModel,
    controllers: Sequence[AgentController | Callable],
    q0: np.ndarray,
    v0: np.ndarray,
    config: SimulationConfig,
    disturbances: Sequence[Disturbance],
    trajectory: Trajectory | None,
    distribution: LoadDistribution | None,
    scenario: str,
    progress: Callable[[float], None] | None,
) -> SimulationResult:
    """The Python reference of the sampled-data loop (:func:`simulate`'s arguments)."""
    bank = AgentBank(plant, controllers, config)
    data = plant.create_data(config.solver())
    engine = make_engine(plant, data, config)
    rec = Recorder(plant, data, config, trajectory, distribution)
    events = EventLog(config.drift_tolerance)
    forcing = make_forcing(plant, bank, disturbances)
    dt, every, n_steps = config.dt, config.control_every, config.n_steps
    q, v = np.array(q0, dtype=float), np.array(v0, dtype=float)
    status = "completed"
    wall0 = _time.perf_counter()
    try:
        for k in range(n_steps):
            t = k * dt
            for f in bank.failures_due(t):
                if f.mode == "release":
                    engine.release(f.agent)
                events.failure(f, t)
            try:
                if k % every == 0:
                    bank.control(t, q, v, start=k == 0)
                step = engine.step(t, q, v, dt, forcing)
            except RunStop as e:
                events.stop(e.event)
                status = e.status
                break
            except (FloatingPointError, np.linalg.LinAlgError) as e:
                events.non_finite(t + dt, str(e))
                status = "diverged"
                break
            events.solver_fallback(t, data.blockwise_fallbacks)
            if config.logged(k):
                events.residual(t, rec.record(t, q, v, step, bank))
            else:
                rec.keep(t, q, v, step, bank)
            q, v = step.q, step.v
            if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
                events.non_finite(t + dt)
                status = "diverged"
                break
            if progress is not None and k % 100 == 0:
                progress((k + 1) / n_steps)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM (the CLI turns it into this): keep what was logged
        status = "interrupted"
        log.warning("simulation interrupted; %d logged samples kept", rec.n)
    wall = _time.perf_counter() - wall0
    if progress is not None and status != "interrupted":
        progress(1.0)
    return rec.finish(status, events.events, scenario, wall, engine, config, bank.limits, bank.stats)
