"""Figures of the PPC controller: funnels, the comparison with the earlier PPC, its first-ms torques.

After the paper's Figs. ppc_pose_errors, ppc_velocity_errors, ppc_tau and
ppc_tau_comp. Funnels are drawn as red lines at ``+-rho`` (gids
``"funnel_upper"`` and ``"funnel_lower"``) over a light red band (gid
``"funnel_band"``); the earlier PPC's errors are overlaid in green.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..io.results import Event, SimulationResult
from . import style
from .data import agent_label, agents_with, controller_internals, result_coordinates
from .markers import TIME_LABEL, mark_axes
from .style import (
    _EARLIER_COLOR,
    _FUNNEL_COLOR,
    MAIN_COLOR,
    agent_style,
    inset_late,
    new_figure,
    plot_lines,
)
from .torques import torque_figure

__all__ = [
    "earlier_torque_figure",
    "figure_legend",
    "funnel_panel",
    "make_earlier_torque_figure",
    "make_ppc_figures",
    "ppc_figures",
]


def funnel_panel(
    ax,
    t,
    e,
    rho,
    sym: str,
    unit: str,
    earlier: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
    zoom: bool,
    others: Sequence[tuple[int, np.ndarray, np.ndarray]] = (),
    events: Sequence[Event] = (),
    agent: int = 0,
) -> None:
    """One coordinate's error ``e`` of ``agent`` in its funnel ``+-rho`` (and the earlier PPC's, green).

    ``others``: ``(agent, e, rho)`` of further agents, drawn in their own line
    styles (their funnel too, dotted, where it differs); ``events``: the
    run's events, marked before the zoom inset is placed.
    """
    ax.fill_between(t, -rho, rho, color=_FUNNEL_COLOR, alpha=0.08, lw=0, gid="funnel_band")
    ax.plot(t, rho, color=_FUNNEL_COLOR, lw=1.0, label=r"$\pm\rho$", gid="funnel_upper")
    ax.plot(t, -rho, color=_FUNNEL_COLOR, lw=1.0, gid="funnel_lower")
    ser = [(e, {"color": MAIN_COLOR, "lw": 1.2, "ls": agent_style(agent)})]
    plot_lines(ax, t, e, [f"${sym}$"], color=MAIN_COLOR, lw=1.2, ls=agent_style(agent), gid=f"agent{agent}")
    ratios = [np.abs(e) / rho]
    for i, e_i, rho_i in others:
        plot_lines(ax, t, e_i, [f"${sym}$ (agent {i})"], color=MAIN_COLOR, lw=1.0, ls=agent_style(i), gid=f"agent{i}")
        ser.append((e_i, {"color": MAIN_COLOR, "lw": 1.0, "ls": agent_style(i)}))
        ratios.append(np.abs(e_i) / rho_i)
        if not np.allclose(rho_i, rho, rtol=1e-9, atol=0.0, equal_nan=True):
            ax.plot(t, rho_i, color=_FUNNEL_COLOR, lw=0.8, ls=":", label=rf"$\pm\rho$ (agent {i})", gid="funnel_other")
            ax.plot(t, -rho_i, color=_FUNNEL_COLOR, lw=0.8, ls=":", gid="funnel_other")
    if earlier is not None:
        te, ee, re = earlier
        plot_lines(ax, te, ee, [f"${sym}$ (earlier PPC)"], color=_EARLIER_COLOR, lw=1.0, gid="earlier")
        both = (te >= t[0]) & (te <= t[-1]) if len(t) else np.zeros(len(te), bool)
        same_funnel = bool(both.all()) and len(t) > 1 and np.allclose(np.interp(te, t, rho), re, rtol=1e-3, atol=1e-9)
        if not same_funnel:
            ax.plot(
                te,
                re,
                color=_FUNNEL_COLOR,
                lw=0.8,
                ls=":",
                label=r"$\pm\rho$ (earlier PPC)",
                gid="funnel_upper_earlier",
            )
            ax.plot(te, -re, color=_FUNNEL_COLOR, lw=0.8, ls=":", gid="funnel_lower_earlier")
    ax.set_xlabel(TIME_LABEL)
    ax.set_ylabel(f"${sym}$ [{unit}]")
    ax.grid(True, alpha=0.3)
    ratio = np.concatenate(ratios)
    worst = np.nanmax(ratio) if np.any(np.isfinite(ratio)) else np.nan
    ax.set_title(f"max |e|/$\\rho$ = {worst:.3f}" + (" (all agents)" if others else ""), fontsize=8)
    mark_axes(ax, events)
    if zoom:
        ins = inset_late(
            ax, t, ser + [(rho, {"color": _FUNNEL_COLOR, "lw": 0.8}), (-rho, {"color": _FUNNEL_COLOR, "lw": 0.8})]
        )
        if ins is not None and earlier is not None:
            te, ee, _ = earlier
            m = te >= ins.get_xlim()[0]
            ins.plot(te[m], ee[m], color=_EARLIER_COLOR, lw=0.8)


def _generic_label(lab: str, several: bool) -> str:
    """A panel's line label for the figure legend: the coordinate dropped."""
    if "$e_" not in lab:
        return lab
    if "earlier" in lab:
        return "error (earlier PPC)"
    m = re.search(r"\(agent (\d+)\)", lab)
    if m:
        return f"error, agent {m.group(1)}"
    return "error, agent 0" if several else "error (this run)"


