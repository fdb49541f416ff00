"""The one run pipeline: scenario -> build -> check -> simulate -> write (results.h5, metrics.json, figures/).

``coopmanip run``, ``coopmanip reproduce`` and any study call :func:`run`; it
logs and never prints, and returns a :class:`RunOutcome`. Bad input raises
:class:`~coopmanip.errors.InputError` before anything is written; a run that
a controller stops or that diverges is an outcome (``status``), not an error.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..io.outputs import BadInput, commit_output, discard_output, prepare_output
from ..io.results import Event, SimulationResult
from ..sim.runner import simulate
from ..viz import scenario_figures
from .build import build_run
from .check import check_run
from .metrics import compute_metrics
from .scenario import Scenario, load_scenario

__all__ = ["RunOutcome", "run", "with_duration", "STOP_KINDS"]

log = logging.getLogger(__name__)

#: Event kinds that end a run early.
STOP_KINDS = ("controller_stop", "non_finite", "singular_configuration")


@dataclass(frozen=True)
class RunOutcome:
    """What one run produced: where, its status, its metrics, the check's warnings and the stop events."""

    scenario: str
    controller: str
    out: Path
    status: str
    metrics: dict
    warnings: list[str] = field(default_factory=list)
    stops: list[Event] = field(default_factory=list)
    result: SimulationResult | None = None

    @property
    def completed(self) -> bool:
        return self.status == "completed"


def with_duration(scn: Scenario, duration: float | None) -> Scenario:
    """``scn`` with its simulated duration replaced (s); ``None`` keeps it."""
    if duration is None:
        return scn
    if not (np.isfinite(duration) and duration > 0):
        raise BadInput(f"--duration {duration}: give a positive number of seconds")
    return scn.model_copy(update={"simulation": scn.simulation.model_copy(update={"duration": float(duration)})})


def run(
    scenario: Scenario | str,
    out: str | Path,
    *,
    text: str = "",
    duration: float | None = None,
    figures: bool = True,
    progress: Callable[[float], None] | None = None,
    keep_result: bool = False,
) -> RunOutcome:
    """Run ``scenario`` (a :class:`Scenario`, a built-in name or a TOML path) into ``out``.

    ``out`` receives ``results.h5``, ``metrics.json`` and ``figures/`` all at
    once (staged, then moved in), or nothing on an error. ``progress(fraction)``
    is called during the simulation; ``keep_result`` keeps the
    :class:`~coopmanip.io.results.SimulationResult` in the outcome.
    """
    if isinstance(scenario, str):
        scenario, text = load_scenario(scenario)
    scn = with_duration(scenario, duration)
    out = Path(out)
    staging = prepare_output(out)
    try:
        rs = build_run(scn, text)
        rep = check_run(rs)
        if not rep.ok:
            raise BadInput(rep.problems[0])
        warnings = rs.warnings + rep.warnings
        for w in warnings:
            log.warning(w)
        res = simulate(
            rs.plant,
            rs.controllers,
            rs.q0,
            rs.v0,
            rs.config,
            rs.disturbances,
            rs.trajectory,
            rs.distribution,
            text,
            progress,
        )
        res.save(staging / "results.h5")
        metrics = compute_metrics(res, scn.name, scn.controller.kind)
        (staging / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        if figures:
            scenario_figures(
                res,
                staging / "figures",
                name=scn.name,
                family=scn.outputs.figures,
                controller=scn.controller.kind,
                true_params=rs.true_params,
            )
        commit_output(staging, out)
    except BaseException:
        discard_output(staging)
        raise
    stops = [e for e in res.events if e.kind in STOP_KINDS]
    return RunOutcome(
        scn.name, scn.controller.kind, out, res.status, metrics, warnings, stops, res if keep_result else None
    )
