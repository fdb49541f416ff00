"""Baselines, load-distribution choices, the internal-wrench term and failure updates."""

import numpy as np
import pytest

from coopmanip.control.base import AgentContext
from coopmanip.control.common import AgentDistribution
from coopmanip.control.computed_torque import ComputedTorque, ComputedTorqueGains
from coopmanip.control.gravity import GravityCompensation
from coopmanip.conventions import rpy_from_matrix
from coopmanip.models.grasp import LoadDistribution, distribution_matrix, grasp_matrix, internal_wrench_projector
from coopmanip.models.trajectory import ConstantPose, EulerSinusoid
from coopmanip.sim.config import AgentFailure, SimulationConfig
from coopmanip.sim.plant import build_plant, consistent_state
from coopmanip.sim.runner import simulate


def setup(layout, method="erhart_hirche"):
    arms, grasps, obj, X_WO = layout
    offs = [g.p_EO_O for g in grasps]
    n = len(arms)
    dist = LoadDistribution.create([1.0] * n, [0.6, 0.4, 0.75, 0.25][:n], offs, method)
    plant = build_plant(arms, grasps, obj)
    q0, v0 = consistent_state(plant, X_WO)
    hold = ConstantPose(X_WO.translation, rpy_from_matrix(X_WO.rotation))
    return arms, grasps, obj, X_WO, offs, dist, plant, q0, v0, hold


@pytest.mark.parametrize("layout", ["four_ur5", "two_planar"])
def test_computed_torque_with_exact_model_tracks(request, layout):
    arms, grasps, obj, X_WO, offs, dist, plant, q0, v0, _ = setup(request.getfixturevalue(layout))
    eta0 = rpy_from_matrix(X_WO.rotation)
    traj = EulerSinusoid(
        np.r_[X_WO.translation, eta0] + np.r_[0.02, 0, 0.02, 0, 0.05, 0],
        np.r_[0.03, 0, 0.02, 0, 0.05, 0],
        np.full(6, 1.0),
        np.zeros(6),
    )
    ctrls = [
        ComputedTorque(AgentContext(i, a, g, offs, dist, obj, trajectory=traj), ComputedTorqueGains(100, 20))
        for i, (a, g) in enumerate(zip(arms, grasps))
    ]
    r = simulate(plant, ctrls, q0, v0, SimulationConfig(1.5, log_every=10), trajectory=traj, distribution=dist)
    e = r.agents[0].controller["e"]
    # Exact feedback linearization: the error obeys e'' + 20 e' + 100 e = 0 up to
    # the 1 ms zero-order hold, so after 1.5 s (15 time constants) it is tiny.
    assert np.linalg.norm(e[0]) > 0.02
    assert np.abs(e[-20:]).max() < 1e-4


def internal_metric(r, plant, dist_eh):
    """Internal part of the measured grasp wrenches, always with the Erhart-Hirche projector."""
    offs = [g.p_EO_O for g in plant.grasps]
    from coopmanip.conventions import matrix_from_quat

    worst = 0.0
    for k in range(0, len(r.time), 10):
        Rk = matrix_from_quat(r.object_quat_wxyz[k])
        G = grasp_matrix([Rk @ p for p in offs])
        Pi = internal_wrench_projector(G, distribution_matrix(dist_eh, Rk, offs))
        f = np.concatenate([a.wrench[k] for a in r.agents])
        worst = max(worst, np.abs(Pi @ f).max())
    return worst


def test_distribution_choice_changes_internal_wrenches(four_ur5):
    *_, offs, dist_eh, plant, q0, v0, hold = setup(four_ur5)
    arms, grasps, obj, X_WO = four_ur5
    out = {}
    for method in ("erhart_hirche", "moore_penrose", "equal"):
        dist = LoadDistribution.create([1.0] * 4, [0.6, 0.4, 0.75, 0.25], offs, method)
        ctrls = [
            GravityCompensation(AgentContext(i, a, g, offs, dist, obj)) for i, (a, g) in enumerate(zip(arms, grasps))
        ]
        r = simulate(plant, ctrls, q0, v0, SimulationConfig(0.1), trajectory=hold, distribution=dist_eh)
        assert np.abs(r.object_position - X_WO.translation).max() < 1e-9  # every choice holds the object
        out[method] = internal_metric(r, plant, dist_eh)
    weight = obj.mass * 9.81
    assert out["erhart_hirche"] < 1e-9 * weight
    assert out["equal"] > 1e-2 * weight  # equal shares squeeze the box (the object is tilted)


