"""Scalar metrics of a run, as written to ``metrics.json`` (fields in docs/scenarios.md)."""

from __future__ import annotations

import numpy as np

from ..conventions import rotation_angle_between
from ..io.results import SimulationResult

__all__ = ["compute_metrics"]


def _funnel_ratio(r: SimulationResult, e: str, rho: str) -> float | None:
    vals = [np.max(np.abs(a.controller[e]) / a.controller[rho]) for a in r.agents if e in a.controller]
    vals = [v for v in vals if np.isfinite(v)]
    return float(max(vals)) if vals else None


def compute_metrics(r: SimulationResult, scenario: str, controller: str) -> dict:
    """Metrics of one run. Errors are taken against the logged desired trajectory;
    "steady" means the maximum over the last 10 % of the logged samples."""
    T = len(r.time)
    sim_time = float(r.time[-1] + r.attrs.get("dt", 0.0)) if T else 0.0
    wall = float(r.attrs.get("wall_time_s", float("nan")))
    m: dict = {
        "scenario": scenario,
        "backend": r.attrs.get("backend", "pinocchio"),
        "implementation": r.attrs.get("implementation", "python"),
        "controller": controller,
        "status": r.status,
        "sim_time_s": sim_time,
        "wall_time_s": wall,
        "realtime_factor": sim_time / wall if wall > 0 else None,
        "events": [e.to_dict() for e in r.events],
    }
    if T == 0:
        return m
    pos_err = np.linalg.norm(r.object_position - r.desired_position, axis=1)
    ang_err = rotation_angle_between(r.object_quat_wxyz, r.desired_quat_wxyz)
    tail = slice(int(0.9 * T), T)
    m["max_position_error_m"] = float(np.nanmax(pos_err))
    m["max_orientation_error_rad"] = float(np.nanmax(ang_err))
    m["steady_position_error_m"] = float(np.nanmax(pos_err[tail]))
    m["steady_orientation_error_rad"] = float(np.nanmax(ang_err[tail]))
    m["funnel_ratio_max"] = _funnel_ratio(r, "e_s", "rho_s")
    m["velocity_funnel_ratio_max"] = _funnel_ratio(r, "e_v", "rho_v")
    ratios, urdf_ratios, peaks, sat, n = [], [], [], 0, 0
    for a in r.agents:
        lim = np.asarray(a.attrs["torque_limit"], float)
        ulim = np.asarray(a.attrs["urdf_effort_limit"], float)
        tc = np.abs(a.tau_cmd)
        ratios.append(float(np.max(tc / lim)))
        urdf_ratios.append(float(np.max(tc / ulim)))
        peaks.append(float(np.max(tc)))
        sat += int(np.sum(tc > lim * (1 + 1e-12)))
        n += tc.size
    m["torque_ratio_max"] = max(ratios)
    m["torque_ratio_urdf_max"] = max(urdf_ratios)
    m["torque_peak_Nm"] = peaks
    m["saturated_fraction"] = sat / n if n else 0.0
    m["internal_wrench_rms"] = float(np.sqrt(np.mean(np.sum(r.internal_wrench**2, axis=1))))
    m["constraint_residual_max"] = float(np.max(r.constraint_residual))
    return m
