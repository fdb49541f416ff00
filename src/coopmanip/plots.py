"""Figures of a run (:class:`~coopmanip.results.SimulationResult`), after the paper's
Section "Simulation and Experimental Results".

Every public ``*_figures`` function writes each figure as PNG and PDF to
``outdir`` as ``<prefix>_<name>.png`` / ``.pdf`` and returns the written paths
(PNG then PDF, figure by figure). The matching ``make_*`` functions return the
:class:`matplotlib.figure.Figure` objects (``{name: Figure}``) without writing
anything, for tests and for callers who want to restyle them.

Matplotlib is used without pyplot: figures are plain ``Figure`` objects drawn
by the Agg canvas, so nothing here touches pyplot's global state or the
process's backend. The module logs (``logging``), never prints.

Conventions in the figures:

* agents are numbered as in the results file (``/agents/0`` is "agent 0");
  joints are numbered from 1;
* joint torques are the *commanded* ones (``tau_cmd``, before saturation) by
  default, because "the torques respect the limit" is only a statement about
  the controller when the saturation has not clipped them; pass
  ``torque="tau"`` for the applied ones;
* torque-limit lines (black) are drawn at ``+-torque_limit`` from each agent's
  attributes, one pair per distinct value (gid ``"torque_limit"``); when the
  torques stay below 20 % of the limit the axes are scaled to the torques and
  the off-scale limit is stated in the panel (as the paper does for its
  Fig. adapt_sim_tau);
* PPC funnels are drawn as red lines at ``+-rho`` (gids ``"funnel_upper"`` and
  ``"funnel_lower"``) over a light red band (gid ``"funnel_band"``);
* error figures show agent 0's internals by default (``agent=``): every agent
  computes its own copy of the object's errors, equal up to round-off when the
  sensing is exact;
* long runs are thinned for drawing by keeping each bucket's minimum and
  maximum, so peaks (torque spikes) survive.
"""

from __future__ import annotations

import logging
import os
import uuid
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .results import SimulationResult

__all__ = [
    "adaptive_figures",
    "ppc_figures",
    "earlier_torque_figure",
    "experiment_figures",
    "generic_figures",
    "make_adaptive_figures",
    "make_ppc_figures",
    "make_earlier_torque_figure",
    "make_experiment_figures",
    "make_generic_figures",
    "save_figures",
    "scenario_figures",
    "task_coordinates",
]

log = logging.getLogger(__name__)

_MAX_POINTS = 4000  # per drawn line, after min/max thinning
_DPI = 110
_LIMIT_STYLES = ("--", ":", "-.", (0, (5, 1, 1, 1)))
_FUNNEL_COLOR = "tab:red"
_EARLIER_COLOR = "tab:green"
_MAIN_COLOR = "tab:blue"

_ADAPTIVE_KEYS = ("e_p", "e_zeta", "e_vf")
_PPC_KEYS = ("e_s", "rho_s", "e_v", "rho_v")


# --- task coordinates ----------------------------------------------------------


def task_coordinates(k: int) -> tuple[list[str], list[str], list[str], list[str]]:
    """``(pose names, pose units, velocity names, velocity units)`` of a k-D task.

    k = 6: spatial ``[x, y, z, roll, pitch, yaw]`` with twist ``[v_x, v_y, v_z,
    omega_x, omega_y, omega_z]``; k = 3: the planar ``[x, z, pitch]`` with
    ``[v_x, v_z, omega_y]`` (see :mod:`coopmanip.models.task`). Other sizes get
    generic names and no units.
    """
    if k == 6:
        return (["x", "y", "z", r"\phi", r"\theta", r"\psi"], ["m"] * 3 + ["rad"] * 3,
                ["v_x", "v_y", "v_z", r"\omega_x", r"\omega_y", r"\omega_z"], ["m/s"] * 3 + ["rad/s"] * 3)
    if k == 3:
        return ["x", "z", r"\theta"], ["m", "m", "rad"], ["v_x", "v_z", r"\omega_y"], ["m/s", "m/s", "rad/s"]
    return [f"c_{j}" for j in range(k)], ["-"] * k, [f"c_{j}" for j in range(k)], ["-"] * k


def _units_label(units: Sequence[str]) -> str:
    u = list(dict.fromkeys(units))
    return " | ".join(u)


# --- small helpers --------------------------------------------------------------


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


def _inset_late(ax, t: np.ndarray, series: Sequence[tuple[np.ndarray, dict]], frac: float = 0.25,
                n_avoid: int | None = None):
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


