"""Shared figure helpers: Agg figures, min/max thinning, insets, legends, event lines, and saving.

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
maximum, so peaks (torque spikes) survive.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..io.outputs import atomic_write
from ..io.results import SimulationResult

__all__ = ["save_figures"]

log = logging.getLogger(__name__)

_MAX_POINTS = 4000  # per drawn line, after min/max thinning
_DPI = 110
_FUNNEL_COLOR = "tab:red"
_EARLIER_COLOR = "tab:green"
_MAIN_COLOR = "tab:blue"


def _figure(nrows: int, ncols: int, size: tuple[float, float], title: str):
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    axs = fig.subplots(nrows, ncols, squeeze=False)
    fig.suptitle(title, fontsize=11)
    return fig, axs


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


def _lines(ax, t, Y, labels, styles=None, **kw) -> list:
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


def _finite_range(*arrays) -> tuple[float, float] | None:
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


def _inset_late(
    ax, t: np.ndarray, series: Sequence[tuple[np.ndarray, dict]], frac: float = 0.25, n_avoid: int | None = None
):
    """A zoomed inset (gid ``"zoom_inset"``) of the last ``frac`` of the time span.

    ``series``: (values (T,) , plot kwargs) pairs, drawn again in the inset.
    The inset goes in the upper or lower right corner, whichever the late
    values of the first ``n_avoid`` series (all by default) leave free.
    Returns the inset axes, or None when there is nothing to zoom.
    """
    if len(t) < 4 or not np.isfinite(t[-1] - t[0]) or t[-1] <= t[0]:
        return None
    t0 = t[0] + (1.0 - frac) * (t[-1] - t[0])
    m = t >= t0
    if m.sum() < 2:
        return None
    rng = _finite_range(*[np.asarray(y)[m] for y, _ in series])
    if rng is None:
        return None
    # Where do the late data sit in the main axes? Put the inset on the other side.
    ax.relim()
    ax.autoscale_view()
    y0, y1 = ax.get_ylim()
    late = np.concatenate([np.asarray(y, dtype=float)[m] for y, _ in series[:n_avoid]])
    late = late[np.isfinite(late)]
    upper = bool(np.median((late - y0) / (y1 - y0)) < 0.5) if (y1 > y0 and late.size) else True
    box = [0.52, 0.55, 0.45, 0.4] if upper else [0.52, 0.06, 0.45, 0.4]
    ins = ax.inset_axes(box)
    ins.set_gid("zoom_inset")
    for y, kw in series:
        tt, yy = _thin(t[m], np.asarray(y, dtype=float)[m], 1500)
        ins.plot(tt, yy, **{k: v for k, v in kw.items() if k != "label"})
    ins.set_xlim(t[m][0], t[-1])
    ins.set_ylim(*_padded(*rng))
    ins.tick_params(labelsize=7)
    ins.ticklabel_format(axis="y", useOffset=False)
    ins.grid(True, alpha=0.3)
    ins.set_title(f"zoom: t >= {t[m][0]:.3g} s", fontsize=7, pad=2)
    (a0, a1), (b0, b1) = ins.get_xlim(), ins.get_ylim()
    ax.indicate_inset([a0, b0, a1 - a0, b1 - b0], edgecolor="0.5", alpha=0.6)  # the zoomed region, no connectors
    return ins


def _legend_right(ax, **kw):
    return ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8, frameon=False, **kw)


def _event_lines(ax, result: SimulationResult) -> None:
    seen = set()
    for e in result.events:
        if np.isfinite(e.time):
            ax.axvline(
                e.time, color="0.4", lw=0.8, ls=":", gid="event", label=None if e.kind in seen else f"event: {e.kind}"
            )
            seen.add(e.kind)


def _status_note(result: SimulationResult) -> str:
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
    ``style.save_figures`` at call time (one place to intercept all writing).
    """
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    out: list[Path] = []
    for name, fig in figures.items():
        stem = f"{prefix}_{name}" if prefix else name
        for fmt in formats:
            p = outdir / f"{stem}.{fmt}"
            _save_figure(fig, p, fmt, dpi)
            log.info("wrote %s", p)
            out.append(p)
    return out
