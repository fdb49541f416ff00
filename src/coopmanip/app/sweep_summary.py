"""The statistics of a sweep's summary page ``DIR/summary.html`` (docs/sweeps.md).

:func:`summarize` reduces the table of :func:`~coopmanip.app.sweep.read_runs` and
the sweep's spec to a :class:`SweepSummary`: per-run success criteria, their rates
with Wilson confidence intervals (SciPy), the metrics' distributions, and per
parameter the rates by value (or by quantile bin of a ``uniform`` parameter) and
the Spearman rank correlations of the metrics with it. :func:`write_summary`
reads ``DIR/runs.parquet`` and ``DIR/sweep.json`` and writes the page through
:mod:`coopmanip.viz.sweep_summary`.

Rates are over the *simulated* runs: an ``error`` row (a variant the scenario
schema refused, or a build or run that raised) is no outcome of the controller;
it is counted and listed with its reason, not in the denominators.
"""

from __future__ import annotations

import datetime as _dt
import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from ..errors import InputError
from .metrics import SCALAR_METRICS, STEADY_FRACTION
from .sweep import DEFAULT_SUMMARY_METRICS, ParameterSpec, SweepSpec, plan_runs, read_runs

if TYPE_CHECKING:
    from ..viz.sweep_summary import SummaryPage

__all__ = [
    "SUMMARY",
    "QUICK_SUMMARY_ROWS",
    "CriterionResult",
    "ParameterSummary",
    "Rate",
    "SweepSummary",
    "label_digits",
    "level_labels",
    "load_spec",
    "summarize",
    "value_label",
    "wilson",
    "write_summary",
]

log = logging.getLogger(__name__)

#: The summary page's file name in a sweep's output folder.
SUMMARY = "summary.html"
#: At most this many quantile bins for a ``uniform`` parameter, and at least this many runs per bin.
MAX_BINS, RUNS_PER_BIN = 5, 4
#: An interrupted sweep writes the summary of its runs so far up to this many rows (each row is a
#: file: 10 000 take a minute to read and draw, too long to wait after a Ctrl-C).
QUICK_SUMMARY_ROWS = 1000
#: A metric or a parameter is drawn on a log axis when all its values are > 0 and span this ratio.
LOG_SPAN = 100.0


@dataclass(frozen=True)
class Rate:
    """``k`` successes of ``n`` runs, and the Wilson interval ``[low, high]`` at ``confidence``
    (NaN for ``n = 0``)."""

    k: int
    n: int
    low: float
    high: float
    confidence: float

    @property
    def rate(self) -> float:
        """``k / n`` (NaN for ``n = 0``)."""
        return self.k / self.n if self.n else math.nan


def wilson(k: int, n: int, confidence: float = 0.95) -> Rate:
    """The rate ``k / n`` with its Wilson score interval, from
    ``scipy.stats.binomtest(k, n).proportion_ci(confidence, method="wilson")``."""
    from scipy.stats import binomtest

    k, n = int(k), int(n)
    if n == 0:
        return Rate(0, 0, math.nan, math.nan, confidence)
    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    return Rate(k, n, float(ci.low), float(ci.high), confidence)


@dataclass(frozen=True)
class CriterionResult:
    """One success criterion: ``key`` (a column of :attr:`SweepSummary.passed`), its ``label``,
    the ``rule`` with the thresholds used, and its ``rate`` (None: not applicable, ``reason``)."""

    key: str
    label: str
    rule: str
    rate: Rate | None
    reason: str = ""


@dataclass(frozen=True, eq=False)  # holds DataFrames: compared by identity
class ParameterSummary:
    """One varied parameter as the page shows it.

    ``column``: its ``param:<path>`` column; ``categorical``: its values are not all real
    numbers (lists such as ``object.com``, text, booleans), labelled as text;
    ``grouping``: ``"value"`` (one level per value) or ``"bin"`` (quantile bins of a
    ``uniform`` parameter); ``success``: per level and criterion, columns ``level``
    (label), ``lo``, ``hi`` (the level's value range; NaN for a categorical one),
    ``criterion``, ``k``, ``n``, ``rate``, ``low``, ``high``.
    """

    path: str
    column: str
    categorical: bool
    grouping: str
    described: str
    success: pd.DataFrame


