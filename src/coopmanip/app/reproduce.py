"""``coopmanip reproduce``: every built-in scenario, the paper's figures, the control-rate
study (:mod:`~coopmanip.app.rate_study`), and report.html with, per claim of the paper
(:mod:`~coopmanip.app.claims`), our measured number, the control model it was checked
under, whether it holds and the figures that show it."""

from __future__ import annotations

import json
import logging
import os
import signal
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

from ..io.outputs import BadInput, commit_output, discard_output, prepare_output
from ..io.results import SimulationResult
from ..viz import earlier_torque_figure, ppc_figures
from ..viz.rate_study import rate_study_figure
from ..viz.report import write_report
from .claims import SIM_EARLIER, SIM_PPC, evaluate_claims, figure_captions
from .processes import die_with_parent
from .rate_study import (
    DEFAULT_RATES,
    RatePrediction,
    RateRun,
    RateStudy,
    assemble_study,
    continuous_run,
    predict_exits,
    simulate_at_rate,
)
from .run import RunOutcome, run
from .scenario import builtin_scenarios, load_scenario

__all__ = ["reproduce", "ReproduceSummary", "metrics_row"]

log = logging.getLogger(__name__)


def _run_one(name: str, out: str, duration_scale: float) -> tuple[RunOutcome, float]:
    scn, text = load_scenario(name)
    duration = None if duration_scale == 1.0 else scn.simulation.duration * duration_scale
    t0 = time.perf_counter()
    outcome = run(scn, out, text=text, duration=duration, view3d=True)
    return outcome, time.perf_counter() - t0


def _stop_workers(ex: ProcessPoolExecutor) -> None:
    """Kill the pool's worker processes (their runs are discarded with the staging folder):
    an interrupted reproduction ends at once, not after the scenarios running or queued."""
    for p in list((getattr(ex, "_processes", None) or {}).values()):
        try:
            os.kill(p.pid, signal.SIGKILL)
        except (ProcessLookupError, TypeError):
            pass


@dataclass(frozen=True)
class ReproduceSummary:
    """What ``reproduce`` produced: the report's path, the claims, one metrics row per scenario,
    and the control-rate study (None when not run)."""

    report: Path
    claims: list
    metrics: dict
    rate_study: RateStudy | None = None


@dataclass
class _PoolRuns:
    """What the process pool returned: per scenario its metrics and wall time (s), in the order
    the runs finished, and the control-rate study's runs and prediction (None when not run)."""

    metrics: dict[str, dict] = field(default_factory=dict)
    walls: dict[str, float] = field(default_factory=dict)
    rate_runs: list[RateRun] = field(default_factory=list)
    prediction: RatePrediction | None = None


#: The report's section of the control-rate study's figure.
_RATE_STUDY_SECTION = "control-rate study: paper-sim-ppc sampled at several rates and in continuous time"


def _submit_runs(
    ex: ProcessPoolExecutor, staging: Path, names: Sequence[str], duration_scale: float, rates: Sequence[float]
) -> dict[Future, str]:
    """Every run of the reproduction, each future tagged ``"rate"``, ``"prediction"`` or ``"scenario"``."""
    # The slowest first (the highest rate runs the whole duration), so the pool ends together.
    futs: dict[Future, str] = {
        ex.submit(simulate_at_rate, f, str(staging / "rate-study" / f"{f:g}hz"), None, duration_scale): "rate"
        for f in sorted(rates, reverse=True)
    }
    if rates:
        # Samples along the trajectory as for the full run (0.2 s apart), at least 20.
        n_samples = max(20, min(200, round(200 * duration_scale)))
        futs[ex.submit(predict_exits, tuple(rates), None, duration_scale, n_samples)] = "prediction"
    futs.update({ex.submit(_run_one, n, str(staging / n), duration_scale): "scenario" for n in names})
    return futs


