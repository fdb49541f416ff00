"""The compiled plant against the Python reference (coopmanip.sim.plant, sim.integrate,
sim.disturbances and the forcing of sim.runner.simulate).

The Python implementation is the oracle. Both sides call the same compiled Pinocchio
(constraintDynamics, integrate, kinematics of libpinocchio_default.so) on the same model
(``saveToString``); they differ in numpy's against libm's ``tanh`` (1 ulp on ~30 % of
arguments), numpy/OpenBLAS against Eigen in the small products, and LAPACK's
against Eigen's Cholesky factor in the projection.

Tolerances:
  * one dynamics evaluation: 1e-13 normwise relative (accelerations and wrenches are
    bit-identical in practice; rounding of R^T w and of the friction term allows a few ulps);
  * 200 steps: ``max|x_C++ - x_Py| <= 1e-12 * max(1, max|x_Py|)`` for x = q and x = v,
    i.e. absolute for the O(1) configuration (rad, m, unit quaternion) and relative for
    larger velocities. Per-step differences are O(1e-16) (the projection's Cholesky);
    at h = 1 ms these chains are not chaotic over 0.2 s, so 200 steps keep them below
    ~1e-14, measured. The exception is explicit integration of a stiff Coulomb friction
    (see ``test_stiff_coulomb_friction_is_as_reproducible_as_the_reference``).
"""

import numpy as np
import pytest

cc = pytest.importorskip("coopmanip_core")
from coopmanip.sim.compiled import available, convert  # noqa: E402

available()  # the C++ code raises coopmanip's own exceptions from here on

from coopmanip.models.layouts import four_ur5_box, two_planar_widowx  # noqa: E402
from coopmanip.sim import plant as P  # noqa: E402
from coopmanip.sim.disturbances import PaperAgentDisturbance, PaperObjectDisturbance  # noqa: E402
from coopmanip.sim.integrate import step  # noqa: E402

H = 1e-3
N_STEPS = 200
RELEASE_AT = 100  # agent 0 lets go here (its grasp constraint is removed)
STATE_TOL = 1e-12  # see the module docstring


def layout(which):
    return four_ur5_box() if which == "ur5" else two_planar_widowx()


def truths(which, n, smoothing=None):
    # Coulomb smoothing: the default 1e-3 on the UR5 chain; 0.02 on the light planar arms,
    # where 1e-3 makes the friction slope coulomb / smoothing = 100 N m s/rad stiffer than
    # explicit Euler resolves at 1 ms (h k / I ~ 7 > 2: the joints chatter, see
    # test_stiff_coulomb_friction_is_as_reproducible_as_the_reference).
    s = (1e-3 if which == "ur5" else 0.02) if smoothing is None else smoothing
    return [P.ArmTruth(link_mass_scale=1.1, viscous_friction=0.3, coulomb_friction=0.1, coulomb_smoothing=s)] * n


def make(which, smoothing=None):
    L = layout(which)
    plant = P.build_plant(L.arms, L.grasps, L.obj, truths(which, len(L.arms), smoothing))
    return plant, convert.plant_from_python(plant), L.X_WO


def disturbances(plant):
    k = plant.arms[0].task.dim
    return [
        PaperAgentDisturbance(1, list(np.linspace(0.5, 1.5, k)), 2.0, 0.3),
        PaperObjectDisturbance([0.8] * k, 1.5, 0.1),
        PaperAgentDisturbance(0, [0.3] * k, 3.0, -0.2),
    ]


def python_forcing(plant, tau_held, dists):
    """The forcing closure of coopmanip.sim.runner.simulate, verbatim in behaviour."""

    def forcing(t, q, v):
        tau = np.zeros(plant.model.nv)
        n = plant.object_v.start
        tau[:n] = tau_held[:n]
        w = None
        for d in dists:
            jt = d.joint_torque(plant, t, q, v)
            if jt is not None:
                tau[:n] += jt[:n]
            ow = d.object_wrench(plant, t, q, v)
            if ow is not None:
                w = ow if w is None else w + ow
        return tau, w

    return forcing


def initial_state(plant, X_WO, rng):
    task = plant.arms[0].task
    q, v = P.consistent_state(plant, X_WO, task.lift(task.vec(rng.normal(size=6) * 0.3)))
    tau = rng.normal(size=plant.model.nv)
    tau[plant.object_v] = 0.0
    return q, v, tau


def state_err(x, ref) -> float:
    return float(np.abs(x - ref).max()) / max(1.0, float(np.abs(ref).max()))


def rel_err(x, ref) -> float:
    return float(np.abs(np.asarray(x) - ref).max()) / max(float(np.abs(ref).max()), 1e-300)