def _ctrl(result: SimulationResult, agent: int, keys: Sequence[str]) -> dict[str, np.ndarray]:
    if not (0 <= agent < result.n_agents):
        raise ValueError(f"agent {agent} not in the result ({result.n_agents} agents)")
    c = result.agents[agent].controller
    missing = [k for k in keys if k not in c]
    if missing:
        raise ValueError(f"agent {agent}: controller internals {missing} not in the result "
                         f"(has {sorted(c)}); is this the right controller?")
    n = len(result.time)
    return {k: np.asarray(c[k], dtype=float)[:n] for k in c}


def _has(result: SimulationResult, keys: Sequence[str]) -> int | None:
    """Index of the first agent whose controller logged all ``keys``, else None."""
    for i, a in enumerate(result.agents):
        if all(k in a.controller for k in keys):
            return i
    return None


def _limits(result: SimulationResult, i: int, n: int) -> np.ndarray | None:
    lim = result.agents[i].attrs.get("torque_limit")
    if lim is None:
        return None
    lim = np.abs(np.asarray(lim, dtype=float)) * np.ones(n)
    return lim if np.all(np.isfinite(lim)) else None


def _torque_panel(ax, t, tau, limit: np.ndarray | None, title: str, label: str, include_limits: bool,
                  step: bool = False) -> None:
    """Joint torques of one agent, with limit lines at ``+-limit`` grouped by value.

    ``include_limits``: scale the axes to show the limit lines; else scale to
    the torques and say that the limit is off scale (the lines are still drawn).
    """
    n = tau.shape[1]
    kw = {"drawstyle": "steps-post", "marker": "."} if step else {}
    _lines(ax, t, tau, [f"joint {j + 1}" for j in range(n)], lw=1.0, **kw)
    rng = _finite_range(np.abs(tau))
    peak = rng[1] if rng else 0.0
    notes = [f"max $|{label}|$ = {peak:.3g} N m"]
    if limit is not None:
        groups: dict[float, list[int]] = {}
        for j, v in enumerate(limit):
            groups.setdefault(float(v), []).append(j + 1)
        several = len(groups) > 1
        off = "" if include_limits else ", off scale"
        for g, (v, joints) in enumerate(sorted(groups.items(), reverse=True)):
            ls = _LIMIT_STYLES[g % len(_LIMIT_STYLES)]
            which = (f" joint{'s' if len(joints) > 1 else ''} {', '.join(map(str, joints))}" if several else "")
            name = f"limit $\\pm${v:g} N m" + (f" ({which.strip()}{off})" if several or off else "")
            ax.axhline(v, color="k", ls=ls, lw=1.0, label=name, gid="torque_limit")
            ax.axhline(-v, color="k", ls=ls, lw=1.0, gid="torque_limit")
        over = np.abs(tau) > limit[None, :] * (1 + 1e-9)
        if np.any(over):
            notes.append(f"above the limit in {int(over.any(axis=1).sum())} of {len(t)} samples")
        lmax = float(limit.max())
        top = 1.1 * max(lmax, peak) if include_limits else 1.15 * peak
        if not include_limits:
            notes.append(f"limit $\\pm${lmax:g} N m off scale")
        if top > 0:
            ax.set_ylim(-top, top)
    ax.set_title(f"{title}\n{'; '.join(notes)}", fontsize=9)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel(f"${label}$ [N m]")
    ax.grid(True, alpha=0.3)
    _legend_right(ax)


def _torque_figure(result: SimulationResult, title: str, torque: str = "tau_cmd", t_max: float | None = None,
                   step: bool = False) -> Figure:
    if torque not in ("tau_cmd", "tau"):
        raise ValueError(f"torque must be 'tau_cmd' or 'tau', got {torque!r}")
    N = result.n_agents
    ncols = 2 if N > 1 else 1
    nrows = int(np.ceil(N / ncols))
    fig, axs = _figure(nrows, ncols, (12, 3.0 * nrows + 0.6), title)
    t = np.asarray(result.time, dtype=float)
    m = np.ones(len(t), bool) if t_max is None else t <= t_max + 1e-12
    taus = [np.asarray(getattr(a, torque), dtype=float)[: len(t)][m] for a in result.agents]
    lims = [_limits(result, i, taus[i].shape[1]) for i in range(N)]
    # One scale decision for the whole figure: show the limits when some agent uses >= 20 % of its limit.
    use = [(_finite_range(np.abs(tau)) or (0.0, 0.0))[1] / float(lim.max())
           for tau, lim in zip(taus, lims) if lim is not None and lim.max() > 0]
    include = t_max is not None or not use or max(use) >= 0.2
    for i in range(nrows * ncols):
        ax = axs.flat[i]
        if i >= N:
            ax.set_visible(False)
            continue
        kind, sym = ("commanded", rf"\tau_{{cmd,{i}}}") if torque == "tau_cmd" else ("applied", rf"\tau_{{{i}}}")
        _torque_panel(ax, t[m], taus[i], lims[i], f"agent {i}: {kind} joint torques", sym, include, step=step)
        if t_max is not None:
            t0 = float(t[m][0]) if m.any() else 0.0
            pad = 0.03 * (t_max - t0)
            ax.set_xlim(t0 - pad, t_max + pad)
    return fig


