"""Figures of the adaptive controller: pose and velocity errors, adaptation signals, joint torques.

After the paper's Section "Simulation and Experimental Results" (Figs.
adapt_sim_errors, adapt_sim_theta_dis_errors, adapt_sim_tau). The error and
adaptation figure builders are also used by :mod:`coopmanip.viz.experiment`.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ..io.results import SimulationResult
from . import style
from .data import ADAPTIVE_KEYS, agent_label, agents_with, controller_internals, result_coordinates, units_label
from .markers import TIME_LABEL, mark_axes, mark_figure
from .style import agent_legend_handles, agent_style, inset_late, legend_right, new_figure, plot_lines
from .torques import torque_figure

__all__ = [
    "adaptation_figure",
    "adaptive_error_figure",
    "adaptive_figures",
    "make_adaptive_figures",
]

log = logging.getLogger(__name__)


def _check_true_params(tp: Mapping[str, Any] | None, N: int) -> dict[str, Any]:
    if tp is None:
        return {}
    unknown = set(tp) - {"theta_i", "theta_O", "dbar_i", "dbar_O"}
    if unknown:
        raise ValueError(f"true_params: unknown keys {sorted(unknown)} (expected theta_i, theta_O, dbar_i, dbar_O)")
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


def _column(key: str, j: int) -> Callable[[dict], np.ndarray]:
    """Column ``j`` of internal ``key`` of one agent's internals."""
    return lambda c: c[key][:, j]


def adaptive_error_figure(result: SimulationResult, agent: int | None, title: str) -> Figure:
    """Pose and velocity errors of ``agent``, or of every agent (``None``: one line style per agent).
    A planar task (3 coordinates ``x, z, pitch``) shows ``e_p`` along x and z and the quaternion's y
    part: the components it moves (the others stay 0)."""
    agents = agents_with(result, agent, ADAPTIVE_KEYS)
    ctrls = {i: controller_internals(result, i, ADAPTIVE_KEYS) for i in agents}
    t = np.asarray(result.time, dtype=float)
    k = ctrls[agents[0]]["e_vf"].shape[1]
    pnames, _, vnames, vunits = result_coordinates(result, k)
    planar = pnames == ["x", "z", r"\theta"]
    colors = [f"C{j}" for j in range(10)]
    comps = [0, 2] if planar else [0, 1, 2]
    eps_label = r"$e_{\varepsilon,y}$" if planar else r"$\|e_\varepsilon\|$"

    def eps(c):
        return c["e_zeta"][:, 2] if planar else np.linalg.norm(c["e_zeta"][:, 1:], axis=1)

    # (title, ylabel, [(label, color, values of one agent's internals)])
    panels: list[tuple[str, str, list[tuple[str, str, Callable[[dict], np.ndarray]]]]] = [
        (
            "(a) position errors $e_p(t)$",
            r"$e_p$ [m]",
            [(f"$e_{{p,{'xyz'[j]}}}$", colors[n], _column("e_p", j)) for n, j in enumerate(comps)],
        ),
        (
            r"(b) quaternion error $e_\varphi(t)$ (scalar part, target 1)",
            r"$e_\varphi$ [-]",
            [(r"$e_\varphi$", colors[0], _column("e_zeta", 0))],
        ),
        (
            (r"(c) quaternion error $e_\varepsilon(t)$" if planar else r"(c) quaternion error $\|e_\varepsilon(t)\|$")
            + " (vector part, target 0)",
            r"$e_\varepsilon$ [-]" if planar else r"$\|e_\varepsilon\|$ [-]",
            [(eps_label, colors[1], eps)],
        ),
        (
            "(d) velocity errors $e_{v_f}(t)$",
            f"$e_{{v_f}}$ [{units_label(vunits)}]",
            [(f"$e_{{v_f,{vnames[j]}}}$ [{vunits[j]}]", colors[j % 10], _column("e_vf", j)) for j in range(k)],
        ),
    ]
    fig, axs = new_figure(len(panels), 1, (10, 2.5 * len(panels) + 0.6), title)
    for ax, (ttl, ylab, comps_) in zip(axs[:, 0], panels):
        ser = []
        for label, color, get in comps_:
            for i in agents:
                y = get(ctrls[i])
                lab = label if i == agents[0] else f"{label} (agent {i})"
                kw = {"color": color, "ls": agent_style(i), "label": lab}
                plot_lines(ax, t, y, [lab], color=color, ls=agent_style(i), lw=1.2, gid=f"agent{i}")
                ser.append((y, kw))
        ax.set_title(ttl, fontsize=9)
        ax.set_ylabel(ylab)
        ax.set_xlabel(TIME_LABEL)
        ax.grid(True, alpha=0.3)
        handles = [ln for ln in ax.get_lines() if ln.get_gid() == f"agent{agents[0]}"]
        if len(agents) > 1:
            handles += agent_legend_handles(agents)
        legend_right(ax, handles=handles)
        mark_axes(ax, result.events)
        inset_late(ax, t, ser)
    return fig


