"""Scalar metrics of a run, as written to ``metrics.json`` (fields in docs/scenarios.md and docs/results.md)."""

from __future__ import annotations

import numpy as np

from ..conventions import rotation_angle_between
from ..io.results import SimulationResult
from ..sim.events import CONTINUING, PHYSICS, UNPHYSICAL

__all__ = ["SCALAR_METRICS", "STEADY_FRACTION", "compute_metrics", "steady_window"]

#: The steady window is the last ``STEADY_FRACTION`` of the planned duration.
STEADY_FRACTION = 0.1
_STOP_RATIO = {"e_s": "funnel_ratio_max", "e_v": "velocity_funnel_ratio_max"}  # a funnel exit's quantity

#: The scalar metrics of :func:`compute_metrics` (a sweep's metric columns), name -> unit ("" for a ratio
#: or a count). ``wall_s`` is the sweep's own: a run's wall time with building, as the sweep measured it.
SCALAR_METRICS: dict[str, str] = {
    "sim_time_s": "s",
    "wall_time_s": "s",
    "realtime_factor": "",
    "max_position_error_m": "m",
    "max_orientation_error_rad": "rad",
    "steady_position_error_m": "m",
    "steady_orientation_error_rad": "rad",
    "funnel_ratio_max": "",
    "velocity_funnel_ratio_max": "",
    "torque_ratio_max": "",
    "torque_ratio_urdf_max": "",
    "saturated_fraction": "",
    "clipped_calls": "",
    "internal_wrench_rms": "N, N m",
    "constraint_residual_max": "",
    "wall_s": "s",
}


def _funnel_ratio(r: SimulationResult, e: str, rho: str) -> float | None:
    vals = [np.max(np.abs(a.controller[e]) / a.controller[rho]) for a in r.agents if e in a.controller]
    vals = [v for v in vals if np.isfinite(v)]
    return float(max(vals)) if vals else None


def steady_window(r: SimulationResult) -> tuple[tuple[float, float] | None, str | None]:
    """``((t0, t1), None)``: the steady window [s] of a run that covered it, or ``(None, reason)``.

    The window is the last :data:`STEADY_FRACTION` of the planned duration
    (``attrs["duration_s"]``; files without it: the logged span of a completed
    run). A run that stopped before its end (any status but ``completed``) has
    no steady errors, with the reason saying when it stopped; an ``unphysical`` run
    (:data:`~coopmanip.sim.events.UNPHYSICAL`: it ran to its end, but a grasp drifted open or an
    internal wrench went beyond the arms' bound) has none either, its first such event the reason.
    """
    T = len(r.time)
    if T == 0:
        return None, "nothing was logged"
    t_end = float(r.time[-1])
    planned = r.attrs.get("duration_s")
    if planned is None:
        if r.status != "completed":
            return None, f"run {r.status} at {t_end:.3g} s and its planned duration is not in the result"
        planned = t_end + float(r.attrs.get("dt", 0.0))
    planned = float(planned)
    t0 = float(r.time[0]) + (1.0 - STEADY_FRACTION) * (planned - float(r.time[0]))
    last = f"last {STEADY_FRACTION * (planned - float(r.time[0])):.3g} s"
    if r.status == UNPHYSICAL:  # it ran to its end, but not as the rigid chain it simulates
        first = next((e for e in r.events if e.kind in PHYSICS), None)
        return None, f"run unphysical: {first.message if first else 'its physics left the valid range'}"
    if r.status != "completed":
        stops = [e.time for e in r.events if np.isfinite(e.time) and e.kind not in CONTINUING]
        stop = stops[0] if stops else t_end
        if stop < t0:
            return None, f"run {r.status} at {stop:.3g} s, before the steady window ({last}, from {t0:.3g} s) began"
        return None, f"run {r.status} at {stop:.3g} s, before the steady window ({last}) ended at {planned:.3g} s"
    if not np.any(r.time >= t0):
        return None, f"no sample logged in the steady window ({last}, from {t0:.3g} s)"
    return (t0, planned), None


