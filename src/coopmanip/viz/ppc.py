"""Figures of the PPC controller: funnels, the comparison with the earlier PPC, its first-ms torques.

After the paper's Figs. ppc_pose_errors, ppc_velocity_errors, ppc_tau and
ppc_tau_comp. Funnels are drawn as red lines at ``+-rho`` (gids
``"funnel_upper"`` and ``"funnel_lower"``) over a light red band (gid
``"funnel_band"``); the earlier PPC's errors are overlaid in green.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..io.results import SimulationResult
from . import style
from .data import _ctrl, _result_coordinates
from .style import (
    _EARLIER_COLOR,
    _FUNNEL_COLOR,
    _MAIN_COLOR,
    _figure,
    _inset_late,
    _lines,
)
from .torques import _torque_figure

__all__ = ["earlier_torque_figure", "make_earlier_torque_figure", "make_ppc_figures", "ppc_figures"]


def _funnel_panel(
    ax, t, e, rho, sym: str, unit: str, earlier: tuple[np.ndarray, np.ndarray, np.ndarray] | None, zoom: bool
) -> None:
    ax.fill_between(t, -rho, rho, color=_FUNNEL_COLOR, alpha=0.08, lw=0, gid="funnel_band")
    ax.plot(t, rho, color=_FUNNEL_COLOR, lw=1.0, label=r"$\pm\rho$", gid="funnel_upper")
    ax.plot(t, -rho, color=_FUNNEL_COLOR, lw=1.0, gid="funnel_lower")
    ser = [(e, {"color": _MAIN_COLOR, "label": f"${sym}$", "lw": 1.2})]
    _lines(ax, t, e, [f"${sym}$"], color=_MAIN_COLOR, lw=1.2)
    if earlier is not None:
        te, ee, re = earlier
        _lines(ax, te, ee, [f"${sym}$ (earlier PPC)"], color=_EARLIER_COLOR, lw=1.0)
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
    ax.set_xlabel("time t [s]")
    ax.set_ylabel(f"${sym}$ [{unit}]")
    ax.grid(True, alpha=0.3)
    ratio = np.abs(e) / rho
    worst = np.nanmax(ratio) if np.any(np.isfinite(ratio)) else np.nan
    ax.set_title(f"max |e|/$\\rho$ = {worst:.3f}", fontsize=8)
    if zoom:
        ins = _inset_late(
            ax,
            t,
            ser + [(rho, {"color": _FUNNEL_COLOR, "lw": 0.8}), (-rho, {"color": _FUNNEL_COLOR, "lw": 0.8})],
            n_avoid=1,
        )
        if ins is not None and earlier is not None:
            te, ee, _ = earlier
            m = te >= ins.get_xlim()[0]
            ins.plot(te[m], ee[m], color=_EARLIER_COLOR, lw=0.8)


def _ppc_funnel_figure(
    result: SimulationResult, agent: int, which: str, title: str, earlier: SimulationResult | None, zoom: bool
) -> Figure:
    e_key, r_key = ("e_s", "rho_s") if which == "s" else ("e_v", "rho_v")
    c = _ctrl(result, agent, (e_key, r_key))
    e, rho = c[e_key], c[r_key]
    k = e.shape[1]
    pnames, punits, vnames, vunits = _result_coordinates(result, k)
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
        _funnel_panel(
            ax,
            t,
            e[:, j],
            rho[:, j],
            sym,
            units[j],
            None if ear is None else (ear[0], ear[1][:, j], ear[2][:, j]),
            zoom,
        )
    for j in range(k, nrows * ncols):
        axs.flat[j].set_visible(False)
    handles, labels = [], []
    for ax in axs.flat[:k]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            generic = (
                lab if "$e_" not in lab else ("error (this run)" if "earlier" not in lab else "error (earlier PPC)")
            )
            if generic not in labels:
                handles.append(h)
                labels.append(generic)
    fig.legend(handles, labels, loc="outside lower center", ncols=len(labels), fontsize=8, frameon=False)
    return fig


def make_ppc_figures(
    result: SimulationResult,
    earlier: SimulationResult | None = None,
    agent: int = 0,
    torque: str = "tau_cmd",
    zoom: bool = True,
) -> dict[str, Figure]:
    """Figures of the PPC controller (paper Figs. ppc_pose_errors, ppc_velocity_errors, ppc_tau):
    ``{"pose_errors", "velocity_errors", "torques"}``.

    ``earlier`` (optional): a second result (the earlier PPC, ``g_s = 1``,
    ``g_v = 200``) whose pose and velocity errors are overlaid in green.
    """
    tag = "" if earlier is None else " (blue: this PPC; green: earlier PPC)"
    return {
        "pose_errors": _ppc_funnel_figure(
            result, agent, "s", f"PPC: pose errors $e_s$ inside $\\pm\\rho_s$ (agent {agent}){tag}", earlier, zoom
        ),
        "velocity_errors": _ppc_funnel_figure(
            result, agent, "v", f"PPC: velocity errors $e_v$ inside $\\pm\\rho_v$ (agent {agent}){tag}", earlier, zoom
        ),
        "torques": _torque_figure(result, "PPC: joint torques", torque),
    }


def ppc_figures(
    result: SimulationResult,
    outdir: str | os.PathLike,
    prefix: str,
    earlier: SimulationResult | None = None,
    agent: int = 0,
    torque: str = "tau_cmd",
) -> list[Path]:
    """Write :func:`make_ppc_figures` as ``<prefix>_{pose_errors,velocity_errors,torques}.{png,pdf}``."""
    return style.save_figures(make_ppc_figures(result, earlier, agent, torque), outdir, prefix)


def make_earlier_torque_figure(result: SimulationResult, t_max: float = 0.001) -> dict[str, Figure]:
    """Commanded torques of every agent over ``[0, t_max]`` s with the ``+-torque_limit`` lines
    (paper Fig. ppc_tau_comp): ``{"earlier_torques"}``. Drawn as steps (zero-order hold)."""
    if not t_max > 0:
        raise ValueError(f"t_max must be positive, got {t_max}")
    fig = _torque_figure(
        result, f"Earlier PPC: commanded joint torques for t in [0, {t_max:g}] s", "tau_cmd", t_max=t_max, step=True
    )
    return {"earlier_torques": fig}


def earlier_torque_figure(
    result: SimulationResult, outdir: str | os.PathLike, prefix: str, t_max: float = 0.001
) -> list[Path]:
    """Write :func:`make_earlier_torque_figure` as ``<prefix>_earlier_torques.{png,pdf}``."""
    return style.save_figures(make_earlier_torque_figure(result, t_max), outdir, prefix)
