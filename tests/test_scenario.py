"""Scenario parsing: pose forms, defaults, trajectories, and the built-in files' stated numbers."""

import numpy as np
import pytest

from coopmanip.app.build import build_run
from coopmanip.app.scenario import PoseSpec, ScenarioError, load_scenario, parse_scenario
from coopmanip.conventions import quat_from_rpy
from coopmanip.models.trajectory import MinimumJerkWaypoints, paper_simulation_trajectory


def test_orientation_forms_agree(rng):
    for _ in range(10):
        rpy = rng.uniform(-1.4, 1.4, 3)
        R = PoseSpec(rpy=tuple(rpy)).rotation_matrix()
        assert np.allclose(PoseSpec(rpy_deg=tuple(np.rad2deg(rpy))).rotation_matrix(), R, atol=1e-12)
        assert np.allclose(PoseSpec(quat_wxyz=tuple(quat_from_rpy(rpy))).rotation_matrix(), R, atol=1e-12)
        assert np.allclose(PoseSpec(rotation=tuple(map(tuple, R))).rotation_matrix(), R, atol=1e-12)
    with pytest.raises(ValueError, match="one orientation"):
        PoseSpec(rpy=(0, 0, 0), quat_wxyz=(1, 0, 0, 0))
    with pytest.raises(ValueError, match="rotation matrix"):
        PoseSpec(rotation=((1, 0, 0), (0, 1, 0), (0, 0, -1)))


def test_minimum_jerk_waypoints_rest_to_rest():
    traj = MinimumJerkWaypoints(
        (0.0, 1.0, 3.0), ((0, 0, 0), (0.1, 0.2, 0.0), (0.1, 0.2, 0.3)), ((0, 0, 0), (0, 0.3, 0), (0, 0.3, 3.1))
    )
    for t in (0.0, 1.0, 3.0):
        s = traj.sample(t)
        assert np.allclose(s.v, 0, atol=1e-12) and np.allclose(s.a[:3], 0, atol=1e-12)
    assert np.allclose(traj.sample(1.0).p, [0.1, 0.2, 0.0])
    h = 1e-6
    for t in (0.3, 1.7, 2.5):
        sp, sm, s = traj.sample(t + h), traj.sample(t - h), traj.sample(t)
        assert np.allclose((sp.p - sm.p) / (2 * h), s.v[:3], atol=1e-8)
        assert np.allclose((sp.v - sm.v) / (2 * h), s.a, atol=1e-6)
    # yaw 0 -> 3.1 rad goes the direct way (no wrap through -pi): monotone
    yaws = [traj.sample(t).eta[2] for t in np.linspace(1, 3, 50)]
    assert np.all(np.diff(yaws) >= -1e-12)


def test_paper_simulation_trajectory_numbers():
    """The paper (docs/conventions.md): p_d, eta_d of the simulation section."""
    traj = paper_simulation_trajectory(np.pi / 6)
    for t in (0.0, 1.3, 7.0):
        s = traj.sample(t)
        p = [-0.225 + 0.1 * np.sin(0.5 * t), -0.612 + 0.2 * np.cos(0.5 * t), 0.25 + 0.05 * np.sin(0.5 * t)]
        eta = [-np.pi + 0.25 * np.cos(0.5 * t), np.pi / 3 + np.pi / 6 * np.sin(0.25 * t), 0.25 * np.cos(0.5 * t)]
        assert np.allclose(s.p, p) and np.allclose(s.eta, eta)
    assert np.isclose(traj.sample(2 * np.pi).eta[1], np.pi / 2)  # the adaptive case reaches pi/2


@pytest.mark.parametrize("name,amp", [("paper-sim-adaptive", np.pi / 6), ("paper-sim-ppc", np.pi / 9)])
def test_builtin_sim_scenarios_state_the_papers_numbers(name, amp):
    scn, _ = load_scenario(name)
    ref = paper_simulation_trajectory(amp)
    traj = scn.trajectory.to_domain()
    for t in (0.0, 3.3, 17.0):
        assert np.allclose(traj.sample(t).p, ref.sample(t).p) and np.allclose(traj.sample(t).eta, ref.sample(t).eta)
    assert np.allclose(scn.initial.position, [-0.225, -0.612, 0.161])
    assert np.allclose(scn.initial.rpy, [-np.pi, np.pi / 3, 0.0])
    assert scn.distribution.m_star == [1.0] * 4 and scn.distribution.J_star == [0.6, 0.4, 0.75, 0.25]
    assert scn.simulation.torque_limit == 150.0 and scn.simulation.duration == 40.0
    c = scn.controller
    if c.kind == "adaptive":
        assert tuple(c.k_p) == (5.0, 5.0, 2.0) and c.k_zeta == 3.0 and c.K_v == 400.0
        assert (c.gamma_i, c.gamma_O, c.beta_i, c.beta_O) == (1.0, 1.0, 1.0, 1.0)
    else:
        assert (c.g_s, c.g_v) == (0.005, 10.0)
        assert (c.funnels_s.value, c.funnels_s.decay, c.funnels_s.rho_inf) == (0.09, 0.5, 0.01)
        assert (c.funnels_v.value, c.funnels_v.decay, c.funnels_v.rho_inf) == (0.95, 0.5, 0.05)


def test_builtin_experiment_scenario_numbers():
    scn, text = load_scenario("paper-exp-ppc")
    rs = build_run(scn, text)
    assert [a.name for a in rs.arms] == ["planar_widowx"] * 2
    assert np.isclose(np.linalg.norm(rs.arms[1].X_WB.translation - rs.arms[0].X_WB.translation), 0.603)
    assert rs.obj_true.mass == 0.062 and rs.obj_true.size[:2] == (0.135, 0.044)
    assert rs.config.control_period == pytest.approx(1 / 120)
    assert np.allclose(rs.torque_limits[0], [3.0, 1.25, 1.25])
    f = scn.controller.funnels_s
    assert [(x.value, x.rho_inf) for x in f] == [(0.03, 0.02), (0.03, 0.02), (0.2, 0.2)]
    # the one number changed, stated in the file
    assert np.allclose(scn.initial.position, [0.3, 0.0, 0.10]) and any("0.15 -> 0.10" in d for d in scn.deviations)


def test_errors_name_the_field():
    base = load_scenario("paper-exp-adaptive")[1]
    with pytest.raises(ScenarioError, match=r"controller\.K_v"):
        parse_scenario(base.replace("K_v = [3.5, 0.5, 0.5]", 'K_v = "fast"'))
    with pytest.raises(ScenarioError, match=r"controller: .*adaptive"):
        parse_scenario(base.replace('kind = "adaptive"', 'kind = "fuzzy"'))
    with pytest.raises(ScenarioError, match=r"arms\[1\]\.grasp"):
        parse_scenario(
            base.replace("grasp = { position = [0.0675, 0.0, 0.0], rpy = [0.0, 0.0, 3.141592653589793] }", "")
        )
