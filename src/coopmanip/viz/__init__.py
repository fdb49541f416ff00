"""Figures and the HTML report of runs (:class:`~coopmanip.io.results.SimulationResult`)."""

from .adaptive import adaptive_figures, make_adaptive_figures
from .data import task_coordinates
from .experiment import experiment_figures, make_experiment_figures
from .figure_sets import FIGURE_FAMILIES, scenario_figures
from .generic import generic_figures, make_generic_figures, make_state_figures, state_figures
from .joints import make_joint_figure
from .pose import make_pose_figure
from .ppc import (
    earlier_torque_figure,
    make_earlier_torque_figure,
    make_ppc_figures,
    ppc_figures,
)
from .report import Claim, render_report, verdict, write_report
from .style import save_figures
from .wrench import make_internal_wrench_figure

__all__ = [
    "FIGURE_FAMILIES",
    "Claim",
    "adaptive_figures",
    "earlier_torque_figure",
    "experiment_figures",
    "generic_figures",
    "make_adaptive_figures",
    "make_earlier_torque_figure",
    "make_experiment_figures",
    "make_generic_figures",
    "make_internal_wrench_figure",
    "make_joint_figure",
    "make_pose_figure",
    "make_ppc_figures",
    "make_state_figures",
    "ppc_figures",
    "render_report",
    "save_figures",
    "scenario_figures",
    "state_figures",
    "task_coordinates",
    "verdict",
    "write_report",
]
