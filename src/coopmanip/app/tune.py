"""Gain tuning (``coopmanip tune``): controller gains that keep every torque command within the
limits with margin while minimizing the steady error, over a stated uncertainty set.

The search is Optuna's TPE sampler (seeded, with constraints), driven through its ask/tell
interface. Each candidate is run on every sample of the uncertainty set (the planned runs of a
sweep file; without one, the scenario as it is) by the sweep's own machinery
(:func:`~coopmanip.app.sweep.run_one` on a Dask client), and is scored by its worst sample::

    objective    = max_u  metric_u                                 (default steady_position_error_m [m])
    c_torque     = ln(max_u torque_ratio_max_u / max_torque_ratio)     (every command within margin)
    c_completed  = 100 (1 - min_u sim_time_s_u / duration)             (every sample ran to its end)
    c_clipped    = max_u  clipped_calls_u                              (PPC "clip": no ratio was clipped)
    c_sampled    = ln(max_u sampled_margin_max_u / 2)                  (sampled PPC: T lambda_max < 2)

A candidate is feasible when every ``c <= 0``. A PPC run that leaves a funnel stops
(``on_funnel_exit = "stop"``), so ``c_completed <= 0`` also means the funnels were kept.
``c_sampled`` (PPC under sampled control only; 0 otherwise) is ``coopmanip check``'s
sampled-data margin along the desired trajectory over the run (docs/check.md): a candidate
that finishes its run while the margin crosses 2 near the end (its funnels still narrowing)
would leave a funnel soon after, as a two-Panda tuning showed (completed 20 s; the check put
the crossing at 19.6 s). ``torque_ratio_max`` is taken over every control call, before
saturation. A sample without a
steady error (it stopped early) is scored by its largest error over the whole run instead
(``max_position_error_m`` for ``steady_position_error_m``); it is infeasible anyway.

Optuna ranks feasible trials by objective and the infeasible ones after them by the sum of
their violations, so the scales matter. A run that stops early commands less than one that goes
on (it stops before its torques grow): a linear torque excess drew the search towards early
stops (150 trials of a two-Panda PPC, none finishing). Hence the logarithm (a command 100x
over the limit weighs 4.6) against a survival weighted by 100 (stopping at 95 % of the run
weighs 5): finishing comes first.

Trial 0 is always the scenario's own gains (the baseline). The gains and the tuned file:
:mod:`coopmanip.app.tune_space`.

Candidates are evaluated in batches of ``ceil(workers / samples)`` trials (one Dask task per
run): the same seed and the same number of workers give the same trials.
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..control.laws import family_of
from ..errors import InputError
from ..io.outputs import atomic_write, claim_file, claim_folder
from ..sim.config import MAX_DURATION
from .sweep import RUNS, SweepRun, dask_client, read_runs, remove_stale_rows, run_one, variant_key, write_row
from .tune_space import FACTOR_RANGE, Gain, _is_number, default_gains, parse_gain, short, tuned_text

__all__ = [
    "CONSTRAINTS",
    "OBJECTIVES",
    "TrialScore",
    "TuneOutcome",
    "TuneResult",
    "TuneSettings",
    "evidence_dir",
    "score_trial",
    "settings_for",
    "tune",
    "tune_scenario",
    "write_evidence",
    "check_samples",
    "EVIDENCE_FILES",
]

log = logging.getLogger(__name__)

#: The constraints of a trial, in :attr:`TrialScore.constraints` order (feasible: all <= 0).
CONSTRAINTS = ("c_torque", "c_completed", "c_clipped", "c_sampled")

#: A sample's fallback when its steady metric is missing (the run stopped before the steady window).
_FALLBACK = {
    "steady_position_error_m": "max_position_error_m",
    "steady_orientation_error_rad": "max_orientation_error_rad",
}
#: The objective of a trial none of whose samples logged anything (an invalid candidate).
_NO_VALUE = 1e3
#: c_torque of a trial with no command logged (it never ran): as bad as 1e4x the limit.
_NO_COMMAND = math.log(1e4)
#: The weight of the missing fraction of a run in c_completed (module docstring).
SURVIVAL_WEIGHT = 100.0


@dataclass(frozen=True)
class TuneSettings:
    """What a tuning searches and how it scores. ``duration`` [s]: each candidate run;
    ``uncertainty``: the samples (path -> value each; ``({},)``: the scenario as it is), named by
    ``uncertainty_source``; ``max_torque_ratio``: the largest |command| / limit allowed;
    ``sampled_margin``: constrain the sampled-data margin (``c_sampled``; sampled PPC)."""

    scenario: str
    gains: tuple[Gain, ...]
    duration: float
    trials: int = 40
    seed: int = 0
    objective: str = "steady_position_error_m"
    max_torque_ratio: float = 0.9
    uncertainty: tuple[dict[str, Any], ...] = ({},)
    uncertainty_source: str = "none: the scenario as it is"
    verify_duration: float | None = None
    sampled_margin: bool = False

    def __post_init__(self):
        if self.trials < 1:
            raise InputError(f"--trials {self.trials}: give at least 1 (trial 0 is the scenario's own gains)")
        if not 0 < self.max_torque_ratio:
            raise InputError(f"--max-torque-ratio {self.max_torque_ratio}: give a positive ratio, e.g. 0.9")
        clash = _overlaps({t for g in self.gains for t in g.targets}, {p for u in self.uncertainty for p in u})
        if clash:
            raise InputError(
                f"--uncertainty varies {', '.join(sorted(clash))}, which is also tuned; tune it or vary it, not both"
            )


def _overlaps(a: set[str], b: set[str]) -> set[str]:
    """The dotted paths of ``a`` that equal, contain or lie inside one of ``b``."""
    parts = [tuple(q.split(".")) for q in b]
    out = set()
    for p in a:
        pa = tuple(p.split("."))
        if any(pa[: len(pb)] == pb or pb[: len(pa)] == pa for pb in parts):
            out.add(p)
    return out


@dataclass(frozen=True)
class TrialScore:
    """A candidate scored by its worst sample (module docstring). ``torque_ratio``: the largest
    ``torque_ratio_max``; ``survived``: the smallest fraction of the duration a sample ran;
    ``sampled_margin``: the largest sampled-data margin (NaN: not estimated);
    ``constraints``: :data:`CONSTRAINTS` in order, feasible when all are <= 0."""

    objective: float
    torque_ratio: float
    survived: float
    clipped_calls: int
    completed: int
    samples: int
    constraints: tuple[float, float, float, float]
    feasible: bool
    errors: tuple[str, ...] = ()
    sampled_margin: float = float("nan")


def _num(v: Any) -> float:
    return float(v) if _is_number(v) else float("nan")


def score_trial(rows: Sequence[dict], settings: TuneSettings, duration: float | None = None) -> TrialScore:
    """Score one candidate from its sample rows (:func:`~coopmanip.app.sweep.run_one`)."""
    T = settings.duration if duration is None else duration
    objective, torque, survived, clipped = [], [], [], []
    for r in rows:
        v = _num(r.get(settings.objective))
        if not np.isfinite(v) and settings.objective in _FALLBACK:
            v = _num(r.get(_FALLBACK[settings.objective]))
        objective.append(v)
        torque.append(_num(r.get("torque_ratio_max")))
        ran = _num(r.get("sim_time_s")) if r.get("status") != "error" else 0.0
        survived.append(min(ran / T, 1.0) if np.isfinite(ran) else 0.0)
        clipped.append(int(r.get("clipped_calls") or 0))
    completed = sum(r.get("status") == "completed" for r in rows)
    obj = float(np.nanmax(objective)) if np.any(np.isfinite(objective)) else _NO_VALUE
    tq = float(np.nanmax(torque)) if np.any(np.isfinite(torque)) else float("inf")
    c_torque = math.log(tq / settings.max_torque_ratio) if np.isfinite(tq) and tq > 0 else _NO_COMMAND
    # (a run that stopped at its last step is still not complete: at least 1e-6)
    c_completed = max(SURVIVAL_WEIGHT * (1.0 - min(survived)), 1e-6) if completed < len(rows) else 0.0
    margins = [_num(r.get("sampled_margin_max")) for r in rows]
    margin = float(np.nanmax(margins)) if np.any(np.isfinite(margins)) else float("nan")
    c_sampled = math.log(margin / 2.0) if settings.sampled_margin and np.isfinite(margin) and margin > 0 else 0.0
    cons = (float(c_torque), float(c_completed), float(max(clipped)), float(c_sampled))
    errors = tuple(sorted({str(r["error"]) for r in rows if r.get("error")}))
    return TrialScore(
        obj, tq, min(survived), max(clipped), completed, len(rows), cons, all(c <= 0 for c in cons), errors, margin
    )


@dataclass
class TuneResult:
    """A finished tuning. ``trials``: one row per trial (``x:<gain>`` the searched numbers,
    ``value:<target>`` the scenario values as JSON, the score); ``runs``: every run's row;
    ``best``: the best feasible trial's number, ``None`` if no candidate was feasible;
    ``verify``: the best candidate re-run over ``settings.verify_duration`` (None: not asked);
    ``runs_reused``: runs an interrupted tuning had finished, not run again."""

    settings: TuneSettings
    trials: Any  # pandas.DataFrame
    runs: Any  # pandas.DataFrame
    best: int | None
    baseline: TrialScore
    best_score: TrialScore | None
    best_values: dict[str, Any] = field(default_factory=dict)
    verify: TrialScore | None = None
    runs_reused: int = 0

    def table(self) -> list[tuple[str, str, str]]:
        """``(what, the scenario's gains, tuned)`` rows for people: every tuned value (4
        significant digits) and the scores of the baseline and the best feasible trial."""
        s = self.settings
        rows = [("", "scenario's gains", "tuned" if self.best is not None else "no feasible candidate")]
        for g in s.gains:
            for t, b in zip(g.targets, g.bases):
                rows.append((t, short(b), short(self.best_values[t]) if self.best is not None else "-"))
        scores = [
            (f"worst {s.objective}", "objective", "{:.4g}"),
            ("worst |tau_cmd| / limit", "torque_ratio", "{:.3g}"),
            ("samples completed", "completed", "{:d}"),
        ]
        if s.sampled_margin:
            scores.append(("largest sampled-data margin (< 2)", "sampled_margin", "{:.3g}"))
        for label, key, fmt in scores:
            tuned = fmt.format(getattr(self.best_score, key)) if self.best_score is not None else "-"
            rows.append((label, fmt.format(getattr(self.baseline, key)), tuned))
        return rows

    def summary(self) -> dict:
        """The evidence as JSON data (written to ``tune.json``)."""
        s = self.settings
        return {
            "scenario": s.scenario,
            "sampler": "optuna TPESampler (multivariate, constant liar, constraints)",
            "trials": s.trials,
            "seed": s.seed,
            "duration_s": s.duration,
            "objective": s.objective,
            "max_torque_ratio": s.max_torque_ratio,
            "sampled_margin_constrained": s.sampled_margin,
            "uncertainty": {"source": s.uncertainty_source, "samples": list(s.uncertainty)},
            "gains": [
                {
                    "path": g.path,
                    "targets": list(g.targets),
                    "scenario_values": list(g.bases),
                    "low": g.low,
                    "high": g.high,
                    "as": "factor on the scenario value" if g.factor else "value",
                }
                for g in s.gains
            ],
            "feasible_trials": int(self.trials["feasible"].sum()),
            "baseline": asdict(self.baseline),
            "best_trial": self.best,
            "best": asdict(self.best_score) if self.best_score is not None else None,
            "tuned_values": self.best_values,
            "verify_duration_s": s.verify_duration,
            "verify": asdict(self.verify) if self.verify is not None else None,
        }


def _trial_row(number: int, params: dict[str, float], gains: Sequence[Gain], score: TrialScore, wall: float) -> dict:
    row: dict[str, Any] = {"trial": number}
    for g in gains:
        row[f"x:{g.path}"] = params[g.path]
        for t, v in g.values(params[g.path]).items():
            row[f"value:{t}"] = json.dumps(v)
    row |= {
        "objective": score.objective,
        "torque_ratio": score.torque_ratio,
        "survived": score.survived,
        "clipped_calls": score.clipped_calls,
        "sampled_margin": score.sampled_margin,
        "completed": score.completed,
        "samples": score.samples,
        "feasible": score.feasible,
        "violation": float(sum(max(c, 0.0) for c in score.constraints)),
        "errors": "; ".join(score.errors),
        "wall_s": wall,
    }
    return row


def _row_dict(r) -> dict:
    """A kept row (a pandas Series) as run_one's dict: NaN back to None, arrays to lists."""
    out = {}
    for k, v in r.items():
        if isinstance(v, float) and math.isnan(v):
            v = None
        out[k] = v.tolist() if hasattr(v, "tolist") else v
    return out


