"""Appendix A's a-priori bounds (``coopmanip.control.bounds``): closed-form pieces
against direct computation, and closed-loop runs whose measured signals must stay
below the bounds computed from dynamic bounds estimated on the same run.

How the dynamic bounds are estimated (``estimate_dynamic_bounds``): along the
logged run, at every ``stride``-th sample, the whole-chain terms ``M~, C~, g~``
(``coopmanip.dynamics.coupled``, the plant's own true model), the exact
``vdot_r`` (``reference_velocity_dot`` at the logged object state) and, over 60 s
of the desired trajectory, ``||xdot_d||``; each maximum (minimum for the inertia)
is then widened by a ``margin``. No disturbance acts in these runs, so d_bar = 0.

The inertia bounds are passed as the ``DynamicBounds`` docstring states them,
eigenvalue bounds of ``M~`` itself (m_low = lambda_min(M~) / margin, m_high =
margin lambda_max(M~)); ``ppc_bounds`` divides by m_low and multiplies by m_high
because the matrix that multiplies the input in xi_v' is M~^-1 (the paper writes
M~ in eq. ksi_v_dot_1): see ``test_dynamic_bounds_docstring_semantics_are_conservative``.
"""

from __future__ import annotations

import logging
import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from coopmanip.control.base import AgentContext
from coopmanip.control.bounds import DynamicBounds, ppc_bounds, torque_bound_report
from coopmanip.control.ppc import (
    Funnel,
    PPCController,
    PPCGains,
    paper_ppc_gains,
    pose_error,
    reference_velocity_dot,
    transformed_error,
)
from coopmanip.conventions import matrix_from_quat, representation_jacobian, rpy_from_matrix
from coopmanip.dynamics.coupled import AgentState, coupled_dynamics
from coopmanip.models.arm import ee_jacobian
from coopmanip.models.grasp import LoadDistribution, distribution_blocks
from coopmanip.models.layouts import paper_four_ur5, two_planar_widowx
from coopmanip.models.task import PLANAR_XZ_PITCH, SPATIAL
from coopmanip.models.trajectory import ConstantPose, paper_simulation_trajectory
from coopmanip.sim.config import SimulationConfig
from coopmanip.sim.plant import build_plant, consistent_state
from coopmanip.sim.runner import simulate

# --- (a) closed-form pieces --------------------------------------------------------------


def paper_distribution():
    L = paper_four_ur5()
    offs = [g.p_EO_O for g in L.grasps]
    return LoadDistribution.create([1] * 4, [0.6, 0.4, 0.75, 0.25], offs), offs


def random_rotations(n, seed=3):
    return [Rotation.random(random_state=seed + k).as_matrix() for k in range(n)]


def direct_bounds(
    task, g_s, g_v, rho_s0, rho_s_inf, l_s, rho_v0, rho_v_inf, l_v, eps_s0, eps_v0, theta_bar, dist, offs, dyn, R_eval
):
    """Appendix A written out again from the paper (its exponential forms), with the
    norms computed numerically: ||J_O|| as the largest 2-norm of representation_jacobian
    over |theta| <= theta_bar + theta* (and random roll/yaw), ||J_Mi|| at R_eval (isotropic
    J* only). Two corrections to the paper's text (see the bounds module docstring):
    ||rho_v xi_v|| <= sqrt(k) max rho_v0 in place of sqrt(k)(||v_r(0)|| + alpha), and
    dyn.m_low / dyn.m_high are eigenvalue bounds of M~ (the paper's m_bar = 1/m_low and
    underline m = 1/m_high are bounds of M~^-1)."""
    k = task.dim
    sk = np.sqrt(k)
    if task.is_spatial:
        th = theta_bar + rho_s0[task.coordinate_names.index("pitch")]
        rng = np.random.default_rng(0)
        J_O_bar = max(
            np.linalg.norm(representation_jacobian(np.array([rng.uniform(-3, 3), t, rng.uniform(-3, 3)])), 2)
            for t in np.linspace(-th, th, 201)
        )
        Jinv = np.sqrt(2.0)
    else:
        J_O_bar = Jinv = 1.0
    B_s = sk * J_O_bar * np.max(rho_v0) + dyn.xd_dot_bar + sk * np.max(l_s * (rho_s0 - rho_s_inf))
    eps_s = max(eps_s0, np.max(rho_s0) * B_s / (2 * g_s))
    E = np.exp(eps_s)
    xi_s = (E - 1) / (E + 1)
    r_s = (E + 1) ** 2 / (2 * E)
    v_r = g_s * Jinv * eps_s * (E + 1) ** 2 / (2 * np.min(rho_s_inf) * E)
    v_O = v_r + sk * np.max(rho_v0)
    v_i = np.array([(np.linalg.norm(p) + 1) * v_O for p in offs])
    m_bar, m_under = 1 / dyn.m_low, 1 / dyn.m_high  # the paper's bounds of M~^-1
    B_v = (
        sk * np.max(l_v * (rho_v0 - rho_v_inf))
        + dyn.vr_dot_bar
        + m_bar * (dyn.g_bar + dyn.d_bar + dyn.c_bar * (v_r + sk * np.max(rho_v0)))
    )
    eps_v = max(eps_v0, np.max(rho_v0) * B_v / (2 * g_v * m_under))
    Ev = np.exp(eps_v)
    xi_v = (Ev - 1) / (Ev + 1)
    r_v = (Ev + 1) ** 2 / (2 * Ev)
    JM = np.array([np.linalg.norm(task.mat(B), 2) for B in distribution_blocks(dist, R_eval, offs)])
    u_i = g_v * JM * r_v * eps_v / np.min(rho_v_inf)
    return dict(
        J_O_bar=J_O_bar,
        eps_s_bar=eps_s,
        xi_s_bar=xi_s,
        r_s_bar=r_s,
        v_r_bar=v_r,
        v_O_bar=v_O,
        v_i_bar=v_i,
        eps_v_bar=eps_v,
        xi_v_bar=xi_v,
        r_v_bar=r_v,
        u_i_bar=u_i,
        J_M_bar=JM,
    )


