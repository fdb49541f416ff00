"""The paper's claims against our measured numbers: one :class:`~coopmanip.viz.report.Claim` each.

Each claim's criterion is stated next to its verdict; a claim that does not
hold is reported as such, with the measured value and the event that stopped
the run, never tuned away.
"""

from __future__ import annotations

import numpy as np

from ..io.results import SimulationResult
from ..viz.report import Claim
from .check import check_scenario
from .run import STOP_KINDS
from .scenario import load_scenario
from .specs import SinusoidSpec

__all__ = ["evaluate_claims", "SIM_ADAPTIVE", "SIM_PPC", "SIM_EARLIER", "EXP_ADAPTIVE", "EXP_PPC"]

SIM_ADAPTIVE, SIM_PPC, SIM_EARLIER = "paper-sim-adaptive", "paper-sim-ppc", "paper-sim-ppc-earlier"
EXP_ADAPTIVE, EXP_PPC = "paper-exp-adaptive", "paper-exp-ppc"


def _g(x: float | None) -> str:
    """A metric to 3 digits; ``n/a`` for a null one (a steady error of a run that stopped early)."""
    return "n/a" if x is None else f"{x:.3g}"


def _stop_text(m: dict) -> str:
    ev = [e for e in m.get("events", []) if e["kind"] in STOP_KINDS]
    return f"; run {m['status']}: {ev[0]['message']}" if ev else ""


def _pitch_ill_posed() -> tuple[bool, str]:
    """The PPC scenario with the adaptive scenario's pitch amplitude pi/6 must be refused."""
    scn, text = load_scenario(SIM_PPC)
    traj = scn.trajectory
    assert isinstance(traj, SinusoidSpec)  # the built-in PPC scenario tracks a sinusoid
    amp = list(traj.amplitude)
    amp[4] = np.pi / 6
    scn2 = scn.model_copy(update={"trajectory": traj.model_copy(update={"amplitude": tuple(amp)})})
    rep = check_scenario(scn2, text, n_samples=50)
    refused = (not rep.ok) and any("ill-posed" in p for p in rep.problems)
    return refused, (rep.problems[0] if rep.problems else "accepted")


def _grasp_offsets(res: SimulationResult) -> list[np.ndarray]:
    """``p_EO_O`` of every agent from the result's ``grasp_position`` / ``grasp_quat_wxyz`` (X_EO)."""
    from ..conventions import matrix_from_quat

    return [
        matrix_from_quat(np.asarray(a.attrs["grasp_quat_wxyz"])).T @ np.asarray(a.attrs["grasp_position"])
        for a in res.agents
    ]


