"""The standalone summary page of a parameter sweep (``DIR/summary.html``).

One file, as the report (:mod:`coopmanip.viz.report`): its CSS, escaping and
Content-Security-Policy (nothing is fetched; figures are base64 PNG ``data:``
URIs), written atomically. This module draws and lays out plain data
(:class:`SummaryPage`); the statistics are :mod:`coopmanip.app.sweep_summary`'s.

The page: the sweep's name and base scenario, the success table (k / n, rate,
confidence interval, the rule with its thresholds), the runs' statuses (error
rows with their reasons), the parameters, the metrics' histograms and
percentiles, and per parameter the success rates by value (or quantile bin)
with their intervals, every metric against it (marker by status), and the
Spearman rank correlations of the metrics with the numeric parameters.
"""

from __future__ import annotations

import io
import logging
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from .report import CSS, csp_meta, escape, png_data_uri, write_html
from .style import new_figure

__all__ = ["CriterionRow", "ParameterPanel", "SummaryPage", "render_summary", "write_summary_page"]

log = logging.getLogger(__name__)

_DPI = 100
_STATUS_STYLE = {  # colour, marker
    "completed": ("tab:green", "o"),
    "stopped": ("tab:orange", "s"),
    "diverged": ("tab:red", "X"),
    "unphysical": ("tab:purple", "D"),  # ran to its end, but a grasp drifted or the wrench went beyond bound
}
_OTHER_STYLE = ("tab:gray", "^")
_CRITERION_COLORS = ("tab:blue", "tab:purple", "tab:brown", "tab:olive", "black")
_EXTRA_CSS = """
td.num, th.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
table.success td:first-child { white-space: nowrap; font-weight: bold; }
p.note { color: #57606a; font-size: 0.9em; }
div.empty { padding: 1em; border: 1px dashed #8c959f; border-radius: 6px; background: #f6f8fa; }
h3 { font-size: 1.1em; margin-top: 1.4em; }
code { background: #f0f3f6; padding: 0 0.25em; border-radius: 3px; }
"""


@dataclass(frozen=True)
class CriterionRow:
    """One row of the success table: ``k`` of ``n`` runs passed; ``rate`` with its interval
    ``[low, high]``; ``na``: why it does not apply ("" when it does)."""

    label: str
    rule: str
    k: int
    n: int
    rate: float
    low: float
    high: float
    na: str = ""


@dataclass(frozen=True, eq=False)  # holds DataFrames: compared by identity
class ParameterPanel:
    """One parameter's sensitivity section.

    ``column``: its values in :attr:`SummaryPage.runs` (numbers, or text labels when
    ``categorical``); ``level_column``: each run's level label; ``grouping``:
    ``"value"`` or ``"bin"`` (quantile bins); ``success``: columns ``level``,
    ``criterion`` (label), ``k``, ``n``, ``rate``, ``low``, ``high``, levels in order.
    """

    path: str
    column: str
    level_column: str
    categorical: bool
    grouping: str
    described: str
    success: pd.DataFrame


@dataclass(frozen=True, eq=False)  # holds DataFrames: compared by identity
class SummaryPage:
    """Everything the page shows. ``runs``: the simulated runs (a ``status`` column, the
    parameter and metric columns); ``metrics``: name -> unit, in order; ``distributions``:
    per metric ``n``, ``median``, ``p95``, ``min``, ``max``; ``correlations`` / ``p_values``:
    metric x numeric parameter; ``log_span``: a positive quantity spanning this ratio is drawn
    on a log axis."""

    title: str
    meta: Sequence[str]
    confidence: float
    criteria: Sequence[CriterionRow]
    n_simulated: int
    statuses: Mapping[str, int]
    errors: pd.DataFrame  # one row per error row: run, the parameters' values (text), error
    parameters: Sequence[ParameterPanel]
    runs: pd.DataFrame
    metrics: Mapping[str, str]
    distributions: pd.DataFrame
    correlations: pd.DataFrame
    p_values: pd.DataFrame
    log_span: float = 100.0
    notes: Sequence[str] = field(default_factory=tuple)


# --- numbers and tables ---------------------------------------------------------------------


