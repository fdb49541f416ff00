"""Pre-run feasibility check of a built run (``coopmanip check`` and every ``run``).

* the scenario builds: robots, the task fits the arm (enough joints), grasps, the
  centroid condition, IK at the initial pose; gains finite and positive (schema);
* no two arms share a base position or a grasp point (closer than 1 mm);
* IK of every arm along the whole desired trajectory (``n_samples`` samples, 200 by
  default: every ``duration / 199`` s, 0.2 s for the paper's 40 s runs), each grasp closed
  also in the coordinates the arm's task does not control (a planar arm's grasp must stay in
  its plane: :func:`~coopmanip.models.arm.off_task_error`), with the worst
  task-Jacobian condition number, smallest manipulability and smallest joint-limit margin;
* collisions at the same samples, with the robots' URDF collision geometry
  (:mod:`coopmanip.models.collision`): arm-arm (bases included: footprints),
  arm-object (the box), every pair at least ``[check] collision_margin`` apart (default
  :data:`COLLISION_MARGIN`; ``[check] collisions = "warn"`` lists them as warnings instead);
* the controllers start (PPC: initial errors strictly inside their funnels, the
  pitch condition) and their first torque command against the limits;
* the torque needed to follow the desired trajectory exactly (nominal inverse
  dynamics of the chain, minimum-norm joint motion for redundant arms) against the
  limits, and for PPC the Appendix A bound: warnings, not refusals;
* for PPC, the sampled-data margin ``T lambda_max(M~^-1 K)`` along the desired trajectory
  (:mod:`coopmanip.app.sampled_data`): a warning when the control rate is below the
  rate that keeps it under 2 for the whole run.

Joints are numbered from 1, with their URDF names; arms (agents) from 0, as in
the scenario's ``arms`` list.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..control.base import ControllerStop
from ..control.bounds import DynamicBounds, ppc_bounds
from ..control.laws import schema_of
from ..control.ppc import PPCController, as_ppc
from ..dynamics.coupled import AgentState, coupled_dynamics
from ..errors import InputError
from ..io.memory import gib
from ..models.arm import (
    ArmData,
    ArmModel,
    SingularConfigurationError,
    ee_jacobian_dot,
    inverse_kinematics,
    jacobian_condition,
    joint_label,
    manipulability,
    off_task_error,
    task_jacobian,
)
from ..models.collision import Clearance, arm_geometry, object_body, scene_clearances
from ..models.grasp import distribution_blocks, grasp_jacobian, grasp_jacobian_dot
from ..models.object import object_coriolis_matrix, object_gravity, object_mass_matrix
from ..sim.budget import MAX_STEPS, run_budget
from .build import RunSetup, build_run
from .sampled_data import SampledDataEstimate, sampled_data_estimate
from .scenario import Scenario
from .specs import CheckSpec

__all__ = [
    "CheckReport",
    "check_run",
    "check_scenario",
    "exact_tracking_torque",
    "MAX_CONDITION",
    "COLLISION_MARGIN",
    "SAME_POINT",
]

log = logging.getLogger(__name__)

#: Task Jacobians worse conditioned than this (2-norm) along the desired trajectory are refused:
#: near a singularity the task-space terms amplify joint errors and torques by that factor
#: (the paper's layouts stay below 30).
MAX_CONDITION = 100.0
#: Default smallest distance (m) allowed between two collision bodies along the desired trajectory
#: (``[check] collision_margin``): tracking errors of a few mm must not make them touch.
COLLISION_MARGIN: float = CheckSpec.model_fields["collision_margin"].default
#: Two bases or two grasp points closer than this (m) are the same one.
SAME_POINT = 1e-3
#: At most this many colliding pairs are listed.
MAX_COLLISIONS = 5


@dataclass
class CheckReport:
    """Findings: ``problems`` (the run would fail: not feasible), ``warnings``, ``info``;
    ``sampled_data``: the PPC's sampled-data estimate (None for other controllers)."""

    ok: bool = True
    problems: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    info: list[str] = field(default_factory=list)
    sampled_data: SampledDataEstimate | None = None

    def problem(self, msg: str) -> None:
        self.ok = False
        self.problems.append(msg)


