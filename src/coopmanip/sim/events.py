"""The run's events as they happen: failures, stops, constraint drift, non-finite states; each is
also logged. After the run, :func:`qualify` holds the logs against the physics: a grasp drifted
open beyond ``drift_tolerance``, or an internal wrench beyond what the arms can exert
(:func:`internal_wrench_bound`), is an event, and a run with one does not end plain
``completed`` but :data:`UNPHYSICAL`."""

from __future__ import annotations

import dataclasses
import logging
from typing import TYPE_CHECKING

import numpy as np

from ..io.results import Event, SimulationResult
from ..models.object import GRAVITY_W
from .config import AgentFailure

if TYPE_CHECKING:
    from .config import SimulationConfig
    from .plant import PlantModel

__all__ = [
    "EventLog",
    "log_event",
    "qualify",
    "internal_wrench_bound",
    "CONTINUING",
    "PHYSICS",
    "UNPHYSICAL",
    "MIN_LEVER",
    "WRENCH_MARGIN",
]

log = logging.getLogger(__name__)

#: Event kinds a run goes on after (no stop): failures, the chain solver's fallbacks (the exact
#: solve took over from the blockwise one) and the physics' warnings (:data:`PHYSICS`).
PHYSICS = ("constraint_drift", "internal_wrench")
CONTINUING = ("agent_failure", "solver_fallback", *PHYSICS)
#: The status of a run that reached its end with a :data:`PHYSICS` event: its numbers are not those
#: of the rigid closed chain it simulates (exit status 1, like a stop).
UNPHYSICAL = "unphysical"
#: The shortest lever (m) over which a joint torque is taken to push on the object: no link of an
#: arm holding a body is shorter, so ``sum |tau| / MIN_LEVER`` bounds the force the arms can exert.
MIN_LEVER = 0.01
#: The factor over that bound (the paper's disturbances and the constraint solver's transients).
WRENCH_MARGIN = 10.0


def log_event(e: Event) -> None:
    """Log an event as it is recorded: failures and drift as warnings, stops and NaNs as errors."""
    if e.kind in CONTINUING:
        log.warning(e.message)
    elif e.kind == "non_finite":
        log.error(e.message)
    else:
        log.error("run stopped: %s", e.message)


class EventLog:
    """Collects :class:`~coopmanip.io.results.Event` records; drift is reported once, when it starts."""

    def __init__(self, drift_tolerance: float):
        self.events: list[Event] = []
        self.drift_tolerance = drift_tolerance
        self.drifting = False
        self.fell_back = False

    def add(self, event: Event) -> None:
        log_event(event)
        self.events.append(event)

    def failure(self, f: AgentFailure, t: float) -> None:
        self.add(Event(t, "agent_failure", f"agent {f.agent} failed ({f.mode}) at t = {t:.4f} s", f.agent))

    def stop(self, event: Event) -> None:
        self.add(event)

    def non_finite(self, t: float, detail: str = "") -> None:
        msg = f"non-finite plant state at t = {t:.4f} s" + (f" ({detail})" if detail else "")
        self.add(Event(t, "non_finite", msg))

    def solver_fallback(self, t: float, fallbacks: int) -> None:
        """Report the first time the block-wise chain solve fell back to constraintDynamics
        (``fallbacks``: the plant data's count so far; the result's attrs hold the total)."""
        if fallbacks and not self.fell_back:
            self.fell_back = True
            msg = (
                f"the block-wise chain solve fell back to Pinocchio's constraintDynamics at t = {t:.4f} s "
                "(an arm's block is not positive definite: a singular arm)"
            )
            self.add(Event(t, "solver_fallback", msg))

    def residual(self, t: float, value: float) -> None:
        """Report the first logged constraint residual above the tolerance (m or rad)."""
        if value > self.drift_tolerance and not self.drifting:
            self.drifting = True
            self.add(_drift(t, value, self.drift_tolerance))


def _drift(t: float, value: float, tol: float) -> Event:
    msg = f"constraint residual {value:.3g} exceeds {tol:g} at t = {t:.4f} s"
    return Event(t, "constraint_drift", msg, -1, value)


def internal_wrench_bound(plant: PlantModel, result: SimulationResult) -> float:
    """The largest internal wrench (norm of the stacked 6N-vector, N and N m) the run's arms can
    exert: ``WRENCH_MARGIN (sum_ij tau_ij / MIN_LEVER + m_O |g|)``, with ``tau_ij`` the larger of
    joint j's torque limit and the largest torque it applied (an unsaturated run goes beyond its
    limits). Above it the grasp wrenches are the constraint solver's, not the arms': the chain
    it closes is inconsistent (a grasp the arms cannot hold)."""
    capacity = 0.0
    for a in result.agents:
        lim = np.abs(np.asarray(a.attrs.get("torque_limit", 0.0), dtype=float)).reshape(-1)
        used = np.nanmax(np.abs(a.tau), axis=0) if a.tau.size else np.zeros_like(lim)
        capacity += float(np.sum(np.maximum(lim, used) if lim.shape == used.shape else np.abs(used)))
    return WRENCH_MARGIN * (capacity / MIN_LEVER + plant.obj.mass * float(np.linalg.norm(GRAVITY_W)))


def _physics_events(result: SimulationResult, plant: PlantModel, config: SimulationConfig) -> list[Event]:
    """The :data:`PHYSICS` events the logs show that the loop did not report itself."""
    out: list[Event] = []
    kinds = {e.kind for e in result.events}
    t, res = np.asarray(result.time), np.asarray(result.constraint_residual)
    tol = float(config.drift_tolerance)
    if "constraint_drift" not in kinds and res.size:
        over = np.flatnonzero(~(res <= tol))  # NaN counts as drift
        if over.size:
            k = int(over[0])
            out.append(_drift(float(t[k]), float(res[k]), tol))
    W = np.asarray(result.internal_wrench)
    if "internal_wrench" not in kinds and W.size:
        norm = np.linalg.norm(W.reshape(len(W), -1), axis=1)
        bound = internal_wrench_bound(plant, result)
        over = np.flatnonzero(norm > bound)
        if over.size:
            k, worst = int(over[0]), int(np.nanargmax(norm))
            msg = (
                f"internal wrench {norm[k]:.3g} (N and N m) exceeds the {bound:.3g} the arms can exert at "
                f"t = {t[k]:.4f} s (largest {norm[worst]:.3g} at t = {t[worst]:.4f} s): the grasp wrenches are "
                "the constraint solver's, the closed chain is inconsistent"
            )
            out.append(Event(float(t[k]), "internal_wrench", msg, -1, float(norm[k]), "internal_wrench"))
    return out


def qualify(result: SimulationResult, plant: PlantModel, config: SimulationConfig) -> SimulationResult:
    """``result`` with the :data:`PHYSICS` events its logs show (logged as they are added, in time
    order with the others), and status :data:`UNPHYSICAL` instead of ``completed`` when it has one."""
    new = _physics_events(result, plant, config)
    for e in new:
        log_event(e)
    events = sorted([*result.events, *new], key=lambda e: (not np.isfinite(e.time), e.time))
    status = result.status
    if status == "completed" and any(e.kind in PHYSICS for e in events):
        status = UNPHYSICAL
    if not new and status == result.status:
        return result
    return dataclasses.replace(result, events=events, status=status)