def _event_lines(ax, result: SimulationResult) -> None:
    seen = set()
    for e in result.events:
        if np.isfinite(e.time):
            ax.axvline(e.time, color="0.4", lw=0.8, ls=":", gid="event",
                       label=None if e.kind in seen else f"event: {e.kind}")
            seen.add(e.kind)


def _status_note(result: SimulationResult) -> str:
    s = f"status: {result.status}"
    if result.events:
        s += f"; {len(result.events)} event(s), first: {result.events[0].kind} at t = {result.events[0].time:.4g} s"
    return s


# --- saving ------------------------------------------------------------------------


def _atomic_savefig(fig: Figure, path: Path, fmt: str, dpi: int) -> None:
    """Save to a hidden temporary name beside ``path``, then rename (a reader never sees half a file).

    The temporary file is created by matplotlib with the usual mode (umask applies).
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        meta = {"Creator": "coopmanip"} if fmt == "pdf" else {"Software": "coopmanip"}
        fig.savefig(tmp, format=fmt, dpi=dpi, metadata=meta)
        os.replace(tmp, path)
    except BaseException:
        if tmp.exists():
            tmp.unlink()
        raise


def save_figures(figures: Mapping[str, Figure], outdir: str | os.PathLike, prefix: str = "",
                 formats: Sequence[str] = ("png", "pdf"), dpi: int = _DPI) -> list[Path]:
    """Write each figure as ``<outdir>/<prefix>_<name>.<fmt>`` (atomically); return the paths."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    out: list[Path] = []
    for name, fig in figures.items():
        stem = f"{prefix}_{name}" if prefix else name
        for fmt in formats:
            p = outdir / f"{stem}.{fmt}"
            _atomic_savefig(fig, p, fmt, dpi)
            log.info("wrote %s", p)
            out.append(p)
    return out


# --- adaptive controller ---------------------------------------------------------------


def _check_true_params(tp: Mapping[str, Any] | None, N: int) -> dict[str, Any]:
    if tp is None:
        return {}
    unknown = set(tp) - {"theta_i", "theta_O", "dbar_i", "dbar_O"}
    if unknown:
        raise ValueError(f"true_params: unknown keys {sorted(unknown)} "
                         "(expected theta_i, theta_O, dbar_i, dbar_O)")
    out = dict(tp)
    for key in ("theta_i", "dbar_i"):
        if key in out and out[key] is not None:
            v = out[key]
            if np.ndim(v) == 0 and key == "dbar_i":
                v = [v] * N
            if len(v) != N:
                raise ValueError(f"true_params[{key!r}]: one entry per agent ({N}), got {len(v)}")
            out[key] = [np.asarray(x, dtype=float) for x in v]
    return out


def _error_norm(est: np.ndarray, true) -> np.ndarray:
    if true is None:
        return np.linalg.norm(est, axis=1)
    true = np.asarray(true, dtype=float)
    if true.ndim == 0:
        true = np.full(est.shape[1], float(true))
    if true.shape != est.shape[1:]:
        raise ValueError(f"true parameter of shape {true.shape} for estimates of width {est.shape[1]}")
    return np.linalg.norm(est - true[None, :], axis=1)


