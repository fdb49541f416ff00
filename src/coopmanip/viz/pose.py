"""The object's pose against the desired one: position and orientation, and the errors.

Left column: the object's position ``p_WO`` [m] and the desired ``p_d`` per
world axis; right column: the orientation as roll-pitch-yaw angles [rad] of
``R_WO`` and ``R_d`` (``R = Rz(psi) Ry(theta) Rx(phi)``, world frame,
unwrapped over time); bottom row: the position error ``|p_O - p_d|`` [m] and
the orientation error angle of ``R_d^T R_O`` [rad]. A coordinate that stays
constant gets a +-1 mm (or mrad) range. Only the coordinates the run's task
controls are drawn (:func:`~coopmanip.viz.data.pose_axes`: a planar run's
``x``, ``z`` and pitch).
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from ..conventions import rotation_angle_between
from ..io.results import SimulationResult
from .data import pose_axes
from .markers import TIME_LABEL, mark_figure
from .style import MAIN_COLOR, finite_range, legend_right, new_figure, plot_lines, status_note

__all__ = ["make_pose_figure", "rpy_series"]

_DESIRED = {"color": "tab:orange", "lw": 1.0, "ls": "--"}


def rpy_series(z: np.ndarray) -> np.ndarray:
    """(T, 3) roll-pitch-yaw angles [rad] of (T, 4) quaternions ``[w, x, y, z]``, unwrapped in time
    (NaN rows stay NaN); the convention of :func:`coopmanip.conventions.rpy_from_matrix`."""
    z = np.asarray(z, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = z / np.linalg.norm(z, axis=1, keepdims=True)
    w, x, y, q3 = z.T
    r00, r10 = 1 - 2 * (y * y + q3 * q3), 2 * (x * y + w * q3)
    r20, r21, r22 = 2 * (x * q3 - w * y), 2 * (y * q3 + w * x), 1 - 2 * (x * x + y * y)
    eta = np.column_stack((np.arctan2(r21, r22), np.arctan2(-r20, np.hypot(r00, r10)), np.arctan2(r10, r00)))
    ok = np.isfinite(eta).all(axis=1)
    if ok.sum() > 1:
        eta[ok] = np.unwrap(eta[ok], axis=0)
    return eta


def _fixed_range(ax, *ys, half: float = 1e-3) -> None:
    rng = finite_range(*ys)
    if rng is not None and rng[1] - rng[0] < 1e-6:
        mid = 0.5 * (rng[0] + rng[1])
        ax.set_ylim(mid - half, mid + half)


def _pose_panel(
    ax, t: np.ndarray, j: int, angle: bool, series: tuple[np.ndarray, np.ndarray], desired: bool, letter: str
) -> None:
    """World axis ``j``'s position (m) or roll-pitch-yaw angle ``j`` (rad) of the object (``series[0]``)
    and of the desired pose (``series[1]``, drawn when ``desired``)."""
    actual, wanted = series
    sym = (r"\phi", r"\theta", r"\psi")[j] if angle else "xyz"[j]
    if angle:
        labels, unit = (f"${sym}_O$ (object)", f"${sym}_d$ (desired)"), "rad"
        title = f"({letter}) {('roll', 'pitch', 'yaw')[j]} ${sym}$"
    else:
        labels, unit = (f"$p_{{O,{sym}}}$ (object)", f"$p_{{d,{sym}}}$ (desired)"), "m"
        title = f"({letter}) position ${sym}$"
    plot_lines(ax, t, actual[:, j], [labels[0]], color=MAIN_COLOR, lw=1.2)
    if desired:
        plot_lines(ax, t, wanted[:, j], [labels[1]], **_DESIRED)
    _fixed_range(ax, actual[:, j], wanted[:, j])
    ax.set_ylabel(f"${sym}$ [{unit}]")
    ax.set_title(title, fontsize=9)


def make_pose_figure(result: SimulationResult) -> Figure:
    """Object position and orientation against the desired ones, and the pose errors, with event markers."""
    t = np.asarray(result.time, dtype=float)
    n = len(t)
    p, pd = np.asarray(result.object_position, float)[:n], np.asarray(result.desired_position, float)[:n]
    zo, zd = np.asarray(result.object_quat_wxyz, float)[:n], np.asarray(result.desired_quat_wxyz, float)[:n]
    has_p, has_q = bool(np.any(np.isfinite(pd))), bool(np.any(np.isfinite(zd)))
    eo, ed = rpy_series(zo), rpy_series(zd)
    axes = pose_axes(result)
    rows = max(len(axes.positions), len(axes.angles))
    fig, axs = new_figure(
        rows + 1, 2, (13, 2.6 * rows + 2.7), f"Object pose: actual and desired ({status_note(result)})"
    )
    letters = iter("abcdefgh")
    for r in range(rows):
        for col, which in ((0, axes.positions), (1, axes.angles)):
            if r < len(which):
                series = (eo, ed) if col else (p, pd)
                _pose_panel(axs[r, col], t, which[r], col == 1, series, has_q if col else has_p, next(letters))
            else:
                axs[r, col].set_visible(False)
    ax = axs[rows, 0]
    if has_p:
        plot_lines(ax, t, np.linalg.norm(p - pd, axis=1), [r"$\|p_O - p_d\|$"], color=MAIN_COLOR, lw=1.2)
    else:
        ax.plot([], [], label="(no desired position)")
    ax.set_ylabel("position error [m]")
    ax.set_title(f"({next(letters)}) position error", fontsize=9)
    ax = axs[rows, 1]
    if has_q:
        ang_err = rotation_angle_between(zd, zo)
        ang_err[~(np.isfinite(zd).all(axis=1) & np.isfinite(zo).all(axis=1))] = np.nan  # a gap, not 0
        plot_lines(ax, t, ang_err, [r"angle of $R_d^\top R_O$"], color=MAIN_COLOR, lw=1.2)
    else:
        ax.plot([], [], label="(no desired orientation)")
    ax.set_ylabel("orientation error [rad]")
    ax.set_title(f"({next(letters)}) orientation error", fontsize=9)
    if not (has_p or has_q):
        for ax in axs[rows]:
            ax.text(0.5, 0.5, "no desired trajectory in this result", transform=ax.transAxes, ha="center")
    for ax in (a for a in axs.flat if a.get_visible()):
        ax.set_xlabel(TIME_LABEL)
        ax.grid(True, alpha=0.3)
        legend_right(ax)
    return mark_figure(fig, result.events)
