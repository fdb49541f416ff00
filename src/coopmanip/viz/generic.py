"""Figures of any result: the object's pose against the desired one, joint torques, internal
wrench, joints against their limits, and the controller's own sets.

Event times (stops, agent failures, drift) are marked on every time axes
(:mod:`coopmanip.viz.markers`).
"""

from __future__ import annotations

import os
from pathlib import Path

from matplotlib.figure import Figure

from ..io.results import SimulationResult
from . import style
from .adaptive import make_adaptive_figures
from .data import ADAPTIVE_KEYS, PPC_KEYS, first_agent_with
from .joints import make_joint_figure
from .pose import make_pose_figure
from .ppc import make_ppc_figures
from .style import status_note
from .torques import torque_figure
from .wrench import make_internal_wrench_figure

__all__ = ["generic_figures", "make_generic_figures", "make_state_figures", "state_figures"]


def make_state_figures(result: SimulationResult) -> dict[str, Figure]:
    """What happened to the object and the arms, whatever the controller: ``{"pose"}`` (position
    and orientation against the desired ones, and the errors), ``{"internal_wrench"}`` (N, N m)
    and ``{"joints"}`` (each agent's joints against their limits)."""
    return {
        "pose": make_pose_figure(result),
        "internal_wrench": make_internal_wrench_figure(result),
        "joints": make_joint_figure(result),
    }


def make_generic_figures(result: SimulationResult, torque: str = "tau_cmd") -> dict[str, Figure]:
    """Figures for any result: :func:`make_state_figures` and ``{"torques"}``."""
    figs = make_state_figures(result)
    figs["torques"] = torque_figure(result, f"Joint torques ({status_note(result)})", torque)
    return figs


def state_figures(result: SimulationResult, outdir: str | os.PathLike, prefix: str) -> list[Path]:
    """Write :func:`make_state_figures` as ``<prefix>_{pose,internal_wrench,joints}.{png,pdf}``."""
    return style.save_figures(make_state_figures(result), outdir, prefix)


def generic_figures(
    result: SimulationResult, outdir: str | os.PathLike, prefix: str, torque: str = "tau_cmd"
) -> list[Path]:
    """The :func:`make_generic_figures` of any result, plus the controller's own figures when its
    internals are in the result (adaptive: ``e_p, e_zeta, e_vf``; PPC: ``e_s, rho_s, e_v, rho_v``).

    Writes ``<prefix>_pose``, ``<prefix>_internal_wrench``, ``<prefix>_joints``,
    ``<prefix>_torques`` and, for the controllers, ``<prefix>_adaptive_*`` or
    ``<prefix>_ppc_*`` (PNG and PDF); returns the paths.
    """
    out = style.save_figures(make_generic_figures(result, torque), outdir, prefix)
    if first_agent_with(result, ADAPTIVE_KEYS) is not None:
        figs = make_adaptive_figures(result, None, None, torque)
        figs.pop("torques")  # already drawn above
        out += style.save_figures(figs, outdir, f"{prefix}_adaptive")
    if first_agent_with(result, PPC_KEYS) is not None:
        figs = make_ppc_figures(result, None, None, torque)
        figs.pop("torques")
        out += style.save_figures(figs, outdir, f"{prefix}_ppc")
    return out