def _collect_runs(futs: dict[Future, str], on_done: Callable[[RunOutcome, float], None] | None) -> _PoolRuns:
    """The runs' results as they finish; ``on_done`` is called per scenario."""
    runs = _PoolRuns()
    for f in as_completed(futs):
        if futs[f] == "rate":
            runs.rate_runs.append(f.result())
            continue
        if futs[f] == "prediction":
            runs.prediction = f.result()
            continue
        outcome, wall = f.result()
        runs.metrics[outcome.scenario], runs.walls[outcome.scenario] = outcome.metrics, wall
        if on_done is not None:
            on_done(outcome, wall)
    return runs


def _run_all(
    staging: Path,
    names: Sequence[str],
    jobs: int,
    duration_scale: float,
    rates: Sequence[float],
    on_done: Callable[[RunOutcome, float], None] | None,
) -> _PoolRuns:
    """The scenarios and the control-rate study's runs in ``jobs`` processes, into ``staging``."""
    # The workers die with this process (SIGKILL included) and hold none of its locks.
    ex = ProcessPoolExecutor(max_workers=jobs, initializer=die_with_parent, initargs=(os.getpid(),))
    try:
        return _collect_runs(_submit_runs(ex, staging, names, duration_scale, rates), on_done)
    except BaseException:
        _stop_workers(ex)  # e.g. Ctrl-C, or SIGTERM to this process only
        raise
    finally:
        ex.shutdown(wait=True, cancel_futures=True)


def _pngs(files: Sequence) -> list[Path]:
    return [Path(f) for f in files if str(f).endswith(".png")]


def _draw_figures(staging: Path, names: Sequence[str], results: dict[str, SimulationResult]) -> dict[str, list[Path]]:
    """Report section -> PNGs: each scenario's own, then PPC against the earlier PPC (drawn here)."""
    figures: dict[str, list[Path]] = {}
    for n in names:
        figures[n] = sorted((staging / n / "figures").glob("*.png"))
    if SIM_PPC in results:
        comp = staging / "figures"
        files = ppc_figures(results[SIM_PPC], comp, "ppc_vs_earlier", earlier=results.get(SIM_EARLIER))
        if SIM_EARLIER in results:
            files += earlier_torque_figure(results[SIM_EARLIER], comp, "earlier_tau_first_ms", t_max=1e-3)
        figures["comparison: PPC and the earlier PPC"] = _pngs(files)
    return figures


def _assemble_rate_study(
    rate_runs: list[RateRun], prediction: RatePrediction, results: dict[str, SimulationResult]
) -> RateStudy:
    """The study from its runs and prediction, with paper-sim-ppc's run as its continuous-time
    row when that run was continuous."""
    cont = continuous_run(results[SIM_PPC]) if results.get(SIM_PPC) is not None else None
    if cont is not None and results[SIM_PPC].attrs.get("control") != "continuous":
        cont = None
    return assemble_study(rate_runs, prediction, cont)


def _write_rate_study(staging: Path, study: RateStudy) -> list[Path]:
    """``rate-study/rate_study.json`` and the study's figure; returns the figure's PNGs."""
    (staging / "rate-study").mkdir(parents=True, exist_ok=True)
    (staging / "rate-study" / "rate_study.json").write_text(json.dumps(study.to_dict(), indent=2) + "\n")
    return _pngs(rate_study_figure(study.to_dict(), staging / "figures"))


def _rate_study_title(study: RateStudy) -> str:
    return (
        f"Control-rate study ({study.scenario}, {study.duration_s:.3g} s; predicted: T lambda_max(M~^-1 K) "
        f"reaches 2; minimum rate {study.min_control_rate_hz / 1e3:.3g} kHz)"
    )