HAND_CASES = {
    # The second term of each max() wins (eps from B_s / g_s and B_v / g_v).
    "spatial_from_B": dict(
        task=SPATIAL,
        g_s=2.0,
        g_v=300.0,
        rho_s0=np.array([0.2, 0.15, 0.1, 0.3, 0.25, 0.3]),
        rho_s_inf=np.full(6, 0.02),
        l_s=np.array([0.5, 0.5, 1.0, 0.3, 0.5, 0.5]),
        rho_v0=np.array([1.0, 1.2, 0.9, 1.1, 1.0, 1.05]),
        rho_v_inf=np.full(6, 0.1),
        l_v=np.full(6, 0.5),
        eps_s0=0.3,
        eps_v0=0.2,
        theta_bar=0.6,
        dyn=DynamicBounds(0.05, 2.0, 0.5, 3.0, 0.2, 0.3, 1.5),
    ),
    # The initial transformed errors win.
    "spatial_from_initial": dict(
        task=SPATIAL,
        g_s=50.0,
        g_v=5000.0,
        rho_s0=np.full(6, 0.1),
        rho_s_inf=np.full(6, 0.05),
        l_s=np.full(6, 0.1),
        rho_v0=np.full(6, 0.5),
        rho_v_inf=np.full(6, 0.4),
        l_v=np.full(6, 0.1),
        eps_s0=2.5,
        eps_v0=3.0,
        theta_bar=0.2,
        dyn=DynamicBounds(0.5, 1.0, 0.1, 0.5, 0.0, 0.1, 0.2),
    ),
    "planar": dict(
        task=PLANAR_XZ_PITCH,
        g_s=1.0,
        g_v=80.0,
        rho_s0=np.array([0.05, 0.05, 0.4]),
        rho_s_inf=np.array([0.02, 0.02, 0.2]),
        l_s=np.full(3, 0.2),
        rho_v0=np.array([1.0, 1.5, 0.7]),
        rho_v_inf=np.array([0.5, 1.0, 0.3]),
        l_v=np.full(3, 0.2),
        eps_s0=0.1,
        eps_v0=0.1,
        theta_bar=0.16,
        dyn=DynamicBounds(0.2, 5.0, 0.2, 10.0, 0.0, 0.05, 1.0),
    ),
}