@pytest.mark.parametrize("which", ["ur5", "planar"])
def test_model_and_constants_travel(which):
    plant, cp, _ = make(which)
    assert (cp.nq, cp.nv, cp.n_agents, cp.planar) == (plant.model.nq, plant.model.nv, plant.n_agents, plant.planar)
    assert cp.q_start == [s.start for s in plant.q_slices] and cp.object_v == plant.object_v.start
    assert np.array_equal(cp.coulomb_smoothing, plant.coulomb_smoothing)


@pytest.mark.parametrize("which", ["ur5", "planar"])
def test_one_evaluation(which):
    """forward_dynamics, friction, forcing, projection and residual at random states."""
    plant, cp, X_WO = make(which)
    pd, cd = plant.create_data(), cp.create_data()
    rng = np.random.default_rng(7)
    dists = disturbances(plant)
    for _ in range(10):
        q, v, tau = initial_state(plant, X_WO, rng)
        v = v + 0.05 * rng.normal(size=v.size)  # off the manifold too
        assert rel_err(cc.friction_torque(cp, v), P.friction_torque(plant, v)) < 1e-13
        t = float(rng.uniform(0, 3))
        tau_py, w_py = python_forcing(plant, tau, dists)(t, q, v)
        tau_c, w_c = cc.eval_forcing(cp, cd, convert.forcing_from_python(plant, dists, tau), t, q, v)
        assert rel_err(tau_c, tau_py) < 1e-13 and rel_err(w_c, w_py) < 1e-13
        a_py = P.forward_dynamics(plant, pd, q, v, tau_py, w_py)
        a_c = cc.forward_dynamics(cp, cd, q, v, tau_py, w_py)
        for k in ("a", "wrench_O", "wrench_E"):
            assert rel_err(getattr(a_c, k), getattr(a_py, k)) < 1e-13, k
        # A perturbed configuration: the same Gauss-Newton iterates and velocity projection.
        qp = q.copy()
        qp[: plant.object_q.start] += 1e-4 * rng.normal(size=plant.object_q.start)
        q1, v1 = P.project_to_constraints(plant, pd, qp, v)
        q2, v2 = cc.project_to_constraints(cp, cd, qp, v)
        assert state_err(q2, q1) < 1e-13 and state_err(v2, v1) < 1e-13
        r_py, r_c = P.constraint_residual(plant, pd, qp), cc.constraint_residual(cp, cd, qp)
        assert abs(r_c[0] - r_py[0]) < 1e-15 and abs(r_c[1] - r_py[1]) < 1e-15


def run_both(plant, cp, X_WO, scheme, project, seed=11, release=True, n_steps=N_STEPS, solver="constraint_dynamics"):
    """``n_steps`` of the Python plant (chain solver ``solver``) and of the compiled one ``cp``."""
    rng = np.random.default_rng(seed)
    q0, v0, tau = initial_state(plant, X_WO, rng)
    dists = disturbances(plant)
    forcing = python_forcing(plant, tau, dists)
    F = convert.forcing_from_python(plant, dists, tau)
    pd, cd = plant.create_data(solver), cp.create_data()
    qp, vp, qc, vc = q0, v0, q0, v0
    rows = list(plant.arms[0].task.rows)
    others = [r for r in range(6) if r not in rows]
    worst_w, worst_out = 0.0, 0.0
    for k in range(n_steps):
        if release and k == RELEASE_AT:
            P.set_active_grasps(plant, pd, [i != 0 for i in range(plant.n_agents)])
            cc.set_active_grasps(cp, cd, [i != 0 for i in range(plant.n_agents)])
        rp = step(plant, pd, k * H, qp, vp, H, forcing, scheme, project)
        rc = cc.step(cp, cd, k * H, qc, vc, H, F, scheme, project)
        dW = np.abs(rc.acc.wrench_E - rp.acc.wrench_E)
        worst_w = max(worst_w, float(dW[:, rows].max()) / max(1.0, float(np.abs(rp.acc.wrench_E[:, rows]).max())))
        if others:
            worst_out = max(worst_out, float(dW[:, others].max()))
        qp, vp, qc, vc = rp.q, rp.v, rc.q, rc.v
    return (qp, vp), (qc, vc), (worst_w, worst_out), (pd, cd)


