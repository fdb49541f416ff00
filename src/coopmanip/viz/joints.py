"""Joints against their limits: each agent's joint positions as a fraction of their URDF range.

One panel per agent. A joint with position limits ``[lo, hi]`` (rad or m,
from the result's ``position_lower`` / ``position_upper`` agent attributes)
is drawn as ``(q - lo) / (hi - lo)``, so 0 and 1 (black lines, gid
``"joint_limit"``) are its limits; joints are numbered from 1 and named as
in the URDF (``joint_names``). Joints without limits are listed in the
panel title; when an agent has no limited joint at all, its raw positions
are drawn in rad.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from ..io.results import SimulationResult
from .data import joint_info
from .markers import TIME_LABEL, mark_figure
from .style import legend_right, new_figure, plot_lines, status_note

__all__ = ["make_joint_figure"]


def _joint_panel(ax, t: np.ndarray, q: np.ndarray, names, lo, hi, i: int) -> None:
    n = q.shape[1]
    limited = np.isfinite(lo) & np.isfinite(hi)
    labels = [f"{j + 1}: {names[j]}" for j in range(n)]
    if not limited.any():
        plot_lines(ax, t, q, labels, lw=1.0, gid=f"agent{i}")
        ax.set_ylabel("$q$ [rad]")
        ax.set_title(f"agent {i}: joint positions (no position limits in the result)", fontsize=9)
        return
    s = (q[:, limited] - lo[limited]) / (hi[limited] - lo[limited])
    plot_lines(ax, t, s, [lab for lab, ok in zip(labels, limited) if ok], lw=1.0, gid=f"agent{i}")
    ax.axhline(0.0, color="k", lw=1.0, ls="--", gid="joint_limit", label="lower / upper limit")
    ax.axhline(1.0, color="k", lw=1.0, ls="--", gid="joint_limit")
    margin = np.minimum(s, 1.0 - s)
    notes = []
    if np.any(np.isfinite(margin)):
        k, j = np.unravel_index(np.nanargmin(margin), margin.shape)
        jj = int(np.flatnonzero(limited)[j])
        side = "lower" if s[k, j] < 0.5 else "upper"
        notes.append(
            f"closest: joint {jj + 1} ({names[jj]}), {100 * margin[k, j]:.3g} % of its range from its {side} limit"
        )
    free = [f"{j + 1} ({names[j]})" for j in np.flatnonzero(~limited)]
    if free:
        notes.append(f"no limits: joint{'s' if len(free) > 1 else ''} {', '.join(free)}")
    ax.set_ylabel(r"$(q - q_{min}) / (q_{max} - q_{min})$ [-]")
    ax.set_ylim(-0.08, 1.08)
    ax.set_title("\n".join([f"agent {i}: joint positions in their limits", *notes]), fontsize=9)


def make_joint_figure(result: SimulationResult) -> Figure:
    """Every agent's joint positions against their limits (one panel per agent), with event markers."""
    N = result.n_agents
    ncols = 2 if N > 1 else 1
    nrows = int(np.ceil(N / ncols))
    fig, axs = new_figure(nrows, ncols, (12, 3.0 * nrows + 0.6), f"Joints and their limits ({status_note(result)})")
    t = np.asarray(result.time, dtype=float)
    for i in range(nrows * ncols):
        ax = axs.flat[i]
        if i >= N:
            ax.set_visible(False)
            continue
        names, lo, hi = joint_info(result, i)
        _joint_panel(ax, t, np.asarray(result.agents[i].q, dtype=float)[: len(t)], names, lo, hi, i)
        ax.set_xlabel(TIME_LABEL)
        ax.grid(True, alpha=0.3)
        legend_right(ax)
    return mark_figure(fig, result.events)