@pytest.mark.parametrize("name", list(HAND_CASES))
def test_bounds_match_direct_computation(name):
    """Every field of PPCBounds against the paper's formulas evaluated independently
    (exp forms of xi_bar and r_bar, numerical norms). rtol 1e-12 for the closed forms;
    ||J_O|| is attained at the end of the theta grid (it grows with |theta|), so it
    matches to round-off too."""
    c = HAND_CASES[name]
    task = c["task"]
    dist, offs = paper_distribution()
    if not task.is_spatial:
        # A planar two-agent distribution: grasps at -+ 0.0675 m along x (the WidowX layout).
        L = two_planar_widowx()
        offs = [g.p_EO_O for g in L.grasps]
        dist = LoadDistribution.create([1, 1], [0.75, 0.25], offs)
    args = (
        task,
        c["g_s"],
        c["g_v"],
        c["rho_s0"],
        c["rho_s_inf"],
        c["l_s"],
        c["rho_v0"],
        c["rho_v_inf"],
        c["l_v"],
        c["eps_s0"],
        c["eps_v0"],
        c["theta_bar"],
        dist,
        offs,
        c["dyn"],
    )
    b = ppc_bounds(*args)
    # ||J_Mi|| evaluated at another orientation than ppc_bounds' R = I (planar: a rotation in the plane).
    R_eval = random_rotations(1, seed=11)[0] if task.is_spatial else Rotation.from_rotvec([0, 0.7, 0]).as_matrix()
    d = direct_bounds(*args, R_eval=R_eval)
    for key, val in d.items():
        np.testing.assert_allclose(getattr(b, key), val, rtol=1e-12, err_msg=key)
    # The identities used by the module: xi_bar = tanh(eps/2), r_bar = 2/(1 - xi_bar^2) = 1 + cosh(eps).
    # 2/(1 - xi^2) in floats has relative error ~ 2^-53 e^eps / 4 (cancellation in 1 - xi^2): below
    # 1e-13 for the eps <= 6.3 of these cases, so rtol 1e-12 checks the identity, not round-off.
    assert max(b.eps_s_bar, b.eps_v_bar) < 7
    assert b.xi_s_bar == pytest.approx(np.tanh(b.eps_s_bar / 2), rel=1e-15)
    assert b.r_s_bar == pytest.approx(2 / (1 - b.xi_s_bar**2), rel=1e-12)
    assert b.r_v_bar == pytest.approx(2 / (1 - b.xi_v_bar**2), rel=1e-12)
    if name == "spatial_from_B":
        assert b.eps_s_bar > c["eps_s0"] and b.eps_v_bar > c["eps_v0"]
    if name == "spatial_from_initial":
        assert b.eps_s_bar == c["eps_s0"] and b.eps_v_bar == c["eps_v0"]


def test_J_O_bar_is_the_largest_norm_over_the_pitch_range():
    """||J_O(eta)|| = sqrt((|sin th| + 1)/(1 - sin^2 th)) grows with |theta| and does not
    depend on roll and yaw, so its sup over |theta| <= th~ is the value at th~ (rtol 1e-12)."""
    rng = np.random.default_rng(5)
    th = 1.2
    grid = np.linspace(-th, th, 401)
    norms = [
        np.linalg.norm(representation_jacobian(np.array([rng.uniform(-3, 3), t, rng.uniform(-3, 3)])), 2) for t in grid
    ]
    s = np.sin(th)
    assert max(norms) == pytest.approx(np.sqrt((s + 1) / (1 - s * s)), rel=1e-12)
    assert np.all(np.diff(norms[200:]) > 0)  # monotone in |theta|
    # and ||J_O^-1|| <= sqrt(2), the constant used in v_r_bar
    inv = [np.linalg.norm(np.linalg.inv(representation_jacobian(np.array([0.3, t, -1.0]))), 2) for t in grid]
    assert max(inv) <= np.sqrt(2) * (1 + 1e-15)


@pytest.mark.parametrize("method", ["erhart_hirche", "moore_penrose", "equal"])
def test_J_Mi_norm_does_not_depend_on_the_configuration(method):
    """With isotropic J*_i (the paper's J*_i = j_i I3), and for Moore-Penrose and equal shares
    whatever J*, J_Mi(R) = diag(R, R) J_Mi(I) diag(R, R)^T, so its 2-norm is the same at every
    object orientation (rtol 1e-12), and u_i_bar uses that exact value (not the anisotropic bound)."""
    _, offs = paper_distribution()
    dist = LoadDistribution.create([1] * 4, [0.6, 0.4, 0.75, 0.25], offs, method=method)
    ref = [np.linalg.norm(B, 2) for B in distribution_blocks(dist, np.eye(3), offs)]
    if method == "erhart_hirche":
        assert len(set(np.round(ref, 6))) == 4  # four different agents' shares: the check is not trivial
    for R in random_rotations(20):
        np.testing.assert_allclose([np.linalg.norm(B, 2) for B in distribution_blocks(dist, R, offs)], ref, rtol=1e-12)
    c = HAND_CASES["spatial_from_B"]
    b = ppc_bounds(
        SPATIAL,
        c["g_s"],
        c["g_v"],
        c["rho_s0"],
        c["rho_s_inf"],
        c["l_s"],
        c["rho_v0"],
        c["rho_v_inf"],
        c["l_v"],
        c["eps_s0"],
        c["eps_v0"],
        c["theta_bar"],
        dist,
        offs,
        c["dyn"],
    )
    np.testing.assert_allclose(b.J_M_bar, ref, rtol=1e-12)
    np.testing.assert_allclose(b.u_i_bar / (c["g_v"] * b.r_v_bar * b.eps_v_bar / 0.1), ref, rtol=1e-12)


