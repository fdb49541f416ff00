"""The paper's claims against our measured numbers: one :class:`~coopmanip.viz.report.Claim` each.

Each claim's criterion is stated next to its verdict; a claim that does not
hold is reported as such, with the measured value and the event that stopped
the run, never tuned away.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TypeGuard

import numpy as np

from ..io.results import SimulationResult
from ..viz.rate_study import CAPTION as RATE_STUDY_CAPTION
from ..viz.report import Claim
from .check import check_scenario
from .run import STOP_KINDS
from .scenario import load_scenario
from .specs import SinusoidSpec

__all__ = [
    "PAPER_FIGURES",
    "control_model",
    "figure_captions",
    "evaluate_claims",
    "SIM_ADAPTIVE",
    "SIM_PPC",
    "SIM_EARLIER",
    "EXP_ADAPTIVE",
    "EXP_PPC",
    "SIM_IMPEDANCE",
]

SIM_ADAPTIVE, SIM_PPC, SIM_EARLIER = "paper-sim-adaptive", "paper-sim-ppc", "paper-sim-ppc-earlier"
#: paper-sim-ppc sampled at the real robots' 1 kHz (paper-sim-ppc itself runs in continuous time).
SIM_PPC_1KHZ = "paper-sim-ppc-1khz"
#: The PPC claims' suffix for their rows under sampled control at 1 kHz.
SAMPLED_1KHZ = " (simulation, sampled at 1 kHz)"
EXP_ADAPTIVE, EXP_PPC = "paper-exp-adaptive", "paper-exp-ppc"
#: The decentralized impedance baseline on the adaptive case's task (not in the paper).
SIM_IMPEDANCE = "paper-sim-impedance"
#: The control-rate study's figure (coopmanip.app.rate_study, coopmanip.viz.rate_study).
RATE_STUDY_FIGURE = "rate_study_exit_vs_rate.png"

#: Our figure (PNG file name) -> the paper figure it regenerates (its LaTeX label, without ``fig:``).
PAPER_FIGURES: dict[str, str] = {
    f"{SIM_ADAPTIVE}_errors.png": "adapt_sim_errors",
    f"{SIM_ADAPTIVE}_adaptation.png": "adapt_sim_theta_dis_errors",
    f"{SIM_ADAPTIVE}_torques.png": "adapt_sim_tau",
    f"{SIM_PPC}_pose_errors.png": "ppc_pose_errors",
    f"{SIM_PPC}_velocity_errors.png": "ppc_velocity_errors",
    f"{SIM_PPC}_torques.png": "ppc_tau",
    f"{SIM_EARLIER}_pose_errors.png": "ppc_pose_errors (the earlier PPC's green lines)",
    f"{SIM_EARLIER}_velocity_errors.png": "ppc_velocity_errors (the earlier PPC)",
    "ppc_vs_earlier_pose_errors.png": "ppc_pose_errors",
    "ppc_vs_earlier_velocity_errors.png": "ppc_velocity_errors",
    "ppc_vs_earlier_torques.png": "ppc_tau",
    "earlier_tau_first_ms_earlier_torques.png": "ppc_tau_comp",
    f"{EXP_ADAPTIVE}_errors.png": "adapt_quat_errors",
    f"{EXP_ADAPTIVE}_adaptation.png": "adaptive_exp_theta_adaptation_signals",
    f"{EXP_ADAPTIVE}_torques.png": "adaptive_exp_theta_inputs",
    f"{EXP_PPC}_errors.png": "ppc_exp_theta_errors",
    f"{EXP_PPC}_torques.png": "ppc_exp_theta_inputs",
}

#: Claim (its statement) -> the figures that show it (PNG file names, in order).
_CLAIM_FIGURES: dict[str, tuple[str, ...]] = {
    "Adaptive: the pose errors converge (simulation)": (f"{SIM_ADAPTIVE}_errors.png",),
    "Adaptive: the estimates stay bounded (simulation)": (f"{SIM_ADAPTIVE}_adaptation.png",),
    "Adaptive: joint torques within 150 N m (simulation)": (f"{SIM_ADAPTIVE}_torques.png",),
    "PPC: pose and velocity errors stay inside their funnels (simulation)": (
        f"{SIM_PPC}_pose_errors.png",
        f"{SIM_PPC}_velocity_errors.png",
        RATE_STUDY_FIGURE,
    ),
    "PPC: joint torques within 150 N m (simulation)": (f"{SIM_PPC}_torques.png",),
    "PPC: pose and velocity errors stay inside their funnels" + SAMPLED_1KHZ: (
        f"{SIM_PPC_1KHZ}_pose_errors.png",
        f"{SIM_PPC_1KHZ}_velocity_errors.png",
        RATE_STUDY_FIGURE,
    ),
    "PPC: joint torques within 150 N m" + SAMPLED_1KHZ: (f"{SIM_PPC_1KHZ}_torques.png",),
    "Earlier PPC: torques peak above 150 N m in the first millisecond": ("earlier_tau_first_ms_earlier_torques.png",),
    "Earlier PPC: better transient (smaller pose error)": ("ppc_vs_earlier_pose_errors.png",),
    "Experiment (PPC): errors inside the funnels, torques within the motor limits": (
        f"{EXP_PPC}_errors.png",
        f"{EXP_PPC}_torques.png",
    ),
    "Experiment (adaptive): errors converge, torques within the motor limits": (
        f"{EXP_ADAPTIVE}_errors.png",
        f"{EXP_ADAPTIVE}_torques.png",
    ),
    "The load distribution creates no internal forces": (f"{SIM_PPC}_internal_wrench.png",),
    "Adaptive beats a decentralized impedance baseline on the same task (not in the paper)": (
        f"{SIM_ADAPTIVE}_errors.png",
        f"{SIM_IMPEDANCE}_pose.png",
    ),
}

#: Claim -> the scenarios whose runs it was checked on (their control model goes into the table).
_CLAIM_SCENARIOS: dict[str, tuple[str, ...]] = {
    "Adaptive: the pose errors converge (simulation)": (SIM_ADAPTIVE,),
    "Adaptive: the estimates stay bounded (simulation)": (SIM_ADAPTIVE,),
    "Adaptive: joint torques within 150 N m (simulation)": (SIM_ADAPTIVE,),
    "PPC: pose and velocity errors stay inside their funnels (simulation)": (SIM_PPC,),
    "PPC: joint torques within 150 N m (simulation)": (SIM_PPC,),
    "PPC: pose and velocity errors stay inside their funnels" + SAMPLED_1KHZ: (SIM_PPC_1KHZ,),
    "PPC: joint torques within 150 N m" + SAMPLED_1KHZ: (SIM_PPC_1KHZ,),
    "Earlier PPC: torques peak above 150 N m in the first millisecond": (SIM_EARLIER,),
    "Earlier PPC: better transient (smaller pose error)": (SIM_EARLIER, SIM_PPC),
    "PPC is ill-posed when the pitch reaches pi/2, the adaptive law is not": (SIM_ADAPTIVE,),
    "Experiment (PPC): errors inside the funnels, torques within the motor limits": (EXP_PPC,),
    "Experiment (adaptive): errors converge, torques within the motor limits": (EXP_ADAPTIVE,),
    "The load distribution creates no internal forces": (SIM_PPC,),
    "Adaptive beats a decentralized impedance baseline on the same task (not in the paper)": (
        SIM_ADAPTIVE,
        SIM_IMPEDANCE,
    ),
}


def control_model(res: SimulationResult) -> str:
    """How a run evaluated its controllers, from its attributes: ``"continuous"`` when the run says so
    (``attrs["control"]``), else ``"sampled, ZOH at <rate>"`` from ``control_period_s`` (s)."""
    if res.attrs.get("control") == "continuous":
        return "continuous"
    T = res.attrs.get("control_period_s")
    if not T:
        return "sampled"
    f = 1.0 / float(T)
    rate = f"{f / 1e3:.4g} kHz" if f >= 1e3 else f"{f:.4g} Hz"
    return f"sampled, ZOH at {rate}"


def figure_captions(figures: Mapping[str, Sequence[Path]] | Sequence[Path]) -> dict[str, str]:
    """Caption per figure file name: the paper figure it regenerates (:data:`PAPER_FIGURES`), or that
    it has none."""
    paths = figures if not isinstance(figures, Mapping) else [p for ps in figures.values() for p in ps]
    out = {}
    for p in paths:
        name = Path(p).name
        paper = PAPER_FIGURES.get(name)
        if name == RATE_STUDY_FIGURE:
            out[name] = RATE_STUDY_CAPTION
        else:
            out[name] = f"regenerates the paper's Fig. {paper}" if paper else "ours, no paper figure"
    return out


def _g(x: float | None) -> str:
    """A metric to 3 digits; ``n/a`` for a null one (a steady error of a run that stopped early)."""
    return "n/a" if x is None else f"{x:.3g}"


def _stop_text(m: dict) -> str:
    ev = [e for e in m.get("events", []) if e["kind"] in STOP_KINDS]
    return f"; run {m['status']}: {ev[0]['message']}" if ev else ""


@dataclass(frozen=True)
class _Test:
    """One condition of a claim's verdict, and what the note says when it is met or not (with the
    same number the verdict was decided on)."""

    passed: bool
    met: str
    unmet: str


def _claim(statement: str, measured: str, tests: Sequence[_Test], context: str = "") -> Claim:
    """A claim whose verdict and note come from the same tests: it holds when every test passes;
    the note gives the failed tests first, then the passed ones, then ``context``."""
    said = [t.unmet for t in tests if not t.passed] + [t.met for t in tests if t.passed]
    return Claim(statement, measured, all(t.passed for t in tests), "; ".join(said + ([context] if context else [])))


def _completed(m: dict) -> _Test:
    """The run lasted its whole duration (a claim about the run needs all of it)."""
    t = f"{m['sim_time_s']:.3g} s"
    return _Test(
        m["status"] == "completed",
        f"the run completed its {t}",
        f"the run {m['status']} at {t}: not shown over the whole run",
    )


def _at_most(x: float | None, limit: float, what: str, unit: str = "", of: str = "") -> _Test:
    """``what = x <= limit`` (``x`` None: not measured, which fails); ``of``: what the limit is."""
    if x is None:
        return _Test(False, "", f"{what} not measured")
    u = f" {unit}" if unit else ""
    return _Test(x <= limit, f"{what} {x:.3g}{u} <= {limit:.3g}{u}{of}", f"{what} {x:.3g}{u} > {limit:.3g}{u}{of}")


def _inside(x: float | None, what: str) -> _Test:
    """``|e|/rho < 1`` for one family of funnels (``x`` None: not measured, which fails)."""
    if x is None:
        return _Test(False, "", f"max |e|/rho {what} not measured")
    return _Test(x < 1.0, f"max |e|/rho {what} {x:.3g} < 1", f"max |e|/rho {what} {x:.3g} >= 1: a funnel was left")


def _funnel_tests(m: dict) -> list[_Test]:
    """A PPC run kept its pose and velocity errors inside their funnels over the whole run."""
    return [
        _completed(m),
        _inside(m.get("funnel_ratio_max"), "pose"),
        _inside(m.get("velocity_funnel_ratio_max"), "velocity"),
    ]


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


def _weighted_pseudo_inverse(dist, R: np.ndarray, G: np.ndarray) -> np.ndarray:
    """``W G (G^T W G)^-1`` with ``W = blkdiag(m*_i I3, R J*_i R^T)``: the distribution that minimizes
    the weighted grasp wrenches ``u^T W^-1 u`` among those with ``G^T u = f``, hence has no internal
    part (the Erhart-Hirche distribution's defining property, computed independently of it)."""
    N = len(dist.m_star)
    W = np.zeros((6 * N, 6 * N))
    for i, (m, J) in enumerate(zip(dist.m_star, dist.J_star)):
        W[6 * i : 6 * i + 3, 6 * i : 6 * i + 3] = m * np.eye(3)
        W[6 * i + 3 : 6 * i + 6, 6 * i + 3 : 6 * i + 6] = R @ J @ R.T
    return W @ G @ np.linalg.inv(G.T @ W @ G)


def _commanded_internal(res: SimulationResult, dist) -> tuple[float, float]:
    """Along the run: how far the distribution ``G_M^+`` is from the weighted pseudo-inverse of
    ``G^T`` (:func:`_weighted_pseudo_inverse`; relative, the claim: round-off), and the internal part
    of the stacked task-space commands, ``|(I - G_M^+ G^T) u| / |u|``. The latter is not zero: each
    agent forms its ``J_Mi`` at its own estimate of the object's orientation, and the estimates,
    from different kinematic chains, differ at round-off level (amplified by the PPC's
    transformation near a funnel's edge)."""
    from ..conventions import matrix_from_quat
    from ..models.grasp import distribution_matrix, grasp_matrix, internal_wrench_projector

    if "u" not in res.agents[0].controller or res.agents[0].controller["u"].shape[1] != 6:
        return float("nan"), float("nan")
    p_EO_O = _grasp_offsets(res)
    worst_d, worst_u = 0.0, 0.0
    for s in range(0, len(res.time), max(1, len(res.time) // 200)):
        R = matrix_from_quat(res.object_quat_wxyz[s])
        G = grasp_matrix([R @ p for p in p_EO_O])
        J_M = distribution_matrix(dist, R, p_EO_O)
        ref = _weighted_pseudo_inverse(dist, R, G)
        Pi = internal_wrench_projector(G, J_M)
        u = np.concatenate([a.controller["u"][s] for a in res.agents])
        worst_d = max(worst_d, float(np.abs(J_M - ref).max() / np.abs(ref).max()))
        worst_u = max(worst_u, float(np.abs(Pi @ u).max() / max(1e-12, np.abs(u).max())))
    return worst_d, worst_u


def evaluate_claims(
    results: dict[str, SimulationResult],
    metrics: dict[str, dict],
    figures: Mapping[str, Sequence[Path]] | Sequence[Path] | None = None,
) -> list:
    """The paper's claims with our numbers (``results``, ``metrics``: by built-in scenario name).

    Each claim names the control model of the runs it was checked on and, from ``figures``
    (section -> PNG paths, or a list of paths), the figures that show it.
    """
    C = _evaluate(results, metrics)
    paths = (
        []
        if figures is None
        else figures
        if not isinstance(figures, Mapping)
        else [p for ps in figures.values() for p in ps]
    )
    by_name = {Path(p).name: Path(p) for p in paths}
    out = []
    for c in C:
        figs = [by_name[n] for n in _CLAIM_FIGURES.get(c.claim, ()) if n in by_name]
        models = dict.fromkeys(
            f"{n}: {control_model(results[n])}" for n in _CLAIM_SCENARIOS.get(c.claim, ()) if n in results
        )
        model = "; ".join(models)
        if c.claim.startswith("PPC is ill-posed"):
            model = "PPC: check only, no run" + (f"; {model}" if model else "")
        out.append(replace(c, figures=figs, control_model=model))
    return out


def _ppc_claims(m: dict, suffix: str, control: str) -> list:
    """The simulation PPC's two claims on one run's metrics (``control``: its control model)."""
    if control == "continuous":
        context = "continuous time, the laws at every integrator stage, as the paper's simulation ran"
    else:
        context = (
            "zero-order hold: the printed gains need ~18 kHz on this layout (coopmanip check, control-rate study); "
            "the theorem is continuous-time"
        )
    return [
        _claim(
            "PPC: pose and velocity errors stay inside their funnels" + suffix,
            f"max |e|/rho pose {_g(m.get('funnel_ratio_max'))}, velocity {_g(m.get('velocity_funnel_ratio_max'))} "
            f"over {m['sim_time_s']:.3g} s (every control call)" + _stop_text(m),
            _funnel_tests(m),
            context,
        ),
        _claim(
            "PPC: joint torques within 150 N m" + suffix,
            f"max |tau_cmd| / 150 N m = {m['torque_ratio_max']:.3g} over {m['sim_time_s']:.3g} s (every control call)",
            [_completed(m), _at_most(m["torque_ratio_max"], 1.0, "max |tau_cmd| / 150 N m")],
            "commanded torques, before saturation",
        ),
    ]


def _has_errors(m: dict | None) -> TypeGuard[dict]:
    """Whether a scenario's metrics hold the pose-error statistics (a run that produced samples)."""
    return bool(m and "max_position_error_m" in m)


def _adaptive_convergence_claim(m: dict) -> Claim:
    p_max, o_max = m["max_position_error_m"], m["max_orientation_error_rad"]
    return _claim(
        "Adaptive: the pose errors converge (simulation)",
        f"max / last-10% position error {p_max:.3g} / "
        f"{_g(m['steady_position_error_m'])} m, "
        f"orientation {o_max:.3g} / {_g(m['steady_orientation_error_rad'])} rad" + _stop_text(m),
        [
            _completed(m),
            _at_most(m["steady_position_error_m"], 0.1 * p_max, "last-10% position error", "m", " (10 % of the worst)"),
            _at_most(m["steady_orientation_error_rad"], 0.1 * o_max, "last-10% orientation error", "rad", " (10 %)"),
        ],
    )


def _estimate_growth(r: SimulationResult) -> float:
    """The largest ``||theta_hat(t)|| / ||theta_hat(0)||`` over the agents' estimates and the
    object's (agent 0's ``theta_O_hat``)."""
    norms = [np.linalg.norm(a.controller["theta_hat"], axis=1) for a in r.agents]
    norm_O = np.linalg.norm(r.agents[0].controller["theta_O_hat"], axis=1)
    return max([n.max() / n[0] for n in norms] + [norm_O.max() / norm_O[0]])


def _adaptive_bounded_claim(m: dict, r: SimulationResult) -> Claim:
    growth = _estimate_growth(r)
    bounded = _Test(
        bool(np.isfinite(growth) and growth < 10),
        f"largest growth {growth:.3g} < 10",
        f"largest growth {growth:.3g}: not finite and below 10",
    )
    return _claim(
        "Adaptive: the estimates stay bounded (simulation)",
        f"largest ||theta_hat(t)|| / ||theta_hat(0)|| over agents and the object: {growth:.3g}",
        [_completed(m), bounded],
    )


def _adaptive_torque_claim(m: dict) -> Claim:
    return _claim(
        "Adaptive: joint torques within 150 N m (simulation)",
        f"max |tau_cmd| / 150 N m = {m['torque_ratio_max']:.3g}; against the URDF ratings "
        f"(28 N m wrists) {m['torque_ratio_urdf_max']:.3g}",
        [_at_most(m["torque_ratio_max"], 1.0, "max |tau_cmd| / 150 N m")],
        f"commanded torques, before saturation, over the {m['sim_time_s']:.3g} s simulated",
    )


def _adaptive_claims(results: dict[str, SimulationResult], metrics: dict[str, dict]) -> list[Claim]:
    """The simulated adaptive law's claims: convergence, bounded estimates, torques."""
    m = metrics.get(SIM_ADAPTIVE)
    if not _has_errors(m):
        return []
    return [
        _adaptive_convergence_claim(m),
        _adaptive_bounded_claim(m, results[SIM_ADAPTIVE]),
        _adaptive_torque_claim(m),
    ]


def _sim_ppc_claims(results: dict[str, SimulationResult], metrics: dict[str, dict]) -> list[Claim]:
    """The simulated PPC's claims, in continuous time and sampled at 1 kHz (each when it ran)."""
    out: list[Claim] = []
    for name, suffix in ((SIM_PPC, " (simulation)"), (SIM_PPC_1KHZ, SAMPLED_1KHZ)):
        if name in metrics and "max_position_error_m" in metrics[name]:
            control = results[name].attrs.get("control", "sampled") if name in results else ""
            out += _ppc_claims(metrics[name], suffix, control)
    return out


def _integral_abs_pose_error(r: SimulationResult, t_end: float) -> float:
    """``integral of ||e_s|| dt`` over ``[0, t_end]`` s (agent 0's pose error, left Riemann sum)."""
    sel = r.time <= t_end
    e = np.abs(r.agents[0].controller["e_s"][sel])
    return float(np.sum(np.linalg.norm(e, axis=1)[:-1] * np.diff(r.time[sel])))


def _earlier_ppc_claims(results: dict[str, SimulationResult], metrics: dict[str, dict]) -> list[Claim]:
    """The earlier PPC against this paper's: its first-millisecond torque peak and its transient."""
    me, mp = metrics.get(SIM_EARLIER), metrics.get(SIM_PPC)
    if not (me and mp and SIM_EARLIER in results and SIM_PPC in results):
        return []
    re_, rp = results[SIM_EARLIER], results[SIM_PPC]
    first = re_.time <= 1e-3 + 1e-12
    peak = max(float(np.abs(a.tau_cmd[first]).max()) for a in re_.agents)
    t_end = min(re_.time[-1], rp.time[-1])
    a_e, a_p = _integral_abs_pose_error(re_, t_end), _integral_abs_pose_error(rp, t_end)
    return [
        _claim(
            "Earlier PPC: torques peak above 150 N m in the first millisecond",
            f"peak |tau_cmd| over t in [0, 1 ms] = {peak:.4g} N m",
            [_Test(peak > 150.0, f"peak {peak:.4g} N m > 150 N m", f"peak {peak:.4g} N m <= 150 N m")],
        ),
        _claim(
            "Earlier PPC: better transient (smaller pose error)",
            f"integral of ||e_s|| over [0, {t_end:.3g}] s: earlier {a_e:.4g}, this paper's {a_p:.4g}" + _stop_text(me),
            [_Test(a_e < a_p, f"earlier {a_e:.4g} < {a_p:.4g}", f"earlier {a_e:.4g} >= {a_p:.4g}")],
            f"compared over the {t_end:.3g} s both runs lasted",
        ),
    ]


def _pitch_claim(metrics: dict[str, dict]) -> Claim:
    """PPC refuses a pi/6 pitch amplitude (a check, no run); the adaptive law runs it."""
    refused, msg = _pitch_ill_posed()
    m = metrics.get(SIM_ADAPTIVE)
    status = m["status"] if m else "not run"
    return _claim(
        "PPC is ill-posed when the pitch reaches pi/2, the adaptive law is not",
        f"PPC with pitch amplitude pi/6: {'refused' if refused else 'accepted'} ({msg}); adaptive with pi/6: {status}",
        [
            _Test(refused, "check refuses the PPC", "check accepts the PPC"),
            _Test(status == "completed", "the adaptive run completed", f"the adaptive run: {status}"),
        ],
    )


def _experiment_adaptive_claim(m: dict) -> Claim:
    p_max = m["max_position_error_m"]
    return _claim(
        "Experiment (adaptive): errors converge, torques within the motor limits",
        f"max / last-10% position error {p_max:.3g} / "
        f"{_g(m['steady_position_error_m'])} m; max |tau_cmd|/limit {m['torque_ratio_max']:.3g}" + _stop_text(m),
        [
            _completed(m),
            _at_most(m["steady_position_error_m"], 0.5 * p_max, "last-10% position error", "m", " (half the worst)"),
            _at_most(m["torque_ratio_max"], 1.0, "max |tau_cmd|/limit"),
        ],
        "our planar model of the WidowX arms, 120 Hz control",
    )


def _experiment_ppc_claim(m: dict) -> Claim:
    return _claim(
        "Experiment (PPC): errors inside the funnels, torques within the motor limits",
        f"max |e|/rho pose {_g(m.get('funnel_ratio_max'))}, velocity {_g(m.get('velocity_funnel_ratio_max'))}; "
        f"max |tau_cmd|/limit {m['torque_ratio_max']:.3g} over {m['sim_time_s']:.3g} s" + _stop_text(m),
        [*_funnel_tests(m), _at_most(m["torque_ratio_max"], 1.0, "max |tau_cmd|/limit")],
        "our planar model of the WidowX arms, 120 Hz control",
    )


def _experiment_claims(metrics: dict[str, dict]) -> list[Claim]:
    """The experiments' claims (the WidowX layouts), adaptive first, each when it ran."""
    out = []
    m_adaptive, m_ppc = metrics.get(EXP_ADAPTIVE), metrics.get(EXP_PPC)
    if _has_errors(m_adaptive):
        out.append(_experiment_adaptive_claim(m_adaptive))
    if _has_errors(m_ppc):
        out.append(_experiment_ppc_claim(m_ppc))
    return out


def _internal_forces_claims(results: dict[str, SimulationResult], metrics: dict[str, dict]) -> list[Claim]:
    """The load distribution's claim, on the simulated PPC's run (when it ran)."""
    from ..models.grasp import LoadDistribution

    if SIM_PPC not in results:
        return []
    scn, _ = load_scenario(SIM_PPC)
    r = results[SIM_PPC]
    d = scn.distribution
    n = len(r.agents)  # the run's own distribution: ones where the scenario leaves m*, J* open (app.build)
    dist = LoadDistribution.create(d.m_star or [1.0] * n, d.J_star or [1.0] * n, _grasp_offsets(r), d.method)
    cd, cu = _commanded_internal(r, dist)
    mm = metrics[SIM_PPC]
    # Two computations of one 6N x 6 matrix of O(1) entries (cond(G) ~ 1, W within [0.25, 1]):
    # 1e-12 is ~1e4 ulp of round-off in the inverses and products.
    weighted = _Test(
        cd < 1e-12,
        f"G_M^+ equals the weighted pseudo-inverse to {cd:.2g} (relative): the distribution that minimizes "
        "the weighted grasp wrenches, which has no internal part",
        f"G_M^+ differs from the weighted pseudo-inverse by {cd:.2g} (relative): a right inverse of G^T that "
        "is not the internal-force-free one",
    )
    return [
        _claim(
            "The load distribution creates no internal forces",
            f"G_M^+ against the weighted pseudo-inverse W G (G^T W G)^-1, relative: {cd:.2g}; internal part "
            f"of the PPC's commands, relative: {cu:.2g}; measured grasp wrenches: internal rms "
            f"{mm['internal_wrench_rms']:.3g} N",
            [weighted],
            "criterion: G_M^+ = W G (G^T W G)^-1, W = blkdiag(m*_i I3, J*_i), along the run (any right inverse "
            "of G^T would pass (I - G_M^+ G^T) G_M^+ = 0); the commands' internal part is round-off: each "
            "agent forms J_Mi at its own estimate of the object's orientation; the measured internal wrench "
            "comes from the arms' own dynamics, which the laws do not cancel exactly",
        )
    ]


def _smaller(a: float | None, b: float | None, what: str, unit: str) -> _Test:
    """``a < b`` (the adaptive law's ``what`` against the baseline's; None: not measured, which fails)."""
    if a is None or b is None:
        return _Test(False, "", f"{what} not measured (a run did not reach its steady window)")
    return _Test(a < b, f"{what} {a:.3g} < {b:.3g} {unit}", f"{what} {a:.3g} >= {b:.3g} {unit}")


def _baseline_claims(metrics: dict[str, dict]) -> list[Claim]:
    """The paper's adaptive law against the decentralized impedance baseline on the same task."""
    ma, mi = metrics.get(SIM_ADAPTIVE), metrics.get(SIM_IMPEDANCE)
    if not (_has_errors(ma) and _has_errors(mi)):
        return []
    tests = [
        _completed(ma),
        _completed(mi),
        _smaller(ma["steady_position_error_m"], mi["steady_position_error_m"], "steady position error", "m"),
        _smaller(
            ma["steady_orientation_error_rad"], mi["steady_orientation_error_rad"], "steady orientation error", "rad"
        ),
    ]
    return [
        _claim(
            "Adaptive beats a decentralized impedance baseline on the same task (not in the paper)",
            f"steady position error adaptive {_g(ma['steady_position_error_m'])} m, impedance "
            f"{_g(mi['steady_position_error_m'])} m; orientation {_g(ma['steady_orientation_error_rad'])} / "
            f"{_g(mi['steady_orientation_error_rad'])} rad; worst torque / limit {_g(ma['torque_ratio_max'])} / "
            f"{_g(mi['torque_ratio_max'])}" + _stop_text(mi),
            tests,
            "the baseline's gains are the stiffest round numbers within the torque limits (paper-sim-impedance)",
        )
    ]


def _evaluate(results: dict[str, SimulationResult], metrics: dict[str, dict]) -> list:
    """Every claim, in the table's order: each family's claims when its scenarios ran."""
    return [
        *_adaptive_claims(results, metrics),
        *_sim_ppc_claims(results, metrics),
        *_earlier_ppc_claims(results, metrics),
        _pitch_claim(metrics),
        *_experiment_claims(metrics),
        *_internal_forces_claims(results, metrics),
        *_baseline_claims(metrics),
    ]
