"""The prescribed-performance controller (paper Section "Prescribed Performance
Control", errata 6-8, docs/conventions.md) on the paper's four-UR5 scenario and a redundant
two-Panda chain: funnels kept, decentralized agreement, exact derivatives,
refusals and reported funnel violations, the torque claim of the comparison.

Runs are short (at most 2 s of simulated time, the transient, where the errors
are largest relative to the funnels: the logged maxima of |e|/rho are reached
between 0.14 s and 1.8 s).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from coopmanip.control.base import AgentContext
from coopmanip.control.common import redundancy_torque
from coopmanip.control.ppc import (
    Funnel,
    PPCController,
    PPCGains,
    earlier_ppc_gains,
    paper_ppc_gains,
    pose_error,
    reference_velocity,
    reference_velocity_dot,
    transformed_error,
)
from coopmanip.conventions import matrix_from_quat, matrix_from_rpy, rpy_from_matrix, wrap_angle
from coopmanip.models.arm import ee_placement, load_arm, task_jacobian
from coopmanip.models.grasp import Grasp, LoadDistribution
from coopmanip.models.layouts import paper_four_ur5
from coopmanip.models.object import box
from coopmanip.models.task import PLANAR_XZ_PITCH, SPATIAL
from coopmanip.models.trajectory import EulerSinusoid, paper_simulation_trajectory
from coopmanip.sim.config import SimulationConfig
from coopmanip.sim.plant import build_plant, consistent_state
from coopmanip.sim.runner import simulate

UNLIMITED = 1e9  # N m: no saturation, so tau_cmd is what the law asks for


# --- the paper's four-UR5 scenario -------------------------------------------------


@pytest.fixture(scope="module")
def paper():
    L = paper_four_ur5()
    offs = [g.p_EO_O for g in L.grasps]
    dist = LoadDistribution.create([1] * 4, [0.6, 0.4, 0.75, 0.25], offs)  # m* = 1, J* of the paper
    plant = build_plant(L.arms, L.grasps, L.obj)
    q0, v0 = consistent_state(plant, L.X_WO)
    return L, offs, dist, plant, q0, v0


def run_paper(paper, gains, traj, duration, dt=1e-3, limit=UNLIMITED):
    L, offs, dist, plant, q0, v0 = paper
    ctrls = [
        PPCController(AgentContext(i, a, g, offs, dist, L.obj, trajectory=traj), gains)
        for i, (a, g) in enumerate(zip(L.arms, L.grasps))
    ]
    cfg = SimulationConfig(duration, dt=dt, torque_limits=[np.full(6, limit)] * 4)
    return simulate(plant, ctrls, q0, v0, cfg, trajectory=traj, distribution=dist)


@pytest.fixture(scope="module")
def paper_run(paper):
    traj = paper_simulation_trajectory(np.pi / 9)
    return run_paper(paper, paper_ppc_gains(SPATIAL), traj, 2.0), traj


@pytest.mark.slow
def test_paper_scenario_keeps_every_error_inside_its_funnel(paper_run):
    r, traj = paper_run
    assert r.status == "completed", r.events
    assert not r.events
    assert len(r.time) == 2000
    worst_s = worst_v = 0.0
    for i, a in enumerate(r.agents):
        c = a.controller
        for key in ("e_s", "rho_s", "e_v", "rho_v", "u"):
            assert np.all(np.isfinite(c[key])), (i, key)
        ratio_s = np.abs(c["e_s"]) / c["rho_s"]
        ratio_v = np.abs(c["e_v"]) / c["rho_v"]
        # Strict: the method's guarantee is |e_k| < rho_k; no tolerance.
        assert ratio_s.max() < 1.0, f"agent {i}: max |e_s|/rho_s = {ratio_s.max():.4f}"
        assert ratio_v.max() < 1.0, f"agent {i}: max |e_v|/rho_v = {ratio_v.max():.4f}"
        worst_s, worst_v = max(worst_s, ratio_s.max()), max(worst_v, ratio_v.max())
    # Measured: 0.909 (e_s[z], t = 0.18 s) and 0.961 (e_v[z], t = 0.14 s). A tight
    # transient: the test would catch a controller that lets the errors reach the funnels.
    assert worst_s > 0.5 and worst_v > 0.5


def test_paper_funnels_are_the_papers(paper_run):
    """rho_s = (|e_s(0)| + 0.09) e^-0.5t + 0.01, rho_v = (|e_v(0)| + 0.95) e^-0.5t + 0.05
    (rtol 1e-12: the same closed form, evaluated in another order)."""
    r, _ = paper_run
    t = r.time[:, None]
    for a in r.agents:
        c = a.controller
        np.testing.assert_allclose(c["rho_s"], (np.abs(c["e_s"][0]) + 0.09) * np.exp(-0.5 * t) + 0.01, rtol=1e-12)
        np.testing.assert_allclose(c["rho_v"], (np.abs(c["e_v"][0]) + 0.95) * np.exp(-0.5 * t) + 0.05, rtol=1e-12)


def test_logged_errors_are_the_true_object_errors(paper_run):
    """e_s from the plant's own object pose (not an agent's estimate), angles wrapped
    (erratum 6: the run starts at roll -pi), and e_v = v_O - v_r with the plant's twist.

    Tolerance 1e-9 (m, rad, m/s, rad/s): the agents' estimates differ from the
    plant's object state only by the weld-closure error, logged below 1e-11.
    """
    r, traj = paper_run
    assert r.constraint_residual.max() < 1e-11
    e_true = np.zeros((len(r.time), 6))
    for k, t in enumerate(r.time):
        ds = traj.sample(t)
        R = matrix_from_quat(r.object_quat_wxyz[k])
        e_true[k] = np.concatenate((r.object_position[k] - ds.p, wrap_angle(rpy_from_matrix(R) - ds.eta)))
    # The unwrapped roll error is near 2 pi at the start: wrapping matters here.
    assert np.abs(e_true[:, 3]).max() < 0.5
    for a in r.agents:
        c = a.controller
        np.testing.assert_allclose(c["e_s"], e_true, rtol=0, atol=1e-9)
        np.testing.assert_allclose(c["e_v"], r.object_twist - c["v_r"], rtol=0, atol=1e-9)


def test_agents_compute_the_same_errors(paper_run):
    """Decentralized estimates agree at exact sensing. Tolerance 1e-9: each agent's
    object pose and twist come from its own kinematics through its weld, which
    the plant keeps closed to < 1e-11 m or rad; lever arms are < 1 m, so
    disagreement above 1e-9 means an agent computes something else (measured: 2e-13)."""
    r, _ = paper_run
    ref = r.agents[0].controller
    for a in r.agents[1:]:
        for key in ("e_s", "e_v", "v_r", "rho_s", "rho_v"):
            np.testing.assert_allclose(a.controller[key], ref[key], rtol=0, atol=1e-9, err_msg=key)


# --- exact derivatives ---------------------------------------------------------------


def _planar_trajectory() -> EulerSinusoid:
    """The experiment's x_d (x-z-pitch): p = [0.3 + 0.05 sin(2 pi t/35), 0, 0.15 - 0.05 cos(2 pi t/35)],
    theta = pi/20 sin(5 pi t/35)."""
    w = 2 * np.pi / 35
    return EulerSinusoid(
        offset=np.array([0.3, 0.0, 0.15, 0.0, 0.0, 0.0]),
        amplitude=np.array([0.05, 0.0, -0.05, 0.0, np.pi / 20, 0.0]),
        omega=np.array([w, 0.0, w, 0.0, 2.5 * w, 0.0]),
        phase=np.array([0.0, 0.0, np.pi / 2, 0.0, 0.0, 0.0]),
    )


CASES = [
    # task, trajectory, t0 (s), g_s. t0 = 6.0 s puts the paper's desired pitch at 1.39 rad,
    # where T(eta) and its derivative are far from their small-angle values.
    ("spatial", SPATIAL, paper_simulation_trajectory(np.pi / 9), 0.7, 0.005),
    ("spatial_high_pitch", SPATIAL, paper_simulation_trajectory(np.pi / 9), 6.0, 1.0),
    ("planar", PLANAR_XZ_PITCH, _planar_trajectory(), 3.0, 0.05),
]


@pytest.mark.parametrize("name,task,traj,t0,g_s", CASES, ids=[c[0] for c in CASES])
def test_reference_velocity_dot_matches_finite_differences(name, task, traj, t0, g_s, rng):
    """Move the object along a twist v_O (pose) while time runs (x_d and rho_s change);
    central differences of ``reference_velocity`` must equal ``reference_velocity_dot``.

    Five-point stencil, h = 1e-5 s: truncation O(h^4) and round-off ~1e-16 |v_r| / h both
    stay near 1e-9 relative (with rho ~ 0.01 and xi ~ 0.8, v_r varies on a ~1 ms time
    scale: a central difference with h = 1e-6 is already off by 5e-7). Tolerance 1e-6
    relative to max |vdot_r| (plus 1e-9 absolute).
    """
    k = task.dim
    A = rng.uniform(0.05, 0.3, k)
    if task.is_spatial:
        # Keep |theta_O| <= 1.39 + 0.8 * 0.07 < 1.45 rad: nearer pi/2 the round-off of the
        # Euler extraction, amplified by 1/cos(theta), starts to dominate the FD error.
        A[4] = 0.05
    lam = rng.uniform(0.2, 2.0, k)
    inf = rng.uniform(0.005, 0.02, k)

    def rho(t):
        return A * np.exp(-lam * t) + inf, -lam * A * np.exp(-lam * t)

    worst = 0.0
    for _ in range(4):
        ds = traj.sample(t0)
        r0, _ = rho(t0)
        xi = rng.uniform(-0.8, 0.8, k)  # inside the funnel, well away from the centre
        e6 = task.lift(r0 * xi)
        p_O = ds.p + e6[:3]
        R_O = matrix_from_rpy(ds.eta + e6[3:])
        v_O = task.lift(task.vec(rng.normal(size=6) * 0.3))  # planar: in-plane twist only

        def v_r_at(s):
            t = t0 + s
            d = traj.sample(t)
            p = p_O + s * v_O[:3]
            R = pin.exp3(s * v_O[3:]) @ R_O  # world-frame omega: Rdot = S(omega) R
            e_s, eta = pose_error(task, p, R, d.p, d.eta)
            return reference_velocity(task, e_s, rho(t)[0], eta, g_s)

        e_s, eta_O = pose_error(task, p_O, R_O, ds.p, ds.eta)
        np.testing.assert_allclose(e_s / r0, xi, atol=1e-9)  # the state built is the one intended
        r_, rd = rho(t0)
        xd_dot = task.vec(np.concatenate((ds.v[:3], ds.eta_dot)))
        analytic = reference_velocity_dot(task, e_s, r_, rd, eta_O, v_O, xd_dot, g_s)
        h = 1e-5
        fd = (-v_r_at(2 * h) + 8 * v_r_at(h) - 8 * v_r_at(-h) + v_r_at(-2 * h)) / (12 * h)
        err = np.abs(analytic - fd).max()
        scale = np.abs(fd).max()
        assert err <= 1e-6 * scale + 1e-9, f"{name}: |analytic - FD| = {err:.3g}, |vdot_r| = {scale:.3g}"
        worst = max(worst, err / scale)
    assert worst < 1e-6


def test_r_derivative_is_erratum_8():
    """r = 2/(1 - xi^2) = d eps/d xi; d/dt r = 4 xi xidot/(1 - xi^2)^2 (erratum 8),
    not the printed 2 xi/(1 - xi)^2. FD step 1e-6, tolerance 1e-7 relative."""
    xi = np.linspace(-0.95, 0.95, 39)
    rho = np.ones_like(xi)
    h = 1e-6
    _, eps_p, r_p = transformed_error(xi + h, rho)
    _, eps_m, r_m = transformed_error(xi - h, rho)
    _, _, r = transformed_error(xi, rho)
    np.testing.assert_allclose((eps_p - eps_m) / (2 * h), r, rtol=1e-7)  # r = d eps / d xi
    dr = 4 * xi / (1 - xi**2) ** 2
    np.testing.assert_allclose((r_p - r_m) / (2 * h), dr, rtol=1e-7, atol=1e-7)
    # The printed 2 xi/(1 - xi)^2 is (1 + xi)^2 / 2 times the true one: right only at
    # xi = 0 and xi = sqrt(2) - 1, off by more than 10% elsewhere on [-0.95, 0.95] away from those.
    nz = np.abs(xi) > 1e-12
    printed = 2 * xi / (1 - xi) ** 2
    np.testing.assert_allclose(printed[nz] / dr[nz], (1 + xi[nz]) ** 2 / 2, rtol=1e-12)
    away = (np.abs(xi) > 0.1) & (np.abs(xi - (np.sqrt(2) - 1)) > 0.1)
    assert (np.abs(printed - dr)[away] / np.abs(dr)[away]).min() > 0.1

    # Along a motion: xi(t) = e(t)/rho(t), chain rule with xidot = (edot - rhodot xi)/rho.
    def xi_t(t):
        return (0.3 * np.sin(2 * t) - 0.05) / (0.4 * np.exp(-t) + 0.1)

    t0 = 0.8
    x = xi_t(t0)
    rho0, rhod = 0.4 * np.exp(-t0) + 0.1, -0.4 * np.exp(-t0)
    xid = (0.6 * np.cos(2 * t0) - rhod * x) / rho0
    r_of = lambda t: 2 / (1 - xi_t(t) ** 2)  # noqa: E731
    fd = (r_of(t0 + h) - r_of(t0 - h)) / (2 * h)
    assert fd == pytest.approx(4 * x * xid / (1 - x * x) ** 2, rel=1e-7)


# --- refusals and reported violations ---------------------------------------------------


@pytest.mark.parametrize("which", ["pose", "velocity"])
def test_initial_error_outside_a_funnel_is_refused(paper, which):
    """At x_O(0) the paper's e_s[y](0) = -0.2 m; a pose funnel starting at 0.06 m gives ratio 0.2/0.06.
    With v_O(0) = 0, e_v(0) = -v_r(0), e_v[y](0) = -0.0966 m/s; a velocity funnel of 0.02 refuses it."""
    base = paper_ppc_gains(SPATIAL)
    if which == "pose":
        gains = PPCGains(base.g_s, base.g_v, [Funnel(0.05, 0.5, 0.01, "given")] * 6, base.funnels_v)
        coord, expected = "e_s[y]", 0.2 / 0.06
    else:
        gains = PPCGains(base.g_s, base.g_v, base.funnels_s, [Funnel(0.01, 0.5, 0.01, "given")] * 6)
        coord, expected = "e_v[y]", None
    r = run_paper(paper, gains, paper_simulation_trajectory(np.pi / 9), 0.05)
    assert r.status == "stopped"
    assert len(r.time) == 0  # stopped before the first step
    (ev,) = [e for e in r.events if e.kind == "controller_stop"]
    assert ev.time == 0.0 and ev.agent == 0
    assert coord in ev.message and "not strictly inside" in ev.message
    assert ev.value > 1.0
    if expected is not None:
        # 1e-9 relative: e_y(0) is -0.2 m up to the IK tolerance (1e-11).
        assert ev.value == pytest.approx(expected, rel=1e-9)
        assert f"ratio {expected:.4f}" in ev.message
    else:
        assert ev.value == pytest.approx(0.0965662747 / 0.02, rel=1e-6)


def test_desired_pitch_reaching_pi_over_2_is_refused(paper):
    """The adaptive case's trajectory (A = pi/6) reaches theta_d = pi/2: PPC must refuse at t = 0."""
    r = run_paper(paper, paper_ppc_gains(SPATIAL), paper_simulation_trajectory(np.pi / 6), 0.05)
    assert r.status == "stopped" and len(r.time) == 0
    (ev,) = [e for e in r.events if e.kind == "controller_stop"]
    assert ev.time == 0.0
    assert "PPC is ill-posed" in ev.message and "pi/2" in ev.message
    # value = max |theta_d| + rho_theta(0) = pi/2 + 0.1 (the horizon is sampled at 20 Hz: 1e-6 rad)
    assert ev.value == pytest.approx(np.pi / 2 + 0.1, abs=1e-6)