def test_u_bound_is_conservative_for_anisotropic_J_star():
    """LoadDistribution accepts any SPD J*_i; with anisotropic ones ||J_Mi(R)|| varies with the
    orientation (by 0.5 to 4% here), so ppc_bounds uses the R-independent bound
    m_i/m_O + (m_i ||p_i|| + ||J*_i||) / (lambda_min(sum J*) + lambda_min(sum m (|p|^2 I - p p^T)))
    (recomputed here, rtol 1e-12); it must be >= the norm at 200 random orientations (and at R = I,
    the value used before), and u_i_bar must use it."""
    _, offs = paper_distribution()
    rng = np.random.default_rng(1)
    Js = []
    for _ in range(4):
        A = rng.normal(size=(3, 3))
        Js.append(A @ A.T + np.eye(3))
    dist = LoadDistribution.create([1] * 4, Js, offs)
    c = HAND_CASES["spatial_from_B"]
    b = ppc_bounds(
        SPATIAL,
        c["g_s"],
        c["g_v"],
        c["rho_s0"],
        c["rho_s_inf"],
        c["l_s"],
        c["rho_v0"],
        c["rho_v_inf"],
        c["l_v"],
        c["eps_s0"],
        c["eps_v0"],
        c["theta_bar"],
        dist,
        offs,
        c["dyn"],
    )
    norms = np.array(
        [
            [np.linalg.norm(B, 2) for B in distribution_blocks(dist, R, offs)]
            for R in [np.eye(3)] + random_rotations(200)
        ]
    )
    assert np.all(norms.max(axis=0) / norms.min(axis=0) > 1.004)  # the norm does vary: the case is not trivial
    assert np.all(norms[0] < norms.max(axis=0))  # the value at R = I (used before) is not an upper bound
    A = sum(np.dot(p, p) * np.eye(3) - np.outer(p, p) for p in offs)  # m*_i = 1
    lam = np.linalg.eigvalsh(sum(Js))[0] + np.linalg.eigvalsh(A)[0]
    expected = [0.25 + (np.linalg.norm(p) + np.linalg.norm(J, 2)) / lam for J, p in zip(Js, offs)]
    np.testing.assert_allclose(b.J_M_bar, expected, rtol=1e-12)
    assert np.all(b.J_M_bar >= norms.max(axis=0))
    np.testing.assert_allclose(b.u_i_bar, c["g_v"] * b.J_M_bar * b.r_v_bar * b.eps_v_bar / 0.1, rtol=1e-12)
    assert np.all(b.u_i_bar >= c["g_v"] * norms.max(axis=0) * b.r_v_bar * b.eps_v_bar / 0.1)


def test_anisotropic_J_M_bound_holds_for_a_planar_task():
    """The bound is on the full 6x6 norm, hence also on the planar task block P J_Mi P^T (two
    WidowX grasps, collinear: lambda_min(sum m (|p|^2 I - p p^T)) = 0, the bound still finite)."""
    L = two_planar_widowx()
    offs = [g.p_EO_O for g in L.grasps]
    Js = [np.diag([0.9, 0.2, 0.5]), np.array([[0.3, 0.1, 0.0], [0.1, 0.4, 0.05], [0.0, 0.05, 0.2]])]
    dist = LoadDistribution.create([1, 1], Js, offs)
    c = HAND_CASES["planar"]
    b = ppc_bounds(
        PLANAR_XZ_PITCH,
        c["g_s"],
        c["g_v"],
        c["rho_s0"],
        c["rho_s_inf"],
        c["l_s"],
        c["rho_v0"],
        c["rho_v_inf"],
        c["l_v"],
        c["eps_s0"],
        c["eps_v0"],
        c["theta_bar"],
        dist,
        offs,
        c["dyn"],
    )
    assert np.all(np.isfinite(b.J_M_bar))
    Rs = [Rotation.from_rotvec([0, a, 0]).as_matrix() for a in np.linspace(-np.pi, np.pi, 73)] + random_rotations(50)
    sup = np.max(
        [[np.linalg.norm(PLANAR_XZ_PITCH.mat(B), 2) for B in distribution_blocks(dist, R, offs)] for R in Rs], axis=0
    )
    assert np.all(b.J_M_bar >= sup)


