"""Joint-torque figures with the torque-limit lines, shared by every figure family.

* Joint torques are the *commanded* ones (``tau_cmd``, before saturation) by
  default, because "the torques respect the limit" is only a statement about
  the controller when the saturation has not clipped them; pass
  ``torque="tau"`` for the applied ones.
* Torque-limit lines (black) are drawn at ``+-torque_limit`` from each agent's
  attributes, one pair per distinct value (gid ``"torque_limit"``); when the
  torques stay below 20 % of the limit the axes are scaled to the torques and
  the off-scale limit is stated in the panel (as the paper does for its
  Fig. adapt_sim_tau).
* Agents are numbered as in the results file (``/agents/0`` is "agent 0");
  joints are numbered from 1.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from ..io.results import SimulationResult
from .markers import TIME_LABEL, mark_figure
from .style import finite_range, legend_right, new_figure, plot_lines

__all__ = [
    "torque_figure",
]

_LIMIT_STYLES = ("--", ":", "-.", (0, (5, 1, 1, 1)))


def _limits(result: SimulationResult, i: int, n: int) -> np.ndarray | None:
    lim = result.agents[i].attrs.get("torque_limit")
    if lim is None:
        return None
    lim = np.abs(np.asarray(lim, dtype=float)) * np.ones(n)
    return lim if np.all(np.isfinite(lim)) else None


def _torque_panel(
    ax,
    t,
    tau,
    limit: np.ndarray | None,
    title: str,
    label: str,
    include_limits: bool,
    step: bool = False,
    gid: str | None = None,
) -> None:
    """Joint torques of one agent, with limit lines at ``+-limit`` grouped by value.

    ``include_limits``: scale the axes to show the limit lines; else scale to
    the torques and say that the limit is off scale (the lines are still drawn).
    """
    n = tau.shape[1]
    kw = {"drawstyle": "steps-post", "marker": "."} if step else {}
    plot_lines(ax, t, tau, [f"joint {j + 1}" for j in range(n)], lw=1.0, gid=gid, **kw)
    rng = finite_range(np.abs(tau))
    peak = rng[1] if rng else 0.0
    notes = [f"max $|{label}|$ = {peak:.3g} N m"]
    if limit is not None:
        groups: dict[float, list[int]] = {}
        for j, v in enumerate(limit):
            groups.setdefault(float(v), []).append(j + 1)
        several = len(groups) > 1
        off = "" if include_limits else ", off scale"
        for g, (v, joints) in enumerate(sorted(groups.items(), reverse=True)):
            ls = _LIMIT_STYLES[g % len(_LIMIT_STYLES)]
            which = f" joint{'s' if len(joints) > 1 else ''} {', '.join(map(str, joints))}" if several else ""
            name = f"limit $\\pm${v:g} N m" + (f" ({which.strip()}{off})" if several or off else "")
            ax.axhline(v, color="k", ls=ls, lw=1.0, label=name, gid="torque_limit")
            ax.axhline(-v, color="k", ls=ls, lw=1.0, gid="torque_limit")
        over = np.abs(tau) > limit[None, :] * (1 + 1e-9)
        if np.any(over):
            notes.append(f"above the limit in {int(over.any(axis=1).sum())} of {len(t)} samples")
        lmax = float(limit.max())
        top = 1.1 * max(lmax, peak) if include_limits else 1.15 * peak
        if not include_limits:
            notes.append(f"limit $\\pm${lmax:g} N m off scale")
        if top > 0:
            ax.set_ylim(-top, top)
    ax.set_title(f"{title}\n{'; '.join(notes)}", fontsize=9)
    ax.set_xlabel(TIME_LABEL)
    ax.set_ylabel(f"${label}$ [N m]")
    ax.grid(True, alpha=0.3)
    legend_right(ax)


def torque_figure(
    result: SimulationResult, title: str, torque: str = "tau_cmd", t_max: float | None = None, step: bool = False
) -> Figure:
    """Every agent's joint torques (``torque``: ``"tau_cmd"`` or ``"tau"``), one panel each;
    ``t_max``: only ``t <= t_max`` (limits then always in view); ``step``: zero-order-hold steps."""
    if torque not in ("tau_cmd", "tau"):
        raise ValueError(f"torque must be 'tau_cmd' or 'tau', got {torque!r}")
    N = result.n_agents
    ncols = 2 if N > 1 else 1
    nrows = int(np.ceil(N / ncols))
    fig, axs = new_figure(nrows, ncols, (12, 3.0 * nrows + 0.6), title)
    t = np.asarray(result.time, dtype=float)
    m = np.ones(len(t), bool) if t_max is None else t <= t_max + 1e-12
    taus = [np.asarray(getattr(a, torque), dtype=float)[: len(t)][m] for a in result.agents]
    lims = [_limits(result, i, taus[i].shape[1]) for i in range(N)]
    # One scale decision for the whole figure: show the limits when some agent uses >= 20 % of its limit.
    use = [
        (finite_range(np.abs(tau)) or (0.0, 0.0))[1] / float(lim.max())
        for tau, lim in zip(taus, lims)
        if lim is not None and lim.max() > 0
    ]
    include = t_max is not None or not use or max(use) >= 0.2
    for i in range(nrows * ncols):
        ax = axs.flat[i]
        if i >= N:
            ax.set_visible(False)
            continue
        kind, sym = ("commanded", rf"\tau_{{cmd,{i}}}") if torque == "tau_cmd" else ("applied", rf"\tau_{{{i}}}")
        _torque_panel(
            ax, t[m], taus[i], lims[i], f"agent {i}: {kind} joint torques", sym, include, step=step, gid=f"agent{i}"
        )
        if t_max is not None:
            t0 = float(t[m][0]) if m.any() else 0.0
            pad = 0.03 * (t_max - t0)
            ax.set_xlim(t0 - pad, t_max + pad)
    events = result.events if t_max is None else [e for e in result.events if e.time <= t_max]
    return mark_figure(fig, events)
