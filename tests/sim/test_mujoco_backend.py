"""Whole runs on the MuJoCo backend against the Pinocchio plant (``SimulationConfig.backend``).

What the tolerances rest on (details in :mod:`coopmanip.sim.mujoco_scene`):

* MuJoCo's welds are soft. At a quasi-static state its constraint rows sit at
  ``efc_pos = -R f timeconst^2`` (``R = efc_R``, ``f = efc_force``; the
  weld's spring ``k = 1/timeconst^2`` balances the regularizer), i.e. each
  weld is open by ``delta = |R f| timeconst^2``: metres on the translation
  rows, and on the rotation rows MuJoCo's residual is the error quaternion's
  vector part (half the angle, torquescale 1 m), so the angle is ``2 delta``.
  The Pinocchio plant's welds are rigid and projected closed (1e-12 m).
* The object is carried by the arms, so a weld opening moves it by at most
  the translational opening plus the angular opening times the lever from
  the arm base to ``O`` (``ell``, the arms deflect about their bases); the
  trajectory tolerances are twice that.
* Transients: every change of the applied torques (t = 0 here) starts a
  weld transient with a double pole at ``-1/timeconst`` (-500 1/s); after
  ``25 timeconst`` (50 ms) its envelope ``(1 + t/tc) exp(-t/tc)`` is 4e-10.
  During it MuJoCo's grasp wrenches differ from the rigid ones by the
  softness (1-3 % for the planar pair); afterwards a static hold is exact
  rigid-body statics in both engines.
"""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from chains import held_chain

from coopmanip.app.build import build_run
from coopmanip.app.scenario import ScenarioError, parse_scenario, scenario_text
from coopmanip.cli import main
from coopmanip.conventions import matrix_from_quat, rpy_from_matrix
from coopmanip.io.results import SimulationResult
from coopmanip.models.arm import ee_placement
from coopmanip.models.grasp import grasp_jacobian
from coopmanip.models.object import object_gravity
from coopmanip.models.trajectory import ConstantPose
from coopmanip.sim.config import AgentFailure, SimulationConfig
from coopmanip.sim.disturbances import FunctionDisturbance
from coopmanip.sim.mujoco_scene import (
    WELD_SOLIMP,
    accelerations,
    build_mujoco,
    grasp_wrenches,
    weld_solref,
)
from coopmanip.sim.plant import ArmTruth, build_plant, consistent_state, forward_dynamics
from coopmanip.sim.runner import simulate

DT = 1e-3
T_HOLD = 0.3  # s
SETTLED = 0.05  # s, 25 weld time constants


setup = held_chain


def _opening(plant, q0, v0, tau, dt=DT):
    """``(delta_lin m, delta_rot)``: MuJoCo's quasi-static weld opening ``|R f| tc^2`` at ``(q0, v0, tau)``."""
    scene = build_mujoco(plant, dt, viscous_friction=True)
    d = scene.create_data()
    accelerations(scene, d, q0, v0, tau)  # set_state + forces + mj_forward
    tc = weld_solref(dt)[0]
    rf = np.abs(d.efc_R * d.efc_force).reshape(-1, 6) * tc**2
    return float(rf[:, :3].max()), float(rf[:, 3:].max())


def _lever(plant, X_WO):
    return max(np.linalg.norm(X_WO.translation - a.X_WB.translation) for a in plant.arms)


def _angle(qa, qb):
    return np.array([np.linalg.norm(pin.log3(matrix_from_quat(a).T @ matrix_from_quat(b))) for a, b in zip(qa, qb)])


def _gravity_torques(plant, ctrls, q, v):
    tau = np.zeros(plant.model.nv)
    for i, c in enumerate(ctrls):
        tau[plant.v_slices[i]] = c(0.0, q[plant.q_slices[i]], v[plant.v_slices[i]]).tau
    return tau


# --- the engine's force interfaces ----------------------------------------------------


