"""Pre-run feasibility check of a built run (``coopmanip check`` and every ``run``).

* the scenario builds: robots, grasps, the centroid condition, IK at the initial pose;
* IK of every arm along the whole desired trajectory, with the worst task-Jacobian
  condition number, smallest manipulability and smallest joint-limit margin;
* the controllers start (PPC: initial errors strictly inside their funnels, the
  pitch condition);
* the torque needed to follow the desired trajectory exactly (nominal inverse
  dynamics of the chain) against the limits, and for PPC the Appendix A bound:
  warnings, not refusals.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from ..control.base import ControllerStop
from ..control.bounds import DynamicBounds, ppc_bounds
from ..control.ppc import PPCController
from ..dynamics.coupled import AgentState, coupled_dynamics
from ..errors import InputError
from ..models.arm import (
    SingularConfigurationError,
    inverse_kinematics,
    jacobian_condition,
    manipulability,
    task_dynamics,
    task_jacobian,
)
from ..models.grasp import distribution_blocks, grasp_jacobian, grasp_jacobian_dot
from ..models.object import object_coriolis_matrix, object_gravity, object_mass_matrix
from .build import RunSetup, build_run
from .scenario import Scenario

__all__ = ["CheckReport", "check_run", "check_scenario", "MAX_CONDITION"]

log = logging.getLogger(__name__)

#: Task Jacobians worse conditioned than this (2-norm) along the desired trajectory are refused:
#: near a singularity the task-space terms amplify joint errors and torques by that factor
#: (the paper's layouts stay below 30).
MAX_CONDITION = 100.0


@dataclass
class CheckReport:
    """Findings: ``problems`` (the run would fail: not feasible), ``warnings``, ``info``."""

    ok: bool = True
    problems: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    info: list[str] = field(default_factory=list)

    def problem(self, msg: str) -> None:
        self.ok = False
        self.problems.append(msg)


def _trajectory_sweep(rs: RunSetup, rep: CheckReport, n_samples: int) -> None:
    scn = rs.scenario
    ts = np.linspace(0.0, scn.simulation.duration, n_samples)
    datas = [a.create_data() for a in rs.arms]
    qs = [rs.q0[rs.plant.q_slices[i]].copy() for i in range(len(rs.arms))]
    worst_cond = [0.0] * len(rs.arms)
    min_manip = [np.inf] * len(rs.arms)
    min_margin = [np.inf] * len(rs.arms)
    need = [np.zeros(a.nv) for a in rs.arms]
    theta_O = rs.obj_nominal.parameters()
    for t in ts:
        ds = rs.trajectory.sample(t)
        X = ds.X
        R = X.rotation
        for i, (arm, d, g) in enumerate(zip(rs.arms, datas, rs.grasps)):
            res = inverse_kinematics(arm, d, X * g.X_OE, qs[i], tol=1e-9, max_iter=300)
            if not res.success:
                c = jacobian_condition(arm, d, res.q)
                if c > MAX_CONDITION:
                    rep.problem(
                        f"arm {i} ({arm.name}): the desired trajectory goes through a kinematic singularity at "
                        f"t = {t:.2f} s (best IK: error {res.error:.2g}, condition number {c:.3g}); move the base "
                        "or change the trajectory"
                    )
                else:
                    rep.problem(
                        f"arm {i} ({arm.name}): cannot reach its grasp at t = {t:.2f} s of the desired "
                        f"trajectory (IK error {res.error:.2g}); move its base or change the trajectory"
                    )
                return
            qs[i] = res.q
            c = jacobian_condition(arm, d, res.q)
            worst_cond[i] = max(worst_cond[i], c)
            min_manip[i] = min(min_manip[i], manipulability(arm, d, res.q))
            lo, hi = arm.position_lower, arm.position_upper
            fin = np.isfinite(lo) & np.isfinite(hi)
            if np.any(fin):
                min_margin[i] = min(min_margin[i], float(np.min(np.minimum(res.q - lo, hi - res.q)[fin])))
            if c > MAX_CONDITION:
                rep.problem(
                    f"arm {i} ({arm.name}): the desired trajectory passes near a singularity at t = {t:.2f} s "
                    f"(task Jacobian condition number {c:.3g} > {MAX_CONDITION:g}); move the base or the grasp"
                )
                return
        # Torque to follow x_d exactly with the nominal models (the chain's inverse dynamics).
        v, a = ds.v, ds.a
        f_O = (
            object_mass_matrix(theta_O, R) @ a + object_coriolis_matrix(theta_O, R, v) @ v + object_gravity(theta_O, R)
        )
        blocks = distribution_blocks(rs.distribution, R, [g.p_EO_O for g in rs.grasps])
        for i, (arm, d, g) in enumerate(zip(rs.arms, datas, rs.grasps)):
            if arm.is_redundant:
                continue
            P = arm.task
            p = R @ g.p_EO_O
            Jo = grasp_jacobian(p)
            vi = Jo @ v
            try:
                Jt = task_jacobian(arm, d, qs[i])
                qd = np.linalg.solve(Jt, P.vec(vi))
                td = task_dynamics(arm, d, qs[i], qd)
            except (SingularConfigurationError, np.linalg.LinAlgError):
                continue
            ai = Jo @ a + grasp_jacobian_dot(p, v[3:]) @ v
            u = P.vec(blocks[i] @ f_O) + td.M @ P.vec(ai) + td.C @ P.vec(vi) + td.g
            need[i] = np.maximum(need[i], np.abs(td.J.T @ u))
    for i, arm in enumerate(rs.arms):
        rep.info.append(
            f"arm {i} ({arm.name}): worst condition number {worst_cond[i]:.3g}, smallest manipulability "
            f"{min_manip[i]:.3g}, smallest joint-limit margin {min_margin[i]:.3g} rad along the trajectory"
        )
        lim = rs.torque_limits[i]
        if np.any(need[i] > lim):
            j = int(np.argmax(need[i] / lim))
            rep.warnings.append(
                f"arm {i}: following the desired trajectory exactly needs {need[i][j]:.4g} N m at joint "
                f"{j} (limit {lim[j]:.4g} N m), nominal model, no disturbances"
            )
        else:
            rep.info.append(
                f"arm {i}: exact tracking needs at most {np.max(need[i] / lim):.1%} of the torque limits "
                "(nominal inverse dynamics)"
            )


def _controllers_start(rs: RunSetup, rep: CheckReport) -> None:
    """Start every controller from the exact initial state and take one step.

    ``initialize`` resets a controller completely, so the run that follows
    starts afresh from its own first sensor reading.
    """
    for i, ctrl in enumerate(rs.controllers):
        q = rs.q0[rs.plant.q_slices[i]]
        dq = rs.v0[rs.plant.v_slices[i]]
        try:
            ctrl.initialize(0.0, q, dq)
            ctrl(0.0, q, dq)
        except ControllerStop as e:
            rep.problem(str(e))
            return
        except SingularConfigurationError as e:
            rep.problem(f"agent {i}: {e}")
            return
        if i == 0 and isinstance(ctrl, PPCController):
            _appendix_a(rs, ctrl, rep)


def _appendix_a(rs: RunSetup, ctrl: PPCController, rep: CheckReport) -> None:
    """Appendix A's input bound with dynamic bounds estimated from the nominal model at x_O(0)."""
    P = rs.arms[0].task
    scn = rs.scenario
    rho_s0, rho_v0 = ctrl.rho(0.0)
    datas = [a.create_data() for a in rs.arms]
    agents = [
        AgentState(a, d, g, rs.q0[rs.plant.q_slices[i]], rs.v0[rs.plant.v_slices[i]])
        for i, (a, d, g) in enumerate(zip(rs.arms, datas, rs.grasps))
    ]
    try:
        cd = coupled_dynamics(agents, rs.obj_nominal)
    except SingularConfigurationError:
        return
    ev = np.linalg.eigvalsh(cd.M)
    samples = [rs.trajectory.sample(t) for t in np.linspace(0, scn.simulation.duration, 200)]
    xd_dot = max(np.linalg.norm(P.vec(np.concatenate((s.v[:3], s.eta_dot)))) for s in samples)
    theta_bar = max(abs(s.eta[1]) for s in samples)
    dyn = DynamicBounds(
        float(ev[0]),
        float(ev[-1]),
        float(np.linalg.norm(cd.C, 2)),
        float(np.linalg.norm(cd.g)),
        0.0,
        float(xd_dot),
        0.0,
    )
    # The initial transformed errors enter only through max(||eps(0)||, ...): the
    # terms in rho_0 B / (2 g) dominate for the paper's funnels, so 0 is used.
    try:
        b = ppc_bounds(
            P,
            ctrl.g.g_s,
            ctrl.g.g_v,
            rho_s0,
            ctrl.inf_s,
            ctrl.l_s,
            rho_v0,
            ctrl.inf_v,
            ctrl.l_v,
            0.0,
            0.0,
            theta_bar if P.is_spatial else 0.0,
            rs.distribution,
            [g.p_EO_O for g in rs.grasps],
            dyn,
        )
    except ValueError as e:
        rep.warnings.append(f"Appendix A bound not available: {e}")
        return
    rep.info.append(
        f"Appendix A (dynamic bounds estimated at x_O(0); vdot_r and d terms omitted): eps_s_bar = "
        f"{b.eps_s_bar:.3g}, eps_v_bar = {b.eps_v_bar:.3g}, ||u_i|| <= "
        f"{', '.join(f'{u:.3g}' for u in b.u_i_bar)} (inf: the sufficient bound is vacuous)"
    )
    lim = min(float(np.min(l)) for l in rs.torque_limits)
    if np.max(b.u_i_bar) > lim:
        rep.warnings.append(
            f"Appendix A input bound {np.max(b.u_i_bar):.3g} exceeds the smallest torque limit "
            f"{lim:.3g} N m (the bound is sufficient, not tight)"
        )


def check_run(rs: RunSetup, n_samples: int = 200) -> CheckReport:
    """Every check of a built run; problems make ``ok`` false (exit status 2 in the CLI)."""
    rep = CheckReport()
    _trajectory_sweep(rs, rep, n_samples)
    if rep.ok:
        _controllers_start(rs, rep)
    return rep


def check_scenario(scn: Scenario, text: str = "", n_samples: int = 200) -> CheckReport:
    """Build the scenario and check it; a scenario that does not build is one problem."""
    try:
        rs = build_run(scn, text)
    except InputError as e:  # a field, unknown robot, centroid, unreachable grasp, ...
        rep = CheckReport()
        rep.problem(str(e))
        return rep
    return check_run(rs, n_samples)