_PANEL_WHAT = {
    "theta": r"$\vartheta_i$, $\vartheta_O$",
    "theta_i": r"$\vartheta_i$",
    "theta_O": r"$\vartheta_O$",
    "d": r"$d_i$, $d_O$",
}
_PANEL_TRUTH = {
    "theta": ("theta_i", "theta_O"),
    "theta_i": ("theta_i",),
    "theta_O": ("theta_O",),
    "d": ("dbar_i", "dbar_O"),
}


def _panel_kind(p: str, tp: Mapping[str, Any]) -> str:
    """Errors where the true values are given, estimates where not, or both."""
    modes = {"error" if tp.get(k) is not None else "estimate" for k in _PANEL_TRUTH[p]}
    if modes == {"error"}:
        return "adaptation error norms"
    return "estimate norms (true values not given)" if modes == {"estimate"} else "error / estimate norms"


def _agent_param_lines(ax, p: str, part: str, t, i: int, ctrl: Mapping[str, np.ndarray], tp: Mapping[str, Any]) -> None:
    """Agent ``i``'s line of panel ``p`` for ``part`` (``"theta_i"``: its arm, ``"theta_O"``: the
    object, dashed when beside the arms' in one panel)."""
    color = f"C{i % 10}"
    if part == "theta_i" and p in ("theta", "theta_i"):
        true = tp["theta_i"][i] if tp.get("theta_i") is not None else None
        lab = rf"$\|\hat\vartheta_{i} - \vartheta_{i}\|$" if true is not None else rf"$\|\hat\vartheta_{i}\|$"
        plot_lines(ax, t, _error_norm(ctrl["theta_hat"], true), [lab], color=color, lw=1.2, gid=f"agent{i}")
    if part == "theta_O" and p in ("theta", "theta_O"):
        true = tp.get("theta_O")
        lab = (
            rf"$\|\hat\vartheta_O - \vartheta_O\|$ (agent {i})"
            if true is not None
            else rf"$\|\hat\vartheta_O\|$ (agent {i})"
        )
        ls = "--" if p == "theta" else "-"
        plot_lines(ax, t, _error_norm(ctrl["theta_O_hat"], true), [lab], color=color, lw=1.0, ls=ls, gid=f"agent{i}")


def _agent_disturbance_lines(ax, t, i: int, ctrl: Mapping[str, np.ndarray], tp: Mapping[str, Any]) -> None:
    """Agent ``i``'s disturbance-bound lines: its own ``d_i`` and its estimate of ``d_O`` (dashed)."""
    color = f"C{i % 10}"
    d_i = ctrl.get("d_hat")
    if d_i is not None and d_i.shape[1] > 0:
        true = tp["dbar_i"][i] if tp.get("dbar_i") is not None else None
        lab = rf"$\|\hat d_{i} - \bar d_{i}\|$" if true is not None else rf"$\|\hat d_{i}\|$"
        plot_lines(ax, t, _error_norm(d_i, true), [lab], color=color, lw=1.2, gid=f"agent{i}")
    d_O = ctrl.get("d_O_hat")
    if d_O is not None and d_O.shape[1] > 0:
        true = tp.get("dbar_O")
        lab = rf"$\|\hat d_O - \bar d_O\|$ (agent {i})" if true is not None else rf"$\|\hat d_O\|$ (agent {i})"
        plot_lines(ax, t, _error_norm(d_O, true), [lab], color=color, lw=1.0, ls="--", gid=f"agent{i}")