def test_internal_wrench_term_sets_internal_forces_only(four_ur5):
    arms, grasps, obj, X_WO, offs, dist, plant, q0, v0, hold = setup(four_ur5)
    # Squeeze: 5 N along each tool's approach axis (object axes), as the Remark suggests.
    f_int = np.zeros((4, 6))
    for i, g in enumerate(grasps):
        f_int[i, :3] = 5.0 * g.X_OE.rotation[:, 2]
    ctrls = [
        GravityCompensation(AgentContext(i, a, g, offs, dist, obj, internal_wrench_O=f_int))
        for i, (a, g) in enumerate(zip(arms, grasps))
    ]
    r = simulate(plant, ctrls, q0, v0, SimulationConfig(0.1), trajectory=hold, distribution=dist)
    assert np.abs(r.object_position - X_WO.translation).max() < 1e-9  # no net effect on the object
    R = X_WO.rotation
    f_W = np.concatenate([np.concatenate((R @ f[:3], R @ f[3:])) for f in f_int])
    G = grasp_matrix([R @ p for p in offs])
    expected = internal_wrench_projector(G, distribution_matrix(dist, R, offs)) @ f_W
    assert np.abs(r.internal_wrench - expected).max() < 1e-8
    assert np.abs(expected).max() > 1.0


def test_failure_update_restores_the_load_share(four_ur5):
    """Agent 1 lets go at 0.3 s: told of it offline, the others take over its share exactly."""
    arms, grasps, obj, X_WO, offs, dist, plant, q0, v0, hold = setup(four_ur5)
    sag = {}
    for update in (True, False):
        ctrls = [
            GravityCompensation(AgentContext(i, a, g, offs, dist, obj, failures=[(0.3, 1)]), update)
            for i, (a, g) in enumerate(zip(arms, grasps))
        ]
        r = simulate(
            plant,
            ctrls,
            q0,
            v0,
            SimulationConfig(0.6, log_every=10, failures=[AgentFailure(1, 0.3, "release")]),
            trajectory=hold,
            distribution=dist,
        )
        sag[update] = np.abs(r.object_position - X_WO.translation).max()
    assert sag[True] < 1e-9
    assert sag[False] > 1e-2


def test_survivor_distribution_is_a_right_inverse(four_ur5, rng):
    arms, grasps, obj, X_WO, offs, dist, *_ = setup(four_ur5)
    import pinocchio as pin

    R = pin.exp3(rng.normal(size=3))
    for failed in (1, 2):
        blocks = [AgentDistribution(i, dist, offs, [(0.0, failed)]).block(1.0, R) for i in range(4)]
        alive = [i for i in range(4) if i != failed]
        G = grasp_matrix([R @ offs[i] for i in alive])
        assert np.abs(G.T @ np.vstack([blocks[i] for i in alive]) - np.eye(6)).max() < 1e-12
        assert np.all(blocks[failed] == 0)
        # before the failure time, the original blocks
        before = AgentDistribution(0, dist, offs, [(5.0, failed)]).block(1.0, R)
        assert np.allclose(before, distribution_matrix(dist, R, offs)[:6])


def test_computed_torque_refuses_redundant(panda):
    import pinocchio as pin

    from coopmanip.models.grasp import Grasp
    from coopmanip.models.object import box

    ctx = AgentContext(
        0,
        panda,
        Grasp(pin.SE3.Identity()),
        [np.zeros(3)],
        LoadDistribution.create([1.0], [1.0], [np.zeros(3)]),
        box((0.1, 0.1, 0.1), 1.0),
        trajectory=ConstantPose(np.zeros(3), np.zeros(3)),
    )
    with pytest.raises(ValueError, match="square"):
        ComputedTorque(ctx)