def _adaptive_error_figure(result: SimulationResult, agent: int, planar_view: bool, title: str) -> Figure:
    c = _ctrl(result, agent, _ADAPTIVE_KEYS)
    t = np.asarray(result.time, dtype=float)
    e_p, e_z, e_vf = c["e_p"], c["e_zeta"], c["e_vf"]
    k = e_vf.shape[1]
    _, _, vnames, vunits = task_coordinates(k)
    planar = planar_view and k == 3
    colors = [f"C{j}" for j in range(10)]
    panels = []  # (title, ylabel, [(values, kwargs)])

    comps = [0, 2] if planar else [0, 1, 2]
    panels.append(("(a) position errors $e_p(t)$", r"$e_p$ [m]",
                   [(e_p[:, j], {"color": colors[n], "label": f"$e_{{p,{'xyz'[j]}}}$"}) for n, j in enumerate(comps)]))
    panels.append((r"(b) quaternion error $e_\varphi(t)$ (scalar part, target 1)", r"$e_\varphi$ [-]",
                   [(e_z[:, 0], {"color": colors[0], "label": r"$e_\varphi$"})]))
    if planar:
        panels.append((r"(b) quaternion error $e_\varepsilon(t)$ (vector part, target 0)", r"$e_\varepsilon$ [-]",
                       [(e_z[:, 2], {"color": colors[1], "label": r"$e_{\varepsilon,y}$"})]))
    else:
        panels.append((r"(b) quaternion error $\|e_\varepsilon(t)\|$ (vector part, target 0)",
                       r"$\|e_\varepsilon\|$ [-]",
                       [(np.linalg.norm(e_z[:, 1:], axis=1), {"color": colors[1], "label": r"$\|e_\varepsilon\|$"})]))
    panels.append(("(c) velocity errors $e_{v_f}(t)$", f"$e_{{v_f}}$ [{_units_label(vunits)}]",
                   [(e_vf[:, j], {"color": colors[j % 10], "label": f"$e_{{v_f,{vnames[j]}}}$ [{vunits[j]}]"})
                    for j in range(k)]))

    fig, axs = _figure(len(panels), 1, (10, 2.5 * len(panels) + 0.6), title)
    for ax, (ttl, ylab, ser) in zip(axs[:, 0], panels):
        for y, kw in ser:
            _lines(ax, t, y, [kw["label"]], color=kw["color"], lw=1.2)
        ax.set_title(ttl, fontsize=9)
        ax.set_ylabel(ylab)
        ax.set_xlabel("time t [s]")
        ax.grid(True, alpha=0.3)
        _legend_right(ax)
        _inset_late(ax, t, ser)
    return fig


