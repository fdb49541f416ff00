"""The internal wrench: the part of the grasp wrenches that squeezes the object and moves nothing.

``result.internal_wrench`` (T, 6N) is ``(I - G_M^+ G^T) f`` for the run's
load distribution: per agent, a force [N] and a moment [N m] at its grasp
point ``E_i``, world axes. One column per agent, forces on top, moments
below; the panel titles give the RMS of each agent's internal force and moment.
Only the components along the task's axes are drawn (a planar run: the forces
along x and z, the moment about y; the others are exactly 0).
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ..io.results import SimulationResult
from .data import pose_axes
from .markers import TIME_LABEL, mark_figure
from .style import new_figure, plot_lines, status_note

__all__ = ["make_internal_wrench_figure"]


def _rms(x: np.ndarray) -> float:
    x = x[np.isfinite(x).all(axis=1)]
    return float(np.sqrt(np.mean(np.sum(x**2, axis=1)))) if len(x) else float("nan")


def make_internal_wrench_figure(result: SimulationResult) -> Figure:
    """Internal forces [N] and moments [N m] of every agent's grasp wrench over time, world axes."""
    N = result.n_agents
    t = np.asarray(result.time, dtype=float)
    W = np.asarray(result.internal_wrench, dtype=float)[: len(t)]
    fig, axs = new_figure(
        2, N, (max(9.0, 4.5 * N), 6.6), f"Internal wrench at the grasp points, world axes\n({status_note(result)})"
    )
    letters = iter("abcdefghijklmnopqrstuvwxyz")
    axes = pose_axes(result)  # a planar run: forces along x and z, the moment about y
    colors = {c: f"C{j}" for j, c in enumerate("xyz")}
    for row, (what, sym, unit, offset, comps) in enumerate(
        (("force", "f", "N", 0, axes.positions), ("moment", "m", "N m", 3, axes.angles))
    ):
        for i in range(N):
            ax = axs[row, i]
            cols = [6 * i + offset + c for c in comps]
            w = W[:, cols] if W.shape[1] >= 6 * (i + 1) else np.full((len(t), len(cols)), np.nan)
            names = ["xyz"[c] for c in comps]
            labels = [f"${sym}_{{int,{i},{c}}}$" for c in names]
            plot_lines(ax, t, w, labels, styles=[{"color": colors[c]} for c in names], lw=1.0, gid=f"agent{i}")
            letter = next(letters) if N * 2 <= 26 else ""
            head = f"({letter}) " if letter else ""
            ax.set_title(f"{head}agent {i}: internal {what}, rms {_rms(w):.3g} {unit}", fontsize=9)
            ax.set_xlabel(TIME_LABEL)
            ax.set_ylabel(f"${sym}_{{int}}$ [{unit}]")
            ax.grid(True, alpha=0.3)
    shown = sorted({"xyz"[c] for c in axes.positions + axes.angles})
    handles = [Line2D([], [], color=colors[c], lw=1.0) for c in shown]
    fig.legend(handles, [f"{c} component" for c in shown], loc="outside lower center", ncols=len(shown), fontsize=8)
    return mark_figure(fig, result.events)