def figure_legend(fig: Figure, axes, several: bool) -> None:
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            generic = _generic_label(lab, several)
            if generic not in labels:
                handles.append(h)
                labels.append(generic)
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 6), fontsize=8, frameon=False)


def _ppc_funnel_figure(
    result: SimulationResult, agent: int | None, which: str, title: str, earlier: SimulationResult | None, zoom: bool
) -> Figure:
    e_key, r_key = ("e_s", "rho_s") if which == "s" else ("e_v", "rho_v")
    agents = agents_with(result, agent, (e_key, r_key))
    cs = {i: controller_internals(result, i, (e_key, r_key)) for i in agents}
    a0 = agents[0]
    e, rho = cs[a0][e_key], cs[a0][r_key]
    k = e.shape[1]
    pnames, punits, vnames, vunits = result_coordinates(result, k)
    names, units = (pnames, punits) if which == "s" else (vnames, vunits)
    t = np.asarray(result.time, dtype=float)
    ear = None
    if earlier is not None:
        ce = controller_internals(earlier, a0, (e_key, r_key))
        if ce[e_key].shape[1] != k:
            raise ValueError(f"earlier result has {ce[e_key].shape[1]} task coordinates, this one {k}")
        ear = (np.asarray(earlier.time, dtype=float), ce[e_key], ce[r_key])
    ncols = 3 if k % 3 == 0 else k
    nrows = int(np.ceil(k / ncols))
    fig, axs = new_figure(nrows, ncols, (13, 3.4 * nrows + 0.8), title)
    for j in range(k):
        ax = axs.flat[j]
        sym = f"e_{{{which},{names[j]}}}"
        funnel_panel(
            ax,
            t,
            e[:, j],
            rho[:, j],
            sym,
            units[j],
            None if ear is None else (ear[0], ear[1][:, j], ear[2][:, j]),
            zoom,
            others=[(i, cs[i][e_key][:, j], cs[i][r_key][:, j]) for i in agents[1:]],
            events=result.events,
            agent=a0,
        )
    for j in range(k, nrows * ncols):
        axs.flat[j].set_visible(False)
    figure_legend(fig, axs.flat[:k], len(agents) > 1)
    return fig


def make_ppc_figures(
    result: SimulationResult,
    earlier: SimulationResult | None = None,
    agent: int | None = None,
    torque: str = "tau_cmd",
    zoom: bool = True,
) -> dict[str, Figure]:
    """Figures of the PPC controller (paper Figs. ppc_pose_errors, ppc_velocity_errors, ppc_tau):
    ``{"pose_errors", "velocity_errors", "torques"}``.

    ``earlier`` (optional): a second result (the earlier PPC, ``g_s = 1``,
    ``g_v = 200``) whose pose and velocity errors (of the first agent drawn)
    are overlaid in green. ``agent``: that agent only; ``None`` (default):
    every agent, one line style each.
    """
    tag = "" if earlier is None else " (blue: this PPC; green: earlier PPC)"
    return {
        "pose_errors": _ppc_funnel_figure(
            result,
            agent,
            "s",
            f"PPC: pose errors $e_s$ inside $\\pm\\rho_s$ ({agent_label(agent)}){tag}",
            earlier,
            zoom,
        ),
        "velocity_errors": _ppc_funnel_figure(
            result,
            agent,
            "v",
            f"PPC: velocity errors $e_v$ inside $\\pm\\rho_v$ ({agent_label(agent)}){tag}",
            earlier,
            zoom,
        ),
        "torques": torque_figure(result, "PPC: joint torques", torque),
    }


def ppc_figures(
    result: SimulationResult,
    outdir: str | os.PathLike,
    prefix: str,
    earlier: SimulationResult | None = None,
    agent: int | None = None,
    torque: str = "tau_cmd",
) -> list[Path]:
    """Write :func:`make_ppc_figures` as ``<prefix>_{pose_errors,velocity_errors,torques}.{png,pdf}``."""
    return style.save_figures(make_ppc_figures(result, earlier, agent, torque), outdir, prefix)


def make_earlier_torque_figure(result: SimulationResult, t_max: float = 0.001) -> dict[str, Figure]:
    """Commanded torques of every agent over ``[0, t_max]`` s with the ``+-torque_limit`` lines
    (paper Fig. ppc_tau_comp): ``{"earlier_torques"}``. Drawn as steps (zero-order hold)."""
    if not t_max > 0:
        raise ValueError(f"t_max must be positive, got {t_max}")
    fig = torque_figure(
        result, f"Earlier PPC: commanded joint torques for t in [0, {t_max:g}] s", "tau_cmd", t_max=t_max, step=True
    )
    return {"earlier_torques": fig}


def earlier_torque_figure(
    result: SimulationResult, outdir: str | os.PathLike, prefix: str, t_max: float = 0.001
) -> list[Path]:
    """Write :func:`make_earlier_torque_figure` as ``<prefix>_earlier_torques.{png,pdf}``."""
    return style.save_figures(make_earlier_torque_figure(result, t_max), outdir, prefix)