def _torque_and_funnel_metrics(r: SimulationResult, m: dict) -> dict:
    """The torque ratios, peaks and saturated share, and the funnel ratios over every control call
    (``m``'s logged-sample funnel ratios raised to them); the keys updated."""
    m = dict(m)
    ratios, urdf_ratios, peaks, sat, n = [], [], [], 0, 0
    every_call = all("control_calls" in a.attrs for a in r.agents)
    for a in r.agents:
        lim = np.asarray(a.attrs["torque_limit"], float)
        ulim = np.asarray(a.attrs["urdf_effort_limit"], float)
        if every_call:
            # Over every control call (ControlStats), not only the logged samples.
            tc = np.asarray(a.attrs["control_tau_cmd_peak"], float)
            sat += int(a.attrs["control_saturated"])
            n += int(a.attrs["control_calls"]) * tc.size
        else:  # results written before the statistics existed
            tc = np.abs(a.tau_cmd)
            sat += int(np.sum(tc > lim * (1 + 1e-12)))
            n += tc.size
        ratios.append(float(np.max(tc / lim)) if tc.size else 0.0)
        urdf_ratios.append(float(np.max(tc / ulim)) if tc.size else 0.0)
        peaks.append(float(np.max(tc)) if tc.size else 0.0)
    if every_call:
        for key, attr in (
            ("funnel_ratio_max", "control_funnel_ratio_max"),
            ("velocity_funnel_ratio_max", "control_velocity_funnel_ratio_max"),
        ):
            vals = [float(a.attrs[attr]) for a in r.agents if np.isfinite(a.attrs[attr])]
            if vals:
                m[key] = max(vals)
    # The call that stopped the run is not in the statistics; its ratio is the stop event's
    # (a run that left a funnel must not read as kept: max |e|/rho >= 1).
    for e in r.events:
        ratio = _STOP_RATIO.get(e.quantity.split("[")[0]) if e.kind == "controller_stop" else None
        if ratio is not None and e.value is not None and np.isfinite(e.value):
            m[ratio] = max(m[ratio], float(e.value)) if m[ratio] is not None else float(e.value)
    m["torque_ratio_max"] = max(ratios)
    m["torque_ratio_urdf_max"] = max(urdf_ratios)
    m["torque_peak_Nm"] = peaks
    m["saturated_fraction"] = sat / n if n else 0.0
    # PPC with on_funnel_exit = "clip": control calls that clipped a ratio xi (the printed law would have stopped)
    m["clipped_calls"] = sum(int(a.attrs.get("control_clipped_calls", 0)) for a in r.agents)
    m["metrics_over"] = "every control call" if every_call else "logged samples"
    return m


def compute_metrics(r: SimulationResult, scenario: str, controller: str) -> dict:
    """Metrics of one run. Errors [m, rad] are taken against the logged desired trajectory;
    the "steady" errors are the maxima over the steady window (:func:`steady_window`),
    ``None`` for a run that did not cover it, with the reason in ``steady_reason``."""
    T = len(r.time)
    sim_time = float(r.time[-1] + r.attrs.get("dt", 0.0)) if T else 0.0
    if r.status == "completed" and "duration_s" in r.attrs:  # the last row need not be the last step
        sim_time = float(r.attrs["duration_s"])
    wall = float(r.attrs.get("wall_time_s", float("nan")))
    m: dict = {
        "scenario": scenario,
        "backend": r.attrs.get("backend", "pinocchio"),
        "implementation": r.attrs.get("implementation", "python"),
        "implementation_reason": r.attrs.get("implementation_reason", ""),
        "transport": r.attrs.get("transport", "in_process"),
        "chain_solver": r.attrs.get("chain_solver", ""),
        "controller": controller,
        "control": r.attrs.get("control", "sampled"),
        "status": r.status,
        "sim_time_s": sim_time,
        "wall_time_s": wall,
        "realtime_factor": sim_time / wall if wall > 0 else None,
        "events": [e.to_dict() for e in r.events],
    }
    if m["control"] == "continuous":  # the integrator's work (coopmanip.sim.continuous.ContinuousStats)
        m["integrator"] = {k: r.attrs[k] for k in ("integrator", "rtol", "atol") if k in r.attrs} | {
            k.removeprefix("continuous_"): r.attrs[k] for k in r.attrs if k.startswith("continuous_")
        }
    if T == 0:
        return m
    pos_err = np.linalg.norm(r.object_position - r.desired_position, axis=1)
    ang_err = rotation_angle_between(r.object_quat_wxyz, r.desired_quat_wxyz)
    m["max_position_error_m"] = float(np.nanmax(pos_err))
    m["max_orientation_error_rad"] = float(np.nanmax(ang_err))
    window, reason = steady_window(r)
    tail = r.time >= window[0] if window is not None else None
    m["steady_window_s"] = list(window) if window is not None else None
    m["steady_position_error_m"] = float(np.nanmax(pos_err[tail])) if tail is not None else None
    m["steady_orientation_error_rad"] = float(np.nanmax(ang_err[tail])) if tail is not None else None
    m["steady_reason"] = reason
    m["funnel_ratio_max"] = _funnel_ratio(r, "e_s", "rho_s")
    m["velocity_funnel_ratio_max"] = _funnel_ratio(r, "e_v", "rho_v")
    m |= _torque_and_funnel_metrics(r, m)
    m["internal_wrench_rms"] = float(np.sqrt(np.mean(np.sum(r.internal_wrench**2, axis=1))))
    m["constraint_residual_max"] = float(np.max(r.constraint_residual))
    return m
