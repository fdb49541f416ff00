"""Shared figure helpers: Agg figures, min/max thinning, insets, legends, agent line styles, and saving.

Every public ``*_figures`` function of :mod:`coopmanip.viz` writes each
figure as PNG and PDF to ``outdir`` as ``<prefix>_<name>.png`` / ``.pdf``
(through :func:`save_figures`) and returns the written paths (PNG then PDF,
figure by figure). The matching ``make_*`` functions return the
:class:`matplotlib.figure.Figure` objects (``{name: Figure}``) without writing
anything, for tests and for callers who want to restyle them.

Matplotlib is used without pyplot: figures are plain ``Figure`` objects drawn
by the Agg canvas, so nothing in :mod:`coopmanip.viz` touches pyplot's global
state or the process's backend. The package logs (``logging``), never prints.

Long runs are thinned for drawing by keeping each bucket's minimum and
maximum, so peaks (torque spikes) survive. Tick labels never use an additive
offset (``1e-6+9.9999e-1``): values are written out. Zoom insets go in a
corner of their axes that no drawn data point falls in; when no corner is
free, the axes' y range is widened so that the data leave the top free.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib as mpl
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..io.outputs import atomic_write, inside, safe_name
from ..io.results import SimulationResult

__all__ = [
    "agent_legend_handles",
    "agent_style",
    "finite_range",
    "inset_late",
    "legend_right",
    "MAIN_COLOR",
    "new_figure",
    "plot_lines",
    "save_figures",
    "status_note",
]

log = logging.getLogger(__name__)

_MAX_POINTS = 4000  # per drawn line, after min/max thinning
_DPI = 110
_FUNNEL_COLOR = "tab:red"
_EARLIER_COLOR = "tab:green"
MAIN_COLOR = "tab:blue"
_AGENT_STYLES = ("-", "--", ":", "-.", (0, (5, 1, 1, 1)), (0, (1, 3)))
_RC: dict = {"axes.formatter.useoffset": False}
_MARKER_GIDS = ("stop", "failure", "event", "torque_limit", "joint_limit")  # not data: insets may cover them


def new_figure(nrows: int, ncols: int, size: tuple[float, float], title: str):
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    with mpl.rc_context(_RC):  # the axes' tick formatters are made now: no additive offsets
        axs = fig.subplots(nrows, ncols, squeeze=False)
    fig.suptitle(title, fontsize=11)
    return fig, axs


def agent_style(i: int) -> str | tuple:
    """Line style of agent ``i`` when several agents share one axes (agent 0 solid)."""
    return _AGENT_STYLES[i % len(_AGENT_STYLES)]


def agent_legend_handles(agents: Sequence[int]) -> list:
    """Grey proxy lines naming each agent's line style, for legends."""
    from matplotlib.lines import Line2D

    return [Line2D([], [], color="0.3", ls=agent_style(i), lw=1.2, label=f"agent {i}") for i in agents]