def _adaptation_figure(result: SimulationResult, true_params: Mapping[str, Any] | None, title: str,
                       split_object: bool) -> Figure:
    N = result.n_agents
    tp = _check_true_params(true_params, N)
    t = np.asarray(result.time, dtype=float)
    idx = [i for i in range(N) if all(k in result.agents[i].controller for k in ("theta_hat", "theta_O_hat"))]
    if not idx:
        raise ValueError("no agent logged the adaptive estimates theta_hat / theta_O_hat")
    ctrls = {i: _ctrl(result, i, ("theta_hat", "theta_O_hat")) for i in idx}
    has_d = any(ctrls[i].get("d_hat", np.zeros((len(t), 0))).shape[1] > 0 for i in idx)
    panels = (["theta_i", "theta_O"] if split_object else ["theta"]) + (["d"] if has_d else [])
    fig, axs = _figure(1, len(panels), (6.2 * len(panels), 4.2), title)
    colors = [f"C{j}" for j in range(10)]
    truth = "theta_i" in tp or "theta_O" in tp

    def mode(key):
        return "error" if tp.get(key) is not None else "estimate"

    for p, ax in zip(panels, axs[0]):
        if p in ("theta", "theta_i"):
            for i in idx:
                true = tp["theta_i"][i] if tp.get("theta_i") is not None else None
                lab = (rf"$\|\hat\vartheta_{i} - \vartheta_{i}\|$" if true is not None else rf"$\|\hat\vartheta_{i}\|$")
                _lines(ax, t, _error_norm(ctrls[i]["theta_hat"], true), [lab], color=colors[i % 10], lw=1.2)
        if p in ("theta", "theta_O"):
            for i in idx:
                true = tp.get("theta_O")
                lab = (rf"$\|\hat\vartheta_O - \vartheta_O\|$ (agent {i})" if true is not None
                       else rf"$\|\hat\vartheta_O\|$ (agent {i})")
                _lines(ax, t, _error_norm(ctrls[i]["theta_O_hat"], true), [lab], color=colors[i % 10], lw=1.0,
                       ls="--" if p == "theta" else "-")
        if p == "d":
            for i in idx:
                d_i = ctrls[i].get("d_hat")
                if d_i is not None and d_i.shape[1] > 0:
                    true = tp["dbar_i"][i] if tp.get("dbar_i") is not None else None
                    lab = rf"$\|\hat d_{i} - \bar d_{i}\|$" if true is not None else rf"$\|\hat d_{i}\|$"
                    _lines(ax, t, _error_norm(d_i, true), [lab], color=colors[i % 10], lw=1.2)
                d_O = ctrls[i].get("d_O_hat")
                if d_O is not None and d_O.shape[1] > 0:
                    true = tp.get("dbar_O")
                    lab = (rf"$\|\hat d_O - \bar d_O\|$ (agent {i})" if true is not None
                           else rf"$\|\hat d_O\|$ (agent {i})")
                    _lines(ax, t, _error_norm(d_O, true), [lab], color=colors[i % 10], lw=1.0, ls="--")
        what = {"theta": r"$\vartheta_i$, $\vartheta_O$", "theta_i": r"$\vartheta_i$", "theta_O": r"$\vartheta_O$",
                "d": r"$d_i$, $d_O$"}[p]
        keys = {"theta": ("theta_i", "theta_O"), "theta_i": ("theta_i",), "theta_O": ("theta_O",),
                "d": ("dbar_i", "dbar_O")}[p]
        modes = {mode(k) for k in keys}
        kind = "adaptation error norms" if modes == {"error"} else (
            "estimate norms (true values not given)" if modes == {"estimate"} else "error / estimate norms")
        ax.set_title(f"({'abc'[panels.index(p)]}) {kind}: {what}", fontsize=9)
        ax.set_xlabel("time t [s]")
        ax.set_ylabel(r"norm [SI, mixed units]" if p != "d" else "norm [N | N m per regressor unit]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    if not truth:
        log.debug("adaptation figure without true parameters: plotting the estimates' norms")
    return fig


def make_adaptive_figures(result: SimulationResult, true_params: Mapping[str, Any] | None = None,
                          agent: int = 0, torque: str = "tau_cmd") -> dict[str, Figure]:
    """Figures of the adaptive controller (paper Figs. adapt_sim_errors, adapt_sim_theta_dis_errors,
    adapt_sim_tau): ``{"errors", "adaptation", "torques"}``.

    ``true_params`` (optional) holds the true values the estimates are
    compared with, any key may be left out (its panel then shows the
    estimates' norms)::

        {"theta_i": [theta_0, ..., theta_{N-1}],   # per agent, the arm's inertial parameters
         "theta_O": theta_O,                       # the object's 10 parameters
         "dbar_i":  [dbar_0, ...] or a scalar,     # per agent, the disturbance amplitudes (k or scalar)
         "dbar_O":  dbar_O or a scalar}
    """
    return {
        "errors": _adaptive_error_figure(result, agent, False,
                                         f"Adaptive quaternion control: pose and velocity errors (agent {agent})"),
        "adaptation": _adaptation_figure(result, true_params, "Adaptive quaternion control: adaptation", False),
        "torques": _torque_figure(result, "Adaptive quaternion control: joint torques", torque),
    }


def adaptive_figures(result: SimulationResult, outdir: str | os.PathLike, prefix: str,
                     true_params: Mapping[str, Any] | None = None, agent: int = 0,
                     torque: str = "tau_cmd") -> list[Path]:
    """Write :func:`make_adaptive_figures` as ``<prefix>_{errors,adaptation,torques}.{png,pdf}``."""
    return save_figures(make_adaptive_figures(result, true_params, agent, torque), outdir, prefix)


# --- PPC ---------------------------------------------------------------------------------


def _funnel_panel(ax, t, e, rho, sym: str, unit: str, earlier: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
                  zoom: bool) -> None:
    ax.fill_between(t, -rho, rho, color=_FUNNEL_COLOR, alpha=0.08, lw=0, gid="funnel_band")
    ax.plot(t, rho, color=_FUNNEL_COLOR, lw=1.0, label=r"$\pm\rho$", gid="funnel_upper")
    ax.plot(t, -rho, color=_FUNNEL_COLOR, lw=1.0, gid="funnel_lower")
    ser = [(e, {"color": _MAIN_COLOR, "label": f"${sym}$", "lw": 1.2})]
    _lines(ax, t, e, [f"${sym}$"], color=_MAIN_COLOR, lw=1.2)
    if earlier is not None:
        te, ee, re = earlier
        _lines(ax, te, ee, [f"${sym}$ (earlier PPC)"], color=_EARLIER_COLOR, lw=1.0)
        both = (te >= t[0]) & (te <= t[-1]) if len(t) else np.zeros(len(te), bool)
        same_funnel = bool(both.all()) and len(t) > 1 and np.allclose(np.interp(te, t, rho), re, rtol=1e-3,
                                                                        atol=1e-9)
        if not same_funnel:
            ax.plot(te, re, color=_FUNNEL_COLOR, lw=0.8, ls=":", label=r"$\pm\rho$ (earlier PPC)",
                    gid="funnel_upper_earlier")
            ax.plot(te, -re, color=_FUNNEL_COLOR, lw=0.8, ls=":", gid="funnel_lower_earlier")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel(f"${sym}$ [{unit}]")
    ax.grid(True, alpha=0.3)
    ratio = np.abs(e) / rho
    worst = np.nanmax(ratio) if np.any(np.isfinite(ratio)) else np.nan
    ax.set_title(f"max |e|/$\\rho$ = {worst:.3f}", fontsize=8)
    if zoom:
        ins = _inset_late(ax, t, ser + [(rho, {"color": _FUNNEL_COLOR, "lw": 0.8}),
                                        (-rho, {"color": _FUNNEL_COLOR, "lw": 0.8})], n_avoid=1)
        if ins is not None and earlier is not None:
            te, ee, _ = earlier
            m = te >= ins.get_xlim()[0]
            ins.plot(te[m], ee[m], color=_EARLIER_COLOR, lw=0.8)


def _ppc_funnel_figure(result: SimulationResult, agent: int, which: str, title: str,
                       earlier: SimulationResult | None, zoom: bool) -> Figure:
    e_key, r_key = ("e_s", "rho_s") if which == "s" else ("e_v", "rho_v")
    c = _ctrl(result, agent, (e_key, r_key))
    e, rho = c[e_key], c[r_key]
    k = e.shape[1]
    pnames, punits, vnames, vunits = task_coordinates(k)
    names, units = (pnames, punits) if which == "s" else (vnames, vunits)
    t = np.asarray(result.time, dtype=float)
    ear = None
    if earlier is not None:
        ce = _ctrl(earlier, agent, (e_key, r_key))
        if ce[e_key].shape[1] != k:
            raise ValueError(f"earlier result has {ce[e_key].shape[1]} task coordinates, this one {k}")
        ear = (np.asarray(earlier.time, dtype=float), ce[e_key], ce[r_key])
    ncols = 3 if k % 3 == 0 else k
    nrows = int(np.ceil(k / ncols))
    fig, axs = _figure(nrows, ncols, (13, 3.4 * nrows + 0.8), title)
    for j in range(k):
        ax = axs.flat[j]
        sym = f"e_{{{which},{names[j]}}}"
        _funnel_panel(ax, t, e[:, j], rho[:, j], sym, units[j],
                      None if ear is None else (ear[0], ear[1][:, j], ear[2][:, j]), zoom)
    for j in range(k, nrows * ncols):
        axs.flat[j].set_visible(False)
    handles, labels = [], []
    for ax in axs.flat[:k]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            generic = lab if "$e_" not in lab else ("error (this run)" if "earlier" not in lab else "error (earlier PPC)")
            if generic not in labels:
                handles.append(h)
                labels.append(generic)
    fig.legend(handles, labels, loc="outside lower center", ncols=len(labels), fontsize=8, frameon=False)
    return fig


def make_ppc_figures(result: SimulationResult, earlier: SimulationResult | None = None, agent: int = 0,
                     torque: str = "tau_cmd", zoom: bool = True) -> dict[str, Figure]:
    """Figures of the PPC controller (paper Figs. ppc_pose_errors, ppc_velocity_errors, ppc_tau):
    ``{"pose_errors", "velocity_errors", "torques"}``.

    ``earlier`` (optional): a second result (the earlier PPC, ``g_s = 1``,
    ``g_v = 200``) whose pose and velocity errors are overlaid in green.
    """
    tag = "" if earlier is None else " (blue: this PPC; green: earlier PPC)"
    return {
        "pose_errors": _ppc_funnel_figure(result, agent, "s", f"PPC: pose errors $e_s$ inside $\\pm\\rho_s$ "
                                          f"(agent {agent}){tag}", earlier, zoom),
        "velocity_errors": _ppc_funnel_figure(result, agent, "v", f"PPC: velocity errors $e_v$ inside "
                                              f"$\\pm\\rho_v$ (agent {agent}){tag}", earlier, zoom),
        "torques": _torque_figure(result, "PPC: joint torques", torque),
    }


def ppc_figures(result: SimulationResult, outdir: str | os.PathLike, prefix: str,
                earlier: SimulationResult | None = None, agent: int = 0, torque: str = "tau_cmd") -> list[Path]:
    """Write :func:`make_ppc_figures` as ``<prefix>_{pose_errors,velocity_errors,torques}.{png,pdf}``."""
    return save_figures(make_ppc_figures(result, earlier, agent, torque), outdir, prefix)


def make_earlier_torque_figure(result: SimulationResult, t_max: float = 0.001) -> dict[str, Figure]:
    """Commanded torques of every agent over ``[0, t_max]`` s with the ``+-torque_limit`` lines
    (paper Fig. ppc_tau_comp): ``{"earlier_torques"}``. Drawn as steps (zero-order hold)."""
    if not t_max > 0:
        raise ValueError(f"t_max must be positive, got {t_max}")
    fig = _torque_figure(result, f"Earlier PPC: commanded joint torques for t in [0, {t_max:g}] s", "tau_cmd",
                         t_max=t_max, step=True)
    return {"earlier_torques": fig}


def earlier_torque_figure(result: SimulationResult, outdir: str | os.PathLike, prefix: str,
                          t_max: float = 0.001) -> list[Path]:
    """Write :func:`make_earlier_torque_figure` as ``<prefix>_earlier_torques.{png,pdf}``."""
    return save_figures(make_earlier_torque_figure(result, t_max), outdir, prefix)


# --- the planar experiment ------------------------------------------------------------------


def make_experiment_figures(result: SimulationResult, controller: str, agent: int = 0,
                            true_params: Mapping[str, Any] | None = None,
                            torque: str = "tau_cmd") -> dict[str, Figure]:
    """Figures of the planar experiment (two arms, task ``[x, z, pitch]``).

    ``controller="adaptive"``: ``{"errors", "adaptation", "torques"}`` (paper
    Figs. adapt_quat_errors, adaptive_exp_theta_adaptation_signals,
    adaptive_exp_theta_inputs; position errors x, z, quaternion errors
    ``e_phi``, ``e_eps,y``; arms' and object's estimates in separate panels).
    ``controller="ppc"``: ``{"errors", "torques"}`` (Figs. ppc_exp_theta_errors,
    ppc_exp_theta_inputs: top pose errors, bottom velocity errors, in their
    funnels). Torque limits are each agent's ``torque_limit`` (3 / 1.25 /
    1.25 N m for the WidowX joints).
    """
    if controller == "adaptive":
        return {
            "errors": _adaptive_error_figure(result, agent, True,
                                             f"Experiment, adaptive control: pose and velocity errors (agent {agent})"),
            "adaptation": _adaptation_figure(result, true_params, "Experiment, adaptive control: adaptation signals",
                                             True),
            "torques": _torque_figure(result, "Experiment, adaptive control: joint torques", torque),
        }
    if controller == "ppc":
        c = _ctrl(result, agent, _PPC_KEYS)
        k = c["e_s"].shape[1]
        pnames, punits, vnames, vunits = task_coordinates(k)
        t = np.asarray(result.time, dtype=float)
        fig, axs = _figure(2, k, (4.3 * k, 7.4), f"Experiment, PPC: pose (top) and velocity (bottom) errors "
                           f"in their funnels (agent {agent})")
        for j in range(k):
            _funnel_panel(axs[0, j], t, c["e_s"][:, j], c["rho_s"][:, j], f"e_{{s,{pnames[j]}}}", punits[j], None,
                          False)
            _funnel_panel(axs[1, j], t, c["e_v"][:, j], c["rho_v"][:, j],
                          f"e_{{v,{vnames[j]}}}", vunits[j], None, False)
        h, lab = axs[0, 0].get_legend_handles_labels()
        fig.legend(h, [("error" if "$e_" in x else x) for x in lab], loc="outside lower center", ncols=len(h),
                   fontsize=8, frameon=False)
        return {"errors": fig, "torques": _torque_figure(result, "Experiment, PPC: joint torques", torque)}
    raise ValueError(f"controller must be 'adaptive' or 'ppc', got {controller!r}")


def experiment_figures(result: SimulationResult, outdir: str | os.PathLike, prefix: str, controller: str,
                       agent: int = 0, true_params: Mapping[str, Any] | None = None,
                       torque: str = "tau_cmd") -> list[Path]:
    """Write :func:`make_experiment_figures` as ``<prefix>_<name>.{png,pdf}``."""
    return save_figures(make_experiment_figures(result, controller, agent, true_params, torque), outdir, prefix)


# --- any result -----------------------------------------------------------------------------


def _rotation_angle(q_d: np.ndarray, q_O: np.ndarray) -> np.ndarray:
    """Angle (rad) of ``R_d^T R_O`` from scalar-first unit quaternions (sign-invariant)."""
    dot = np.abs(np.sum(np.asarray(q_d, float) * np.asarray(q_O, float), axis=1))
    return 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))


