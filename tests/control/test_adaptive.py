"""The adaptive quaternion law: derivatives, Lyapunov decrease, decentralization, unwinding.

The closed-loop test uses the exact parameterization: plant arms and object
have the nominal structure (the regressors are exact) but the estimates start
wrong (70 % of the arms' parameters, 50 % of the object's), and the plant
carries the paper's disturbances with constant dbar the controllers estimate.
"""

import numpy as np
import pinocchio as pin
import pytest

from coopmanip.control.adaptive import AdaptiveController, AdaptiveGains, PaperDelta, reference_velocity
from coopmanip.control.base import AgentContext
from coopmanip.conventions import quat_from_matrix, rpy_from_matrix
from coopmanip.dynamics.coupled import AgentState, coupled_dynamics
from coopmanip.models.arm import inertial_parameters, load_arm
from coopmanip.models.grasp import Grasp, LoadDistribution
from coopmanip.models.object import box
from coopmanip.models.trajectory import ConstantPose, EulerSinusoid
from coopmanip.sim.config import SimulationConfig
from coopmanip.sim.disturbances import PaperAgentDisturbance, PaperObjectDisturbance
from coopmanip.sim.plant import build_plant, consistent_state
from coopmanip.sim.runner import simulate

DELTA = PaperDelta(0.5, 0.3, 0.7, 0.1)
DBAR_I, DBAR_O = 0.2, 0.3


def gentle_trajectory(X_WO):
    eta0 = rpy_from_matrix(X_WO.rotation)
    return EulerSinusoid(
        np.r_[X_WO.translation, eta0] + np.r_[0.02, 0, 0.02, 0, 0.05, 0],
        np.r_[0.05, 0.0, 0.03, 0.0, 0.1, 0.0],
        np.full(6, 1.0),
        np.zeros(6),
    )


def make_controllers(arms, grasps, obj, traj, gains, dist):
    offs = [g.p_EO_O for g in grasps]
    return [
        AdaptiveController(
            AgentContext(i, a, g, offs, dist, obj, trajectory=traj),
            gains,
            theta_i0=0.7 * inertial_parameters(a),
            theta_O0=0.5 * obj.parameters(),
        )
        for i, (a, g) in enumerate(zip(arms, grasps))
    ]


@pytest.mark.parametrize("error", ["quaternion", "unwinding_free"])
def test_vf_dot_is_the_time_derivative_of_vf(rng, error):
    """vdot_f from the error dynamics equals d/dt v_f along the motion (no acceleration sensing)."""
    traj = EulerSinusoid(rng.normal(size=6) * 0.3, rng.normal(size=6) * 0.2, rng.uniform(0.3, 1, 6), rng.normal(size=6))
    kp, kz = np.array([5.0, 4.0, 2.0]), np.array([3.0, 2.0, 1.0])
    p0, R0 = rng.normal(size=3), pin.exp3(rng.normal(size=3))
    v_O = rng.normal(size=6)
    t0, h = 0.7, 1e-6

    def vf_at(t):
        # The object moves with constant twist v_O (world): p = p0 + pdot t, R = exp(w t) R0.
        dt = t - t0
        p, R = p0 + v_O[:3] * dt, pin.exp3(v_O[3:] * dt) @ R0
        z = quat_from_matrix(R)
        z = z if z @ quat_from_matrix(R0) > 0 else -z
        ds = traj.sample(t)
        zd = ds.quat if ds.quat @ zd0 > 0 else -ds.quat
        return reference_velocity(p, v_O, z, zd, ds, kp, kz, error)

    zd0 = traj.sample(t0).quat

    _, _, vd_f, _ = vf_at(t0)
    fd = (vf_at(t0 + h)[1] - vf_at(t0 - h)[1]) / (2 * h)
    # Central differences: truncation ~h^2 |v_f'''| ~ 1e-11, rounding ~1e-10.
    assert np.allclose(vd_f, fd, atol=1e-7)