@pytest.mark.parametrize(
    "solvers",
    [("constraint_dynamics", "blockwise"), ("blockwise", "blockwise"), ("constraint_dynamics", "constraint_dynamics")],
    ids="-vs-".join,
)
@pytest.mark.parametrize("project", [True, False], ids=["projected", "unprojected"])
@pytest.mark.parametrize("scheme", ["rk4", "rk3", "semi_implicit_euler"])
@pytest.mark.parametrize("which", ["ur5", "planar"])
def test_200_steps(which, scheme, project, solvers):
    """200 steps with friction, the paper's disturbances at every stage and a grasp released
    half-way: the same state as the Python reference, on the same chain solver and across
    the two (Python constraintDynamics against the compiled default, block-wise; planar
    chains use constraintDynamics whatever is asked)."""
    py_solver, c_solver = solvers
    plant, _, X_WO = make(which)
    cp = convert.plant_from_python(plant, c_solver)
    assert cp.blockwise == (which == "ur5" and c_solver == "blockwise")
    (qp, vp), (qc, vc), (worst_w, worst_out), (pd, cd) = run_both(plant, cp, X_WO, scheme, project, solver=py_solver)
    assert cd.active == pd.active == [False] + [True] * (plant.n_agents - 1)
    assert np.all(np.isfinite(qp)) and np.abs(vp).max() > 0.1  # the chain really moved
    assert state_err(qc, qp) < STATE_TOL
    assert state_err(vc, vp) < STATE_TOL
    # Grasp wrenches logged at each step's start, task rows (N, N m; scale 1-100): the same
    # bound, relative to their largest entry.
    assert worst_w < STATE_TOL
    # Planar chains: the out-of-plane rows are the redundant directions of the 6-D welds,
    # fixed only by Pinocchio's proximal iterations (mu = 1e-6, accuracy 1e-13); they are
    # solver noise of size ~1e-7 N, and their split between the grasps moves by up to
    # ~1e-11 under 1e-16 changes of the state (measured up to 4e-11). Absolute bound 1e-9 N.
    assert worst_out < 1e-9


def test_stiff_coulomb_friction_is_as_reproducible_as_the_reference():
    """Semi-implicit Euler on the planar chain with the default Coulomb smoothing 1e-3 and a
    slow motion (no disturbances): the friction slope (100 N m s/rad on ~0.015 kg m^2 joints)
    is beyond what explicit Euler resolves at 1 ms, joints chatter about zero velocity and
    every rounding difference is amplified (numpy's tanh against libm's, 1 ulp).
    There the Python reference is itself only reproducible to its sensitivity to a 1-ulp
    change of the initial velocity (measured 6e-12 over these 200 steps, the C++ state 3e-13
    from the reference; other set-ups reach 1e-10 for both); the C++
    trajectory must stay within 100 times that sensitivity (worst over the steps)."""
    plant, cp, X_WO = make("planar", smoothing=1e-3)
    rng = np.random.default_rng(1)
    q0, v0, tau = initial_state(plant, X_WO, rng)
    forcing = python_forcing(plant, tau, [])
    F = convert.forcing_from_python(plant, [], tau)
    v0_ulp = v0.copy()
    v0_ulp[0] = np.nextafter(v0_ulp[0], np.inf)
    pd, pd2, cd = plant.create_data(), plant.create_data(), cp.create_data()
    x_py, x_ulp, x_c = (q0, v0), (q0, v0_ulp), (q0, v0)
    diff_c, diff_ulp = 0.0, 0.0
    for k in range(N_STEPS):
        r = step(plant, pd, k * H, *x_py, H, forcing, "semi_implicit_euler")
        r2 = step(plant, pd2, k * H, *x_ulp, H, forcing, "semi_implicit_euler")
        rc = cc.step(cp, cd, k * H, *x_c, H, F, "semi_implicit_euler")
        x_py, x_ulp, x_c = (r.q, r.v), (r2.q, r2.v), (rc.q, rc.v)
        diff_c = max(diff_c, state_err(rc.q, r.q), state_err(rc.v, r.v))
        diff_ulp = max(diff_ulp, state_err(r2.q, r.q), state_err(r2.v, r.v))
    assert diff_ulp > 1e-13  # the case really is that sensitive
    assert diff_c <= 100 * diff_ulp + STATE_TOL


def test_errors_map_to_python_exceptions():
    plant, cp, X_WO = make("ur5")
    cd = cp.create_data()
    q, v, tau = initial_state(plant, X_WO, np.random.default_rng(0))
    F = convert.forcing_from_python(plant, [], tau)
    with pytest.raises(ValueError, match="unknown"):
        cc.step(cp, cd, 0.0, q, v, H, F, "euler")
    with pytest.raises(FloatingPointError, match="non-finite"):
        cc.step(cp, cd, 0.0, q, v * np.inf, H, F)
    with pytest.raises(ValueError, match="tau_held"):
        cc.step(cp, cd, 0.0, q, v, H, cc.Forcing(np.zeros(3)))
    with pytest.raises(TypeError):
        from coopmanip.sim.disturbances import FunctionDisturbance

        convert.forcing_from_python(plant, [FunctionDisturbance(joint=lambda t, q, v: 0 * q)], tau)