def make_generic_figures(result: SimulationResult, torque: str = "tau_cmd") -> dict[str, Figure]:
    """Figures for any result: ``{"pose"}`` (object position vs desired, per axis, and the
    orientation error angle) and ``{"torques"}``. Event times are dotted grey lines."""
    t = np.asarray(result.time, dtype=float)
    p, pd = np.asarray(result.object_position, float), np.asarray(result.desired_position, float)
    has_d = bool(np.any(np.isfinite(pd)))
    fig, axs = _figure(4, 1, (10, 10), f"Object pose ({_status_note(result)})")
    for j, name in enumerate("xyz"):
        ax = axs[j, 0]
        _lines(ax, t, p[:, j], [f"$p_{{O,{name}}}$ (object)"], color=_MAIN_COLOR, lw=1.2)
        if has_d:
            _lines(ax, t, pd[:, j], [f"$p_{{d,{name}}}$ (desired)"], color="tab:orange", lw=1.0, ls="--")
        ax.set_ylabel(f"${name}$ [m]")
        rng = _finite_range(p[:, j], pd[:, j])
        if rng is not None and rng[1] - rng[0] < 1e-6:  # a constant coordinate (e.g. y of a planar run)
            mid = 0.5 * (rng[0] + rng[1])
            ax.set_ylim(mid - 1e-3, mid + 1e-3)
    ax = axs[3, 0]
    if has_d and np.any(np.isfinite(result.desired_quat_wxyz)):
        ang = _rotation_angle(result.desired_quat_wxyz, result.object_quat_wxyz)
        _lines(ax, t, ang, [r"angle of $R_d^\top R_O$"], color=_MAIN_COLOR, lw=1.2)
    else:
        ax.text(0.5, 0.5, "no desired trajectory in this result", transform=ax.transAxes, ha="center", va="center")
        ax.plot([], [], label="(no desired orientation)")
    ax.set_ylabel("orientation error [rad]")
    for ax in axs[:, 0]:
        ax.set_xlabel("time t [s]")
        ax.grid(True, alpha=0.3)
        _event_lines(ax, result)
        _legend_right(ax)
    return {"pose": fig, "torques": _torque_figure(result, f"Joint torques ({_status_note(result)})", torque)}


