"""Figures of the planar experiment (two arms, task ``[x, z, pitch]``), for the adaptive controller or PPC.

After the paper's Figs. adapt_quat_errors, adaptive_exp_theta_adaptation_signals,
adaptive_exp_theta_inputs, ppc_exp_theta_errors and ppc_exp_theta_inputs.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ..io.results import SimulationResult
from . import style
from .adaptive import adaptation_figure, adaptive_error_figure
from .data import PPC_KEYS, agent_label, agents_with, controller_internals, result_coordinates
from .ppc import figure_legend, funnel_panel
from .style import new_figure
from .torques import torque_figure

__all__ = ["experiment_figures", "make_experiment_figures"]


def make_experiment_figures(
    result: SimulationResult,
    controller: str,
    agent: int | None = None,
    true_params: Mapping[str, Any] | None = None,
    torque: str = "tau_cmd",
) -> dict[str, Figure]:
    """Figures of the planar experiment (two arms, task ``[x, z, pitch]``).

    ``controller="adaptive"``: ``{"errors", "adaptation", "torques"}`` (paper
    Figs. adapt_quat_errors, adaptive_exp_theta_adaptation_signals,
    adaptive_exp_theta_inputs; position errors x, z, quaternion errors
    ``e_phi``, ``e_eps,y``; arms' and object's estimates in separate panels).
    ``controller="ppc"``: ``{"errors", "torques"}`` (Figs. ppc_exp_theta_errors,
    ppc_exp_theta_inputs: top pose errors, bottom velocity errors, in their
    funnels). Torque limits are each agent's ``torque_limit`` (3 / 1.25 /
    1.25 N m for the WidowX joints). ``agent``: errors of that agent only;
    ``None`` (default): of every agent, one line style each.
    """
    if controller == "adaptive":
        return {
            "errors": adaptive_error_figure(
                result, agent, f"Experiment, adaptive control: pose and velocity errors ({agent_label(agent)})"
            ),
            "adaptation": adaptation_figure(
                result, true_params, "Experiment, adaptive control: adaptation signals", True
            ),
            "torques": torque_figure(result, "Experiment, adaptive control: joint torques", torque),
        }
    if controller == "ppc":
        agents = agents_with(result, agent, PPC_KEYS)
        cs = {i: controller_internals(result, i, PPC_KEYS) for i in agents}
        c = cs[agents[0]]
        k = c["e_s"].shape[1]
        pnames, punits, vnames, vunits = result_coordinates(result, k)
        t = np.asarray(result.time, dtype=float)
        fig, axs = new_figure(
            2,
            k,
            (4.3 * k, 7.4),
            f"Experiment, PPC: pose (top) and velocity (bottom) errors in their funnels ({agent_label(agent)})",
        )
        for row, (e_key, r_key, names, units) in enumerate(
            (("e_s", "rho_s", pnames, punits), ("e_v", "rho_v", vnames, vunits))
        ):
            for j in range(k):
                funnel_panel(
                    axs[row, j],
                    t,
                    c[e_key][:, j],
                    c[r_key][:, j],
                    f"e_{{{e_key[-1]},{names[j]}}}",
                    units[j],
                    None,
                    False,
                    others=[(i, cs[i][e_key][:, j], cs[i][r_key][:, j]) for i in agents[1:]],
                    events=result.events,
                    agent=agents[0],
                )
        figure_legend(fig, axs.flat, len(agents) > 1)
        return {"errors": fig, "torques": torque_figure(result, "Experiment, PPC: joint torques", torque)}
    raise ValueError(f"controller must be 'adaptive' or 'ppc', got {controller!r}")


def experiment_figures(
    result: SimulationResult,
    outdir: str | os.PathLike,
    prefix: str,
    controller: str,
    agent: int | None = None,
    true_params: Mapping[str, Any] | None = None,
    torque: str = "tau_cmd",
) -> list[Path]:
    """Write :func:`make_experiment_figures` as ``<prefix>_<name>.{png,pdf}``."""
    return style.save_figures(make_experiment_figures(result, controller, agent, true_params, torque), outdir, prefix)