def test_r_bar_is_accurate_for_large_eps():
    """eps_s_bar = ||eps_s(0)|| = 30 (the initial term wins with these gains); r_s_bar must be
    1 + cosh(30) to 1e-12 relative (2/(1 - tanh(15)^2) is off by ~0.1% there: 1 - xi^2 cancels).
    Also against the paper's exp form, exact in floats at eps = 30."""
    c = HAND_CASES["spatial_from_initial"]
    dist, offs = paper_distribution()
    b = ppc_bounds(
        SPATIAL,
        c["g_s"],
        c["g_v"],
        c["rho_s0"],
        c["rho_s_inf"],
        c["l_s"],
        c["rho_v0"],
        c["rho_v_inf"],
        c["l_v"],
        30.0,
        c["eps_v0"],
        c["theta_bar"],
        dist,
        offs,
        c["dyn"],
    )
    assert b.eps_s_bar == 30.0
    assert b.r_s_bar == pytest.approx(1 + np.cosh(30.0), rel=1e-12)
    E = np.exp(30.0)
    assert b.r_s_bar == pytest.approx((E + 1) ** 2 / (2 * E), rel=1e-12)


def test_bounds_survive_xi_bar_rounding_to_one():
    """g_s = 0.005 (the paper's): eps_s_bar ~ 1.5e2 here, xi_s_bar == 1.0 in floats; r_s_bar must be
    1 + cosh(eps_s_bar) (finite below eps ~ 710) and everything downstream finite or +inf, never nan.
    With eps_s0 = 800, r_s_bar overflows to +inf and so do v_r_bar .. u_i_bar, without warnings."""
    c = dict(HAND_CASES["spatial_from_B"])
    dist, offs = paper_distribution()
    b = ppc_bounds(
        SPATIAL,
        0.005,
        10.0,
        c["rho_s0"],
        c["rho_s_inf"],
        c["l_s"],
        c["rho_v0"],
        c["rho_v_inf"],
        c["l_v"],
        c["eps_s0"],
        c["eps_v0"],
        c["theta_bar"],
        dist,
        offs,
        c["dyn"],
    )
    assert 40 < b.eps_s_bar < 700 and b.xi_s_bar == 1.0
    assert b.r_s_bar == pytest.approx(1 + np.cosh(b.eps_s_bar), rel=1e-12)
    assert np.isfinite(b.r_s_bar) and np.all(np.isfinite(b.v_i_bar))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        big = ppc_bounds(
            SPATIAL,
            0.005,
            10.0,
            c["rho_s0"],
            c["rho_s_inf"],
            c["l_s"],
            c["rho_v0"],
            c["rho_v_inf"],
            c["l_v"],
            800.0,
            c["eps_v0"],
            c["theta_bar"],
            dist,
            offs,
            c["dyn"],
        )
        # c_bar = 0 (C~ = 0, e.g. the chain at rest): c_bar * v_r_bar is 0, not inf * 0 = nan
        zero_c = ppc_bounds(
            SPATIAL,
            0.005,
            10.0,
            c["rho_s0"],
            c["rho_s_inf"],
            c["l_s"],
            c["rho_v0"],
            c["rho_v_inf"],
            c["l_v"],
            800.0,
            c["eps_v0"],
            c["theta_bar"],
            dist,
            offs,
            DynamicBounds(0.05, 2.0, 0.0, 3.0, 0.2, 0.3, 1.5),
        )
    assert big.r_s_bar == np.inf and big.v_r_bar == np.inf and big.v_O_bar == np.inf
    assert np.all(big.v_i_bar == np.inf) and big.eps_v_bar == np.inf and big.xi_v_bar == 1.0
    assert big.r_v_bar == np.inf and np.all(big.u_i_bar == np.inf)
    assert zero_c.v_r_bar == np.inf and np.isfinite(zero_c.eps_v_bar) and np.all(np.isfinite(zero_c.u_i_bar))