def test_trajectory_rates_match_finite_differences(rng):
    traj = EulerSinusoid(rng.normal(size=6), rng.normal(size=6) * 0.3, rng.uniform(0.2, 1, 6), rng.normal(size=6))
    t, h = 1.3, 1e-6
    s, sp, sm = traj.sample(t), traj.sample(t + h), traj.sample(t - h)
    W = (sp.R - sm.R) / (2 * h) @ s.R.T
    assert np.allclose(s.v[3:], [W[2, 1], W[0, 2], W[1, 0]], atol=1e-8)
    assert np.allclose(s.v[:3], (sp.p - sm.p) / (2 * h), atol=1e-8)
    assert np.allclose(s.a, (sp.v - sm.v) / (2 * h), atol=1e-7)


@pytest.fixture(scope="module")
def closed_loop(four_ur5):
    arms, grasps, obj, X_WO = four_ur5
    offs = [g.p_EO_O for g in grasps]
    dist = LoadDistribution.create([1] * 4, [0.6, 0.4, 0.75, 0.25], offs)
    plant = build_plant(arms, grasps, obj)
    q0, v0 = consistent_state(plant, X_WO)
    traj = gentle_trajectory(X_WO)
    gains = AdaptiveGains(k_p=5, k_zeta=3, K_v=50, delta=DELTA)
    ctrls = make_controllers(arms, grasps, obj, traj, gains, dist)
    dists = [PaperAgentDisturbance(i, np.full(6, DBAR_I), DELTA.omega_i, DELTA.phase_i) for i in range(4)]
    dists.append(PaperObjectDisturbance(np.full(6, DBAR_O), DELTA.omega_O, DELTA.phase_O))
    # No saturation: the Lyapunov argument is for the unconstrained law.
    r = simulate(
        plant,
        ctrls,
        q0,
        v0,
        SimulationConfig(2.0, log_every=10, saturate=False),
        disturbances=dists,
        trajectory=traj,
        distribution=dist,
    )
    return r, arms, grasps, obj


def lyapunov(r, arms, grasps, obj, gamma=1.0):
    """The paper's V (eq. Lyap_f) with the true parameters, at every logged sample."""
    datas = [a.create_data() for a in arms]
    th = [inertial_parameters(a) for a in arms]
    th_O = obj.parameters()
    V = np.zeros(len(r.time))
    for k in range(len(r.time)):
        c0 = r.agents[0].controller
        ep, ephi, evf = c0["e_p"][k], c0["e_zeta"][k, 0], c0["e_vf"][k]
        cd = coupled_dynamics(
            [
                AgentState(a, d, g, r.agents[i].q[k], r.agents[i].dq[k])
                for i, (a, d, g) in enumerate(zip(arms, datas, grasps))
            ],
            obj,
        )
        V[k] = 0.5 * ep @ ep + 2 * (1 - ephi) + 0.5 * evf @ cd.M @ evf
        for i in range(len(arms)):
            ci = r.agents[i].controller
            V[k] += 0.5 * np.sum((th[i] - ci["theta_hat"][k]) ** 2) / gamma
            V[k] += 0.5 * np.sum((DBAR_I - ci["d_hat"][k]) ** 2) / gamma
        V[k] += 0.5 * np.sum((th_O - c0["theta_O_hat"][k]) ** 2) / gamma
        V[k] += 0.5 * np.sum((DBAR_O - c0["d_O_hat"][k]) ** 2) / gamma
    return V