def _num(v: float, digits: int = 3) -> str:
    """A number as text (``%.3g``; "n/a" for NaN or None)."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return f"{v:.{digits}g}"


def _pct(v: float) -> str:
    return "n/a" if not math.isfinite(v) else f"{100 * v:.0f} %" if v in (0.0, 1.0) else f"{100 * v:.1f} %"


def _table(header: Sequence[str], rows: Sequence[Sequence[object]], num: Sequence[int] = (), cls: str = "") -> str:
    """An HTML table, every cell escaped; columns ``num`` right-aligned."""

    def cell(tag: str, j: int, v: object) -> str:
        c = ' class="num"' if j in num else ""
        return f"<{tag}{c}>{escape(v)}</{tag}>"

    head = "<tr>" + "".join(cell("th", j, h) for j, h in enumerate(header)) + "</tr>"
    body = ["<tr>" + "".join(cell("td", j, v) for j, v in enumerate(r)) + "</tr>" for r in rows]
    c = f' class="{cls}"' if cls else ""
    return "\n".join([f"<table{c}>", f"<thead>{head}</thead>", "<tbody>", *body, "</tbody>", "</table>"])


def _figure_html(fig: Figure, alt: str, caption: str) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI, metadata={"Software": "coopmanip"})
    uri = png_data_uri(buf.getvalue(), alt)
    return f'<figure><img src="{uri}" alt="{escape(alt)}"><figcaption>{escape(caption)}</figcaption></figure>'


def _spans_decades(v: np.ndarray, span: float) -> bool:
    v = v[np.isfinite(v)]
    return bool(v.size) and bool(np.all(v > 0)) and float(v.max() / v.min()) >= span


def _axis_label(name: str, unit: str) -> str:
    return f"{name} [{unit}]" if unit else name


def _status_order(status: pd.Series) -> list[str]:
    """The statuses present: completed, stopped, diverged, then any other, for legends."""
    known = [s for s in _STATUS_STYLE if (status == s).any()]
    return known + sorted(set(status) - set(known))


def _style(status: str) -> tuple[str, str]:
    return _STATUS_STYLE.get(status, _OTHER_STYLE)


# --- figures ------------------------------------------------------------------------------


def _grid(n: int, ncols: int, cell: tuple[float, float], title: str):
    ncols = max(1, min(ncols, n))
    nrows = max(1, math.ceil(n / ncols))
    fig, axs = new_figure(nrows, ncols, (cell[0] * ncols, cell[1] * nrows + 0.5), title)
    flat = list(axs.ravel())
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat[:n]


def _hist_edges(v: np.ndarray, log: bool) -> np.ndarray:
    nb = int(np.clip(np.ceil(np.sqrt(v.size)) + 2, 5, 30))
    lo, hi = float(v.min()), float(v.max())
    return np.geomspace(lo, hi, nb + 1) if log else np.linspace(lo, hi, nb + 1)


def _few_ticks(ax, axis: str = "both") -> None:
    """At most 5 ticks on the linear axes (long tick labels such as 0.001104 would overlap)."""
    for name in ("x", "y") if axis == "both" else (axis,):
        a = ax.xaxis if name == "x" else ax.yaxis
        if a.get_scale() == "linear":
            a.set_major_locator(MaxNLocator(5))


def _constant(ax, name: str, value: float, n: int) -> None:
    ax.text(0.5, 0.55, f"all {n} runs: {value:.4g}", ha="center", va="center", transform=ax.transAxes, fontsize=10)
    ax.text(0.5, 0.35, name, ha="center", va="center", transform=ax.transAxes, fontsize=8, color="0.35")
    ax.set_xticks([])
    ax.set_yticks([])


def distributions_figure(page: SummaryPage, metrics: Sequence[str]) -> Figure:
    """One histogram per metric (stacked by status; log x when the values span decades), the median
    (solid line) and 95th percentile (dashed) marked; a metric with one value for every run is
    written, not drawn."""
    fig, axs = _grid(len(metrics), 3, (3.6, 2.6), "Distributions over the simulated runs")
    status = page.runs["status"].astype(str)
    order = _status_order(status)
    for ax, m in zip(axs, metrics):
        v_all = pd.to_numeric(page.runs.get(m, pd.Series(dtype=float)), errors="coerce").to_numpy(float)
        fin = np.isfinite(v_all)
        unit = page.metrics.get(m, "")
        if np.ptp(v_all[fin]) == 0:
            _constant(ax, _axis_label(m, unit), float(v_all[fin][0]), int(fin.sum()))
            continue
        log = _spans_decades(v_all, page.log_span)
        shown = [s for s in order if (fin & (status.to_numpy() == s)).any()]  # a stopped run has no steady error
        data = [v_all[fin & (status.to_numpy() == s)] for s in shown]
        ax.hist(
            data,
            bins=_hist_edges(v_all[fin], log),
            stacked=True,
            color=[_style(s)[0] for s in shown],
            label=[f"{s} ({d.size})" for s, d in zip(shown, data)],
            edgecolor="white",
            linewidth=0.5,
        )
        if log:
            ax.set_xscale("log")
        med, p95 = np.median(v_all[fin]), np.percentile(v_all[fin], 95)
        ax.axvline(med, color="0.15", lw=1.2)
        ax.axvline(p95, color="0.15", lw=1.2, ls="--")
        ax.set_title(f"median {med:.3g}, 95th pct {p95:.3g}", fontsize=7)
        ax.set_xlabel(_axis_label(m, unit), fontsize=8)
        ax.set_ylabel("runs", fontsize=8)
        ax.tick_params(labelsize=7)
        _few_ticks(ax, "x")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.legend(fontsize=6, frameon=False)
        ax.grid(True, alpha=0.3)
    return fig


def _slanted(levels: Sequence[str], room: int = 8) -> dict:
    """Tick label options: slanted when more than ``room`` levels or long labels would overlap."""
    crowded = len(levels) > room or sum(len(lv) for lv in levels) > 12 * room
    return {"rotation": 30, "ha": "right", "rotation_mode": "anchor"} if crowded else {}


def _level_ticks(success: pd.DataFrame) -> tuple[list[str], list[int]]:
    first = success.drop_duplicates("level")
    return list(first["level"]), [int(n) for n in first["n"]]


def success_figure(panel: ParameterPanel, confidence: float) -> Figure:
    """Each applicable criterion's success rate per level of the parameter, with its interval."""
    levels, ns = _level_ticks(panel.success)
    crits = list(dict.fromkeys(panel.success["criterion"]))
    width = min(11.0, max(8.0, 1.0 + 0.9 * len(levels)))  # [in]
    fig, axs = new_figure(1, 1, (width, 3.3), f"Success rate against {panel.path}")
    ax = axs[0, 0]
    x = np.arange(len(levels), dtype=float)
    dodge = np.linspace(-0.22, 0.22, len(crits)) if len(crits) > 1 else np.zeros(1)
    for j, c in enumerate(crits):
        d = panel.success[panel.success["criterion"] == c].set_index("level").reindex(levels)
        r, lo, hi = (d[k].to_numpy(float) for k in ("rate", "low", "high"))
        ax.errorbar(
            x + dodge[j],
            r,
            yerr=np.vstack([r - lo, hi - r]),
            fmt="o-" if panel.grouping == "bin" or not panel.categorical else "o",
            color=_CRITERION_COLORS[j % len(_CRITERION_COLORS)],
            ms=4,
            lw=1,
            capsize=3,
            label=c,
        )
    ax.set_xticks(x, [f"{lv}\n(n = {n})" for lv, n in zip(levels, ns)], fontsize=7, **_slanted(levels))
    ax.set_xlim(-0.6, len(levels) - 0.4)
    ax.set_ylim(-0.05, 1.05)
    ax.set_ylabel(f"rate ({confidence:.0%} CI)", fontsize=8)
    group = "quantile bin" if panel.grouping == "bin" else "value"
    ax.set_xlabel(f"{panel.path} (per {group})", fontsize=8)
    ax.tick_params(axis="y", labelsize=7)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=7, frameon=False)
    return fig