def exact_tracking_torque(
    arm: ArmModel, data: ArmData, q: np.ndarray, v_E: np.ndarray, a_E: np.ndarray, w_E: np.ndarray
) -> np.ndarray:
    """Joint torques (N m) that move the end effector with twist ``v_E`` and its derivative
    ``a_E`` (6-vectors ``[linear; angular]``, world axes, m/s, rad/s, m/s^2, rad/s^2) while it
    applies the wrench ``w_E`` (N, N m, world axes, at the end-effector origin) on the object.

    ``qdot = J^+ P v_E``, ``qddot = J^+ (P a_E - Jdot qdot)`` with the task Jacobian ``J``
    (the inverse for a square arm, the minimum-norm motion for a redundant one), and
    ``tau = M qddot + C qdot + g + J^T P w_E`` (RNEA). For a square arm this equals
    ``J^T (M_i P a_E + C_i P v_E + g_i + P w_E)`` of the task-space terms.
    """
    P = arm.task
    J = task_jacobian(arm, data, q)
    J_pinv = np.linalg.pinv(J)
    qd = J_pinv @ P.vec(v_E)
    Jd = P.rows_of(ee_jacobian_dot(arm, data, q, qd))
    qdd = J_pinv @ (P.vec(a_E) - Jd @ qd)
    return pin.rnea(arm.model, data.pin_data, q, qd, qdd).copy() + J.T @ P.vec(w_E)


@dataclass
class _Samples:
    """The sweep's samples: times (s), each arm's IK solution and the object pose."""

    times: list[float] = field(default_factory=list)
    qs: list[list[np.ndarray]] = field(default_factory=list)
    X_WO: list[pin.SE3] = field(default_factory=list)


@dataclass
class _Kinematics:
    """Per arm along the sweep: the worst task-Jacobian condition number, the smallest
    manipulability, the smallest joint-limit margin (rad) and its joint."""

    cond: list[float]
    manip: list[float]
    margin: list[float]
    joint: list[int]

    @staticmethod
    def create(n: int) -> _Kinematics:
        return _Kinematics([0.0] * n, [np.inf] * n, [np.inf] * n, [0] * n)

    def add(self, i: int, arm: ArmModel, d: ArmData, q: np.ndarray, c: float) -> None:
        self.cond[i] = max(self.cond[i], c)
        self.manip[i] = min(self.manip[i], manipulability(arm, d, q))
        lo, hi = arm.position_lower, arm.position_upper
        fin = np.isfinite(lo) & np.isfinite(hi)
        if np.any(fin):
            gap = np.where(fin, np.minimum(q - lo, hi - q), np.inf)
            k = int(np.argmin(gap))
            if gap[k] < self.margin[i]:
                self.margin[i], self.joint[i] = float(gap[k]), k


def _sample_ik(rs: RunSetup, rep: CheckReport, datas: list, qs: list, t: float, X: pin.SE3, kin: _Kinematics) -> bool:
    """IK of every arm onto its grasp at object pose ``X`` (time ``t``, s), warm-started from
    ``qs`` (updated); False (with the problem on ``rep``) when an arm cannot reach or close its
    grasp there or passes near a singularity."""
    for i, (arm, d, g) in enumerate(zip(rs.arms, datas, rs.grasps)):
        res = inverse_kinematics(arm, d, X * g.X_OE, qs[i], tol=1e-9)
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
                    f"trajectory ({res.message}); move its base or change the trajectory"
                )
            return False
        miss = off_task_error(arm, d, res.q, X * g.X_OE)
        if not miss.closes:
            rep.problem(
                f"arm {i} ({arm.name}): its grasp cannot be closed at t = {t:.2f} s of the desired trajectory: "
                f"the end effector is {miss.describe()}, outside the {arm.task.name} coordinates the arm "
                "moves in; keep the trajectory in the arms' plane of motion or use spatial arms"
            )
            return False
        qs[i] = res.q
        c = jacobian_condition(arm, d, res.q)
        kin.add(i, arm, d, res.q, c)
        if c > MAX_CONDITION:
            rep.problem(
                f"arm {i} ({arm.name}): the desired trajectory passes near a singularity at t = {t:.2f} s "
                f"(task Jacobian condition number {c:.3g} > {MAX_CONDITION:g}); move the base or the grasp"
            )
            return False
    return True