def test_grasp_wrenches_and_object_wrench_match_pinocchio(four_ur5):
    """Spatial chain (rotated object, moving, random torques, an object wrench):

    1. with the object wrench applied through ``apply_forces``, the
       accelerations tangent to the closed-chain manifold agree with Pinocchio
       to 1e-8 s (``s = max(1, |a|)``; the criterion of test_mujoco_scene:
       softness only acts in the constraint-normal directions), so the
       wrench reaches the free joint with the right frame and point;
    2. MuJoCo's per-weld object wrenches minus Pinocchio's equal the
       softness prediction ``J_i,obj^T [A^-1 (a_stab - R f)]_i`` to 1e-8 of the
       largest wrench (the four-UR5 ``A`` is full rank, so each weld's share is
       unique); the raw difference is at most 1.25 times that prediction and
       is real (above 1e-4 of the wrenches).
    """
    arms, grasps, obj, X_WO = four_ur5
    plant = build_plant(arms, grasps, obj)
    scene = build_mujoco(plant, DT)
    q, v = consistent_state(plant, X_WO, np.array([0.05, -0.02, 0.03, 0.1, -0.2, 0.15]))
    rng = np.random.default_rng(7)
    tau = np.zeros(plant.model.nv)
    tau[: plant.object_v.start] = rng.normal(0.0, 5.0, plant.object_v.start)
    w = np.array([3.0, -2.0, 4.0, 0.5, -0.3, 0.4])  # N, N m at O, world
    pdata = plant.create_data()
    acc = forward_dynamics(plant, pdata, q, v, tau, w)
    d = scene.create_data()
    a_mj = accelerations(scene, d, q, v, tau, w)

    # 1. tangential agreement (M-orthogonal projector onto ker J, Pinocchio quantities).
    s = max(1.0, np.abs(acc.a).max())
    M = pin.crba(plant.model, plant.model.createData(), q)
    M = np.triu(M) + np.triu(M, 1).T
    m, pd = plant.model, pdata.pin_data
    pin.computeJointJacobians(m, pd, q)
    J = []
    for cm, cd in zip(plant.constraints, pdata.constraint_data):
        cm.calc(m, pd, cd)
        J.append(pin.getConstraintJacobian(m, pd, cm, cd))
    J = np.vstack(J)
    MiJt = np.linalg.solve(M, J.T)
    P_t = np.eye(m.nv) - MiJt @ np.linalg.pinv(J @ MiJt) @ J
    assert np.abs(P_t @ (a_mj - acc.a)).max() < 1e-8 * s

    # 2. grasp wrenches against the softness prediction.
    wO, wE = grasp_wrenches(scene, d, [g.p_EO_O for g in plant.grasps])
    mm = scene.model
    Jm = d.efc_J.reshape(d.nefc, mm.nv)
    Mm = np.zeros((mm.nv, mm.nv))
    mujoco.mj_fullM(mm, d, Mm)
    A = Jm @ np.linalg.solve(Mm, Jm.T)
    tc, zeta = weld_solref(DT)
    d0, dw = WELD_SOLIMP[0], WELD_SOLIMP[1]
    b, k = 2.0 / (dw * tc), d0 / (dw**2 * tc**2 * zeta**2)  # MuJoCo's solref formulas
    df = np.linalg.solve(A, -b * d.efc_vel - k * d.efc_pos - d.efc_R * d.efc_force)
    R = d.xmat[scene.obj_body].reshape(3, 3)
    ov = scene.obj_dof
    pred = np.zeros_like(wO)
    for i, e in enumerate(scene.welds):
        rows = d.efc_id[: d.nefc] == e
        g = Jm[rows][:, ov : ov + 6].T @ df[rows]
        pred[i] = np.concatenate((g[:3], R @ g[3:]))
    scale = np.abs(acc.wrench_O).max()
    assert np.abs(wO - acc.wrench_O - pred).max() < 1e-8 * scale
    assert np.abs(wO - acc.wrench_O).max() <= 1.25 * np.abs(pred).max() + 1e-8 * scale
    assert np.abs(pred).max() > 1e-4 * scale
    # wrench_E is wrench_O moved to the grasp point, as in the plant.
    for i, g in enumerate(plant.grasps):
        np.testing.assert_allclose(wE[i, 3:], wO[i, 3:] + np.cross(R @ g.p_EO_O, wO[i, :3]), atol=1e-12 * scale)


# --- (a) static hold ------------------------------------------------------------------


@pytest.fixture(scope="module")
def holds(two_planar):
    out = {}
    for backend in ("pinocchio", "mujoco"):
        plant, q0, v0, ctrls, dist, X_WO = setup(two_planar)
        traj = ConstantPose(X_WO.translation, rpy_from_matrix(X_WO.rotation))
        out[backend] = simulate(
            plant, ctrls, q0, v0, SimulationConfig(T_HOLD, backend=backend), trajectory=traj, distribution=dist
        )
    plant, q0, v0, ctrls, dist, X_WO = setup(two_planar)
    return plant, q0, v0, ctrls, X_WO, out