def scatter_figure(page: SummaryPage, panel: ParameterPanel, metrics: Sequence[str]) -> Figure:
    """Every metric against the parameter, one point per simulated run, marker by status
    (text levels side by side, spread a little so equal values stay visible)."""
    fig, axs = _grid(len(metrics), 3, (3.6, 2.5), f"Metrics against {panel.path}")
    runs = page.runs
    status = runs["status"].astype(str).to_numpy()
    if panel.categorical:
        levels, _ = _level_ticks(panel.success)
        pos = {lv: i for i, lv in enumerate(levels)}
        rng = np.random.default_rng(0)  # a fixed spread: the page is the same each time
        x = np.array([pos.get(lv, np.nan) for lv in runs[panel.level_column]], float)
        x = x + rng.uniform(-0.12, 0.12, len(x))
    else:
        x = pd.to_numeric(runs[panel.column], errors="coerce").to_numpy(float)
    for ax, m in zip(axs, metrics):
        y = pd.to_numeric(runs.get(m, pd.Series(np.nan, index=runs.index)), errors="coerce").to_numpy(float)
        for s in _status_order(runs["status"].astype(str)):
            sel = status == s
            c, mk = _style(s)
            ax.scatter(x[sel], y[sel], s=16, c=c, marker=mk, alpha=0.8, label=s, linewidths=0.5)
        if _spans_decades(y, page.log_span):
            ax.set_yscale("log")
        if panel.categorical:
            ax.set_xticks(range(len(levels)), levels, fontsize=6, **_slanted(levels, 4))
        elif _spans_decades(x, page.log_span):
            ax.set_xscale("log")
        if not np.isfinite(y).any():
            ax.text(0.5, 0.5, "no finite values", ha="center", va="center", transform=ax.transAxes, fontsize=8)
        ax.set_ylabel(_axis_label(m, page.metrics.get(m, "")), fontsize=7)
        ax.set_xlabel(panel.path, fontsize=7)
        ax.tick_params(labelsize=6)
        _few_ticks(ax, "y" if panel.categorical else "both")
        ax.grid(True, alpha=0.3)
    if len(axs):
        axs[0].legend(fontsize=6, frameon=False)
    return fig