def test_paper_trajectory_of_the_ppc_case_passes_the_pitch_check(paper):
    """A = pi/9: max theta_d + rho_theta(0) = pi/3 + pi/9 + 0.1 = 1.496 < pi/2: accepted."""
    r = run_paper(paper, paper_ppc_gains(SPATIAL), paper_simulation_trajectory(np.pi / 9), 0.003)
    assert r.status == "completed" and len(r.time) == 3


def test_funnel_left_mid_run_is_reported_and_stops_the_run(paper):
    """Pose funnels shrinking at 20 1/s with g_s = 1e-6 (v_r ~ 0: nothing drives e_s to zero).
    e_s[roll](0) = e_s[yaw](0) = -0.25 rad with rho(0) = 0.34: the funnels cross 0.25 at
    t* = ln(0.339 / 0.249) / 20 = 15.4 ms. The first control sample at or after the crossing
    (16 ms, dt = 1 ms; allow 15-20 ms for the small motion of the object) must report it."""
    base = paper_ppc_gains(SPATIAL)
    gains = PPCGains(1e-6, base.g_v, [Funnel(0.09, 20.0, 0.001, "abs")] * 6, base.funnels_v)
    r = run_paper(paper, gains, paper_simulation_trajectory(np.pi / 9), 0.2)
    assert r.status == "stopped"
    (ev,) = [e for e in r.events if e.kind == "controller_stop"]
    t_star = np.log(0.339 / 0.249) / 20
    assert t_star <= ev.time <= 0.020
    assert ev.value >= 1.0
    assert "left its funnel" in ev.message and f"t = {ev.time:.4f} s" in ev.message
    assert ("e_s[yaw]" in ev.message) or ("e_s[roll]" in ev.message)
    # The run stopped there: nothing logged at or after the violation, all logged samples inside.
    assert r.time[-1] < ev.time
    c = r.agents[0].controller
    assert (np.abs(c["e_s"]) / c["rho_s"]).max() < 1.0


