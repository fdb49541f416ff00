"""Figures of any result: object pose against the desired one, joint torques, and the controller's own sets.

Event times are drawn as dotted grey lines (gid ``"event"``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..conventions import rotation_angle_between
from ..io.results import SimulationResult
from . import style
from .adaptive import make_adaptive_figures
from .data import _ADAPTIVE_KEYS, _PPC_KEYS, _has
from .ppc import make_ppc_figures
from .style import (
    _MAIN_COLOR,
    _event_lines,
    _figure,
    _finite_range,
    _legend_right,
    _lines,
    _status_note,
)
from .torques import _torque_figure

__all__ = ["generic_figures", "make_generic_figures"]


def make_generic_figures(result: SimulationResult, torque: str = "tau_cmd") -> dict[str, Figure]:
    """Figures for any result: ``{"pose"}`` (object position vs desired, per axis, and the
    orientation error angle) and ``{"torques"}``. Event times are dotted grey lines."""
    t = np.asarray(result.time, dtype=float)
    p, pd = np.asarray(result.object_position, float), np.asarray(result.desired_position, float)
    has_d = bool(np.any(np.isfinite(pd)))
    fig, axs = _figure(4, 1, (10, 10), f"Object pose ({_status_note(result)})")
    for j, name in enumerate("xyz"):
        ax = axs[j, 0]
        _lines(ax, t, p[:, j], [f"$p_{{O,{name}}}$ (object)"], color=_MAIN_COLOR, lw=1.2)
        if has_d:
            _lines(ax, t, pd[:, j], [f"$p_{{d,{name}}}$ (desired)"], color="tab:orange", lw=1.0, ls="--")
        ax.set_ylabel(f"${name}$ [m]")
        rng = _finite_range(p[:, j], pd[:, j])
        if rng is not None and rng[1] - rng[0] < 1e-6:  # a constant coordinate (e.g. y of a planar run)
            mid = 0.5 * (rng[0] + rng[1])
            ax.set_ylim(mid - 1e-3, mid + 1e-3)
    ax = axs[3, 0]
    if has_d and np.any(np.isfinite(result.desired_quat_wxyz)):
        q_d, q_O = np.asarray(result.desired_quat_wxyz, float), np.asarray(result.object_quat_wxyz, float)
        ang = rotation_angle_between(q_d, q_O)
        # A gap where a quaternion is not finite (rotation_angle_between would give 0 there).
        ang[~(np.isfinite(q_d).all(axis=1) & np.isfinite(q_O).all(axis=1))] = np.nan
        _lines(ax, t, ang, [r"angle of $R_d^\top R_O$"], color=_MAIN_COLOR, lw=1.2)
    else:
        ax.text(0.5, 0.5, "no desired trajectory in this result", transform=ax.transAxes, ha="center", va="center")
        ax.plot([], [], label="(no desired orientation)")
    ax.set_ylabel("orientation error [rad]")
    for ax in axs[:, 0]:
        ax.set_xlabel("time t [s]")
        ax.grid(True, alpha=0.3)
        _event_lines(ax, result)
        _legend_right(ax)
    return {"pose": fig, "torques": _torque_figure(result, f"Joint torques ({_status_note(result)})", torque)}


def generic_figures(
    result: SimulationResult, outdir: str | os.PathLike, prefix: str, torque: str = "tau_cmd"
) -> list[Path]:
    """Pose and torque figures of any result, plus the controller's own figures when its
    internals are in the result (adaptive: ``e_p, e_zeta, e_vf``; PPC: ``e_s, rho_s, e_v, rho_v``).

    Writes ``<prefix>_pose``, ``<prefix>_torques`` and, for the controllers,
    ``<prefix>_adaptive_*`` or ``<prefix>_ppc_*`` (PNG and PDF); returns the paths.
    """
    out = style.save_figures(make_generic_figures(result, torque), outdir, prefix)
    i = _has(result, _ADAPTIVE_KEYS)
    if i is not None:
        figs = make_adaptive_figures(result, None, i, torque)
        figs.pop("torques")  # already drawn above
        out += style.save_figures(figs, outdir, f"{prefix}_adaptive")
    i = _has(result, _PPC_KEYS)
    if i is not None:
        figs = make_ppc_figures(result, None, i, torque)
        figs.pop("torques")
        out += style.save_figures(figs, outdir, f"{prefix}_ppc")
    return out
