"""The internal wrench: the part of the grasp wrenches that squeezes the object and moves nothing.

``result.internal_wrench`` (T, 6N) is ``(I - G_M^+ G^T) f`` for the run's
load distribution: per agent, a force [N] and a moment [N m] at its grasp
point ``E_i``, world axes. One column per agent, forces on top, moments
below; the panel titles give the RMS of each agent's internal force and moment.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from ..io.results import SimulationResult
from .markers import TIME_LABEL, mark_figure
from .style import _figure, _lines, _status_note

__all__ = ["make_internal_wrench_figure"]


def _rms(x: np.ndarray) -> float:
    x = x[np.isfinite(x).all(axis=1)]
    return float(np.sqrt(np.mean(np.sum(x**2, axis=1)))) if len(x) else float("nan")


def make_internal_wrench_figure(result: SimulationResult) -> Figure:
    """Internal forces [N] and moments [N m] of every agent's grasp wrench over time, world axes."""
    N = result.n_agents
    t = np.asarray(result.time, dtype=float)
    W = np.asarray(result.internal_wrench, dtype=float)[: len(t)]
    fig, axs = _figure(
        2, N, (max(9.0, 4.5 * N), 6.6), f"Internal wrench at the grasp points, world axes\n({_status_note(result)})"
    )
    letters = iter("abcdefghijklmnopqrstuvwxyz")
    for row, (what, sym, unit, cols) in enumerate(
        (("force", "f", "N", slice(0, 3)), ("moment", "m", "N m", slice(3, 6)))
    ):
        for i in range(N):
            ax = axs[row, i]
            w = W[:, 6 * i : 6 * i + 6][:, cols] if W.shape[1] >= 6 * (i + 1) else np.full((len(t), 3), np.nan)
            labels = [f"${sym}_{{int,{i},{c}}}$" for c in "xyz"]
            _lines(ax, t, w, labels, lw=1.0, gid=f"agent{i}")
            letter = next(letters) if N * 2 <= 26 else ""
            head = f"({letter}) " if letter else ""
            ax.set_title(f"{head}agent {i}: internal {what}, rms {_rms(w):.3g} {unit}", fontsize=9)
            ax.set_xlabel(TIME_LABEL)
            ax.set_ylabel(f"${sym}_{{int}}$ [{unit}]")
            ax.grid(True, alpha=0.3)
    handles = axs[0, 0].get_lines()[:3]
    fig.legend(handles, ["x component", "y component", "z component"], loc="outside lower center", ncols=3, fontsize=8)
    return mark_figure(fig, result.events)