def adaptation_figure(
    result: SimulationResult, true_params: Mapping[str, Any] | None, title: str, split_object: bool
) -> Figure:
    N = result.n_agents
    tp = _check_true_params(true_params, N)
    t = np.asarray(result.time, dtype=float)
    idx = [i for i in range(N) if all(k in result.agents[i].controller for k in ("theta_hat", "theta_O_hat"))]
    if not idx:
        raise ValueError("no agent logged the adaptive estimates theta_hat / theta_O_hat")
    ctrls = {i: controller_internals(result, i, ("theta_hat", "theta_O_hat")) for i in idx}
    has_d = any(ctrls[i].get("d_hat", np.zeros((len(t), 0))).shape[1] > 0 for i in idx)
    panels = (["theta_i", "theta_O"] if split_object else ["theta"]) + (["d"] if has_d else [])
    fig, axs = new_figure(1, len(panels), (6.2 * len(panels), 4.2), title)
    for p, ax in zip(panels, axs[0]):
        for part in ("d",) if p == "d" else ("theta_i", "theta_O"):
            for i in idx:
                if p == "d":
                    _agent_disturbance_lines(ax, t, i, ctrls[i], tp)
                else:
                    _agent_param_lines(ax, p, part, t, i, ctrls[i], tp)
        ax.set_title(f"({'abc'[panels.index(p)]}) {_panel_kind(p, tp)}: {_PANEL_WHAT[p]}", fontsize=9)
        ax.set_xlabel(TIME_LABEL)
        ax.set_ylabel(r"norm [SI, mixed units]" if p != "d" else "norm [N | N m per regressor unit]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    if "theta_i" not in tp and "theta_O" not in tp:
        log.debug("adaptation figure without true parameters: plotting the estimates' norms")
    return mark_figure(fig, result.events)


def make_adaptive_figures(
    result: SimulationResult,
    true_params: Mapping[str, Any] | None = None,
    agent: int | None = None,
    torque: str = "tau_cmd",
) -> dict[str, Figure]:
    """Figures of the adaptive controller (paper Figs. adapt_sim_errors, adapt_sim_theta_dis_errors,
    adapt_sim_tau): ``{"errors", "adaptation", "torques"}``.

    ``true_params`` (optional) holds the true values the estimates are
    compared with, any key may be left out (its panel then shows the
    estimates' norms)::

        {"theta_i": [theta_0, ..., theta_{N-1}],   # per agent, the arm's inertial parameters
         "theta_O": theta_O,                       # the object's 10 parameters
         "dbar_i":  [dbar_0, ...] or a scalar,     # per agent, the disturbance amplitudes (k or scalar)
         "dbar_O":  dbar_O or a scalar}

    ``agent``: draw the errors of that agent only; ``None`` (default): of
    every agent, one line style per agent.
    """
    return {
        "errors": adaptive_error_figure(
            result, agent, f"Adaptive quaternion control: pose and velocity errors ({agent_label(agent)})"
        ),
        "adaptation": adaptation_figure(result, true_params, "Adaptive quaternion control: adaptation", False),
        "torques": torque_figure(result, "Adaptive quaternion control: joint torques", torque),
    }


def adaptive_figures(
    result: SimulationResult,
    outdir: str | os.PathLike,
    prefix: str,
    true_params: Mapping[str, Any] | None = None,
    agent: int | None = None,
    torque: str = "tau_cmd",
) -> list[Path]:
    """Write :func:`make_adaptive_figures` as ``<prefix>_{errors,adaptation,torques}.{png,pdf}``."""
    return style.save_figures(make_adaptive_figures(result, true_params, agent, torque), outdir, prefix)
