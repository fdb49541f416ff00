"""The exact plant against the paper's reduced model, energy, and constraint keeping.

Tolerances: the plant's constrained accelerations come from a direct solve
(spatial chains) or from proximal iterations to 1e-13 (planar chains, whose
6-D welds are redundant out of plane), so model-vs-plant identities hold to
~1e-9 on accelerations of order 1-100; finite differences of the energy
along (v, a) with h = 1e-6 carry ~1e-8 relative error.
"""

import numpy as np
import pinocchio as pin
import pytest

from coopmanip.dynamics.coupled import AgentState, coupled_dynamics
from coopmanip.models import arm as A
from coopmanip.models.grasp import grasp_jacobian, grasp_jacobian_dot
from coopmanip.sim.config import SimulationConfig
from coopmanip.sim.disturbances import PaperAgentDisturbance, PaperObjectDisturbance
from coopmanip.sim.plant import (
    ArmTruth,
    build_plant,
    consistent_state,
    constraint_residual,
    forward_dynamics,
    mechanical_energy,
    object_pose,
    object_twist,
)
from coopmanip.sim.runner import simulate


@pytest.fixture(scope="module")
def ur5_plant(four_ur5):
    arms, grasps, obj, X_WO = four_ur5
    return build_plant(arms, grasps, obj), X_WO


@pytest.fixture(scope="module")
def planar_plant(two_planar):
    arms, grasps, obj, X_WO = two_planar
    return build_plant(arms, grasps, obj), X_WO


def object_acceleration_W(plant, q, v, a):
    """World ``[pddot; omega_dot]`` of O from the free-flyer's body acceleration."""
    R = object_pose(plant, q).rotation
    nu, nud = v[plant.object_v], a[plant.object_v]
    return np.concatenate((R @ (nud[:3] + np.cross(nu[3:], nu[:3])), R @ nud[3:]))


def zero_torque_controllers(plant):
    return [lambda t, q, dq: np.zeros(len(q)) for _ in plant.arms]


@pytest.mark.parametrize("which", ["ur5_plant", "planar_plant"])
def test_plant_equals_reduced_model(request, rng, which):
    """M~ vdot_O + C~ v_O + g~ + d~ = G^T u at random consistent states (the paper's model
    against constrained multibody dynamics), and each grasp wrench is the paper's f_i."""
    plant, X_WO = request.getfixturevalue(which)
    task = plant.arms[0].task
    data = plant.create_data()
    worst_acc, worst_f = 0.0, 0.0
    for _ in range(5):
        v_O = task.lift(task.vec(rng.normal(size=6) * 0.5))
        q, v = consistent_state(plant, X_WO, v_O)
        tau = rng.normal(size=plant.model.nv) * 5
        d_O = task.lift(task.vec(rng.normal(size=6)))  # paper's d_O, on the left-hand side
        acc = forward_dynamics(plant, data, q, v, tau, -d_O)
        a_O = object_acceleration_W(plant, q, v, acc.a)
        agents, us = [], []
        for i, arm in enumerate(plant.arms):
            qi, vi = q[plant.q_slices[i]], v[plant.v_slices[i]]
            d = arm.create_data()
            agents.append(AgentState(arm, d, plant.grasps[i], qi, vi))
            J = A.task_jacobian(arm, d, qi)
            us.append(np.linalg.solve(J.T, tau[plant.v_slices[i]]))  # tau_i = J_i^T u_i
        cd = coupled_dynamics(agents, plant.obj)
        lhs = cd.M @ task.vec(a_O) + cd.C @ cd.v_O + cd.g + task.vec(d_O)
        worst_acc = max(worst_acc, np.abs(lhs - cd.G.T @ np.concatenate(us)).max())
        # f_i = u_i - (M_i vdot_i + C_i v_i + g_i), the agent's own task-space dynamics.
        for i, (ag, u) in enumerate(zip(agents, us)):
            p = object_pose(plant, q).rotation @ plant.grasps[i].p_EO_O
            Jo, Jod = task.mat(grasp_jacobian(p)), task.mat(grasp_jacobian_dot(p, object_twist(plant, q, v)[3:]))
            td = A.task_dynamics(ag.arm, ag.data, ag.q, ag.v)
            vi, ai = Jo @ cd.v_O, Jo @ task.vec(a_O) + Jod @ cd.v_O
            f_i = u - (td.M @ ai + td.C @ vi + td.g)
            worst_f = max(worst_f, np.abs(task.vec(acc.wrench_E[i]) - f_i).max())
    assert worst_acc < 1e-8
    assert worst_f < 1e-8


@pytest.mark.parametrize("which", ["ur5_plant", "planar_plant"])
def test_energy_rate_is_joint_power(request, rng, which):
    """dE/dt = sum tau_i . qdot_i (grasp wrenches do no work), by central differences along (v, a)."""
    plant, X_WO = request.getfixturevalue(which)
    task = plant.arms[0].task
    data = plant.create_data()
    for _ in range(3):
        q, v = consistent_state(plant, X_WO, task.lift(task.vec(rng.normal(size=6))))
        tau = rng.normal(size=plant.model.nv) * 3
        tau[plant.object_v] = 0
        a = forward_dynamics(plant, data, q, v, tau).a
        h = 1e-6
        Ep = mechanical_energy(plant, data, pin.integrate(plant.model, q, h * v), v + h * a)
        Em = mechanical_energy(plant, data, pin.integrate(plant.model, q, -h * v), v - h * a)
        Edot = (Ep - Em) / (2 * h)
        power = float(tau @ v)
        assert abs(Edot - power) < 1e-6 * max(1.0, abs(power))