def test_static_hold_on_both_backends(holds):
    """The planar pair held by gravity compensation for 0.3 s.

    Measured: object positions agree to 1.9e-7 m and orientations to 1.3e-8 rad (tolerances, from
    the softness: 4.7e-7 m, 1.4e-6 rad); MuJoCo's welds open by 7.6e-7 rad (bound 8.6e-7); after
    50 ms its grasp wrenches sum to the weight to 3e-11 N (rigid plant: 2e-12 N; tolerance 6e-9 N).
    """
    plant, q0, v0, ctrls, X_WO, out = holds
    rp, rm = out["pinocchio"], out["mujoco"]
    assert rp.status == rm.status == "completed" and not rm.events
    assert rp.attrs["backend"] == "pinocchio" and rm.attrs["backend"] == "mujoco"
    assert rm.attrs["mujoco_version"] == mujoco.__version__

    d_lin, d_rot = _opening(plant, q0, v0, _gravity_torques(plant, ctrls, q0, v0))
    assert 1e-9 < 2 * d_rot < 1e-5  # the stiff-weld regime the argument assumes
    ell = _lever(plant, X_WO)
    # MuJoCo's welds sit at their quasi-static opening (measured at t = 0; the rotation rows'
    # |R f| settles ~9 % higher after the transient, hence 1.25); the rigid plant's stay closed.
    assert rm.constraint_residual.max() < 1.25 * max(d_lin, 2 * d_rot)
    assert rm.constraint_residual.max() > 0.25 * max(d_lin, 2 * d_rot)  # really the soft weld
    assert rp.constraint_residual.max() < 1e-9
    dp = np.linalg.norm(rp.object_position - rm.object_position, axis=1)
    assert dp.max() < 2 * (d_lin + 2 * d_rot * ell)
    assert _angle(rp.object_quat_wxyz, rm.object_quat_wxyz).max() < 2 * 2 * d_rot

    # Grasp wrenches: after the weld transient the hold is static, and MuJoCo's object
    # equation is exact rigid-body dynamics, so its weld wrenches sum to the weight like
    # the rigid plant's (tolerance of test_runner: 1e-8 of the weight).
    R = X_WO.rotation
    g_O = object_gravity(plant.obj.parameters(), R)
    weight = plant.obj.mass * 9.81
    settled = rm.time >= SETTLED
    for r in (rp, rm):
        total = sum(
            np.einsum("ij,tj->ti", grasp_jacobian(R @ g.p_EO_O).T, a.wrench) for g, a in zip(plant.grasps, r.agents)
        )
        assert np.abs(total[settled] - g_O).max() < 1e-8 * weight
    # ... and each grasp carries what it carries on the rigid plant, in the plane (x, z, pitch;
    # out of plane the planar welds are redundant and the split is not unique): statics of each
    # arm, f_i = J_i^-T (tau_i - g_i(q_i)), at joint angles that differ by < 1.5e-6 rad, i.e.
    # |df| ~ |f| 1e-6 (measured 5.5e-9 N); tolerance 1e-6 of the weight.
    inplane = [0, 2, 4]
    for a_p, a_m in zip(rp.agents, rm.agents):
        diff = np.abs(a_m.wrench[settled][:, inplane] - a_p.wrench[settled][:, inplane]).max()
        assert diff < 1e-6 * weight
        # the joints take up the weld opening (measured 6.8e-7 rad)
        assert np.abs(a_m.q - a_p.q).max() < 2 * rm.constraint_residual.max()
    # During the transient the soft welds really do differ (1-3 % of the weight at t = 0).
    total0 = sum(grasp_jacobian(R @ g.p_EO_O).T @ a.wrench[0] for g, a in zip(plant.grasps, rm.agents))
    assert np.abs(total0 - g_O).max() > 1e-3 * weight