def _trajectory_sweep(rs: RunSetup, rep: CheckReport, n_samples: int) -> _Samples:
    scn = rs.scenario
    ts = np.linspace(0.0, scn.simulation.duration, n_samples)
    datas = [a.create_data() for a in rs.arms]
    qs = [rs.q0[rs.plant.q_slices[i]].copy() for i in range(len(rs.arms))]
    kin = _Kinematics.create(len(rs.arms))
    need = [np.zeros(a.nv) for a in rs.arms]
    theta_O = rs.obj_nominal.parameters()
    out = _Samples()
    for t in ts:
        ds = rs.trajectory.sample(t)
        X = ds.X
        R = X.rotation
        if not _sample_ik(rs, rep, datas, qs, float(t), X, kin):
            return out
        out.times.append(float(t))
        out.qs.append([q.copy() for q in qs])
        out.X_WO.append(X)
        # Torque to follow x_d exactly with the nominal models (the chain's inverse dynamics).
        v, a = ds.v, ds.a
        f_O = (
            object_mass_matrix(theta_O, R) @ a + object_coriolis_matrix(theta_O, R, v) @ v + object_gravity(theta_O, R)
        )
        blocks = distribution_blocks(rs.distribution, R, [g.p_EO_O for g in rs.grasps])
        for i, (arm, d, g) in enumerate(zip(rs.arms, datas, rs.grasps)):
            p = R @ g.p_EO_O
            Jo = grasp_jacobian(p)
            vi = Jo @ v
            ai = Jo @ a + grasp_jacobian_dot(p, v[3:]) @ v
            tau = exact_tracking_torque(arm, d, qs[i], vi, ai, blocks[i] @ f_O)
            need[i] = np.maximum(need[i], np.abs(tau))
    for i, arm in enumerate(rs.arms):
        rep.info.append(
            f"arm {i} ({arm.name}): worst condition number {kin.cond[i]:.3g}, smallest manipulability "
            f"{kin.manip[i]:.3g}, smallest joint-limit margin {kin.margin[i]:.3g} rad "
            f"({joint_label(arm, kin.joint[i])}) along the trajectory"
        )
        _torque_need(rs, rep, i, need[i])
    return out


def _torque_need(rs: RunSetup, rep: CheckReport, i: int, need: np.ndarray) -> None:
    """Arm ``i``'s exact-tracking torque need (N m) against its limits: a warning or an info line."""
    arm, lim = rs.arms[i], rs.torque_limits[i]
    how = "minimum-norm joint motion, " if arm.is_redundant else ""
    j = int(np.argmax(need / lim))
    if np.any(need > lim):
        rep.warnings.append(
            f"arm {i}: following the desired trajectory exactly needs {need[j]:.4g} N m at "
            f"{joint_label(arm, j)} (limit {lim[j]:.4g} N m), nominal model, {how}no disturbances"
        )
    else:
        rep.info.append(
            f"arm {i}: exact tracking needs at most {need[j] / lim[j]:.1%} of the torque limits, at "
            f"{joint_label(arm, j)} ({need[j]:.3g} of {lim[j]:.3g} N m; nominal inverse dynamics, {how}"
            "no disturbances)"
        )


def _distinct_arms(rs: RunSetup, rep: CheckReport) -> None:
    """No two arms on the same base position, no two grasps on the same point."""
    n = len(rs.arms)
    for i in range(n):
        for j in range(i + 1, n):
            db = float(np.linalg.norm(rs.arms[i].X_WB.translation - rs.arms[j].X_WB.translation))
            if db < SAME_POINT:
                rep.problem(
                    f"arms {i} and {j} stand on the same base position ({db:.2g} m apart); "
                    "give each arm its own base (arms[].base)"
                )
            dg = float(np.linalg.norm(rs.grasps[i].p_EO_O - rs.grasps[j].p_EO_O))
            if dg < SAME_POINT:
                rep.problem(
                    f"arms {i} and {j} grasp the object at the same point ({dg:.2g} m apart); "
                    "give each arm its own grasp (arms[].grasp)"
                )


def _body(who: tuple[int, str]) -> str:
    i, name = who
    return "the object" if i < 0 else f"{name} of arm {i}"