# --- torques of the two gain sets ----------------------------------------------------------


def test_earlier_gains_exceed_150Nm_in_the_first_millisecond_paper_gains_do_not(paper):
    """The paper's comparison: g_s = 1, g_v = 200 (no input-bound tuning) peaks far above
    tau_bar = 150 N m in t in [0, 1 ms]; g_s = 0.005, g_v = 10 does not.
    Measured: 295 N m (earlier) and 0.98 N m (paper). dt = 0.1 ms: 10 control samples."""
    traj = paper_simulation_trajectory(np.pi / 9)
    peaks = {}
    for name, gains in (("paper", paper_ppc_gains(SPATIAL)), ("earlier", earlier_ppc_gains(SPATIAL))):
        r = run_paper(paper, gains, traj, 0.001, dt=1e-4, limit=150.0)
        assert r.status == "completed" and len(r.time) == 10
        peaks[name] = max(np.abs(a.tau_cmd).max() for a in r.agents)
        assert max(np.abs(a.tau).max() for a in r.agents) <= 150.0  # applied torques are saturated
    assert peaks["earlier"] > 150.0, peaks
    assert peaks["paper"] < 150.0, peaks


# --- redundant arms -----------------------------------------------------------------------------


def two_panda_layout():
    """Two Pandas facing each other, each at its home configuration, holding a
    0.3 x 0.1 x 0.05 m, 1 kg box from the top at x = -+0.15 m (object frame = world axes).

    ``four_ur5_box("panda")`` is not usable: ``solve_chain_state`` fails for agent 0
    (IK task error 1.24), hence this layout.
    """
    a0 = load_arm("panda")
    X_E0 = ee_placement(a0, a0.create_data(), a0.home())
    p_c = X_E0.translation + np.array([0.15, 0.0, 0.0])
    a1 = load_arm("panda", pin.SE3(pin.utils.rotate("z", np.pi), np.array([2 * p_c[0], 0.0, 0.0])))
    X_E1 = ee_placement(a1, a1.create_data(), a1.home())
    X_WO = pin.SE3(np.eye(3), p_c)
    grasps = [Grasp(X_E0.inverse() * X_WO), Grasp(X_E1.inverse() * X_WO)]
    return [a0, a1], grasps, box((0.3, 0.1, 0.05), 1.0), X_WO