# --- the page -----------------------------------------------------------------------------


def _success_section(page: SummaryPage) -> list[str]:
    rows = []
    for c in page.criteria:
        if c.na:
            rows.append((c.label, "n/a", "n/a", "", c.na))
        elif c.n == 0:
            rows.append((c.label, "0 / 0", "n/a", "n/a", c.rule))
        else:
            ci = f"{_pct(c.low)} to {_pct(c.high)}"
            rows.append((c.label, f"{c.k} / {c.n}", _pct(c.rate), ci, c.rule))
    n_err = page.statuses.get("error", 0)
    note = (
        f"Over the {page.n_simulated} simulated run{'s' if page.n_simulated != 1 else ''}"
        + (f" ({n_err} error row{'s' if n_err != 1 else ''} excluded: see Status)" if n_err else "")
        + f"; {page.confidence:.0%} Wilson score intervals (scipy.stats.binomtest). A missing metric fails."
    )
    header = ("criterion", "runs passing", "rate", f"{page.confidence:.0%} CI", "rule (thresholds)")
    return [
        "<h2>Success</h2>",
        _table(header, rows, num=(1, 2, 3), cls="success"),
        f'<p class="note">{escape(note)}</p>',
    ]


def _status_section(page: SummaryPage) -> list[str]:
    total = sum(page.statuses.values())
    rows = [(s, n, _pct(n / total)) for s, n in page.statuses.items()]
    out = ["<h2>Status</h2>", _table(("status", "runs", "share"), rows, num=(1, 2), cls="status")]
    if len(page.errors):
        out.append(f"<h3>Error rows ({len(page.errors)})</h3>")
        rows = list(page.errors.itertuples(index=False))
        out.append(_table(list(page.errors.columns), rows, cls="errors"))
    return out


def _parameters_section(page: SummaryPage) -> list[str]:
    rows = [
        (
            p.path,
            p.described,
            "text (categorical)" if p.categorical else "numeric",
            "quantile bins" if p.grouping == "bin" else "per value",
        )
        for p in page.parameters
    ]
    return ["<h2>Parameters</h2>", _table(("path", "values", "kind", "sensitivity"), rows, cls="parameters")]


def _metric_views(page: SummaryPage) -> tuple[list[str], list[str]]:
    """``(drawable, empty)``: the metrics with a finite value, and those with none."""
    d = page.distributions
    drawable = [m for m in page.metrics if m in d.index and d.loc[m, "n"] > 0]
    return drawable, [m for m in page.metrics if m not in drawable]


