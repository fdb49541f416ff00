"""The one run pipeline: scenario -> build -> check -> simulate -> write (results.h5, metrics.json, figures/).

``coopmanip run``, ``coopmanip reproduce`` and any study call :func:`run`; it
logs and never prints, and returns a :class:`RunOutcome`. Bad input raises
:class:`~coopmanip.errors.InputError` before anything is written; a run that
a controller stops or that diverges is an outcome (``status``), not an error;
so is a run interrupted during the simulation (Ctrl-C, or SIGTERM in the CLI):
what was simulated is written with ``status = "interrupted"`` (no figures).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..io.outputs import BadInput, commit_output, discard_output, prepare_output, safe_name
from ..io.results import Event, SimulationResult
from ..sim.config import MAX_DURATION
from ..sim.runner import simulate
from ..viz import scenario_figures
from .build import RunSetup, build_run
from .check import CheckReport, check_run
from .metrics import compute_metrics
from .scenario import Scenario, load_scenario, scenario_folder

__all__ = ["RunOutcome", "run", "with_duration", "STOP_KINDS"]

log = logging.getLogger(__name__)

#: Event kinds that end a run early (agent_timeout, agent_lost: a transport's agent that sent no
#: command, or whose process ended; coopmanip.ros2).
STOP_KINDS = ("controller_stop", "non_finite", "singular_configuration", "agent_timeout", "agent_lost")

#: ``simulator(setup, progress) -> SimulationResult``: how a run's closed loop is simulated
#: (default: :func:`coopmanip.sim.runner.simulate`, the agents in this process).
Simulator = Callable[[RunSetup, "Callable[[float], None] | None"], SimulationResult]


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
    #: the simulated duration asked for (s); ``metrics["sim_time_s"]`` is what was simulated
    duration_s: float | None = None

    @property
    def completed(self) -> bool:
        return self.status == "completed"


def with_duration(scn: Scenario, duration: float | None) -> Scenario:
    """``scn`` with its simulated duration replaced (s); ``None`` keeps it."""
    if duration is None:
        return scn
    if not (np.isfinite(duration) and 0 < duration <= MAX_DURATION):
        steps = f"{duration / scn.simulation.dt:.3g} steps at dt = {scn.simulation.dt:g} s"
        raise BadInput(
            f"--duration {duration:g} ({steps}): give a positive number of seconds, at most {MAX_DURATION:g} (a day)"
        )
    return scn.model_copy(update={"simulation": scn.simulation.model_copy(update={"duration": float(duration)})})


@dataclass(frozen=True)
class _CheckedSetup:
    """A built run that passed the feasibility check: the set-up, the check's report, and the
    build's and the check's warnings (already logged)."""

    setup: RunSetup
    report: CheckReport
    warnings: list[str]


def _log_stale_staging(stale: Sequence[Path], overwrite: bool) -> None:
    for p in stale:
        if overwrite:
            log.info("removed %s, the staging folder of a killed run", p)
        else:
            log.warning("%s is the staging folder of a killed run; `coopmanip clean` removes it", p)


def _build_and_check(scn: Scenario, text: str, check: bool, folder: Path | None = None) -> _CheckedSetup:
    """Build ``scn`` and check it (unless not ``check``); the first problem is a :class:`BadInput`."""
    rs = build_run(scn, text, folder)
    rep = check_run(rs) if check else CheckReport()
    if not rep.ok:
        raise BadInput(rep.problems[0])
    warnings = rs.warnings + rep.warnings
    for w in warnings:
        log.warning(w)
    return _CheckedSetup(rs, rep, warnings)


def _simulate(
    scn: Scenario, rs: RunSetup, text: str, progress: Callable[[float], None] | None, simulator: Simulator | None
) -> SimulationResult:
    log.info("simulating %s for %g s", scn.name, scn.simulation.duration)
    if simulator is not None:
        return simulator(rs, progress)
    return simulate(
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


def _write_metrics(folder: Path, res: SimulationResult, scn: Scenario, rep: CheckReport) -> dict:
    """``metrics.json`` of the run, with the check's sampled-data analysis when it made one."""
    metrics = compute_metrics(res, scn.name, scn.controller.kind)
    if rep.sampled_data is not None:
        metrics["sampled_data"] = rep.sampled_data.to_dict()
    (folder / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    return metrics


def _draw_run(folder: Path, res: SimulationResult, scn: Scenario, rs: RunSetup, figures: bool, view3d: bool) -> None:
    """``figures/`` and ``view3d.html`` as asked; an interrupted run gets neither (results.h5 and
    metrics.json only)."""
    if res.status == "interrupted":
        return
    if figures:
        scenario_figures(
            res,
            folder / "figures",
            name=safe_name(scn.name, "run"),  # figure files are NAME_<figure>.png: inside figures/
            family=scn.outputs.figures,
            controller=scn.controller.kind,
            true_params=rs.true_params,
        )
    if view3d:
        from ..viz.view3d import write_view3d

        write_view3d(folder / "view3d.html", rs.plant, res, title=scn.name)


def run(
    scenario: Scenario | str,
    out: str | Path,
    *,
    text: str = "",
    duration: float | None = None,
    figures: bool = True,
    progress: Callable[[float], None] | None = None,
    keep_result: bool = False,
    overwrite: bool = False,
    check: bool = True,
    view3d: bool = False,
    folder: str | Path | None = None,
    simulator: Simulator | None = None,
) -> RunOutcome:
    """Run ``scenario`` (a :class:`Scenario`, a built-in name or a TOML path) into ``out``.

    ``out`` receives ``results.h5``, ``metrics.json`` and ``figures/`` all at
    once (staged, then moved in; :mod:`coopmanip.io.outputs`), or nothing on an
    error. An ``out`` that holds files is refused unless ``overwrite``; then
    only the files coopmanip wrote there are replaced. ``progress(fraction)``
    is called during the simulation; ``keep_result`` keeps the
    :class:`~coopmanip.io.results.SimulationResult` in the outcome. A
    :class:`KeyboardInterrupt` during the simulation gives an outcome with
    ``status = "interrupted"`` (results.h5 and metrics.json of the simulated
    part, no figures); at any other moment it propagates and nothing is written.
    ``check=False`` skips the feasibility check (for a caller that checked the same
    set-up already, e.g. ``compare`` on its second engine). ``view3d``: also write
    ``view3d.html``, the offline playable 3-D view (:mod:`coopmanip.viz.view3d`).
    ``folder``: where a user's law (``controller.factory``) is looked up first (default: the
    scenario file's folder when ``scenario`` is a path). ``simulator``: how the closed loop is
    simulated once built and checked (default :func:`~coopmanip.sim.runner.simulate`; the ROS 2
    transport passes its plant node's, :mod:`coopmanip.ros2.plant`): the results and metrics are
    written by this same pipeline whichever simulated them.
    """
    if isinstance(scenario, str):
        folder = scenario_folder(scenario) if folder is None else folder
        scenario, text = load_scenario(scenario)
    scn = with_duration(scenario, duration)
    out = Path(out)
    staging = prepare_output(out, overwrite=overwrite)
    _log_stale_staging(staging.stale, overwrite)
    try:
        checked = _build_and_check(scn, text, check, Path(folder) if folder is not None else None)
        res = _simulate(scn, checked.setup, text, progress, simulator)
        res.save(staging.path / "results.h5")
        metrics = _write_metrics(staging.path, res, scn, checked.report)
        _draw_run(staging.path, res, scn, checked.setup, figures, view3d)
        commit_output(staging)
    except BaseException:
        discard_output(staging)
        raise
    stops = [e for e in res.events if e.kind in STOP_KINDS]
    return RunOutcome(
        scn.name,
        scn.controller.kind,
        out,
        res.status,
        metrics,
        checked.warnings,
        stops,
        res if keep_result else None,
        float(scn.simulation.duration),
    )