def _values(gains: Sequence[Gain], params: dict[str, float]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for g in gains:
        out |= g.values(params[g.path])
    return out


@dataclass
class _Runs:
    """Where a tuning's runs go: the Dask ``client``, the row files in ``folder``, the rows an
    interrupted tuning ``kept`` (by :func:`~coopmanip.app.sweep.variant_key`: the base text, the
    values, the duration, the margin flag and the version), and the progress over ``total`` runs."""

    client: Any
    base_text: str
    settings: TuneSettings
    folder: Path
    kept: dict[str, dict]
    total: int
    progress: Callable[[int, int], None] | None
    law_folder: str | None = None  # the scenario's (a user's law is looked up there first)
    done: int = 0
    reused: int = 0

    def _count(self, reused: bool) -> None:
        self.done += 1
        self.reused += reused
        if self.progress is not None:
            self.progress(self.done, self.total)

    def evaluate(self, batch: Sequence[tuple[int, dict[str, Any]]], duration: float) -> list[tuple[list[dict], float]]:
        """Run every (candidate, sample) of ``batch`` (``(trial, values)`` pairs; trial -1: the
        verification), each row written as it completes; a kept row with the same values is used
        instead of running again. Returns per candidate its rows in sample order and their
        total wall time [s]."""
        from distributed import as_completed

        st = self.settings
        U = len(st.uncertainty)
        futures = {}
        got: list[list[Any]] = [[None] * U for _ in batch]
        for b, (trial, values) in enumerate(batch):
            index = (st.trials if trial < 0 else trial) * U  # run indices: trial-major, verification last
            for u, unc in enumerate(st.uncertainty):
                run = SweepRun(index + u, {**unc, **values})
                old = self.kept.get(
                    variant_key(self.base_text, run.values, duration, st.sampled_margin, self.law_folder)
                )
                if old is not None:  # this very variant ran before: its row, under this run's labels
                    got[b][u] = old | {"run": run.run, "trial": trial, "sample": u}
                    if int(old["run"]) != run.run:
                        write_row(self.folder, got[b][u])
                    self._count(True)
                    continue
                fut = self.client.submit(
                    run_one, self.base_text, run, duration, None, st.sampled_margin, self.law_folder, pure=False
                )
                futures[fut] = (b, u, trial)
        for fut in as_completed(list(futures)):
            b, u, trial = futures[fut]
            row = fut.result() | {"trial": trial, "sample": u, "phase": "verify" if trial < 0 else "search"}
            got[b][u] = row
            write_row(self.folder, row)
            self._count(False)
        return [(rows, float(sum(r["wall_s"] for r in rows))) for rows in got]


def _study(settings: TuneSettings):
    """The seeded TPE study, trial 0 enqueued as the scenario's own gains, and the search space."""
    import optuna

    # Through `logging`, never printed; Optuna logs every study and trial at INFO (ours: each trial).
    optuna.logging.disable_default_handler()
    optuna.logging.enable_propagation()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    dists: dict[str, optuna.distributions.BaseDistribution] = {
        g.path: optuna.distributions.FloatDistribution(g.low, g.high, log=True) for g in settings.gains
    }
    sampler = optuna.samplers.TPESampler(
        seed=settings.seed,
        multivariate=True,
        constant_liar=True,
        n_startup_trials=max(1, min(10, settings.trials // 3)),
    )
    study = optuna.create_study(direction="minimize", sampler=sampler)
    study.enqueue_trial({g.path: g.baseline for g in settings.gains}, skip_if_exists=False)
    return study, dists


def _search(settings: TuneSettings, runs: _Runs) -> tuple[list[dict], dict[int, TrialScore], dict[int, dict]]:
    """Every trial, asked and told in batches that fill the workers: ``(trial rows, scores and
    searched numbers by trial)``."""
    study, dists = _study(settings)
    U = len(settings.uncertainty)
    per_batch = max(1, math.ceil(max(1, sum(runs.client.nthreads().values())) / U))
    log.info("tuning %s: %d trials x %d samples, %d trials at a time", settings.scenario, settings.trials, U, per_batch)
    rows_out: list[dict] = []
    scores: dict[int, TrialScore] = {}
    params: dict[int, dict] = {}
    while len(rows_out) < settings.trials:
        asked = [study.ask(dists) for _ in range(min(per_batch, settings.trials - len(rows_out)))]
        for t in asked:
            params[t.number] = {g.path: float(t.params[g.path]) for g in settings.gains}
        results = runs.evaluate(
            [(t.number, _values(settings.gains, params[t.number])) for t in asked], settings.duration
        )
        for t, (rows, wall) in zip(asked, results):
            score = score_trial(rows, settings)
            for key, c in zip(CONSTRAINTS, score.constraints):
                t.set_constraint(key, c)  # TPE ranks infeasible trials after feasible ones
            study.tell(t, score.objective)
            scores[t.number] = score
            rows_out.append(_trial_row(t.number, params[t.number], settings.gains, score, wall))
            log.info(
                "trial %d: objective %.4g, torque ratio %.3g, feasible %s",
                t.number,
                score.objective,
                score.torque_ratio,
                score.feasible,
            )
    return rows_out, scores, params


def tune(
    settings: TuneSettings,
    base_text: str,
    evidence: str | os.PathLike,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    client: Any = None,
    progress: Callable[[int, int], None] | None = None,
    law_folder: str | None = None,
) -> TuneResult:
    """Search the gains (module docstring); run rows go to ``evidence/runs.parquet`` as they
    complete (``law_folder``: the scenario's, where a user's law is looked up first). The runs go
    to ``client`` (a ``distributed.Client``) when given, else to a client
    of :func:`~coopmanip.app.sweep.dask_client`. ``progress(done, total)`` after each run.
    Returns the :class:`TuneResult` (written by the caller: :func:`write_evidence`)."""
    import pandas as pd

    folder = Path(evidence) / RUNS
    folder.mkdir(parents=True, exist_ok=True)
    remove_stale_rows(folder)
    rows = read_runs(evidence) if any(folder.iterdir()) else None
    kept = {} if rows is None else {r["key"]: _row_dict(r) for _, r in rows.iterrows() if isinstance(r.get("key"), str)}
    if kept:
        log.info("%s: %d runs of an interrupted tuning kept; they are not run again", evidence, len(kept))
    U = len(settings.uncertainty)
    total = settings.trials * U + (U if settings.verify_duration else 0)
    with dask_client(workers, scheduler, client) as c:
        runs = _Runs(c, base_text, settings, folder, kept, total, progress, law_folder)
        trial_rows, scores, params = _search(settings, runs)
        trials = pd.DataFrame(trial_rows)
        feasible = trials[trials["feasible"]]
        best = int(feasible.loc[feasible["objective"].idxmin(), "trial"]) if len(feasible) else None
        best_values, verify = {}, None
        if best is not None:
            best_values = _values(settings.gains, params[best])
            if settings.verify_duration:
                ((rows, _),) = runs.evaluate([(-1, best_values)], settings.verify_duration)
                verify = score_trial(rows, settings, settings.verify_duration)
    return TuneResult(
        settings,
        trials,
        read_runs(evidence),
        best,
        scores[0],
        scores.get(best) if best is not None else None,
        best_values,
        verify,
        runs.reused,
    )


def write_evidence(result: TuneResult, evidence: str | os.PathLike) -> None:
    """``trials.parquet``, ``tune.png``, then ``tune.json`` (settings, baseline, best,
    verification), last: its presence marks a finished tuning."""
    import matplotlib.pyplot as plt

    from ..viz.tune import tune_figure

    ev = Path(evidence)
    with atomic_write(ev / "trials.parquet") as tmp:
        result.trials.to_parquet(tmp, index=False)
    fig = tune_figure(result.trials, result.settings.objective, result.settings.max_torque_ratio, result.best)
    try:
        with atomic_write(ev / "tune.png") as tmp:
            fig.savefig(tmp, format="png", dpi=110)
    finally:
        plt.close(fig)
    with atomic_write(ev / "tune.json") as tmp:
        tmp.write_text(json.dumps(result.summary(), indent=2, default=float) + "\n")


#: Metrics a tuning can minimize (the scalar columns of a run's row, worst sample taken).
OBJECTIVES = (
    "steady_position_error_m",
    "steady_orientation_error_rad",
    "max_position_error_m",
    "max_orientation_error_rad",
    "internal_wrench_rms",
    "saturated_fraction",
)


@dataclass(frozen=True)
class TuneOutcome:
    """What ``coopmanip tune`` wrote: the tuned scenario (None when no candidate was feasible)
    and the evidence folder, with the :class:`TuneResult`."""

    result: TuneResult
    tuned: Path | None
    evidence: Path


def evidence_dir(out: str | os.PathLike) -> Path:
    """The evidence folder beside a tuned scenario file: ``tuned.toml`` -> ``tuned-evidence/``."""
    out = Path(out)
    return out.with_name(out.stem + "-evidence")


def settings_for(
    scenario,
    *,
    gains: Sequence[str] = (),
    factor_range: tuple[float, float] = FACTOR_RANGE,
    trials: int = 40,
    seed: int = 0,
    duration: float | None = None,
    objective: str = "steady_position_error_m",
    max_torque_ratio: float = 0.9,
    uncertainty: str | os.PathLike | None = None,
    verify: bool = True,
) -> TuneSettings:
    """The :class:`TuneSettings` for a validated scenario; InputError naming the option on bad input.

    ``gains``: ``--gain`` texts (:func:`parse_gain`; none: :func:`default_gains`);
    ``duration`` [s]: each candidate's run (None: the sweep file's, else the scenario's);
    ``uncertainty``: a sweep file whose planned runs are the samples; ``verify``: re-run the
    best candidate over the scenario's duration when the candidates ran shorter.
    """
    if objective not in OBJECTIVES:
        raise InputError(f"--objective {objective}: give one of {', '.join(OBJECTIVES)}")
    lo, hi = factor_range
    if not 0 < lo < hi:
        raise InputError(f"--factor-range {lo:g}:{hi:g}: needs 0 < LO < HI")
    data = scenario.model_dump(mode="json")
    gs = [parse_gain(g, data, factor_range) for g in gains] if gains else default_gains(data, factor_range)
    paths = [g.path for g in gs]
    if len(set(paths)) < len(paths):
        raise InputError(
            f"--gain: a gain is named twice ({', '.join(sorted({p for p in paths if paths.count(p) > 1}))})"
        )
    samples: tuple[dict, ...] = ({},)
    source = "none: the scenario as it is"
    if uncertainty is not None:
        from .sweep import load_sweep, plan_runs

        spec, _ = load_sweep(uncertainty)
        samples = tuple(r.values for r in plan_runs(spec))
        source = f"{uncertainty} ({spec.mode}, {len(samples)} samples)"
        if spec.scenario != scenario.name:
            log.info(
                "--uncertainty %s: its parameters are applied to %s (its scenario %s is not used)",
                uncertainty,
                scenario.name,
                spec.scenario,
            )
        if duration is None:
            duration = spec.duration
    full = float(scenario.simulation.duration)
    T = full if duration is None else float(duration)
    if not 0 < T <= MAX_DURATION:
        raise InputError(f"--duration {T:g}: give a positive duration in seconds, at most {MAX_DURATION:g} (a day)")
    return TuneSettings(
        scenario=scenario.name,
        gains=tuple(gs),
        duration=T,
        trials=trials,
        seed=seed,
        objective=objective,
        max_torque_ratio=max_torque_ratio,
        uncertainty=samples,
        uncertainty_source=source,
        verify_duration=full if verify and T < full else None,
        sampled_margin=family_of(scenario.controller.kind) == "ppc" and scenario.simulation.control == "sampled",
    )


def _note(result: TuneResult, evidence: Path) -> str:
    s = result.settings
    changed = ", ".join(
        f"{t} {short(b)} -> {short(result.best_values[t])}" for g in s.gains for t, b in zip(g.targets, g.bases)
    )
    b, base = result.best_score, result.baseline
    assert b is not None
    text = (
        f"gains tuned by coopmanip tune (Optuna TPE, {s.trials} trials, seed {s.seed}, {s.duration:g} s runs, "
        f"{len(s.uncertainty)} uncertainty sample(s): {s.uncertainty_source}; "
        f"|tau_cmd| <= {s.max_torque_ratio:g} of the limits): "
        f"{changed}. Worst {s.objective}: {b.objective:.4g} (the scenario's gains: {base.objective:.4g}, "
        f"{'feasible' if base.feasible else 'infeasible'}); worst torque ratio {b.torque_ratio:.3g}."
    )
    if result.verify is not None:
        v = result.verify
        text += (
            f" Verified over {s.verify_duration:g} s: {v.completed}/{v.samples} completed, worst {s.objective} "
            f"{v.objective:.4g}, worst torque ratio {v.torque_ratio:.3g}, "
            f"{'feasible' if v.feasible else 'NOT feasible'}."
        )
    return text + f" Evidence: {evidence.name}/tune.json."


#: What a tuning writes into its evidence folder (``--overwrite`` removes these and nothing else).
EVIDENCE_FILES = ("settings.json", RUNS, "tune.json", "trials.parquet", "tune.png")


def _settings_json(settings: TuneSettings, text: str) -> str:
    import hashlib

    data = {"settings": asdict(settings), "scenario_sha256": hashlib.sha256(text.encode()).hexdigest()}
    return json.dumps(data, indent=2, default=float) + "\n"


def _evidence_rule(out: Path) -> Callable[[str], bool]:
    """Which files of an evidence folder a tuning writes (:data:`EVIDENCE_FILES`, the tuned copy)."""
    from .sweep import is_sweep_file

    names = set(EVIDENCE_FILES) - {RUNS} | {out.name}
    return lambda rel: rel in names or (rel.startswith(RUNS + "/") and is_sweep_file(rel))


def _check_resumable(ev: Path, out: Path, settings_json: str) -> None:
    """An evidence folder is new, or an unfinished tuning with the same settings; InputError otherwise."""
    if (ev / "tune.json").exists():
        raise InputError(f"--out {out}: {ev} holds a finished tuning; give another --out or --overwrite")
    old = (ev / "settings.json").read_text() if (ev / "settings.json").is_file() else None
    if old is not None and old != settings_json or old is None and (ev / RUNS).is_dir() and any((ev / RUNS).iterdir()):
        raise InputError(
            f"--out {out}: {ev} holds an unfinished tuning with other settings or another scenario; "
            "run it with its own options to resume it, or give --overwrite"
        )


def check_samples(settings: TuneSettings, text: str, law_folder: str | None = None) -> None:
    """Refuse, before the first trial, a run the scenario cannot take: every uncertainty sample
    (or the scenario as it is), with the scenario's own gains and the candidates' duration, is
    validated and built (a user's law looked up from ``law_folder`` first); the first that fails
    is one InputError naming it and its values (else every trial would run on error rows)."""
    from pydantic import ValidationError

    from .build import build_run
    from .scenario import Scenario, validation_problems
    from .sweep import variant_text

    for k, unc in enumerate(settings.uncertainty):
        values = ", ".join(f"{p} = {v!r}" for p, v in unc.items())
        what = (
            f"--uncertainty {settings.uncertainty_source}: sample {k} ({values})"
            if unc
            else f"{settings.scenario} over {settings.duration:g} s"
        )
        fix = "fix the uncertainty file" if unc else "change --duration or the scenario"
        try:
            scn = Scenario.model_validate_json(variant_text(text, unc, settings.duration), strict=True)
            build_run(scn, text, law_folder)
        except ValidationError as e:
            raise InputError(f"{what}: {validation_problems(e)[0]}; {fix}") from None
        except InputError as e:
            raise InputError(f"{what}: {str(e).splitlines()[0]}; {fix}") from None


def tune_scenario(
    scenario,
    text: str,
    out: str | os.PathLike,
    settings: TuneSettings,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    overwrite: bool = False,
    client: Any = None,
    progress: Callable[[int, int], None] | None = None,
    law_folder: str | None = None,
) -> TuneOutcome:
    """Tune into the evidence folder (:func:`evidence_dir`) and, when a candidate was feasible,
    write the tuned scenario ``out`` (atomically; refused if it exists, unless ``overwrite``).

    Everything that can be refused is refused before anything is written: ``out`` (claimed:
    :func:`~coopmanip.io.outputs.claim_file`), the uncertainty samples (:func:`check_samples`),
    the cluster (``workers``, ``scheduler``: started first), the evidence folder
    (:func:`~coopmanip.io.outputs.claim_folder`: a folder with other files is refused unless
    ``overwrite``, which removes only what coopmanip wrote there).

    Each run's row is kept in ``evidence/runs.parquet`` as it completes: an interrupted or
    killed tuning run again with the same options resumes, reusing every finished run (by its
    variant's key; the seeded sampler asks for the same candidates again), and ends with the
    same trials as one that was never interrupted. ``tune.json``, written last, marks a
    finished tuning.
    """
    out = Path(out)
    ev = evidence_dir(out)
    with claim_file(out, overwrite=overwrite, option="--out", suffixes=(".toml",)):
        check_samples(settings, text, law_folder)
        settings_json = _settings_json(settings, text)
        with dask_client(workers, scheduler, client) as c:
            claim = claim_folder(ev, overwrite=overwrite, ours=_evidence_rule(out), kind="a tuning's evidence")
            try:
                _check_resumable(ev, out, settings_json)
                ev.mkdir(parents=True, exist_ok=True)
                with atomic_write(ev / "settings.json") as tmp:
                    tmp.write_text(settings_json)
                result = tune(settings, text, ev, client=c, progress=progress, law_folder=law_folder)
                tuned = _write_tuned(scenario, text, out, ev, result)
            finally:
                claim.close()
    return TuneOutcome(result, tuned, ev)


def _write_tuned(scenario, text: str, out: Path, ev: Path, result: TuneResult) -> Path | None:
    """The evidence files, and the tuned scenario (``out`` and its copy in ``ev``) when a candidate
    was feasible; returns ``out`` then, else None."""
    tuned_toml = None
    if result.best is not None:
        name = scenario.name if scenario.name.endswith("-tuned") else f"{scenario.name}-tuned"
        tuned_toml = (
            f"# Tuned by coopmanip tune from {scenario.name}: the gains of trial {result.best}; how and with\n"
            f"# what evidence is the last of the deviations ({ev.name}/tune.json).\n"
            + tuned_text(text, result.best_values, name, _note(result, ev))
        )
        with atomic_write(ev / out.name) as tmp:  # a copy beside the evidence
            tmp.write_text(tuned_toml)
    write_evidence(result, ev)
    if tuned_toml is None:
        return None
    with atomic_write(out) as tmp:
        tmp.write_text(tuned_toml)
    return out
