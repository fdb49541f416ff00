"""The cross-engine comparison's figure (``coopmanip compare``): Pinocchio against MuJoCo over time.

Drawn from a :class:`coopmanip.app.compare.EngineComparison` (duck-typed: ``time`` s,
``position_diff`` m, ``orientation_diff`` rad, ``force_diff`` N and ``moment_diff`` N m
per agent, ``weld_opening`` m or rad, ``drift_tolerance``, ``scenario``). Logarithmic
y axes: the differences span decades.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from . import style
from .style import new_figure

__all__ = ["make_compare_figure", "compare_figure"]

_FLOOR = 1e-16  # log axes: exact zeros drawn at the floor


def make_compare_figure(cmp) -> Figure:
    """Four panels against time: object position and orientation differences, grasp force
    and moment differences per agent, and MuJoCo's weld opening with its drift tolerance."""
    fig, axs = new_figure(2, 2, (10.0, 6.5), f"{cmp.scenario}: Pinocchio (rigid welds) against MuJoCo (soft welds)")
    t = cmp.time
    agents = [f"agent {i}" for i in range(cmp.force_diff.shape[1])]
    panels = [
        (axs[0, 0], [cmp.position_diff], ["object"], "|p_pin - p_mj| (m)"),
        (axs[0, 1], [cmp.orientation_diff], ["object"], "angle(R_pin^T R_mj) (rad)"),
        (axs[1, 0], list(cmp.force_diff.T), agents, "grasp force diff (N)"),
    ]
    for ax, ys, labels, ylabel in panels:
        for y, lab in zip(ys, labels):
            ax.semilogy(t, np.maximum(y, _FLOOR), lw=1.0, label=lab)
        ax.set_ylabel(ylabel)
        ax.set_xlabel("t (s)")
        ax.grid(True, which="both", alpha=0.3)
        if len(ys) > 1:
            ax.legend(fontsize=7, ncol=2)
    ax = axs[1, 1]
    ax.semilogy(t, np.maximum(cmp.weld_opening, _FLOOR), lw=1.0, color=style.MAIN_COLOR, label="MuJoCo weld opening")
    if np.isfinite(cmp.drift_tolerance):
        ax.axhline(cmp.drift_tolerance, color="0.3", ls="--", lw=1.0, label=f"drift_tolerance {cmp.drift_tolerance:g}")
    ax.set_ylabel("constraint residual (m or rad)")
    ax.set_xlabel("t (s)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    return fig


def compare_figure(cmp, outdir: str | os.PathLike, prefix: str = "compare") -> list[Path]:
    """Write ``<outdir>/<prefix>_engines.png`` / ``.pdf``; return the paths."""
    return style.save_figures({"engines": make_compare_figure(cmp)}, outdir, prefix)