def test_friction_dissipates(four_ur5, rng):
    arms, grasps, obj, X_WO = four_ur5
    plant = build_plant(arms, grasps, obj, [ArmTruth(viscous_friction=0.5, coulomb_friction=0.2)] * 4)
    data = plant.create_data()
    q, v = consistent_state(plant, X_WO, rng.normal(size=6))
    a = forward_dynamics(plant, data, q, v, np.zeros(plant.model.nv)).a
    h = 1e-6
    Edot = (
        mechanical_energy(plant, data, pin.integrate(plant.model, q, h * v), v + h * a)
        - mechanical_energy(plant, data, pin.integrate(plant.model, q, -h * v), v - h * a)
    ) / (2 * h)
    vv = v[: plant.object_v.start]
    expected = -0.5 * vv @ vv - 0.2 * vv @ np.tanh(vv / 1e-3)
    assert expected < 0 and abs(Edot - expected) < 1e-6 * abs(expected)


@pytest.mark.slow
def test_passive_chain_keeps_its_grasps_for_10_s(ur5_plant):
    plant, X_WO = ur5_plant
    q0, v0 = consistent_state(plant, X_WO)
    r = simulate(plant, zero_torque_controllers(plant), q0, v0, SimulationConfig(10.0, log_every=10))
    assert r.status == "completed"
    # The chain really moved (it collapses under gravity), and stayed closed.
    assert np.ptp(r.object_position[:, 2]) > 0.1
    data = plant.create_data()
    for i in range(0, len(r.time), 50):
        q = np.concatenate(
            [a.q[i] for a in r.agents]
            + [
                pin.SE3ToXYZQUAT(
                    pin.XYZQUATToSE3(np.concatenate((r.object_position[i], r.object_quat_wxyz[i][[1, 2, 3, 0]])))
                )
            ]
        )
        pos, rot = constraint_residual(plant, data, q)
        assert pos < 1e-6 and rot < 1e-6
    assert r.constraint_residual.max() < 1e-6
    assert not r.events_of("constraint_drift")


@pytest.mark.slow
def test_energy_is_conserved_without_gravity(four_ur5, rng):
    arms, grasps, obj, X_WO = four_ur5
    plant = build_plant(arms, grasps, obj, gravity_W=np.zeros(3))
    data = plant.create_data()
    q0, v0 = consistent_state(plant, X_WO, rng.normal(size=6) * 0.3)
    E0 = mechanical_energy(plant, data, q0, v0)
    r = simulate(plant, zero_torque_controllers(plant), q0, v0, SimulationConfig(10.0, log_every=100))
    i = len(r.time) - 1
    q = np.concatenate(
        [a.q[i] for a in r.agents] + [np.concatenate((r.object_position[i], r.object_quat_wxyz[i][[1, 2, 3, 0]]))]
    )
    v = np.concatenate([a.dq[i] for a in r.agents] + [np.zeros(6)])
    R = object_pose(plant, q).rotation
    v[plant.object_v] = np.concatenate((R.T @ r.object_twist[i][:3], R.T @ r.object_twist[i][3:]))
    assert r.time[-1] > 9.8
    assert abs(mechanical_energy(plant, data, q, v) - E0) / E0 < 1e-4


def test_disturbance_signs_enter_the_left_hand_side(ur5_plant, rng):
    """The paper's d_i, d_O act as -J_i^T d_i and -d_O on the plant."""
    plant, X_WO = ur5_plant
    q, v = consistent_state(plant, X_WO, rng.normal(size=6) * 0.3)
    t = 0.7
    dA = PaperAgentDisturbance(1, [1, 2, 3, 4, 5, 6], 0.3, 0.2)
    jt = dA.joint_torque(plant, t, q, v)
    arm = plant.arms[1]
    qi, vi = q[plant.v_slices[1]], v[plant.v_slices[1]]
    d1 = (np.linalg.norm(qi) * np.sin(0.3 * t + 0.2) + vi) * np.arange(1, 7)
    assert np.allclose(jt[plant.v_slices[1]], -A.task_jacobian(arm, arm.create_data(), qi).T @ d1)
    assert np.allclose(np.delete(jt, np.r_[6:12]), 0)
    dO = PaperObjectDisturbance([1, 1, 1, 2, 2, 2], 0.5, 0.1)
    w = dO.object_wrench(plant, t, q, v)
    vO = object_twist(plant, q, v)
    X = object_pose(plant, q)
    from coopmanip.conventions import rpy_from_matrix

    xn = np.linalg.norm(np.concatenate((X.translation, rpy_from_matrix(X.rotation))))
    assert np.allclose(w, -(xn * np.sin(0.5 * t + 0.1) + vO) * np.array([1, 1, 1, 2, 2, 2]))


def test_true_parameters_differ_from_nominal(four_ur5):
    arms, grasps, obj, X_WO = four_ur5
    plant = build_plant(arms, grasps, obj, [ArmTruth(link_mass_scale=1.2)] + [ArmTruth()] * 3)
    q, _ = consistent_state(plant, X_WO)
    M = pin.crba(plant.model, plant.model.createData(), q)
    Mn = A.mass_matrix(arms[0], arms[0].create_data(), q[plant.q_slices[0]])
    M0 = np.triu(M[:6, :6]) + np.triu(M[:6, :6], 1).T
    assert np.allclose(M0, 1.2 * Mn)
    M1 = np.triu(M[6:12, 6:12]) + np.triu(M[6:12, 6:12], 1).T
    assert np.allclose(M1, A.mass_matrix(arms[1], arms[1].create_data(), q[plant.q_slices[1]]))