def metrics_row(name: str, m: dict, wall: float | None = None) -> dict[str, str]:
    """One scenario's row of the report's metrics table from its ``metrics.json`` (wall time in s;
    None: no wall column, as in the docs' table, whose numbers must not depend on the machine)."""
    row = {
        "scenario": name,
        "controller": m["controller"],
        "status": m["status"],
        "simulated s": f"{m['sim_time_s']:.3g}",
        "wall s": "" if wall is None else f"{wall:.1f}",
        "max pos err m": f"{m.get('max_position_error_m', float('nan')):.3g}",
        "steady pos err m": "-" if m.get("steady_position_error_m") is None else f"{m['steady_position_error_m']:.3g}",
        "max orient err rad": f"{m.get('max_orientation_error_rad', float('nan')):.3g}",
        "funnel ratio": "-" if m.get("funnel_ratio_max") is None else f"{m['funnel_ratio_max']:.3g}",
        "velocity funnel ratio": "-"
        if m.get("velocity_funnel_ratio_max") is None
        else f"{m['velocity_funnel_ratio_max']:.3g}",
        "torque ratio": f"{m.get('torque_ratio_max', float('nan')):.3g}",
    }
    if wall is None:
        del row["wall s"]
    return row


def _report_notes(names: Sequence[str], wall_s: float, jobs: int, duration_scale: float) -> list[str]:
    """The scenarios' deviations from the paper, then the total wall time (s)."""
    notes = [f"{n}: {d}" for n in names for d in load_scenario(n)[0].deviations]
    notes.append(
        f"total wall time {wall_s:.0f} s with {jobs} processes"
        + (f"; durations scaled by {duration_scale}" if duration_scale != 1.0 else "")
    )
    return notes


def _write_claims_json(path: Path, claims: list) -> None:
    rows = [
        {
            "claim": c.claim,
            "measured": c.measured,
            "control_model": c.control_model,
            "holds": c.holds,
            "note": c.note,
            "figures": [Path(p).name for p in c.figures],
        }
        for c in claims
    ]
    path.write_text(json.dumps(rows, indent=2) + "\n")


def reproduce(
    out: Path,
    jobs: int = 2,
    duration_scale: float = 1.0,
    on_done: Callable[[RunOutcome, float], None] | None = None,
    overwrite: bool = False,
    rates: Sequence[float] = DEFAULT_RATES,
) -> ReproduceSummary:
    """Run everything into ``out``. ``on_done(outcome, wall_s)`` is called as each scenario finishes.

    ``rates``: the control-rate study's simulated rates (Hz; empty: no study); its runs
    (``out/rate-study/<rate>hz``) and its prediction share the scenarios' process pool, and
    ``duration_scale`` shortens them as it does the scenarios.

    ``out`` is staged and moved in whole (:mod:`coopmanip.io.outputs`); one
    that holds files is refused unless ``overwrite``, and then only the files
    coopmanip wrote there are replaced. Claims that do not hold are results,
    not errors; an interrupted reproduction writes nothing.
    """
    if jobs < 1:
        raise BadInput(f"--jobs {jobs}: give at least 1")
    st = prepare_output(out, overwrite=overwrite)
    staging = st.path
    t0 = time.perf_counter()
    try:
        names = builtin_scenarios()
        runs = _run_all(staging, names, jobs, duration_scale, rates, on_done)
        results = {n: SimulationResult.load(staging / n / "results.h5") for n in names}
        figures = _draw_figures(staging, names, results)
        study = None
        tables = {}
        if runs.prediction is not None:
            study = _assemble_rate_study(runs.rate_runs, runs.prediction, results)
            figures[_RATE_STUDY_SECTION] = _write_rate_study(staging, study)
            tables[_rate_study_title(study)] = study.table()
        claims = evaluate_claims(results, runs.metrics, figures)
        rows = [metrics_row(n, runs.metrics[n], runs.walls[n]) for n in names]
        notes = _report_notes(names, time.perf_counter() - t0, jobs, duration_scale)
        _write_claims_json(staging / "claims.json", claims)
        write_report(
            staging / "report.html",
            "coopmanip: reproduction of Verginis, Mastellaro, Dimarogonas",
            claims,
            rows,
            figures,
            notes,
            captions=figure_captions(figures),
            tables=tables,
            views={n: f"{n}/view3d.html" for n in names if (staging / n / "view3d.html").exists()},
        )
        commit_output(st)
    except BaseException:
        discard_output(st)
        raise
    return ReproduceSummary(Path(out) / "report.html", claims, runs.metrics, study)