def test_dynamic_bounds_docstring_semantics_are_conservative():
    """The derivation: V_v' <= -(g_v / lambda_max(M~)) |a|^2 + |a| (sqrt(k) max l_v (rho_v0 - rho_v_inf)
    + vdot_r_bar + (g + d + c v_O_bar) / lambda_min(M~)), so eps_v_bar >= rho_v0 lambda_max B' / (2 g_v),
    with m_low, m_high the eigenvalue bounds of M~ (DynamicBounds' documented meaning). Here
    lambda_min lambda_max = 18 > 1, where reading them as bounds of M~^-1 would not be conservative."""
    c = HAND_CASES["spatial_from_B"]
    dist, offs = paper_distribution()
    lam_min, lam_max = 0.4, 45.0  # kg: the four-UR5 chain's M~ along the paper's run (measured 0.40 .. 45.3)
    dyn = DynamicBounds(lam_min, lam_max, 25.0, 360.0, 0.0, 0.21, 16.0)
    b = ppc_bounds(
        SPATIAL,
        c["g_s"],
        c["g_v"],
        c["rho_s0"],
        c["rho_s_inf"],
        c["l_s"],
        c["rho_v0"],
        c["rho_v_inf"],
        c["l_v"],
        c["eps_s0"],
        c["eps_v0"],
        c["theta_bar"],
        dist,
        offs,
        dyn,
    )
    sk = np.sqrt(6)
    B = (
        sk * np.max(c["l_v"] * (c["rho_v0"] - c["rho_v_inf"]))
        + dyn.vr_dot_bar
        + (dyn.g_bar + dyn.d_bar + dyn.c_bar * (b.v_r_bar + sk * np.max(c["rho_v0"]))) / lam_min
    )
    assert b.eps_v_bar >= np.max(c["rho_v0"]) * lam_max * B / (2 * c["g_v"])
    # the second term of the max wins here, so the two must agree (rtol 1e-12: same formula)
    assert b.eps_v_bar == pytest.approx(np.max(c["rho_v0"]) * lam_max * B / (2 * c["g_v"]), rel=1e-12)
    with pytest.raises(ValueError, match="m_low <= m_high"):
        ppc_bounds(
            SPATIAL,
            c["g_s"],
            c["g_v"],
            c["rho_s0"],
            c["rho_s_inf"],
            c["l_s"],
            c["rho_v0"],
            c["rho_v_inf"],
            c["l_v"],
            c["eps_s0"],
            c["eps_v0"],
            c["theta_bar"],
            dist,
            offs,
            DynamicBounds(lam_max, lam_min, 25.0, 360.0, 0.0, 0.21, 16.0),
        )


def test_torque_bound_report_warns_only_above_the_limit(caplog):
    limits = [np.full(6, 150.0), np.array([87.0] * 4 + [12.0] * 3), np.full(6, 150.0)]
    with caplog.at_level(logging.WARNING, logger="coopmanip.control.bounds"):
        lines = torque_bound_report(np.array([100.0, 100.0, np.inf]), [1.2, 0.5, 1.0], limits)
    # agent 0: 120 <= 150 (no line); agent 1: 50 > 12 (its smallest limit); agent 2: inf
    assert len(lines) == 2
    assert lines[0].startswith("agent 1:") and "50 N m" in lines[0] and "12 N m" in lines[0]
    assert lines[1].startswith("agent 2:") and "inf" in lines[1]
    assert [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING] == lines


# --- (b) closed loop ----------------------------------------------------------------------------


def run_ppc(L, dist, traj, gains, duration):
    offs = [g.p_EO_O for g in L.grasps]
    plant = build_plant(L.arms, L.grasps, L.obj)
    q0, v0 = consistent_state(plant, L.X_WO)
    ctrls = [
        PPCController(AgentContext(i, a, g, offs, dist, L.obj, trajectory=traj), gains)
        for i, (a, g) in enumerate(zip(L.arms, L.grasps))
    ]
    n = L.arms[0].nv
    cfg = SimulationConfig(duration, torque_limits=[np.full(n, 1e9)] * len(L.arms))
    r = simulate(plant, ctrls, q0, v0, cfg, trajectory=traj, distribution=dist)
    assert r.status == "completed", r.events
    return r, ctrls[0]


