"""The run's events as they happen: failures, stops, constraint drift, non-finite states; each is also logged."""

from __future__ import annotations

import logging

from ..io.results import Event
from .config import AgentFailure

__all__ = ["EventLog", "log_event"]

log = logging.getLogger(__name__)


def log_event(e: Event) -> None:
    """Log an event as it is recorded: failures and drift as warnings, stops and NaNs as errors."""
    if e.kind in ("agent_failure", "constraint_drift", "solver_fallback"):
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
            msg = f"constraint residual {value:.3g} exceeds {self.drift_tolerance:g} at t = {t:.4f} s"
            self.add(Event(t, "constraint_drift", msg, -1, value))
