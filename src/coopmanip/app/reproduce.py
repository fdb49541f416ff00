"""``coopmanip reproduce``: every built-in scenario, the paper's figures, and report.html
with, per claim of the paper (:mod:`~coopmanip.app.claims`), our measured
number and whether it holds."""

from __future__ import annotations

import json
import logging
import os
import signal
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

from ..io.outputs import BadInput, commit_output, discard_output, prepare_output
from ..io.results import SimulationResult
from ..viz import earlier_torque_figure, ppc_figures
from ..viz.report import write_report
from .claims import SIM_EARLIER, SIM_PPC, evaluate_claims
from .run import RunOutcome, run
from .scenario import builtin_scenarios, load_scenario

__all__ = ["reproduce", "ReproduceSummary"]

log = logging.getLogger(__name__)


def _run_one(name: str, out: str, duration_scale: float) -> tuple[RunOutcome, float]:
    scn, text = load_scenario(name)
    duration = None if duration_scale == 1.0 else scn.simulation.duration * duration_scale
    t0 = time.perf_counter()
    outcome = run(scn, out, text=text, duration=duration)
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
    """What ``reproduce`` produced: the report's path, the claims, one metrics row per scenario."""

    report: Path
    claims: list
    metrics: dict


def reproduce(
    out: Path,
    jobs: int = 2,
    duration_scale: float = 1.0,
    on_done: Callable[[RunOutcome, float], None] | None = None,
    overwrite: bool = False,
) -> ReproduceSummary:
    """Run everything into ``out``. ``on_done(outcome, wall_s)`` is called as each scenario finishes.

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
        metrics, walls = {}, {}
        ex = ProcessPoolExecutor(max_workers=jobs)
        try:
            futs = [ex.submit(_run_one, n, str(staging / n), duration_scale) for n in names]
            for f in as_completed(futs):
                outcome, wall = f.result()
                metrics[outcome.scenario], walls[outcome.scenario] = outcome.metrics, wall
                if on_done is not None:
                    on_done(outcome, wall)
        except BaseException:
            _stop_workers(ex)  # e.g. Ctrl-C, or SIGTERM to this process only
            raise
        finally:
            ex.shutdown(wait=True, cancel_futures=True)
        results = {n: SimulationResult.load(staging / n / "results.h5") for n in names}
        figures: dict[str, list[Path]] = {}
        for n in names:
            figures[n] = sorted((staging / n / "figures").glob("*.png"))
        if SIM_PPC in results:
            comp = staging / "figures"
            files = ppc_figures(results[SIM_PPC], comp, "ppc_vs_earlier", earlier=results.get(SIM_EARLIER))
            if SIM_EARLIER in results:
                files += earlier_torque_figure(results[SIM_EARLIER], comp, "earlier_tau_first_ms", t_max=1e-3)
            figures["comparison: PPC and the earlier PPC"] = [Path(f) for f in files if str(f).endswith(".png")]
        claims = evaluate_claims(results, metrics)
        rows = []
        for n in names:
            m = metrics[n]
            rows.append(
                {
                    "scenario": n,
                    "controller": m["controller"],
                    "status": m["status"],
                    "simulated s": f"{m['sim_time_s']:.3g}",
                    "wall s": f"{walls[n]:.1f}",
                    "max pos err m": f"{m.get('max_position_error_m', float('nan')):.3g}",
                    "steady pos err m": "-"
                    if m.get("steady_position_error_m") is None
                    else f"{m['steady_position_error_m']:.3g}",
                    "max orient err rad": f"{m.get('max_orientation_error_rad', float('nan')):.3g}",
                    "funnel ratio": "-" if m.get("funnel_ratio_max") is None else f"{m['funnel_ratio_max']:.3g}",
                    "velocity funnel ratio": "-"
                    if m.get("velocity_funnel_ratio_max") is None
                    else f"{m['velocity_funnel_ratio_max']:.3g}",
                    "torque ratio": f"{m.get('torque_ratio_max', float('nan')):.3g}",
                }
            )
        notes = [f"{n}: {d}" for n in names for d in load_scenario(n)[0].deviations]
        notes.append(
            f"total wall time {time.perf_counter() - t0:.0f} s with {jobs} processes"
            + (f"; durations scaled by {duration_scale}" if duration_scale != 1.0 else "")
        )
        (staging / "claims.json").write_text(
            json.dumps(
                [{"claim": c.claim, "measured": c.measured, "holds": c.holds, "note": c.note} for c in claims], indent=2
            )
            + "\n"
        )
        write_report(
            staging / "report.html",
            "coopmanip: reproduction of Verginis, Mastellaro, Dimarogonas",
            claims,
            rows,
            figures,
            notes,
        )
        commit_output(st)
    except BaseException:
        discard_output(st)
        raise
    return ReproduceSummary(Path(out) / "report.html", claims, metrics)