def _thin(t: np.ndarray, y: np.ndarray, max_points: int = _MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Keep at most ~max_points samples of one line: each bucket's min and max (peaks survive)."""
    T = len(t)
    if T <= max_points:
        return t, y
    nb = max(1, max_points // 2)
    bs = int(np.ceil(T / nb))
    n_full = T // bs
    head = y[: n_full * bs].reshape(n_full, bs)
    lo = np.where(np.isnan(head), np.inf, head).argmin(axis=1)
    hi = np.where(np.isnan(head), -np.inf, head).argmax(axis=1)
    base = np.arange(n_full) * bs
    idx = np.unique(np.concatenate((base + lo, base + hi, np.arange(n_full * bs, T), [0, T - 1])))
    return t[idx], y[idx]


def plot_lines(ax, t, Y, labels, styles=None, **kw) -> list:
    """One line per column of Y (thinned), labelled; returns the Line2D objects."""
    Y = np.asarray(Y, dtype=float)
    if Y.ndim == 1:
        Y = Y[:, None]
    out = []
    for j in range(Y.shape[1]):
        tt, yy = _thin(t, Y[:, j])
        extra = dict(kw)
        if styles is not None:
            extra.update(styles[j])
        (ln,) = ax.plot(tt, yy, label=labels[j] if labels is not None else None, **extra)
        out.append(ln)
    return out


def finite_range(*arrays) -> tuple[float, float] | None:
    vals = [np.asarray(a, dtype=float).ravel() for a in arrays]
    v = np.concatenate(vals) if vals else np.zeros(0)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    return float(v.min()), float(v.max())


def _padded(lo: float, hi: float, frac: float = 0.08) -> tuple[float, float]:
    span = hi - lo
    if span <= 0:
        span = max(abs(hi), 1e-12)
    return lo - frac * span, hi + frac * span


def inset_late(ax, t: np.ndarray, series: Sequence[tuple[np.ndarray, dict]], frac: float = 0.25):
    """A zoomed inset (gid ``"zoom_inset"``) of the last ``frac`` of the time span.

    ``series``: (values (T,) , plot kwargs) pairs, drawn again in the inset.
    The inset goes in a corner no data point of ``ax`` falls in
    (:func:`_free_corner`, which may widen the y range); draw the event
    markers on ``ax`` first, so that the frozen limits include them.
    Returns the inset axes, or None when there is nothing to zoom.
    """
    if len(t) < 4 or not np.isfinite(t[-1] - t[0]) or t[-1] <= t[0]:
        return None
    t0 = t[0] + (1.0 - frac) * (t[-1] - t[0])
    m = t >= t0
    if m.sum() < 2:
        return None
    rng = finite_range(*[np.asarray(y)[m] for y, _ in series])
    if rng is None:
        return None
    box = _free_corner(ax)
    ins = ax.inset_axes(box)
    ins.set_gid("zoom_inset")
    for y, kw in series:
        tt, yy = _thin(t[m], np.asarray(y, dtype=float)[m], 1500)
        ins.plot(tt, yy, **{k: v for k, v in kw.items() if k != "label"})
    ins.set_xlim(t[m][0], t[-1])
    ins.set_ylim(*_padded(*rng))
    ins.tick_params(labelsize=7)
    ins.ticklabel_format(useOffset=False)
    ins.grid(True, alpha=0.3)
    ins.set_title(f"zoom: t >= {t[m][0]:.3g} s", fontsize=7, pad=2)
    (a0, a1), (b0, b1) = ins.get_xlim(), ins.get_ylim()
    ax.indicate_inset([a0, b0, a1 - a0, b1 - b0], edgecolor="0.5", alpha=0.6)  # the zoomed region, no connectors
    return ins


_CORNERS = ((0.52, 0.55), (0.52, 0.06), (0.06, 0.55), (0.06, 0.06))  # lower-left of each box, axes fraction
_BOX = (0.42, 0.36)  # width, height


def _data_points(ax) -> np.ndarray:
    """(n, 2) axes-fraction coordinates of every data vertex drawn in ``ax`` (lines and filled areas;
    not the event, limit or zoom-indicator lines)."""
    pts = [
        np.column_stack((ln.get_xdata(), ln.get_ydata())) for ln in ax.get_lines() if ln.get_gid() not in _MARKER_GIDS
    ]
    for col in ax.collections:
        pts += [p.vertices for p in col.get_paths()]
    P = np.concatenate([np.asarray(p, dtype=float).reshape(-1, 2) for p in pts]) if pts else np.zeros((0, 2))
    P = P[np.isfinite(P).all(axis=1)]
    return ax.transAxes.inverted().transform(ax.transData.transform(P)) if len(P) else P


def _free_corner(ax) -> list[float]:
    """The inset box ``[x0, y0, w, h]`` (axes fraction) of the first corner holding no data point.

    The axes' limits are frozen first (autoscaled to the data drawn so far).
    With every corner taken, the y range is widened so that all data lie in
    the lower half, and the upper right corner is used.
    """
    ax.relim()
    ax.autoscale_view()
    ax.set_xlim(*ax.get_xlim())
    ax.set_ylim(*ax.get_ylim())
    w, h = _BOX
    pad_x, pad_lo, pad_hi = 0.04, 0.1, 0.1  # room for the inset's tick labels (left, below) and title (above)
    P = _data_points(ax)
    for x0, y0 in _CORNERS:
        inside = (
            (P[:, 0] >= x0 - pad_x)
            & (P[:, 0] <= x0 + w + 0.01)
            & (P[:, 1] >= y0 - pad_lo)
            & (P[:, 1] <= y0 + h + pad_hi)
        )
        if not inside.any():
            return [x0, y0, w, h]
    y_lo, y_hi = ax.get_ylim()
    frac = P[:, 1] if len(P) else np.array([0.0, 1.0])
    d_lo, d_hi = y_lo + frac.min() * (y_hi - y_lo), y_lo + frac.max() * (y_hi - y_lo)
    span = max(d_hi - d_lo, 1e-12 * max(abs(d_hi), 1.0)) / 0.38  # data in [0.04, 0.42] of the new range
    ax.set_ylim(d_lo - 0.04 * span, d_lo + 0.96 * span)
    return [0.55, 0.55, w, h]


def legend_right(ax, **kw):
    return ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8, frameon=False, **kw)


def status_note(result: SimulationResult) -> str:
    s = f"status: {result.status}"
    if result.events:
        s += f"; {len(result.events)} event(s), first: {result.events[0].kind} at t = {result.events[0].time:.4g} s"
    return s


# --- saving ------------------------------------------------------------------------


def _save_figure(fig: Figure, path: Path, fmt: str, dpi: int) -> None:
    """Save one figure through :func:`~coopmanip.io.outputs.atomic_write` (a reader never sees half a file).

    The temporary file is created by matplotlib with the usual mode (umask applies).
    """
    meta = {"Creator": "coopmanip"} if fmt == "pdf" else {"Software": "coopmanip"}
    with atomic_write(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=dpi, metadata=meta)


def save_figures(
    figures: Mapping[str, Figure],
    outdir: str | os.PathLike,
    prefix: str = "",
    formats: Sequence[str] = ("png", "pdf"),
    dpi: int = _DPI,
) -> list[Path]:
    """Write each figure as ``<outdir>/<prefix>_<name>.<fmt>`` (atomically); return the paths.

    The figure families write through this function, looked up as
    ``style.save_figures`` at call time (one place to intercept all writing). The file
    names pass :func:`~coopmanip.io.outputs.safe_name` (a scenario named ``../../x`` writes
    ``x_pose.png`` in ``outdir``, never outside it).
    """
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    out: list[Path] = []
    for name, fig in figures.items():
        stem = safe_name(f"{prefix}_{name}" if prefix else name, "figure", max_bytes=200)
        for k, fmt in enumerate(formats):
            p = inside(outdir, f"{stem}.{fmt}")
            _save_figure(fig, p, fmt, dpi)
            log.info("wrote %s", p)
            out.append(p)
            if k == 0 and fig.get_layout_engine() is not None:
                # The first save laid the figure out; the other formats keep those positions
                # (the constrained-layout solve is a quarter of each save).
                fig.set_layout_engine("none")
    return out