def estimate_dynamic_bounds(L, r, traj, ctrl, stride, margin):
    """See the module docstring. Returns (DynamicBounds, raw extremes)."""
    task = L.arms[0].task
    datas = [a.create_data() for a in L.arms]
    lam_min, lam_max, c_bar, g_bar, vrd_bar = np.inf, 0.0, 0.0, 0.0, 0.0
    c = r.agents[0].controller
    A_s = c["rho_s"][0] - ctrl.inf_s
    for k in range(0, len(r.time), stride):
        agents = [
            AgentState(a, d, g, r.agents[i].q[k], r.agents[i].dq[k])
            for i, (a, d, g) in enumerate(zip(L.arms, datas, L.grasps))
        ]
        cd = coupled_dynamics(agents, L.obj)
        ev = np.linalg.eigvalsh(cd.M)
        lam_min, lam_max = min(lam_min, ev[0]), max(lam_max, ev[-1])
        c_bar, g_bar = max(c_bar, np.linalg.norm(cd.C, 2)), max(g_bar, np.linalg.norm(cd.g))
        t = r.time[k]
        ds = traj.sample(t)
        e_s, eta = pose_error(task, r.object_position[k], matrix_from_quat(r.object_quat_wxyz[k]), ds.p, ds.eta)
        rho_dot = -ctrl.l_s * A_s * np.exp(-ctrl.l_s * t)
        vrd = reference_velocity_dot(
            task,
            e_s,
            c["rho_s"][k],
            rho_dot,
            eta,
            r.object_twist[k],
            task.vec(np.concatenate((ds.v[:3], ds.eta_dot))),
            ctrl.gains.g_s,
        )
        vrd_bar = max(vrd_bar, np.linalg.norm(vrd))
    xd_bar = max(
        np.linalg.norm(task.vec(np.concatenate((traj.sample(t).v[:3], traj.sample(t).eta_dot))))
        for t in np.linspace(0.0, 60.0, 1201)
    )
    raw = dict(lam_min=lam_min, lam_max=lam_max, c_bar=c_bar, g_bar=g_bar, vr_dot_bar=vrd_bar, xd_dot_bar=xd_bar)
    # m_low, m_high: eigenvalue bounds of M~ itself (DynamicBounds' documented meaning).
    dyn = DynamicBounds(
        lam_min / margin, margin * lam_max, margin * c_bar, margin * g_bar, 0.0, margin * xd_bar, margin * vrd_bar
    )
    return dyn, raw


def measured(L, r):
    """Per-run maxima of the quantities Appendix A bounds."""
    task = L.arms[0].task
    c = r.agents[0].controller
    eps_s = np.array([transformed_error(e, rho)[1] for e, rho in zip(c["e_s"], c["rho_s"])])
    eps_v = np.array([transformed_error(e, rho)[1] for e, rho in zip(c["e_v"], c["rho_v"])])
    v_i = []
    for arm, a in zip(L.arms, r.agents):
        d = arm.create_data()
        v_i.append(max(np.linalg.norm(task.vec(ee_jacobian(arm, d, q) @ dq)) for q, dq in zip(a.q, a.dq)))
    return dict(
        eps_s=np.linalg.norm(eps_s, axis=1).max(),
        xi_s=np.abs(c["e_s"] / c["rho_s"]).max(),
        v_r=np.linalg.norm(c["v_r"], axis=1).max(),
        v_O=np.linalg.norm(task.vec(r.object_twist.T).T, axis=1).max(),
        v_i=np.array(v_i),
        eps_v=np.linalg.norm(eps_v, axis=1).max(),
        xi_v=np.abs(c["e_v"] / c["rho_v"]).max(),
        u=np.array([np.linalg.norm(a.controller["u"], axis=1).max() for a in r.agents]),
    )


def bounds_for_run(L, dist, r, ctrl, dyn, theta_bar):
    c = r.agents[0].controller
    eps0 = np.linalg.norm(transformed_error(c["e_s"][0], c["rho_s"][0])[1])
    epsv0 = np.linalg.norm(transformed_error(c["e_v"][0], c["rho_v"][0])[1])
    return ppc_bounds(
        L.arms[0].task,
        ctrl.gains.g_s,
        ctrl.gains.g_v,
        c["rho_s"][0],
        ctrl.inf_s,
        ctrl.l_s,
        c["rho_v"][0],
        ctrl.inf_v,
        ctrl.l_v,
        eps0,
        epsv0,
        theta_bar,
        dist,
        [g.p_EO_O for g in L.grasps],
        dyn,
    )


def assert_below(m, b):
    assert m["eps_s"] <= b.eps_s_bar
    assert m["xi_s"] <= b.xi_s_bar
    assert m["v_r"] <= b.v_r_bar
    assert m["v_O"] <= b.v_O_bar
    assert np.all(m["v_i"] <= b.v_i_bar)
    assert m["eps_v"] <= b.eps_v_bar
    assert m["xi_v"] <= b.xi_v_bar
    assert np.all(m["u"] <= b.u_i_bar), (m["u"], b.u_i_bar)