def test_constant_disturbances_on_both_backends(two_planar):
    """Constant joint torques and object wrench (FunctionDisturbance) reach MuJoCo like the
    plant: the hold is pushed (~1.5e-4 m in 0.1 s) and both engines agree within the softness
    tolerance of the hold test (measured 1.6e-7 m). Constant forcing makes MuJoCo's once-per-step
    evaluation exact, so no zero-order-hold term enters."""
    joint = np.full(two_planar[0][0].nv * 2, 0.01)  # N m on every arm joint
    wrench = np.array([0.05, 0.0, 0.1, 0.0, 0.005, 0.0])  # N, N m at O (world)
    res = {}
    for backend in ("pinocchio", "mujoco"):
        plant, q0, v0, ctrls, dist, X_WO = setup(two_planar)
        dist_ = FunctionDisturbance(
            joint=lambda t, q, v: np.concatenate((joint, np.zeros(6))), obj=lambda t, q, v: wrench
        )
        res[backend] = simulate(
            plant, ctrls, q0, v0, SimulationConfig(0.1, backend=backend), [dist_], distribution=dist
        )
    rp, rm = res["pinocchio"], res["mujoco"]
    motion = np.abs(rp.object_position[-1] - rp.object_position[0]).max()
    assert motion > 1e-4
    d_lin, d_rot = _opening(plant, q0, v0, _gravity_torques(plant, ctrls, q0, v0))
    dp = np.linalg.norm(rp.object_position - rm.object_position, axis=1).max()
    assert dp < 2 * (d_lin + 2 * d_rot * _lever(plant, X_WO))


# --- (b) a built-in scenario through the CLI --------------------------------------------


@pytest.fixture(scope="module")
def exp_runs(tmp_path_factory):
    """paper-exp-adaptive for 1 s (120 Hz adaptive control, encoder quantization, 10 % heavier
    arms with viscous friction) through ``coopmanip run``, once per backend."""
    tmp = tmp_path_factory.mktemp("mujoco_backend")
    text, _ = scenario_text("paper-exp-adaptive")
    assert "backend" not in text
    mj = text.replace("[simulation]\n", '[simulation]\nbackend = "mujoco"\n', 1)
    assert parse_scenario(mj).simulation.backend == "mujoco"
    (tmp / "mj.toml").write_text(mj)
    codes = {
        "pinocchio": main(["run", "paper-exp-adaptive", "--out", str(tmp / "pinocchio"), "--duration", "1"]),
        "mujoco": main(["run", str(tmp / "mj.toml"), "--out", str(tmp / "mujoco"), "--duration", "1"]),
    }
    return tmp, codes


@pytest.mark.slow
def test_builtin_scenario_on_both_backends(exp_runs, capsys):
    """Same status, same result files, ``backend`` recorded in metrics.json and results.h5.

    Object positions: the engines differ only by MuJoCo's weld opening (its run logs it as the
    constraint residual, measured 2.3e-6), which moves the object by at most that opening times
    the base-to-object lever (0.34 m) per weld; bound 2 ell res_max (1.6e-6 m), measured 5.6e-7 m
    against a 9e-3 m motion (and below 1e-3 of it). The controllers close the loop on
    quantized encoders (2 pi / 4096 rad): the applied torques agree to 1e-3 N m (measured 6e-5,
    peaks 0.7 N m), i.e. no encoder count differed between the engines, so the difference is the
    engines' own.
    """
    tmp, codes = exp_runs
    capsys.readouterr()
    assert codes == {"pinocchio": 0, "mujoco": 0}
    files = {b: sorted(p.relative_to(tmp / b).as_posix() for p in (tmp / b).rglob("*")) for b in codes}
    assert files["pinocchio"] == files["mujoco"] and "results.h5" in files["mujoco"]
    assert any(f.startswith("figures/") for f in files["mujoco"])
    m = {b: json.loads((tmp / b / "metrics.json").read_text()) for b in codes}
    assert m["pinocchio"]["backend"] == "pinocchio" and m["mujoco"]["backend"] == "mujoco"
    assert m["pinocchio"]["status"] == m["mujoco"]["status"] == "completed"
    assert set(m["pinocchio"]) == set(m["mujoco"])
    r = {b: SimulationResult.load(tmp / b / "results.h5") for b in codes}
    assert r["pinocchio"].attrs["backend"] == "pinocchio" and r["mujoco"].attrs["backend"] == "mujoco"
    rp, rm = r["pinocchio"], r["mujoco"]
    np.testing.assert_array_equal(rp.time, rm.time)
    motion = np.linalg.norm(rp.object_position - rp.object_position[0], axis=1).max()
    assert motion > 5e-3
    for ap, am in zip(rp.agents, rm.agents):
        assert np.abs(ap.tau - am.tau).max() < 1e-3
    res_max = rm.constraint_residual.max()
    assert 1e-8 < res_max < 1e-5  # MuJoCo's soft welds, open by |R f| tc^2
    rs = build_run(parse_scenario(scenario_text("paper-exp-adaptive")[0]))
    ell = _lever(rs.plant, rs.X_WO0)
    dp = np.linalg.norm(rp.object_position - rm.object_position, axis=1).max()
    assert dp < 2 * ell * res_max
    assert dp < 1e-3 * motion
    assert _angle(rp.object_quat_wxyz, rm.object_quat_wxyz).max() < 4 * res_max
    # Tracking metrics agree to far better than the errors themselves (~2e-3 m).
    assert abs(m["pinocchio"]["max_position_error_m"] - m["mujoco"]["max_position_error_m"]) < 2 * ell * res_max