def generic_figures(result: SimulationResult, outdir: str | os.PathLike, prefix: str,
                    torque: str = "tau_cmd") -> list[Path]:
    """Pose and torque figures of any result, plus the controller's own figures when its
    internals are in the result (adaptive: ``e_p, e_zeta, e_vf``; PPC: ``e_s, rho_s, e_v, rho_v``).

    Writes ``<prefix>_pose``, ``<prefix>_torques`` and, for the controllers,
    ``<prefix>_adaptive_*`` or ``<prefix>_ppc_*`` (PNG and PDF); returns the paths.
    """
    out = save_figures(make_generic_figures(result, torque), outdir, prefix)
    i = _has(result, _ADAPTIVE_KEYS)
    if i is not None:
        figs = make_adaptive_figures(result, None, i, torque)
        figs.pop("torques")  # already drawn above
        out += save_figures(figs, outdir, f"{prefix}_adaptive")
    i = _has(result, _PPC_KEYS)
    if i is not None:
        figs = make_ppc_figures(result, None, i, torque)
        figs.pop("torques")
        out += save_figures(figs, outdir, f"{prefix}_ppc")
    return out


# --- a scenario's own figure set ---------------------------------------------------------------


def scenario_figures(result: SimulationResult, scenario: Any, outdir: str | os.PathLike,
                     true_params: Mapping[str, Any] | None = None, prefix: str | None = None) -> list[Path]:
    """The figure set a scenario asks for (``scenario.outputs.figures``), written to ``outdir``.

    ``"auto"`` picks from ``scenario.controller.kind`` (adaptive, ppc, else
    generic); ``"experiment"`` draws :func:`experiment_figures` for the
    scenario's controller; ``"none"`` draws nothing. ``prefix`` defaults to
    ``scenario.name``. ``true_params`` (see :func:`make_adaptive_figures`) is
    used by the adaptive sets. The comparison with another run
    (``outputs.compare_with``) needs both results and is drawn by the caller
    with :func:`ppc_figures` (``earlier=``). When the result lacks the
    internals of the requested set (another controller), the generic set is drawn.
    """
    outputs = getattr(scenario, "outputs", None)
    want = getattr(outputs, "figures", "auto") if outputs is not None else "auto"
    kind = getattr(getattr(scenario, "controller", None), "kind", None)
    prefix = prefix if prefix is not None else str(getattr(scenario, "name", "result"))
    if want == "none":
        return []
    if want == "auto":
        want = kind if kind in ("adaptive", "ppc") else "generic"
    needs = {"adaptive": _ADAPTIVE_KEYS, "ppc": _PPC_KEYS,
             "experiment": _ADAPTIVE_KEYS if kind == "adaptive" else _PPC_KEYS if kind == "ppc" else None}
    if want in needs and (needs[want] is None or _has(result, needs[want]) is None):
        log.warning("%s: figures %r need controller internals the result does not have; drawing the generic set",
                    prefix, want)
        want = "generic"
    if want in ("adaptive", "experiment") and true_params:
        try:
            _adaptation_figure(result, true_params, "", want == "experiment")
        except ValueError as e:  # truth of another shape than the estimates: plot the estimates' norms
            log.warning("%s: true parameters not usable (%s); plotting the estimates' norms", prefix, e)
            true_params = None
    if want == "adaptive":
        return adaptive_figures(result, outdir, prefix, true_params=true_params or None)
    if want == "ppc":
        return ppc_figures(result, outdir, prefix)
    if want == "experiment":
        return experiment_figures(result, outdir, prefix, kind, true_params=true_params or None)
    if want == "generic":
        return generic_figures(result, outdir, prefix)
    raise ValueError(f"outputs.figures {want!r}: expected auto, adaptive, ppc, experiment, generic or none")