def _commanded_internal(res: SimulationResult, dist) -> float:
    """Largest internal part ``|(I - G_M^+ G^T) u| / |u|`` of the stacked task-space commands."""
    from ..conventions import matrix_from_quat
    from ..models.grasp import distribution_matrix, grasp_matrix, internal_wrench_projector

    if "u" not in res.agents[0].controller or res.agents[0].controller["u"].shape[1] != 6:
        return float("nan")
    p_EO_O = _grasp_offsets(res)
    worst = 0.0
    for s in range(0, len(res.time), max(1, len(res.time) // 200)):
        R = matrix_from_quat(res.object_quat_wxyz[s])
        G = grasp_matrix([R @ p for p in p_EO_O])
        Pi = internal_wrench_projector(G, distribution_matrix(dist, R, p_EO_O))
        u = np.concatenate([a.controller["u"][s] for a in res.agents])
        worst = max(worst, float(np.abs(Pi @ u).max() / max(1e-12, np.abs(u).max())))
    return worst


def evaluate_claims(results: dict[str, SimulationResult], metrics: dict[str, dict]) -> list:
    """The paper's claims with our numbers (``results``, ``metrics``: by built-in scenario name)."""
    C = []
    m = metrics.get(SIM_ADAPTIVE)
    if m and "max_position_error_m" in m:
        ok = (
            m["status"] == "completed"
            and m["steady_position_error_m"] <= 0.1 * m["max_position_error_m"]
            and m["steady_orientation_error_rad"] <= 0.1 * m["max_orientation_error_rad"]
        )
        C.append(
            Claim(
                "Adaptive: the pose errors converge (simulation)",
                f"max / last-10% position error {m['max_position_error_m']:.3g} / "
                f"{_g(m['steady_position_error_m'])} m, "
                f"orientation {m['max_orientation_error_rad']:.3g} / {_g(m['steady_orientation_error_rad'])} rad"
                + _stop_text(m),
                ok,
                "criterion: steady errors at most 10 % of the worst, run completed",
            )
        )
        r = results[SIM_ADAPTIVE]
        norms = [np.linalg.norm(a.controller["theta_hat"], axis=1) for a in r.agents]
        norm_O = np.linalg.norm(r.agents[0].controller["theta_O_hat"], axis=1)
        growth = max([n.max() / n[0] for n in norms] + [norm_O.max() / norm_O[0]])
        ok = bool(np.isfinite(growth) and growth < 10 and m["status"] == "completed")
        C.append(
            Claim(
                "Adaptive: the estimates stay bounded (simulation)",
                f"largest ||theta_hat(t)|| / ||theta_hat(0)|| over agents and the object: {growth:.3g}",
                ok,
                "criterion: finite and below 10 over the run",
            )
        )
        C.append(
            Claim(
                "Adaptive: joint torques within 150 N m (simulation)",
                f"max |tau_cmd| / 150 N m = {m['torque_ratio_max']:.3g}; against the URDF ratings "
                f"(28 N m wrists) {m['torque_ratio_urdf_max']:.3g}",
                m["torque_ratio_max"] <= 1.0,
                "commanded torques, before saturation",
            )
        )
    m = metrics.get(SIM_PPC)
    if m and "max_position_error_m" in m:
        inside = (
            m["status"] == "completed"
            and (m["funnel_ratio_max"] or 2) < 1
            and (m["velocity_funnel_ratio_max"] or 2) < 1
        )
        C.append(
            Claim(
                "PPC: pose and velocity errors stay inside their funnels (simulation)",
                f"max |e|/rho pose {m['funnel_ratio_max']:.3g}, velocity {m['velocity_funnel_ratio_max']:.3g} "
                f"over {m['sim_time_s']:.3g} s" + _stop_text(m),
                inside,
                "sampled at 1 kHz; the theorem is continuous-time (see docs/reproduction.md)",
            )
        )
        C.append(
            Claim(
                "PPC: joint torques within 150 N m (simulation)",
                f"max |tau_cmd| / 150 N m = {m['torque_ratio_max']:.3g} over {m['sim_time_s']:.3g} s",
                m["torque_ratio_max"] <= 1.0 and m["status"] == "completed",
                "holds only over the simulated time when the run stopped early",
            )
        )
    me, mp = metrics.get(SIM_EARLIER), metrics.get(SIM_PPC)
    if me and mp and SIM_EARLIER in results and SIM_PPC in results:
        re_, rp = results[SIM_EARLIER], results[SIM_PPC]
        first = re_.time <= 1e-3 + 1e-12
        peak = max(float(np.abs(a.tau_cmd[first]).max()) for a in re_.agents)
        C.append(
            Claim(
                "Earlier PPC: torques peak above 150 N m in the first millisecond",
                f"peak |tau_cmd| over t in [0, 1 ms] = {peak:.4g} N m",
                peak > 150.0,
                "",
            )
        )
        t_end = min(re_.time[-1], rp.time[-1])

        def iae(r):
            sel = r.time <= t_end
            e = np.abs(r.agents[0].controller["e_s"][sel])
            return float(np.sum(np.linalg.norm(e, axis=1)[:-1] * np.diff(r.time[sel])))

        a_e, a_p = iae(re_), iae(rp)
        C.append(
            Claim(
                "Earlier PPC: better transient (smaller pose error)",
                f"integral of ||e_s|| over [0, {t_end:.3g}] s: earlier {a_e:.4g}, this paper's {a_p:.4g}"
                + _stop_text(me),
                a_e < a_p,
                "compared over the time both runs lasted",
            )
        )
    refused, msg = _pitch_ill_posed()
    m = metrics.get(SIM_ADAPTIVE)
    adaptive_ok = bool(m and m["status"] == "completed")
    C.append(
        Claim(
            "PPC is ill-posed when the pitch reaches pi/2, the adaptive law is not",
            f"PPC with pitch amplitude pi/6: {'refused' if refused else 'accepted'} ({msg}); adaptive with "
            f"pi/6: {m['status'] if m else 'not run'}",
            refused and adaptive_ok,
            "",
        )
    )
    for name, label in ((EXP_ADAPTIVE, "adaptive"), (EXP_PPC, "PPC")):
        m = metrics.get(name)
        if not m or "max_position_error_m" not in m:
            continue
        within = m["torque_ratio_max"] <= 1.0
        if label == "PPC":
            inside = (
                m["status"] == "completed"
                and (m["funnel_ratio_max"] or 2) < 1
                and (m["velocity_funnel_ratio_max"] or 2) < 1
            )
            C.append(
                Claim(
                    "Experiment (PPC): errors inside the funnels, torques within the motor limits",
                    f"max |e|/rho pose {m['funnel_ratio_max']:.3g}, velocity {m['velocity_funnel_ratio_max']:.3g}; "
                    f"max |tau_cmd|/limit {m['torque_ratio_max']:.3g} over {m['sim_time_s']:.3g} s" + _stop_text(m),
                    inside and within,
                    "our planar model of the WidowX arms, 120 Hz control",
                )
            )
        else:
            C.append(
                Claim(
                    "Experiment (adaptive): errors converge, torques within the motor limits",
                    f"max / last-10% position error {m['max_position_error_m']:.3g} / "
                    f"{_g(m['steady_position_error_m'])} m; max |tau_cmd|/limit {m['torque_ratio_max']:.3g}"
                    + _stop_text(m),
                    within
                    and m["status"] == "completed"
                    and m["steady_position_error_m"] <= 0.5 * m["max_position_error_m"],
                    "our planar model of the WidowX arms, 120 Hz control",
                )
            )
    if SIM_PPC in results:
        from ..models.grasp import LoadDistribution

        scn, _ = load_scenario(SIM_PPC)
        r = results[SIM_PPC]
        d = scn.distribution
        n = len(r.agents)  # the run's own distribution: ones where the scenario leaves m*, J* open (app.build)
        dist = LoadDistribution.create(d.m_star or [1.0] * n, d.J_star or [1.0] * n, _grasp_offsets(r), d.method)
        ci = _commanded_internal(r, dist)
        mm = metrics[SIM_PPC]
        C.append(
            Claim(
                "The load distribution creates no internal forces",
                f"internal part of the PPC's commands, relative: {ci:.2g}; measured grasp wrenches: internal "
                f"rms {mm['internal_wrench_rms']:.3g} N (the arms' own uncompensated dynamics)",
                ci < 1e-9,
                "criterion: (I - G_M^+ G^T) u = 0 for the distributed commands",
            )
        )
    return C