# --- (c) a released grasp ---------------------------------------------------------------


def test_release_removes_the_weld_on_mujoco(two_planar):
    """Agent 1 lets go at 50 ms: on MuJoCo its end effector separates from the object
    (34 mm after 0.1 s, as on the rigid plant to 2e-9 m) while agent 0's weld stays closed
    (soft-weld level, < 1e-5 m), its wrench rows are zero and the residual covers only the
    remaining weld."""
    plant, q0, v0, ctrls, dist, X_WO = setup(two_planar)
    cfg = SimulationConfig(0.15, backend="mujoco", failures=[AgentFailure(1, 0.05, "release")])
    r = simulate(plant, ctrls, q0, v0, cfg, distribution=dist)
    assert r.status == "completed" and [(e.kind, e.agent) for e in r.events] == [("agent_failure", 1)]
    after = r.time >= 0.05 - 1e-12

    def gap(i):
        arm, d = plant.arms[i], plant.arms[i].create_data()
        return np.array(
            [
                np.linalg.norm((ee_placement(arm, d, q) * plant.grasps[i].X_EO).translation - p)
                for q, p in zip(r.agents[i].q, r.object_position)
            ]
        )

    g0, g1 = gap(0), gap(1)
    assert g1[~after].max() < 1e-5 and g0.max() < 1e-5
    assert g1[-1] > 1e-2  # the released hand and the object part
    assert np.all(r.agents[1].wrench[after] == 0) and np.abs(r.agents[0].wrench[after]).max() > 0.1
    assert r.constraint_residual[after].max() < 1e-5
    # Same as the rigid plant (softness level: the gap grows by 3.4e-2 m, the engines agree to ~1e-9 m).
    plant, q0, v0, ctrls, dist, X_WO = setup(two_planar)
    rp = simulate(plant, ctrls, q0, v0, SimulationConfig(0.15, failures=cfg.failures), distribution=dist)
    assert np.linalg.norm(rp.object_position - r.object_position, axis=1).max() < 1e-6


# --- refusals -------------------------------------------------------------------------


def test_backend_refusals(two_planar):
    plant, q0, v0, ctrls, _, _ = setup(two_planar)
    with pytest.raises(ValueError, match="backend must be one of"):
        simulate(plant, ctrls, q0, v0, SimulationConfig(0.01, backend="bullet"))
    with pytest.raises(ValueError, match="RK4"):
        simulate(plant, ctrls, q0, v0, SimulationConfig(0.01, backend="mujoco", scheme="semi_implicit_euler"))
    arms, grasps, obj, _ = two_planar
    rough = build_plant(arms, grasps, obj, truths=[ArmTruth(coulomb_friction=0.01)] * 2)
    with pytest.raises(ValueError, match="Coulomb"):
        SimulationConfig(0.01, backend="mujoco").validate(rough)
    text, _ = scenario_text("paper-exp-adaptive")
    with pytest.raises(ScenarioError, match="backend"):
        parse_scenario(text.replace("[simulation]\n", '[simulation]\nbackend = "bullet"\n', 1))
    coul = text.replace("viscous_friction = 0.01", "coulomb_friction = 0.01").replace(
        "[simulation]\n", '[simulation]\nbackend = "mujoco"\n', 1
    )
    with pytest.raises(ScenarioError, match="simulation: .*Coulomb"):
        build_run(parse_scenario(coul))
    assert parse_scenario(text).simulation.backend == "pinocchio"