def _collision_message(c: Clearance, margin: float) -> str:
    """One pair: a collision (the bodies touch or overlap) or a close approach (apart, but
    closer than the clearance margin), said as such, with the distance and the margin."""
    dist = c.separation()
    i, a = c.first
    j, b = c.second
    within = f"within the {margin:g} m clearance margin ([check] collision_margin), no contact"
    if c.static:
        verdict = "their bases overlap" if c.contact else "their bases stand closer than the clearance margin"
        return (
            f"arms {i} and {j}: {verdict} ({a} of arm {i} and {b} of arm {j} are {dist}"
            f"{'' if c.contact else '; ' + within}); move a base (arms[].base)"
        )
    when = f"at t = {c.time:.2f} s"
    if j < 0:
        if c.contact:
            return f"arm {i}: its {a} collides with the object ({dist} {when}); move its base or its grasp"
        return f"arm {i}: its {a} comes close to the object ({dist} {when}; {within}); move its base or its grasp"
    pair = f"{a} of arm {i} and {b} of arm {j} are {dist} {when}"
    if c.contact:
        return f"arms {i} and {j} collide along the desired trajectory: {pair}; move a base or a grasp"
    return f"arms {i} and {j} come close along the desired trajectory: {pair} ({within}); move a base or a grasp"


def _collisions(rs: RunSetup, rep: CheckReport, samples: _Samples) -> None:
    """Arm-arm and arm-object distances at the sweep's samples (see :mod:`coopmanip.models.collision`);
    margin and refuse/warn from the scenario's ``[check]`` table."""
    if not samples.times:
        return
    margin = rs.scenario.check.collision_margin
    warn_only = rs.scenario.check.collisions == "warn"
    geoms = []
    for i, arm in enumerate(rs.arms):
        try:
            geoms.append(arm_geometry(arm))
        except (ValueError, RuntimeError) as e:  # a collision mesh that cannot be found
            rep.warnings.append(f"arm {i} ({arm.name}): no collision check, its collision geometry fails to load ({e})")
            return
    without = [i for i, g in enumerate(geoms) if not g.bodies]
    if without:
        rep.warnings.append(
            f"arms {', '.join(map(str, without))}: their URDF has no collision geometry; they are not checked "
            "for collisions"
        )
    size = rs.obj_true.size
    obj = object_body(size) if size is not None else None
    look = margin + 0.04  # to state the smallest clearance up to 5 cm
    found = scene_clearances(geoms, obj, np.asarray(samples.times), samples.qs, samples.X_WO, look)
    bad = [c for c in found if c.distance < margin]
    say = (lambda m: rep.warnings.append(f'{m} [check.collisions = "warn"]')) if warn_only else rep.problem
    # overlapping bases cannot be built: refused even under collisions = "warn"
    overlap = [c for c in bad if c.static and c.distance < 0]
    for c in overlap:
        rep.problem(_collision_message(c, margin))
    rest = [c for c in bad if c not in overlap]
    for c in rest[:MAX_COLLISIONS]:
        say(_collision_message(c, margin))
    if len(rest) > MAX_COLLISIONS:
        say(f"... and {len(rest) - MAX_COLLISIONS} more pairs of bodies closer than the {margin:g} m clearance margin")
    held = sorted({geoms[i].bodies[k].name for i in range(len(geoms)) for k in geoms[i].holding})
    dt = samples.times[1] - samples.times[0] if len(samples.times) > 1 else 0.0
    closest = (
        f"smallest clearance {found[0].distance:.3f} m ({_body(found[0].first)} and "
        f"{_body(found[0].second)}, t = {found[0].time:.2f} s)"
        if found
        else f"every clearance above {look:g} m"
    )
    rep.info.append(
        f"collisions: {len(samples.times)} samples every {dt:.3g} s, clearance margin {margin:g} m, URDF collision "
        f"shapes (meshes as convex hulls); arm-arm (bases included) and arm-object without the links holding it "
        f"({', '.join(held) or 'none'}); {closest}"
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
            tau = np.asarray(ctrl(0.0, q, dq).tau, float)
        except ControllerStop as e:
            rep.problem(str(e))
            return
        except SingularConfigurationError as e:
            rep.problem(f"agent {i}: {e}")
            return
        lim = rs.torque_limits[i]
        if not np.all(np.isfinite(tau)):
            rep.problem(f"agent {i}: the controller's first torque command is not finite; check its gains")
            return
        if np.any(np.abs(tau) > lim):
            j = int(np.argmax(np.abs(tau) / lim))
            rep.warnings.append(
                f"agent {i}: the controller's first torque command is {tau[j]:.4g} N m at "
                f"{joint_label(rs.arms[i], j)}, beyond its limit {lim[j]:.4g} N m"
                + (" (saturated)" if rs.config.saturate else " (not saturated)")
            )
        ppc = as_ppc(ctrl)
        if i == 0 and ppc is not None:
            _appendix_a(rs, ppc, rep)
        if i == 0 and schema_of(ctrl) is None:
            rep.info.append(
                f"controller: a user's law ({getattr(ctrl, 'factory', type(ctrl).__name__)}): checked that it "
                "starts and that its first command is finite and within the limits; check cannot judge its "
                "stability, its error bounds or its torque need along the run"
            )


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
    redundant = [f"arm {i} ({a.name}: {a.nv} joints)" for i, a in enumerate(rs.arms) if a.nv != P.dim]
    if redundant:  # Appendix A is written in the task-space terms of square arms: it does not apply
        rep.info.append(
            f"Appendix A input bound: not defined here, its task-space terms need as many joints as the "
            f"{P.dim} task coordinates ({', '.join(redundant)}); the PPC commands are checked at the first "
            "step only"
        )
        return
    try:
        cd = coupled_dynamics(agents, rs.obj_nominal)
    except SingularConfigurationError as e:
        rep.warnings.append(
            f"Appendix A input bound not computed ({e}): the PPC commands are checked at the first step only, "
            "not bounded along the run"
        )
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
            ctrl.gains.g_s,
            ctrl.gains.g_v,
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
            f"Appendix A input bound {np.max(b.u_i_bar):.3g} N m exceeds the smallest torque limit "
            f"{lim:.3g} N m: Appendix A does not guarantee that these gains keep the torques within the "
            "limits (the bound is sufficient, not tight; the run measures the torques)"
        )