def _distribution_section(page: SummaryPage, drawable: list[str], empty: list[str]) -> list[str]:
    out = ["<h2>Distributions</h2>"]
    if drawable:
        out.append(
            _figure_html(
                distributions_figure(page, drawable),
                "histograms of the metrics",
                "Histograms over the simulated runs, stacked by status; solid line: median, dashed: 95th percentile.",
            )
        )
    rows = []
    for m in page.metrics:
        r = page.distributions.loc[m] if m in page.distributions.index else None
        vals = [_num(r[k]) for k in ("median", "p95", "min", "max")] if r is not None else ["n/a"] * 4
        rows.append((m, page.metrics[m], int(r["n"]) if r is not None else 0, *vals))
    out.append(_table(("metric", "unit", "runs", "median", "95th pct", "min", "max"), rows, num=(2, 3, 4, 5, 6)))
    if empty:
        out.append(f'<p class="note">No finite value in any run: {escape(", ".join(empty))}.</p>')
    return out


def _correlation_section(page: SummaryPage) -> list[str]:
    c, p = page.correlations, page.p_values
    if c.shape[1] == 0:
        return []
    rows = []
    for m in c.index:
        cells = [
            "n/a" if not math.isfinite(c.loc[m, k]) else f"{c.loc[m, k]:+.2f} (p = {p.loc[m, k]:.2g})"
            for k in c.columns
        ]
        rows.append((m, *cells))
    return [
        "<h3>Spearman rank correlations (numeric parameters)</h3>",
        _table(("metric", *c.columns), rows, num=tuple(range(1, c.shape[1] + 1)), cls="correlations"),
        '<p class="note">rho in [-1, 1] over the runs where the metric is finite (scipy.stats.spearmanr); '
        "n/a with fewer than 3 such runs or a constant column.</p>",
    ]


def _sensitivity_section(page: SummaryPage, drawable: list[str]) -> list[str]:
    out = ["<h2>Sensitivity</h2>"]
    for panel in page.parameters:
        out.append(f"<h3>{escape(panel.path)}</h3>")
        if len(panel.success):
            out.append(
                _figure_html(
                    success_figure(panel, page.confidence),
                    f"success rate against {panel.path}",
                    f"Success rate per {'quantile bin' if panel.grouping == 'bin' else 'value'} of {panel.path}, "
                    f"with {page.confidence:.0%} Wilson intervals; n: simulated runs at that level.",
                )
            )
        if drawable:
            out.append(
                _figure_html(
                    scatter_figure(page, panel, drawable),
                    f"metrics against {panel.path}",
                    f"Each simulated run's metrics against {panel.path}; colour and marker by status.",
                )
            )
    return out + _correlation_section(page)


def render_summary(page: SummaryPage) -> str:
    """The page's HTML text (see :func:`write_summary_page`)."""
    from .. import __version__

    out = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        csp_meta(),
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{escape(page.title)}</title>",
        f"<style>{CSS}{_EXTRA_CSS}</style>",
        "</head>",
        "<body>",
        f"<h1>{escape(page.title)}</h1>",
        f'<p class="meta">{escape(" · ".join(page.meta))}; coopmanip {escape(__version__)}.</p>',
    ]
    if not page.statuses:
        out.append(
            '<div class="empty"><p><b>Nothing has run yet</b>: the sweep\'s table '
            "(<code>runs.parquet</code>) holds no row. Run <code>coopmanip sweep FILE --out DIR</code>; "
            "the page is rewritten when it ends.</p></div>"
        )
        out += _parameters_section(page)
    else:
        drawable, empty = _metric_views(page)
        out += _success_section(page)
        out += _status_section(page)
        out += _parameters_section(page)
        if page.n_simulated:
            out += _distribution_section(page, drawable, empty)
            out += _sensitivity_section(page, drawable)
        else:
            out.append('<p class="note">No run was simulated (every row is an error): no distribution to show.</p>')
    if page.notes:
        out += ["<h2>Notes</h2>", '<ul class="notes">', *(f"<li>{escape(n)}</li>" for n in page.notes), "</ul>"]
    out += ["</body>", "</html>", ""]
    return "\n".join(out)


def write_summary_page(path: str | os.PathLike, page: SummaryPage) -> Path:
    """Write the summary page to ``path`` atomically (whole or absent) and return ``path``."""
    text = render_summary(page)
    path = write_html(path, text)
    log.info("wrote %s (%.1f kB)", path, len(text) / 1e3)
    return path