@dataclass(frozen=True, eq=False)  # holds DataFrames: compared by identity
class SweepSummary:
    """The summary of one sweep (:func:`summarize`).

    ``runs``: the simulated rows (not ``error``), parameters of categorical
    kind as their text labels, a ``level:<path>`` column with each run's level
    per parameter; ``errors``: the ``error`` rows, ``run``, a column per parameter
    path (the value as text) and ``error``; ``passed``: one boolean column per applicable criterion,
    same index; ``distributions``: per metric (index) ``n`` (finite values),
    ``median``, ``p95``, ``min``, ``max``; ``correlations`` / ``p_values``:
    Spearman's rho and its p-value, metric (index) x numeric parameter path
    (NaN with fewer than 3 runs or a constant column).
    """

    name: str
    scenario: str
    mode: str
    duration: float | None
    n_planned: int
    n_rows: int
    confidence: float
    statuses: dict[str, int]
    errors: pd.DataFrame
    criteria: tuple[CriterionResult, ...]
    runs: pd.DataFrame
    passed: pd.DataFrame
    parameters: tuple[ParameterSummary, ...]
    metrics: tuple[str, ...]
    distributions: pd.DataFrame
    correlations: pd.DataFrame
    p_values: pd.DataFrame

    @property
    def n_simulated(self) -> int:
        """Rows that ran (every status but ``error``): the rates' denominator."""
        return len(self.runs)

    @property
    def n_errors(self) -> int:
        return self.statuses.get("error", 0)


# --- values and levels ---------------------------------------------------------------


def _plain(v: Any) -> Any:
    """A Parquet cell as a Python value (numpy arrays and scalars to lists and numbers)."""
    if isinstance(v, np.ndarray):
        return [_plain(x) for x in v.tolist()]
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def value_label(v: Any, digits: int = 6) -> str:
    """A parameter value as text: numbers to ``digits`` significant digits (``%g``), lists
    ``[0.03, 0, 0]``, anything else ``str``."""
    v = _plain(v)
    if _is_number(v):
        return f"{v:.{digits}g}"
    if isinstance(v, list):
        return "[" + ", ".join(value_label(x, digits) for x in v) + "]"
    return str(v)


def _numbers_in(v: Any) -> list[float]:
    v = _plain(v)
    if _is_number(v):
        return [float(v)]
    return [x for e in v for x in _numbers_in(e)] if isinstance(v, list) else []


def label_digits(values: Sequence[Any]) -> int:
    """The fewest significant digits, at least 4, that write distinct numbers in ``values``
    (nested in lists too) distinctly: short labels that still tell levels apart."""
    nums = sorted({x for v in values for x in _numbers_in(v)})
    for d in range(4, 18):
        if len({f"{x:.{d}g}" for x in nums}) == len(nums):
            return d
    return 17


def level_labels(values: pd.Series, spec: ParameterSpec | None) -> tuple[pd.Series, pd.DataFrame, str]:
    """Each run's level of one parameter: ``(labels, levels, grouping)``.

    ``labels``: the level label per run (same index); ``levels``: one row per
    level, in order (``level``, ``lo``, ``hi``: its value range, NaN for text
    levels); ``grouping``: ``"bin"`` for a numeric ``uniform`` parameter, cut
    into quantile bins (at most :data:`MAX_BINS`, at least :data:`RUNS_PER_BIN`
    runs each; ties may merge bins), else ``"value"``, one level per distinct
    value in the spec's order.
    """
    plain = [_plain(v) for v in values]
    numeric = all(_is_number(v) for v in plain)
    if numeric and spec is not None and spec.uniform is not None:
        labels, levels = _quantile_bins(pd.Series(plain, index=values.index, dtype=float))
        return labels, levels, "bin"
    given = list(spec.values or []) if spec is not None else []
    d = label_digits(given + plain)
    labels = pd.Series([value_label(v, d) for v in plain], index=values.index, dtype=object)
    order = [value_label(v, d) for v in given]
    seen = list(dict.fromkeys([o for o in order if o in set(labels)] + list(labels)))
    if numeric:
        by = {value_label(v, d): float(v) for v in plain}
        rows = [{"level": s, "lo": by[s], "hi": by[s]} for s in seen]
    else:
        rows = [{"level": s, "lo": math.nan, "hi": math.nan} for s in seen]
    return labels, pd.DataFrame(rows, columns=["level", "lo", "hi"]), "value"