@pytest.mark.slow
def test_lyapunov_function_decreases_and_errors_converge(closed_loop):
    r, arms, grasps, obj = closed_loop
    assert r.status == "completed"
    V = lyapunov(r, arms, grasps, obj)
    dV = np.diff(V)
    # Non-increasing up to integration error: the 1 kHz zero-order hold and the
    # Euler adaptation make V's samples deviate by O(h) from the continuous
    # law; measured, V decreases at every 10 ms sample (max dV ~ -4e-4).
    assert dV.max() <= 1e-6 * V[0]
    c = r.agents[0].controller
    n = len(r.time)
    head, tail = slice(0, n // 10), slice(9 * n // 10, n)
    for name, x in (("e_p", c["e_p"]), ("e_eps", c["e_zeta"][:, 1:]), ("e_vf", c["e_vf"])):
        early, late = np.linalg.norm(x[head], axis=1).max(), np.linalg.norm(x[tail], axis=1).max()
        assert late < 0.3 * early, (name, early, late)
    # Bounded estimates: V(t) <= V(0) bounds each parameter error by sqrt(2 gamma V(0)).
    th = [inertial_parameters(a) for a in arms]
    for i, a in enumerate(r.agents):
        assert np.linalg.norm(a.controller["theta_hat"] - th[i], axis=1).max() <= np.sqrt(2 * V[0])
    assert np.linalg.norm(c["theta_O_hat"] - obj.parameters(), axis=1).max() <= np.sqrt(2 * V[0])


def test_every_agent_keeps_the_same_object_estimates(closed_loop):
    r = closed_loop[0]
    ref = r.agents[0].controller
    for a in r.agents[1:]:
        # Same initial values, same law, same signals (exact sensing): equal up to
        # the round-off of each agent's own kinematics.
        assert np.abs(a.controller["theta_O_hat"] - ref["theta_O_hat"]).max() < 1e-9
        assert np.abs(a.controller["d_O_hat"] - ref["d_O_hat"]).max() < 1e-9
        assert np.abs(a.controller["e_p"] - ref["e_p"]).max() < 1e-10


def test_torque_depends_only_on_the_agents_own_state(four_ur5, rng):
    arms, grasps, obj, X_WO = four_ur5
    offs = [g.p_EO_O for g in grasps]
    dist = LoadDistribution.create([1] * 4, [0.6, 0.4, 0.75, 0.25], offs)
    plant = build_plant(arms, grasps, obj)
    q, v = consistent_state(plant, X_WO, rng.normal(size=6) * 0.1)
    traj = gentle_trajectory(X_WO)
    gains = AdaptiveGains(k_p=5, k_zeta=3, K_v=50, delta=DELTA)
    own = (0.1, q[plant.q_slices[0]].copy(), v[plant.v_slices[0]].copy())
    tau_a = make_controllers(arms, grasps, obj, traj, gains, dist)[0](*own).tau
    # Perturb every other agent and the object in the plant: agent 0 cannot see it.
    q2 = q.copy()
    for i in (1, 2, 3):
        q2[plant.q_slices[i]] += rng.normal(size=6)
    q2[plant.object_q][:3] += 1.0
    tau_b = make_controllers(arms, grasps, obj, traj, gains, dist)[0](*own).tau
    assert np.array_equal(tau_a, tau_b)
    # ... and its call signature admits nothing else.
    with pytest.raises(TypeError):
        make_controllers(arms, grasps, obj, traj, gains, dist)[0](*own, q2)


def unwinding_run(error):
    """One UR5 holding a box at its centre; desired yaw -179 deg, object at +179 deg."""
    arm = load_arm("ur5")
    obj = box((0.2, 0.1, 0.05), 0.5)
    g = Grasp(pin.SE3(pin.utils.rotate("x", np.pi), np.zeros(3)))  # tool z down, object z up
    X_WO = pin.SE3(pin.utils.rotate("z", np.deg2rad(179)), np.array([0.45, 0.1, 0.3]))
    plant = build_plant([arm], [g], obj)
    q0, v0 = consistent_state(plant, X_WO)
    traj = ConstantPose(X_WO.translation, np.array([0.0, 0.0, np.deg2rad(-179)]))
    dist = LoadDistribution.create([1.0], [1.0], [g.p_EO_O])
    # "canonical" quaternion signs (w >= 0) put the start at e_phi = -cos(1 deg).
    gains = AdaptiveGains(k_p=5, k_zeta=10, K_v=20, error=error, quaternion_sign="canonical")
    c = AdaptiveController(AgentContext(0, arm, g, [g.p_EO_O], dist, obj, trajectory=traj), gains)
    r = simulate(plant, [c], q0, v0, SimulationConfig(4.0, log_every=10), trajectory=traj)
    turned = np.sum(r.object_twist[:-1, 5] * np.diff(r.time))
    return r, np.rad2deg(turned)


@pytest.mark.slow
def test_unwinding():
    r_main, turn_main = unwinding_run("quaternion")
    r_var, turn_var = unwinding_run("unwinding_free")
    assert r_main.agents[0].controller["e_zeta"][0, 0] < -0.999
    # Main text: e_phi = -1 is unstable, the object turns the long way (358 deg) to e_phi = +1.
    assert abs(abs(turn_main) - 358.0) < 3.0
    assert r_main.agents[0].controller["e_zeta"][-1, 0] > 0.999
    # Remark "Unwinding" variant: settles at e_phi = -1, the same orientation, 2 deg away.
    assert abs(abs(turn_var) - 2.0) < 0.5
    assert r_var.agents[0].controller["e_zeta"][-1, 0] < -0.999


def test_redundant_arm_refused(panda):
    ctx = AgentContext(
        0,
        panda,
        Grasp(pin.SE3.Identity()),
        [np.zeros(3)],
        LoadDistribution.create([1.0], [1.0], [np.zeros(3)]),
        box((0.1, 0.1, 0.1), 1.0),
        trajectory=ConstantPose(np.zeros(3), np.zeros(3)),
    )
    with pytest.raises(ValueError, match="square Jacobians.*PPC"):
        AdaptiveController(ctx, AdaptiveGains())


@pytest.mark.slow
def test_planar_experiment_arms(two_planar):
    """The same code on the planar task (x, z, pitch) of the experiment's two arms."""
    arms, grasps, obj, X_WO = two_planar
    offs = [g.p_EO_O for g in grasps]
    dist = LoadDistribution.create([1, 1], [0.75, 0.25], offs)
    plant = build_plant(arms, grasps, obj)
    q0, v0 = consistent_state(plant, X_WO)
    traj = ConstantPose(X_WO.translation + np.array([0.01, 0.0, 0.01]), rpy_from_matrix(X_WO.rotation) + [0, 0.05, 0])
    gains = AdaptiveGains(k_p=5, k_zeta=5, K_v=[3.5, 0.5, 0.5])
    ctrls = make_controllers(arms, grasps, obj, traj, gains, dist)
    r = simulate(plant, ctrls, q0, v0, SimulationConfig(3.0, log_every=10), trajectory=traj)
    c = r.agents[0].controller
    assert r.status == "completed" and c["e_vf"].shape[1] == 3
    assert np.linalg.norm(c["e_p"][-1]) < 0.2 * np.linalg.norm(c["e_p"][0])
    assert np.linalg.norm(c["e_zeta"][-1, 1:]) < 0.2 * np.linalg.norm(c["e_zeta"][0, 1:])


def test_error_stays_continuous_where_the_desired_quaternion_changes_sign():
    """Desired yaw 179 deg + 3 deg sin(2t) crosses 180 deg, where the canonical quaternion (w >= 0)
    of the desired rotation flips sign; the controller's error must not flip with it."""
    arm = load_arm("ur5")
    obj = box((0.2, 0.1, 0.05), 0.5)
    g = Grasp(pin.SE3(pin.utils.rotate("x", np.pi), np.zeros(3)))
    X_WO = pin.SE3(pin.utils.rotate("z", np.deg2rad(179)), np.array([0.45, 0.1, 0.3]))
    plant = build_plant([arm], [g], obj)
    q0, v0 = consistent_state(plant, X_WO)
    traj = EulerSinusoid(
        np.r_[X_WO.translation, 0, 0, np.deg2rad(179)],
        np.r_[0, 0, 0, 0, 0, np.deg2rad(3)],
        np.full(6, 2.0),
        np.zeros(6),
    )
    assert traj.sample(0.0).quat[0] > 0 and traj.sample(0.785).quat[3] < 0  # the canonical sign did flip
    dist = LoadDistribution.create([1.0], [1.0], [g.p_EO_O])
    c = AdaptiveController(
        AgentContext(0, arm, g, [g.p_EO_O], dist, obj, trajectory=traj), AdaptiveGains(k_p=5, k_zeta=10, K_v=20)
    )
    r = simulate(plant, [c], q0, v0, SimulationConfig(1.5, log_every=10), trajectory=traj)
    e_phi = r.agents[0].controller["e_zeta"][:, 0]
    assert e_phi.min() > 0.999
    assert np.abs(np.diff(r.object_twist[:, 5])).max() < 0.5  # no spin-up