def test_ppc_on_redundant_pandas_keeps_funnels_and_null_space_does_no_task_work():
    arms, grasps, obj, X_WO = two_panda_layout()
    assert all(a.is_redundant for a in arms)
    offs = [g.p_EO_O for g in grasps]
    dist = LoadDistribution.create([1, 1], [0.5, 0.5], offs)
    plant = build_plant(arms, grasps, obj)
    q0, v0 = consistent_state(plant, X_WO)
    eta0 = rpy_from_matrix(X_WO.rotation)
    # A gentle motion: 2 cm and 0.05 rad amplitudes at 1 rad/s about the initial pose.
    traj = EulerSinusoid(np.r_[X_WO.translation, eta0], np.array([0.02] * 3 + [0.05] * 3), np.ones(6), np.zeros(6))
    gains = paper_ppc_gains(SPATIAL)
    ctrls = [
        PPCController(AgentContext(i, a, g, offs, dist, obj, trajectory=traj), gains)
        for i, (a, g) in enumerate(zip(arms, grasps))
    ]
    cfg = SimulationConfig(0.8, torque_limits=[np.full(7, UNLIMITED)] * 2)
    r = simulate(plant, ctrls, q0, v0, cfg, trajectory=traj, distribution=dist)
    assert r.status == "completed", r.events
    for a in r.agents:
        c = a.controller
        assert (np.abs(c["e_s"]) / c["rho_s"]).max() < 1.0  # measured 0.83 (z: the arms' weight sags the box)
        assert (np.abs(c["e_v"]) / c["rho_v"]).max() < 1.0  # measured 0.88
    np.testing.assert_allclose(r.agents[1].controller["e_s"], r.agents[0].controller["e_s"], atol=1e-9)

    # tau = J^T u + N^T tau_0 with N = I - J^+ J. Checked at every 20th logged sample:
    #  - the task wrench the torque exerts, J^{+T} tau, is the PPC law's u (J^{+T} J^T = I);
    #  - the remainder is the posture/damping term N^T tau_0 and does no work on any task
    #    twist: (J^+ v)^T N^T tau_0 = 0 for all v, i.e. J^{+T} N^T tau_0 = 0.
    # Tolerances relative to the torque scale (1e-9): pinv of a Jacobian with condition ~10.
    null_seen = 0.0
    for i, (arm, a) in enumerate(zip(arms, r.agents)):
        d = arm.create_data()
        for k in range(0, len(r.time), 20):
            q, dq, tau, u = a.q[k], a.dq[k], a.tau_cmd[k], a.controller["u"][k]
            J = task_jacobian(arm, d, q)
            Jp = np.linalg.pinv(J)
            scale = np.abs(tau).max()
            np.testing.assert_allclose(Jp.T @ tau, u, atol=1e-9 * scale)
            tau_N = tau - J.T @ u
            np.testing.assert_allclose(
                tau_N, redundancy_torque(arm, d, q, dq, gains.k_posture, gains.k_damping), atol=1e-9 * scale
            )
            assert np.abs(Jp.T @ tau_N).max() <= 1e-9 * scale
            null_seen = max(null_seen, np.abs(tau_N).max())
    # Measured 0.056 N m, i.e. 1e6 times the tolerances above: the null-space term is
    # active, so the checks are not vacuous.
    assert null_seen > 0.01