def _sampled_data(rs: RunSetup, rep: CheckReport, n_samples: int) -> None:
    """The PPC's sampled-data estimate on the report; a warning when the control rate is too low.
    Continuous-time control has no control period: the limit does not apply (one info line)."""
    if rs.config.control == "continuous":
        if any(as_ppc(c) is not None for c in rs.controllers):
            rep.info.append(
                'sampled-data PPC margin: not applicable (control = "continuous"; the laws run inside the '
                "integrator, whose step size adapts to the loop's stiffness)"
            )
        return
    try:
        est = sampled_data_estimate(rs, n_samples)
    except (ValueError, np.linalg.LinAlgError) as e:  # IK along the trajectory, a singular chain inertia
        rep.warnings.append(f"sampled-data margin not computed ({e})")
        return
    rep.sampled_data = est
    if est is not None and est.below_minimum:
        axis = est.exit_axis or est.max_axis
        when = f"at t = {est.predicted_exit:.2f} s" if est.predicted_exit is not None else "within the run"
        rep.warnings.append(
            f"sampled-data PPC: the control rate {est.control_rate:g} Hz is below the {est.min_control_rate:.4g} Hz "
            f"that keeps T lambda_max(M~^-1 K) < 2 for the whole run; the {axis} velocity loop is predicted to "
            f"oscillate (period 2) and leave its funnel {when}"
        )


def check_run(rs: RunSetup, n_samples: int = 200) -> CheckReport:
    """Every check of a built run; problems make ``ok`` false (exit status 2 in the CLI).

    ``n_samples`` samples of the desired trajectory, evenly spaced over the run's
    duration, for IK, conditioning, torque need and collisions.
    """
    rep = CheckReport()
    _distinct_arms(rs, rep)
    samples = _trajectory_sweep(rs, rep, n_samples)
    if rep.ok:
        _collisions(rs, rep, samples)
    if rep.ok:
        _controllers_start(rs, rep)
    if rep.ok:
        _sampled_data(rs, rep, n_samples)
    b = run_budget(rs.config, rs.plant)  # (within it: build_run refused it otherwise)
    free = "memory free unknown" if b.available is None else f"{gib(b.available)} free"
    table = f" with the desired trajectory's table ({gib(b.table_bytes)})" if b.table_bytes else ""
    rep.info.append(
        f"budget: {b.steps:,} steps, {b.rows:,} logged rows of {b.row_bytes} bytes: "
        f"about {gib(b.bytes)} of logs{table} at the peak ({free}; at most {MAX_STEPS:.0e} steps)"
    )
    return rep


def check_scenario(scn: Scenario, text: str = "", n_samples: int = 200, folder=None) -> CheckReport:
    """Build the scenario and check it; a scenario that does not build is one problem.
    ``folder``: the scenario file's (a user's law is looked up there first)."""
    try:
        rs = build_run(scn, text, folder)
    except InputError as e:  # a field, unknown robot, centroid, unreachable grasp, ...
        rep = CheckReport()
        for problem in e.problems:
            rep.problem(problem)
        return rep
    return check_run(rs, n_samples)