@pytest.fixture(scope="module")
def planar_run():
    """Two planar WidowX holding the cuboid at its initial pose (x_d constant), gains chosen
    so that Appendix A gives a finite bound: g_s = 1, g_v = 10, rho_s = 0.05 e^-0.5t + 0.05,
    rho_v = 0.3 e^-0.5t + 0.2 (SI units). 1 s."""
    L = two_planar_widowx()
    offs = [g.p_EO_O for g in L.grasps]
    dist = LoadDistribution.create([1, 1], [0.75, 0.25], offs)
    traj = ConstantPose(L.X_WO.translation, rpy_from_matrix(L.X_WO.rotation))
    gains = PPCGains(1.0, 10.0, [Funnel(0.05, 0.5, 0.05)] * 3, [Funnel(0.3, 0.5, 0.2)] * 3)
    r, ctrl = run_ppc(L, dist, traj, gains, 1.0)
    return L, dist, traj, r, ctrl


@pytest.mark.parametrize("margin", [1.0, 2.0])
def test_planar_run_stays_below_the_appendix_a_bounds(planar_run, margin):
    """Measured (t in [0, 1] s, WidowX model of this writing): max ||u_i|| = 5.5 N per agent; bound
    with the run's own extremes (margin 1, every sample) 1.8e3 and 1.2e3 N; with every extreme
    widened 2x, 2e13 N (the bound is exponential in eps_v_bar). ||rho_v xi_v|| is bounded by
    sqrt(3) max rho_v(0) = sqrt(3) 0.5. theta_bar: x_d is constant, pitch 0.1 rad."""
    L, dist, traj, r, ctrl = planar_run
    dyn, raw = estimate_dynamic_bounds(L, r, traj, ctrl, stride=1, margin=margin)
    assert raw["xd_dot_bar"] == 0.0 and raw["lam_min"] > 0
    b = bounds_for_run(L, dist, r, ctrl, dyn, theta_bar=0.1)
    assert np.all(np.isfinite(b.u_i_bar))
    m = measured(L, r)
    assert_below(m, b)
    if margin == 1.0:
        # Tight inputs give a bound of the order of 1e3 times the measurement, not more:
        # catches a bound that blows up for no reason (e.g. the J_Mi norms or r_v wrong by orders).
        assert np.all(b.u_i_bar / m["u"] < 1e4)
    # The bounds predict torques far above the WidowX limits (3 and 1.25 N m): reported, not refused.
    J_max = [
        max(np.linalg.norm(L.arms[i].task.rows_of(ee_jacobian(L.arms[i], L.arms[i].create_data(), q)), 2) for q in a.q)
        for i, a in enumerate(r.agents)
    ]
    lines = torque_bound_report(b.u_i_bar, J_max, [arm.effort_limit for arm in L.arms])
    assert len(lines) == 2 and "exceeds its smallest joint limit 1.25 N m" in lines[0]


def test_paper_run_stays_below_the_appendix_a_bounds():
    """The paper's four-UR5 PPC, 1 s. Dynamic bounds from every 10th sample, widened 2x.
    theta_bar = pi/3 + pi/9. Measured max ||u_i|| = 255 N. With g_s = 0.005, eps_s_bar ~ 1.9e3
    (J_O_bar = 19 at theta~ = 1.547 rad): r_s_bar overflows and v_r_bar .. u_i_bar are +inf,
    i.e. Appendix A gives no usable bound for this scenario (asserted: a finite value would mean
    a formula changed)."""
    L = paper_four_ur5()
    dist, offs = paper_distribution()
    traj = paper_simulation_trajectory(np.pi / 9)
    r, ctrl = run_ppc(L, dist, traj, paper_ppc_gains(SPATIAL), 1.0)
    dyn, _ = estimate_dynamic_bounds(L, r, traj, ctrl, stride=10, margin=2.0)
    b = bounds_for_run(L, dist, r, ctrl, dyn, theta_bar=np.pi / 3 + np.pi / 9)
    assert b.J_O_bar == pytest.approx(19, rel=0.01) and 1e3 < b.eps_s_bar < 3e3
    assert b.r_s_bar == np.inf and np.all(b.u_i_bar == np.inf)
    assert_below(measured(L, r), b)
