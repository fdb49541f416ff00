"""Static (stick-slip) joint friction (sim/friction.py) on the planar WidowX plant: a joint at
rest stays at rest while the torque that holds it is below its static limit (one arm, and the
closed two-arm chain, where the holding torques come from the constrained dynamics), slides
with the analytic Coulomb deceleration above it, and friction never adds energy; the hyperstatic
sharing; the refusals (MuJoCo backend, compiled core, static below Coulomb).

Tolerances: "at rest" is |qdot| <= 1e-12 rad/s (the projections' round-off) over 0.25-0.5 s;
the Coulomb deceleration is compared to 1e-9 relative (RK4 integrates a constant acceleration
exactly, the rest is round-off).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from coopmanip.errors import InputError
from coopmanip.models.arm import ee_jacobian
from coopmanip.models.grasp import object_twist_from_ee
from coopmanip.models.layouts import two_planar_widowx
from coopmanip.sim.config import SimulationConfig
from coopmanip.sim.friction import holding_torques
from coopmanip.sim.integrate import step
from coopmanip.sim.plant import ArmTruth, build_plant, consistent_state, mechanical_energy

DT = 1e-3


def passive(plant):
    return lambda t, q, v: (np.zeros(plant.model.nv), None)


def run(plant, q, v, n, forcing=None):
    d = plant.create_data()
    forcing = forcing or passive(plant)
    qs, vs, E = [q], [v], [mechanical_energy(plant, d, q, v)]
    for k in range(n):
        r = step(plant, d, k * DT, q, v, DT, forcing)
        q, v = r.q, r.v
        qs.append(q)
        vs.append(v)
        E.append(mechanical_energy(plant, d, q, v))
    return np.array(qs), np.array(vs), np.array(E), d


@pytest.fixture(scope="module")
def layout():
    return two_planar_widowx()


def one_arm(layout, truth, gravity=True):
    return build(layout.arms[:1], layout.grasps[:1], layout.obj, [truth], None if gravity else np.zeros(3))


def build(arms, grasps, obj, truths, gravity_W=None):
    kw = {} if gravity_W is None else {"gravity_W": gravity_W}
    return build_plant(arms, grasps, obj, truths, **kw)


def plant_constraint_velocity(plant, d, q, v):
    """``J_c v`` of the active grasps (zero for a velocity that keeps them closed)."""
    pin.computeJointJacobians(plant.model, d.pin_data, q)
    for cm, cd in zip(d._cms, d._cds):
        cm.calc(plant.model, d.pin_data, cd)
    return pin.getConstraintsJacobian(plant.model, d.pin_data, d._cms, d._cds) @ v


def gravity_torques(plant, q):
    """The joint torques (arm joints) that hold the chain at rest against gravity, shared
    by the minimum-norm rule: tau = -(S A S^T)^+ S a_g (independent of the friction module:
    Pinocchio's constrained dynamics and finite differences of it in tau)."""
    d = plant.create_data()
    nv, n = plant.model.nv, plant.object_v.start
    v = np.zeros(nv)
    a0 = pin.constraintDynamics(plant.model, d.pin_data, q, v, np.zeros(nv), d._cms, d._cds, d.prox).copy()
    B = np.zeros((n, n))
    for j in range(n):
        e = np.zeros(nv)
        e[j] = 1.0
        B[:, j] = pin.constraintDynamics(plant.model, d.pin_data, q, v, e, d._cms, d._cds, d.prox)[:n] - a0[:n]
    return np.linalg.lstsq(B, -a0[:n], rcond=1e-9)[0]


def test_one_arm_is_held_below_its_static_limit_and_falls_above(layout):
    """One arm holding the object: with static limits above the gravity torques it stays at rest
    for 0.5 s; with limits below them it falls, and the same arm without static friction falls too."""
    q0, v0 = consistent_state(one_arm(layout, ArmTruth()), layout.X_WO)
    need = np.abs(gravity_torques(one_arm(layout, ArmTruth()), q0))
    assert need.min() > 0.01  # every joint has a gravity load to hold
    held = one_arm(layout, ArmTruth(coulomb_friction=need, static_friction=1.05 * need))
    qs, vs, E, d = run(held, q0, v0, 500)
    assert np.abs(vs).max() <= 1e-12 and np.abs(qs[:, :3] - q0[:3]).max() <= 1e-12
    assert list(d.stick.locked) == [0, 1, 2] and d.stick.breakaways == 0
    weak = one_arm(layout, ArmTruth(coulomb_friction=0.5 * need, static_friction=0.9 * need))
    _, vs, _, d = run(weak, q0, v0, 100)
    assert np.abs(vs[-1, :3]).max() > 0.1 and d.stick.breakaways >= 1


def test_the_closed_chain_is_held_at_rest(layout):
    """Two arms and the object, passive: the chain's holding torques (a hyperstatic set, six
    joints locked on a 3-DOF chain) are within the limits, so nothing moves over 0.5 s; without
    static friction (the same Coulomb level, tanh model) the chain creeps down."""
    L = layout
    truth = ArmTruth(coulomb_friction=0.4, static_friction=0.5)
    plant = build(L.arms, L.grasps, L.obj, [truth, truth])
    q0, v0 = consistent_state(plant, L.X_WO)
    need = np.abs(gravity_torques(plant, q0))
    assert need.max() > 0.05
    qs, vs, _, d = run(plant, q0, v0, 500)
    assert np.abs(vs).max() <= 1e-12 and np.abs(qs - q0).max() <= 1e-11
    assert len(d.stick.locked) == 6
    tanh = build(L.arms, L.grasps, L.obj, [ArmTruth(coulomb_friction=0.4)] * 2)
    qs, _, _, _ = run(tanh, q0, v0, 250)
    assert np.abs(qs[-1, :6] - q0[:6]).max() > 1e-3


def test_sliding_decelerates_at_the_coulomb_rate_then_sticks(layout):
    """Zero gravity, joints 2 and 3 locked by large static limits, joint 1 spinning at w0: the
    distal body turns rigidly about joint 1, so w(t) = w0 - tau_c t / I with I = 2 KE / w0^2
    (Pinocchio's kinetic energy), until it stops at t* = w0 I / tau_c and stays stopped. The
    stick velocity is set far below the velocity change per step (1.25e-3 rad/s), so the stop
    is found by the zero-crossing rule, within one step of t*."""
    tau_c, w0 = 0.05, 0.2
    truth = ArmTruth(coulomb_friction=[tau_c, 0.0, 0.0], static_friction=[tau_c, 100.0, 100.0], stick_velocity=1e-6)
    plant = one_arm(layout, truth, gravity=False)
    d = plant.create_data()
    q0, _ = consistent_state(plant, layout.X_WO)
    # The object's twist when only joint 1 turns, as an agent computes it from its own joints.
    arm = plant.arms[0]
    J = ee_jacobian(arm, arm.create_data(), q0[:3])
    R = layout.X_WO.rotation
    v_O = object_twist_from_ee(J @ np.array([w0, 0.0, 0.0]), R @ plant.grasps[0].p_EO_O)
    v0 = np.zeros(plant.model.nv)
    v0[0] = w0
    v0[plant.object_v] = np.concatenate((R.T @ v_O[:3], R.T @ v_O[3:]))
    assert np.abs(plant_constraint_velocity(plant, d, q0, v0)).max() < 1e-12
    I = 2 * pin.computeKineticEnergy(plant.model, d.pin_data, q0, v0) / w0**2
    t_stop = w0 * I / tau_c
    n = int(t_stop / DT) + 200
    _, vs, E, d = run(plant, q0, v0, n)
    t = np.arange(n + 1) * DT
    sliding = t < t_stop - 2 * DT
    assert np.allclose(vs[sliding, 0], w0 - tau_c * t[sliding] / I, rtol=1e-9, atol=1e-12)
    stopped = np.flatnonzero(np.abs(vs[:, 0]) <= 1e-12)
    assert stopped[0] * DT == pytest.approx(t_stop, abs=2 * DT)  # the crossing is caught within a step
    assert np.abs(vs[stopped[0] :, :3]).max() <= 1e-12  # stopped and stuck
    assert np.abs(vs[:, 1:3]).max() <= 1e-12  # the locked joints never moved
    # Energy: only the step that crosses zero may add its O(dt^2) overshoot, 1/2 I (tau_c / I dt)^2.
    assert np.max(np.diff(E)) <= 0.5 * I * (tau_c / I * DT) ** 2 * (1 + 1e-6)


@pytest.mark.parametrize("drive", [0.09, 0.15])
def test_break_away_above_the_static_limit_only(layout, drive):
    """Zero gravity, joints 2 and 3 locked, joint 1 at rest under a constant torque: below its
    static limit (0.1 N m) it stays at rest; above it, it slides with qddot = (tau - tau_c) / I
    (tau_c = 0.08 N m), I = the distal body's inertia about joint 1 (from Pinocchio's kinetic
    energy at a unit joint velocity)."""
    tau_s, tau_c = 0.1, 0.08
    truth = ArmTruth(coulomb_friction=[tau_c, 0.0, 0.0], static_friction=[tau_s, 100.0, 100.0])
    plant = one_arm(layout, truth, gravity=False)
    q0, v0 = consistent_state(plant, layout.X_WO)
    tau = np.zeros(plant.model.nv)
    tau[0] = drive
    _, vs, _, d = run(plant, q0, v0, 100, lambda t, q, v: (tau, None))
    if drive < tau_s:
        assert np.abs(vs).max() <= 1e-12 and d.stick.breakaways == 0
        return
    arm = plant.arms[0]
    J = ee_jacobian(arm, arm.create_data(), q0[:3])
    R = layout.X_WO.rotation
    v_O = object_twist_from_ee(J @ np.array([1.0, 0.0, 0.0]), R @ plant.grasps[0].p_EO_O)
    v1 = np.zeros(plant.model.nv)
    v1[0] = 1.0
    v1[plant.object_v] = np.concatenate((R.T @ v_O[:3], R.T @ v_O[3:]))
    I = 2 * pin.computeKineticEnergy(plant.model, d.pin_data, q0, v1)
    t = np.arange(101) * DT
    assert np.allclose(vs[:, 0], (drive - tau_c) / I * t, rtol=1e-9, atol=1e-12)
    assert np.abs(vs[:, 1:3]).max() <= 1e-12
    # Released at every step start that found it below the stick velocity, never locked.
    assert d.stick.breakaways == np.count_nonzero(np.abs(vs[:-1, 0]) < 0.01) >= 1


def test_friction_never_adds_energy(layout):
    """The passive chain falling on weak stick-slip joints (it breaks away, slides, sticks and
    breaks away again): mechanical energy never increases from one step to the next."""
    L = layout
    truth = ArmTruth(coulomb_friction=0.03, static_friction=0.05, viscous_friction=0.002)
    plant = build(L.arms, L.grasps, L.obj, [truth, truth])
    q0, v0 = consistent_state(plant, L.X_WO)
    _, vs, E, d = run(plant, q0, v0, 400)
    assert d.stick.breakaways > 0 and np.abs(vs).max() > 0.5
    assert np.max(np.diff(E)) <= 1e-9 and E[-1] < E[0] - 0.1


def test_hyperstatic_sharing_is_found_by_the_linear_program():
    """Two joints locking one common motion: lambda_0 + lambda_1 = 3.5 N m with limits (1, 3).
    The weighted minimum-norm sharing (0.35, 1.05) x (1, 3) exceeds joint 1's limit; the sharing
    that minimizes max |lambda_j| / tau_s,j, 0.875 x (1, 3), holds both."""
    M = np.eye(2)
    Z = np.array([[1.0], [1.0]]) / np.sqrt(2.0)  # K = Z^T M Z = 1, S A S^T = [[.5, .5], [.5, .5]]
    a0 = np.array([-1.75, -1.75])
    h = holding_torques(M, Z, np.array([0, 1]), a0, np.array([1.0, 3.0]), feasibility=False)
    assert h.ratio == pytest.approx(1.05)
    h = holding_torques(M, Z, np.array([0, 1]), a0, np.array([1.0, 3.0]))
    assert h.ratio == pytest.approx(0.875) and np.allclose(h.torque, [0.875, 2.625])
    a = a0 + Z @ Z.T @ h.torque
    assert np.allclose(a, 0.0, atol=1e-12)


def test_static_below_coulomb_is_refused(layout):
    with pytest.raises(InputError, match="static_friction must be >= coulomb_friction"):
        one_arm(layout, ArmTruth(coulomb_friction=0.5, static_friction=0.4))


def test_mujoco_is_refused(layout):
    plant = one_arm(layout, ArmTruth(coulomb_friction=0.1, static_friction=0.2))
    with pytest.raises(InputError) as e:
        SimulationConfig(1.0, backend="mujoco").validate(plant)
    msg = str(e.value)
    assert "static_friction" in msg and 'backend "pinocchio" only' in msg and "\n" not in msg


def test_the_compiled_core_is_refused(layout):
    """Static friction has no compiled twin: asked for, the compiled core is refused in one line;
    left open, the Python implementation runs it."""
    from coopmanip.sim.compiled import available, decide

    if not available()[0]:
        pytest.skip("the compiled core is not installed")
    plant = one_arm(layout, ArmTruth(coulomb_friction=0.1, static_friction=0.2))
    with pytest.raises(InputError) as e:
        decide("compiled", [], plant)
    msg = str(e.value)
    assert "static joint friction (truth.static_friction)" in msg and 'implementation = "python"' in msg
    assert "\n" not in msg
    d = decide(None, [], plant)
    assert d.implementation == "python" and "static joint friction" in d.reason
