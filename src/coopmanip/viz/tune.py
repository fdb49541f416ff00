"""The gain tuning's figure (``coopmanip tune``): every trial's score, and the torque margin.

Drawn from the trials table of :class:`coopmanip.app.tune.TuneResult` (duck-typed columns:
``trial``, ``objective``, ``torque_ratio``, ``feasible``). Logarithmic objective axis: the
steady errors of candidates span decades.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from . import style
from .style import new_figure

__all__ = ["tune_figure"]


def tune_figure(trials, objective: str, max_torque_ratio: float, best: int | None) -> Figure:
    """Left: the objective [its unit] of each trial (filled: feasible; hollow: not) and the best
    feasible so far; trial 0 (the scenario's own gains) starred. Right: the worst torque ratio
    against the objective, with the allowed ratio."""
    fig, axs = new_figure(
        1, 2, (10.0, 4.0), f"coopmanip tune: {len(trials)} trials, {int(trials['feasible'].sum())} feasible"
    )
    n = trials["trial"].to_numpy()
    obj = trials["objective"].to_numpy(float)
    tq = trials["torque_ratio"].to_numpy(float)
    ok = trials["feasible"].to_numpy(bool)
    ax = axs[0, 0]
    ax.semilogy(n[ok], obj[ok], "o", color=style.MAIN_COLOR, ms=5, label="feasible")
    ax.semilogy(n[~ok], obj[~ok], "o", mfc="none", color="0.45", ms=5, label="infeasible")
    if ok.any():
        run_best = np.minimum.accumulate(np.where(ok, obj, np.inf))
        seen = np.isfinite(run_best)
        ax.step(n[seen], run_best[seen], where="post", color=style._FUNNEL_COLOR, lw=1.2, label="best feasible so far")
    ax.semilogy(n[:1], obj[:1], "*", color="black", ms=11, label="scenario's gains")
    ax.set_xlabel("trial")
    ax.set_ylabel(f"worst {objective}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax = axs[0, 1]
    fin = np.isfinite(tq)
    ax.loglog(tq[ok & fin], obj[ok & fin], "o", color=style.MAIN_COLOR, ms=5)  # diverged candidates reach 1e6
    ax.loglog(tq[~ok & fin], obj[~ok & fin], "o", mfc="none", color="0.45", ms=5)
    ax.loglog(tq[:1], obj[:1], "*", color="black", ms=11)
    if best is not None:
        b = np.flatnonzero(n == best)[0]
        ax.loglog(tq[b], obj[b], "D", color=style._FUNNEL_COLOR, ms=7, label=f"tuned (trial {best})")
    ax.axvline(max_torque_ratio, color="0.3", ls="--", lw=1.0, label=f"allowed {max_torque_ratio:g}")
    ax.legend(fontsize=7)
    ax.set_xlabel("worst |tau_cmd| / limit")
    ax.set_ylabel(f"worst {objective}")
    ax.grid(True, which="both", alpha=0.3)
    return fig
