"""The control-rate study's figure: funnel-exit time against control rate, simulated and predicted.

Drawn from the study's JSON form (``coopmanip.app.rate_study.RateStudy.to_dict()``):
``points`` (``rate_hz``, ``simulated_exit_s``, ``predicted_exit_s``,
``duration_s``), ``curve`` (``rate_hz``, ``predicted_exit_s``),
``min_control_rate_hz`` and ``duration_s``. Rates in Hz (log axis), times in s.
A run without an exit is drawn at its duration with an upward arrow ("no exit");
the predicted curve is where ``T lambda_max(M~^-1 K)`` (``K T / I``) first
reaches 2; ``continuous`` (optional) is the continuous-time run, drawn right of the
rates. No figure of the paper corresponds (its simulation was continuous-time).
"""

from __future__ import annotations

import os
import textwrap
from collections.abc import Mapping
from pathlib import Path

from matplotlib.figure import Figure

from . import style
from .style import new_figure

__all__ = ["CAPTION", "make_rate_study_figure", "rate_study_figure"]

#: The figure's caption (also written under the axes).
CAPTION = (
    "Funnel exit of paper-sim-ppc against control rate (ZOH, dt = control period). Dots: simulated "
    "first controller stop; triangles: no exit over the run (drawn at its duration). Line: predicted "
    "exit, first time T lambda_max(M~^-1 K) = K T / I reaches 2. Dashed: minimum control rate for the "
    "whole run. Square (right): the same scenario with continuous-time control. No paper figure: the paper's "
    "simulation was continuous-time."
)


def make_rate_study_figure(study: Mapping) -> Figure:
    """The figure of ``study`` (a ``RateStudy.to_dict()``): exit time (s) against control rate (Hz, log)."""
    fig, axs = new_figure(1, 1, (7.5, 4.8), "Control-rate study: funnel exit time against control rate")
    ax = axs[0, 0]
    dur = float(study["duration_s"])
    # The predictions at the simulated rates lie on the same curve.
    merged = {float(c["rate_hz"]): c["predicted_exit_s"] for c in study["curve"]}
    merged |= {float(p["rate_hz"]): p["predicted_exit_s"] for p in study["points"]}
    curve = sorted(merged.items())
    cx = [f for f, e in curve if e is not None]
    cy = [e for f, e in curve if e is not None]
    ax.plot(cx, cy, "-", color=style._FUNNEL_COLOR, lw=1.5, label="predicted exit (K T / I = 2)", gid="predicted")
    nx = [f for f, e in curve if e is None]
    if nx:
        ax.plot(nx, [dur] * len(nx), ":", color=style._FUNNEL_COLOR, lw=1.0, label=f"predicted: none in {dur:g} s")
    pts = study["points"]
    sx = [p["rate_hz"] for p in pts if p["simulated_exit_s"] is not None]
    sy = [p["simulated_exit_s"] for p in pts if p["simulated_exit_s"] is not None]
    ax.plot(sx, sy, "o", color=style.MAIN_COLOR, ms=7, label="simulated exit", gid="simulated")
    full = [p for p in pts if p["simulated_exit_s"] is None]
    if full:
        ax.plot(
            [p["rate_hz"] for p in full],
            [p["duration_s"] for p in full],
            "^",
            color=style.MAIN_COLOR,
            mfc="white",
            ms=9,
            label="simulated: no exit (full run)",
            gid="no_exit",
        )
        for p in full:
            ax.annotate(
                "no exit",
                (p["rate_hz"], p["duration_s"]),
                xytext=(0, 18),
                textcoords="offset points",
                ha="center",
                fontsize=8,
                arrowprops={"arrowstyle": "<-", "color": style.MAIN_COLOR},
            )
    cont = study.get("continuous")
    if cont is not None:
        xc = max(cx + sx + [p["rate_hz"] for p in full] or [1e4]) * 2.5
        yc = cont["simulated_exit_s"] if cont["simulated_exit_s"] is not None else cont["duration_s"]
        done = cont["simulated_exit_s"] is None
        ax.plot(
            [xc],
            [yc],
            "s",
            color="tab:green",
            mfc="white" if done else "tab:green",
            ms=9,
            gid="continuous",
            label="continuous-time control" + (": no exit (full run)" if done else ": exit"),
        )
        ax.annotate("continuous", (xc, yc), xytext=(0, -16), textcoords="offset points", ha="center", fontsize=8)
    fmin = study.get("min_control_rate_hz")
    if fmin:
        ax.axvline(fmin, color="0.3", ls="--", lw=1.0, label=f"minimum rate {fmin / 1e3:.3g} kHz", gid="min_rate")
    ax.set_xscale("log")
    ax.set_xlabel("control rate (Hz)")
    ax.set_ylabel("funnel exit time (s)")
    ax.set_ylim(0.0, dur * 1.15)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    fig.text(0.01, 0.005, textwrap.fill(CAPTION, 140), fontsize=7, va="bottom")
    fig.get_layout_engine().set(rect=(0, 0.1, 1, 0.9))
    return fig


def rate_study_figure(study: Mapping, outdir: str | os.PathLike, prefix: str = "rate_study") -> list[Path]:
    """Write the figure as ``<outdir>/<prefix>_exit_vs_rate.png`` / ``.pdf``; return the paths."""
    return style.save_figures({"exit_vs_rate": make_rate_study_figure(study)}, outdir, prefix)
