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
from .adaptive import _adaptation_figure, _adaptive_error_figure
from .data import _PPC_KEYS, _ctrl, _result_coordinates
from .ppc import _funnel_panel
from .style import _figure
from .torques import _torque_figure

__all__ = ["experiment_figures", "make_experiment_figures"]


def make_experiment_figures(
    result: SimulationResult,
    controller: str,
    agent: int = 0,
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
    1.25 N m for the WidowX joints).
    """
    if controller == "adaptive":
        return {
            "errors": _adaptive_error_figure(
                result, agent, True, f"Experiment, adaptive control: pose and velocity errors (agent {agent})"
            ),
            "adaptation": _adaptation_figure(
                result, true_params, "Experiment, adaptive control: adaptation signals", True
            ),
            "torques": _torque_figure(result, "Experiment, adaptive control: joint torques", torque),
        }
    if controller == "ppc":
        c = _ctrl(result, agent, _PPC_KEYS)
        k = c["e_s"].shape[1]
        pnames, punits, vnames, vunits = _result_coordinates(result, k)
        t = np.asarray(result.time, dtype=float)
        fig, axs = _figure(
            2,
            k,
            (4.3 * k, 7.4),
            f"Experiment, PPC: pose (top) and velocity (bottom) errors in their funnels (agent {agent})",
        )
        for j in range(k):
            _funnel_panel(
                axs[0, j], t, c["e_s"][:, j], c["rho_s"][:, j], f"e_{{s,{pnames[j]}}}", punits[j], None, False
            )
            _funnel_panel(
                axs[1, j], t, c["e_v"][:, j], c["rho_v"][:, j], f"e_{{v,{vnames[j]}}}", vunits[j], None, False
            )
        h, lab = axs[0, 0].get_legend_handles_labels()
        fig.legend(
            h,
            [("error" if "$e_" in x else x) for x in lab],
            loc="outside lower center",
            ncols=len(h),
            fontsize=8,
            frameon=False,
        )
        return {"errors": fig, "torques": _torque_figure(result, "Experiment, PPC: joint torques", torque)}
    raise ValueError(f"controller must be 'adaptive' or 'ppc', got {controller!r}")


def experiment_figures(
    result: SimulationResult,
    outdir: str | os.PathLike,
    prefix: str,
    controller: str,
    agent: int = 0,
    true_params: Mapping[str, Any] | None = None,
    torque: str = "tau_cmd",
) -> list[Path]:
    """Write :func:`make_experiment_figures` as ``<prefix>_<name>.{png,pdf}``."""
    return style.save_figures(make_experiment_figures(result, controller, agent, true_params, torque), outdir, prefix)