def _quantile_bins(x: pd.Series) -> tuple[pd.Series, pd.DataFrame]:
    """``(labels, levels)`` of :func:`level_labels` for quantile bins of ``x`` (ranks cut in equal parts)."""
    nb = max(1, min(MAX_BINS, len(x) // RUNS_PER_BIN, x.nunique()))
    codes = pd.qcut(x.rank(method="average"), nb, labels=False, duplicates="drop") if nb > 1 else x * 0
    bounds = [(float(x[codes == c].min()), float(x[codes == c].max())) for c in sorted(pd.unique(codes))]
    for digits in range(3, 18):  # enough digits to tell every bound apart
        ends = [(f"{lo:.{digits}g}", f"{hi:.{digits}g}") for lo, hi in bounds]
        names = [a if lo == hi else f"{a} to {b}" for (a, b), (lo, hi) in zip(ends, bounds)]
        if len(set(names)) == len(names) and all(a != b for (a, b), (lo, hi) in zip(ends, bounds) if lo != hi):
            break
    labels = pd.Series("", index=x.index, dtype=object)
    for c, name in zip(sorted(pd.unique(codes)), names):
        labels[codes == c] = name
    levels = pd.DataFrame([(n, lo, hi) for n, (lo, hi) in zip(names, bounds)], columns=["level", "lo", "hi"])
    return labels, levels


def _is_categorical(values: pd.Series, spec: ParameterSpec) -> bool:
    """Not every value a real number (judged on the spec's values when no run holds one)."""
    plain = [_plain(v) for v in values] or ([] if spec.uniform is not None else list(spec.values or []))
    return not all(_is_number(v) for v in plain)


def _describe(spec: ParameterSpec) -> str:
    if spec.uniform is not None:
        return f"uniform in [{spec.uniform[0]:g}, {spec.uniform[1]:g}]"
    vals = spec.values or []
    d = label_digits(vals)
    return f"{len(vals)} value{'s' if len(vals) != 1 else ''}: " + ", ".join(value_label(v, d) for v in vals)


# --- the criteria -----------------------------------------------------------------------


def _col(t: pd.DataFrame, name: str) -> pd.Series:
    """A numeric column of ``t`` (NaN where absent: a metric no run reported)."""
    if name not in t:
        return pd.Series(np.nan, index=t.index, dtype=float)
    return pd.to_numeric(t[name], errors="coerce").astype(float)


def _has_values(t: pd.DataFrame, name: str) -> bool:
    return bool(np.isfinite(_col(t, name)).any())


def _criteria(t: pd.DataFrame, s) -> tuple[tuple[CriterionResult, ...], pd.DataFrame]:
    """``(criteria, passed)`` over the simulated rows ``t`` under ``s`` (the
    :class:`~coopmanip.app.sweep.SummarySpec`): each criterion with its rate, and one boolean
    column per applicable criterion. A NaN metric (a run that did not report it) fails."""
    out: list[CriterionResult] = []
    passed: dict[str, pd.Series] = {}

    def add(key: str, label: str, rule: str, ok: pd.Series | None, reason: str = "") -> None:
        rate = None if ok is None else wilson(int(ok.sum()), len(ok), s.confidence)
        out.append(CriterionResult(key, label, rule, rate, reason))
        if ok is not None:
            passed[key] = ok.astype(bool)

    completed = t["status"] == "completed"
    add("completed", "completed", "status = completed (ran its whole duration)", completed)
    ratios = [c for c in ("funnel_ratio_max", "velocity_funnel_ratio_max") if _has_values(t, c)]
    if ratios:
        # Tables of every run since "clip" existed have clipped_calls; without the column nothing clipped.
        ok = completed & ((_col(t, "clipped_calls") == 0) if "clipped_calls" in t else True)
        for c in ratios:
            ok &= _col(t, c) < 1.0
        rule = "completed, " + " and ".join(f"{c} < 1" for c in ratios) + ", no clipped control call"
        add("funnels", "funnels kept", rule, ok)
    else:
        add("funnels", "funnels kept", "PPC runs only", None, "not applicable: no run has a funnel ratio (not PPC)")
    rule = f"torque_ratio_max (max |tau_cmd| / limit over every control call) <= {s.torque_ratio:g}"
    add("torques", "torques within limits", rule, _col(t, "torque_ratio_max") <= s.torque_ratio)
    steady = (_col(t, "steady_position_error_m") <= s.steady_position_error_m) & (
        _col(t, "steady_orientation_error_rad") <= s.steady_orientation_error_rad
    )
    rule = (
        f"steady position error <= {s.steady_position_error_m * 1e3:g} mm and orientation error <= "
        f"{s.steady_orientation_error_rad:g} rad (maxima over the last {STEADY_FRACTION:.0%} of the duration; "
        "a run that stopped before has none and fails)"
    )
    add("steady", "steady error under threshold", rule, steady)
    every = pd.concat(list(passed.values()), axis=1).all(axis=1) if len(t) else pd.Series(dtype=bool)
    add("all", "all of the above", "every applicable criterion above", every)
    return tuple(out), pd.DataFrame(passed, index=t.index)


# --- per parameter -----------------------------------------------------------------------


def _success_by_level(labels: pd.Series, levels: pd.DataFrame, passed: pd.DataFrame, confidence: float) -> pd.DataFrame:
    rows = []
    for lv in levels.itertuples(index=False):
        sel = labels == lv.level
        for key in passed.columns:
            r = wilson(int(passed.loc[sel, key].sum()), int(sel.sum()), confidence)
            rows.append(
                {"level": lv.level, "lo": lv.lo, "hi": lv.hi, "criterion": key, "k": r.k, "n": r.n}
                | {"rate": r.rate, "low": r.low, "high": r.high}
            )
    return pd.DataFrame(rows, columns=["level", "lo", "hi", "criterion", "k", "n", "rate", "low", "high"])


def _spearman(x: pd.Series, y: pd.Series) -> tuple[float, float]:
    """Spearman's ``(rho, p)`` over the runs where both are finite; NaN with fewer than 3 or a constant one."""
    from scipy.stats import spearmanr

    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3 or x[ok].nunique() < 2 or y[ok].nunique() < 2:
        return math.nan, math.nan
    res = spearmanr(x[ok], y[ok])
    return float(res.statistic), float(res.pvalue)


def _distributions(t: pd.DataFrame, metrics: tuple[str, ...]) -> pd.DataFrame:
    rows = {}
    for m in metrics:
        v = _col(t, m)
        v = v[np.isfinite(v)]
        rows[m] = {
            "n": len(v),
            "median": float(v.median()) if len(v) else math.nan,
            "p95": float(v.quantile(0.95)) if len(v) else math.nan,
            "min": float(v.min()) if len(v) else math.nan,
            "max": float(v.max()) if len(v) else math.nan,
        }
    return pd.DataFrame.from_dict(rows, orient="index", columns=["n", "median", "p95", "min", "max"])


def _chosen_metrics(t: pd.DataFrame, s) -> tuple[str, ...]:
    """The ``[summary] metrics`` as given, or the default set restricted to the metrics the table has."""
    if s.metrics is not None:
        return tuple(s.metrics)
    return tuple(m for m in DEFAULT_SUMMARY_METRICS if _has_values(t, m))


def _error_rows(err: pd.DataFrame, spec: SweepSpec) -> pd.DataFrame:
    """The ``error`` rows: ``run``, each parameter's value as text (column: its path), ``error``."""
    out = pd.DataFrame({"run": err["run"].astype(int)})
    for p in spec.parameters:
        col = f"param:{p.path}"
        vals = [_plain(v) for v in err[col]] if col in err else []
        d = label_digits(list(p.values or []) + vals)
        out[p.path] = [value_label(v, d) for v in vals] if col in err else ""
    out["error"] = err["error"].astype(str)
    return out.reset_index(drop=True)


def _parameter(runs: pd.DataFrame, p: ParameterSpec, passed: pd.DataFrame, confidence: float) -> ParameterSummary:
    """One parameter's summary; sets its ``level:<path>`` column in ``runs`` and its values there
    as floats, or as text labels for a categorical one."""
    col = f"param:{p.path}"
    if col not in runs:  # a parameter added to the spec after these rows were written
        runs[col] = pd.Series([None] * len(runs), index=runs.index, dtype=object)
    labels, levels, grouping = level_labels(runs[col], p)
    categorical = _is_categorical(runs[col], p)
    runs[f"level:{p.path}"] = labels
    runs[col] = labels if categorical else pd.to_numeric(runs[col], errors="coerce").astype(float)
    success = _success_by_level(labels, levels, passed, confidence)
    return ParameterSummary(p.path, col, categorical, grouping, _describe(p), success)


# --- the summary ---------------------------------------------------------------------------


def summarize(table: pd.DataFrame, spec: SweepSpec) -> SweepSummary:
    """The summary of a sweep's ``table`` (:func:`~coopmanip.app.sweep.read_runs`) under ``spec``
    (its thresholds: ``spec.summary``). Works on any table, empty or all ``error``."""
    s = spec.summary
    table = table.copy() if len(table) else pd.DataFrame({"run": [], "status": [], "error": []})
    for c in ("status", "error"):
        if c not in table:
            table[c] = ""
    status = table["status"].astype(str)
    statuses = {str(k): int(v) for k, v in status.value_counts().sort_index().items()}
    err = table[status == "error"]
    errors = _error_rows(err, spec)
    runs = table[status != "error"].copy()
    runs["status"] = runs["status"].astype(str)
    criteria, passed = _criteria(runs, s)
    metrics = _chosen_metrics(runs, s)
    params = [_parameter(runs, p, passed, s.confidence) for p in spec.parameters]
    rho = {p.path: {m: _spearman(runs[p.column], _col(runs, m)) for m in metrics} for p in params if not p.categorical}
    corr = {k: {m: r for m, (r, _) in v.items()} for k, v in rho.items()}
    pval = {k: {m: q for m, (_, q) in v.items()} for k, v in rho.items()}
    return SweepSummary(
        name=spec.name,
        scenario=spec.scenario,
        mode=spec.mode,
        duration=spec.duration,
        n_planned=len(plan_runs(spec)),
        n_rows=len(table),
        confidence=s.confidence,
        statuses=statuses,
        errors=errors,
        criteria=criteria,
        runs=runs,
        passed=passed,
        parameters=tuple(params),
        metrics=metrics,
        distributions=_distributions(runs, metrics),
        correlations=pd.DataFrame(corr, index=list(metrics), dtype=float),
        p_values=pd.DataFrame(pval, index=list(metrics), dtype=float),
    )


def load_spec(out: str | os.PathLike) -> SweepSpec:
    """The spec a sweep wrote to ``out/sweep.json`` (InputError if absent or invalid)."""
    from pydantic import ValidationError

    from .scenario import validation_problems

    path = Path(out) / "sweep.json"
    try:
        text = path.read_text()
    except OSError as e:
        raise InputError(f"{path}: {e.strerror}; give a folder coopmanip sweep wrote") from None
    try:
        return SweepSpec.model_validate_json(text, strict=True)
    except ValidationError as e:
        raise InputError(f"{path}: {validation_problems(e)[0]}") from None


def _page(sm: SweepSummary, generated: str) -> SummaryPage:
    """The page's plain data (:mod:`coopmanip.viz.sweep_summary`) of a summary; ``generated``: when (text)."""
    from ..viz.sweep_summary import CriterionRow, ParameterPanel, SummaryPage

    meta = [
        f"base scenario {sm.scenario}",
        f"mode {sm.mode}" + (f", {sm.duration:g} s per run" if sm.duration is not None else ""),
        f"{sm.n_rows} of {sm.n_planned} planned runs in the table",
        f"generated {generated}",
    ]
    rows = [
        CriterionRow(c.label, c.rule, c.rate.k, c.rate.n, c.rate.rate, c.rate.low, c.rate.high)
        if c.rate is not None
        else CriterionRow(c.label, c.rule, 0, 0, math.nan, math.nan, math.nan, c.reason)
        for c in sm.criteria
    ]
    labels = {c.key: c.label for c in sm.criteria}
    panels = [
        ParameterPanel(
            p.path,
            p.column,
            f"level:{p.path}",
            p.categorical,
            p.grouping,
            p.described,
            p.success.assign(criterion=p.success["criterion"].map(labels)),
        )
        for p in sm.parameters
    ]
    return SummaryPage(
        title=f"Sweep {sm.name}: summary",
        meta=meta,
        confidence=sm.confidence,
        criteria=rows,
        n_simulated=sm.n_simulated,
        statuses=sm.statuses,
        errors=sm.errors,
        parameters=panels,
        runs=sm.runs,
        metrics={m: SCALAR_METRICS.get(m, "") for m in sm.metrics},
        distributions=sm.distributions,
        correlations=sm.correlations,
        p_values=sm.p_values,
        log_span=LOG_SPAN,
    )


def write_summary(out: str | os.PathLike) -> Path:
    """Write ``out/summary.html`` from ``out/runs.parquet`` and ``out/sweep.json``; returns its path.

    A folder with no row yet gets a page that says so.
    """
    from ..viz.sweep_summary import write_summary_page

    out = Path(out)
    spec = load_spec(out)
    sm = summarize(read_runs(out), spec)
    now = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    path = write_summary_page(out / SUMMARY, _page(sm, now))
    rates = ", ".join(f"{c.key} {c.rate.k}/{c.rate.n}" for c in sm.criteria if c.rate is not None)
    log.info("wrote %s (%d runs; %s)", path, sm.n_rows, rates)
    return path
