"""The compiled agent laws (coopmanip_core._laws, core/src/control/) against the Python
reference (coopmanip.control), which is the oracle.

Every law is built from a Python controller by ``compile_controller`` and both are fed
the same ``(t, q_i, qdot_i)``: seeded random states (200 per case) and the states of
recorded closed-loop runs, as sequences, so the adaptive estimates' explicit-Euler
integration, the quaternion sign tracks and the funnels carry over from call to call.
Stops (PPC refusals, funnel exits, singular configurations) must be the same exception
with the same message, time, quantity and value.

Tolerance (RTOL = 1e-12, relative, normwise per array: max |C++ - Python| / max |Python|).
The C++ code repeats numpy's expressions in the same order and grouping and uses the
same libm functions, but not the same small dense kernels: numpy's BLAS (OpenBLAS,
FMA kernels) and LAPACK (np.linalg.inv) against Eigen's products and partial-pivot LU,
and the adaptive law's fused Slotine-Li regressor accumulates the three regressor
sweeps of the polarization in another order. Each such difference is a few ulps of the
largest term of a sum (~1e-16 relative to the array's scale), amplified at most by the
task Jacobian's condition number (< 100 here) and, for PPC, by the funnel
transformation 2 / (1 - xi^2) near a funnel's edge; measured worst cases are ~1e-14.
Normwise, not componentwise: components that cancel to near zero (an error component
of an on-track state) carry the round-off of their large operands. Sequences keep the
same tolerance: the estimates' increments carry relative round-off only (measured
~1e-14 after 200 steps).
"""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pinocchio as pin
import pytest

pytest.importorskip("coopmanip_core")
from coopmanip_core import _laws  # noqa: E402

from coopmanip.control.adaptive import AdaptiveController, AdaptiveGains, PaperDelta  # noqa: E402
from coopmanip.control.base import AgentContext, ControllerStop  # noqa: E402
from coopmanip.control.computed_torque import ComputedTorque, ComputedTorqueGains  # noqa: E402
from coopmanip.control.gravity import GravityCompensation  # noqa: E402
from coopmanip.control.impedance import ImpedanceController, ImpedanceGains  # noqa: E402
from coopmanip.control.ppc import Funnel, FunnelViolation, PPCController, PPCGains, paper_ppc_gains  # noqa: E402
from coopmanip.conventions import rpy_from_matrix  # noqa: E402
from coopmanip.models.arm import SingularConfigurationError, ee_placement, load_arm, task_jacobian  # noqa: E402
from coopmanip.models.grasp import Grasp, LoadDistribution  # noqa: E402
from coopmanip.models.layouts import four_ur5_box, paper_four_ur5, two_planar_widowx  # noqa: E402
from coopmanip.models.object import box  # noqa: E402
from coopmanip.models.task import SPATIAL  # noqa: E402
from coopmanip.models.trajectory import ConstantPose, EulerSinusoid, paper_simulation_trajectory  # noqa: E402
from coopmanip.sim.compiled import convert  # noqa: E402
from coopmanip.sim.compiled.laws import compile_controller  # noqa: E402
from coopmanip.sim.config import SimulationConfig  # noqa: E402
from coopmanip.sim.plant import build_plant, consistent_state  # noqa: E402
from coopmanip.sim.runner import simulate  # noqa: E402

RTOL = 1e-12
T = 1e-3  # control period of every case (s)
N_STATES = 200
DELTA = PaperDelta(0.5, 0.3, 0.7, 0.1)

# Worst relative residual per case, printed at the end of the module (pytest -s).
RESIDUALS: dict[str, float] = {}


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    if RESIDUALS:
        w = max(len(k) for k in RESIDUALS)
        print("\nworst relative residual C++ vs Python, per case:")
        for k, v in sorted(RESIDUALS.items()):
            print(f"  {k:<{w}}  {v:.2e}")


def note(case: str, err: float) -> None:
    RESIDUALS[case] = max(RESIDUALS.get(case, 0.0), err)


# --- comparison -----------------------------------------------------------------------------


def rel_err(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, (a.shape, b.shape)
    if a.size == 0:
        return 0.0
    d = float(np.abs(a - b).max())
    s = float(np.abs(b).max())
    return d / s if s > 0 else d


def compare_outputs(out_py, out_c, where: str) -> float:
    assert set(out_c.internals) == set(out_py.internals), where
    worst = rel_err(out_c.tau, out_py.tau)
    assert worst <= RTOL, f"{where}: tau differs by {worst:.3g} (relative)"
    for k, x in out_py.internals.items():
        e = rel_err(out_c.internals[k], x)
        assert e <= RTOL, f"{where}: internals[{k!r}] differs by {e:.3g} (relative)"
        worst = max(worst, e)
    return worst


def compare_stops(e_py: Exception, e_c: Exception, where: str) -> None:
    assert isinstance(e_c, type(e_py)), f"{where}: {type(e_c).__name__} raised, Python raised {type(e_py).__name__}"
    assert str(e_c) == str(e_py), f"{where}:\n  C++:    {e_c}\n  Python: {e_py}"
    if isinstance(e_py, ControllerStop):
        assert e_c.time == e_py.time and e_c.quantity == e_py.quantity, where
        assert e_c.value == pytest.approx(e_py.value, rel=RTOL, abs=0.0), where


STOPS = (ControllerStop, SingularConfigurationError)


def run_both(fn_py, fn_c, where: str):
    """Call both; (None, None) and stops compared when both stop, else the two results."""
    r_py = r_c = None
    e_py = e_c = None
    try:
        r_py = fn_py()
    except STOPS as e:
        e_py = e
    try:
        r_c = fn_c()
    except STOPS as e:
        e_c = e
    if e_py is not None or e_c is not None:
        assert e_py is not None and e_c is not None, f"{where}: only one side stopped: Python {e_py!r}, C++ {e_c!r}"
        compare_stops(e_py, e_c, where)
        return None, None
    return r_py, r_c


def replay(case: str, py, cc, ts, Q, DQ, init=True) -> int:
    """Feed the same sequence to both; returns the number of compared outputs (stops end it)."""
    if init:
        _, _ = run_both(lambda: py.initialize(ts[0], Q[0], DQ[0]), lambda: cc.initialize(ts[0], Q[0], DQ[0]), case)
    n = 0
    for k, (t, q, dq) in enumerate(zip(ts, Q, DQ)):
        a, b = run_both(lambda: py(t, q, dq), lambda: cc(t, q, dq), f"{case} step {k} (t = {t})")
        if a is None:
            break
        note(case, compare_outputs(a, b, f"{case} step {k} (t = {t})"))
        n += 1
    return n


# --- layouts ------------------------------------------------------------------------------------


class Chain:
    def __init__(self, L, jstar):
        self.L = L
        self.arms, self.grasps, self.obj, self.X_WO = L.arms, L.grasps, L.obj, L.X_WO
        self.offs = [g.p_EO_O for g in L.grasps]
        self.dist = LoadDistribution.create([1.0] * len(L.arms), jstar, self.offs)
        self.plant = build_plant(L.arms, L.grasps, L.obj)
        self.q0, self.v0 = consistent_state(self.plant, L.X_WO)

    def own(self, i):
        return self.q0[self.plant.q_slices[i]].copy(), self.v0[self.plant.v_slices[i]].copy()

    def ctx(self, i, traj, **kw):
        return AgentContext(
            i, self.arms[i], self.grasps[i], self.offs, kw.pop("dist", self.dist), self.obj, trajectory=traj, **kw
        )


def two_panda_layout():
    """The redundant chain of tests/control/test_ppc.py: two Pandas at home holding a box from the top."""
    a0 = load_arm("panda")
    X_E0 = ee_placement(a0, a0.create_data(), a0.home())
    p_c = X_E0.translation + np.array([0.15, 0.0, 0.0])
    a1 = load_arm("panda", pin.SE3(pin.utils.rotate("z", np.pi), np.array([2 * p_c[0], 0.0, 0.0])))
    X_E1 = ee_placement(a1, a1.create_data(), a1.home())
    X_WO = pin.SE3(np.eye(3), p_c)
    grasps = [Grasp(X_E0.inverse() * X_WO), Grasp(X_E1.inverse() * X_WO)]

    class L:
        pass

    L.arms, L.grasps, L.obj, L.X_WO = [a0, a1], grasps, box((0.3, 0.1, 0.05), 1.0), X_WO
    return L


@pytest.fixture(scope="module")
def ur5_box():
    return Chain(four_ur5_box(), [0.6, 0.4, 0.75, 0.25])


@pytest.fixture(scope="module")
def ur5_paper():
    return Chain(paper_four_ur5(), [0.6, 0.4, 0.75, 0.25])


@pytest.fixture(scope="module")
def planar():
    return Chain(two_planar_widowx(), [0.75, 0.25])


@pytest.fixture(scope="module")
def pandas():
    return Chain(two_panda_layout(), [0.5, 0.5])


TRAJ_A = paper_simulation_trajectory(np.pi / 6)  # the adaptive case's
TRAJ_P = paper_simulation_trajectory(np.pi / 9)  # the PPC case's


def planar_trajectory(X_WO):
    eta0 = rpy_from_matrix(X_WO.rotation)
    return EulerSinusoid(
        np.r_[X_WO.translation, eta0] + np.r_[0.01, 0, 0.01, 0, 0.05, 0],
        np.r_[0.02, 0, 0.02, 0, 0.1, 0],
        np.full(6, 1.0),
        np.zeros(6),
    )


def random_states(chain, i, n, rng, sq=0.05, sdq=0.3):
    q0, _ = chain.own(i)
    Q = q0 + sq * rng.normal(size=(n, q0.size))
    DQ = sdq * rng.normal(size=(n, q0.size))
    return Q, DQ


def grid(n, t0=0.0):
    return [t0 + k * T for k in range(n)]


# --- the offline tables ------------------------------------------------------------------------


def test_desired_table_is_the_trajectory_on_the_grid():
    tab = convert.sample_trajectory(TRAJ_A, T, 0.05)
    assert len(tab) == 51
    for k in (0, 17, 50):
        t = k * T
        s, ds = tab.sample(t), TRAJ_A.sample(t)
        for name in ("p", "R", "quat", "eta", "eta_dot", "v", "a"):
            # tabulated by the vectorized closed forms (sample_grid): a few ulps of O(1) values
            np.testing.assert_allclose(s[name], getattr(ds, name), rtol=0, atol=1e-14)
    # within 1e-9 T of a grid point: that sample; farther off, or outside: refused
    assert tab.index(0.017 + 0.5e-9 * T) == 17
    with pytest.raises(IndexError, match="not on the control grid"):
        tab.index(0.0175)
    with pytest.raises(IndexError, match="outside the table"):
        tab.index(0.051)
    with pytest.raises(IndexError, match="outside the table"):
        tab.index(-T)
    assert convert.sample_trajectory(TRAJ_A, T, 0.05) is tab  # shared between agents


def test_a_call_off_the_grid_is_refused(ur5_box):
    c = ur5_box
    cc = compile_controller(AdaptiveController(c.ctx(0, TRAJ_A), AdaptiveGains()), T, 0.1)
    q, dq = c.own(0)
    cc.initialize(0.0, q, dq)
    with pytest.raises(IndexError, match="not on the control grid"):
        cc(0.0005, q, dq)
    with pytest.raises(IndexError, match="outside the table"):
        cc(0.2, q, dq)


def test_decentralized_inputs_only(ur5_box):
    """The compiled agent holds its own arm and offline data; its call takes (t, q_i, qdot_i) only."""
    c = ur5_box
    cc = compile_controller(AdaptiveController(c.ctx(2, TRAJ_A), AdaptiveGains()), T, 0.1)
    assert cc.law.ctx.index == 2 and cc.law.ctx.arm.nv == 6
    q, dq = c.own(2)
    with pytest.raises(TypeError):
        cc(0.0, q, dq, c.q0)
    with pytest.raises(ValueError, match="nq = 6"):
        cc(0.0, c.q0, c.v0)  # the whole plant state is not an agent's reading


# --- adaptive ---------------------------------------------------------------------------------

ADAPTIVE_CASES = {
    "quaternion": dict(k_p=[5, 5, 2], k_zeta=3, K_v=400, delta=DELTA),
    "unwinding_free": dict(k_p=5, k_zeta=[3, 2, 1], K_v=50, delta=DELTA, error="unwinding_free"),
    "canonical_sign": dict(k_p=5, k_zeta=3, K_v=50, quaternion_sign="canonical"),
    "no_delta": dict(k_p=5, k_zeta=3, K_v=[50, 40, 30, 20, 10, 5], gamma_i=2.0, gamma_O=0.5),
    "pose_rate_delta": dict(k_p=5, k_zeta=3, K_v=50, delta=PaperDelta(0.5, 0.3, 0.7, 0.1, "pose_rate"), beta_i=3.0),
}


def adaptive_pair(chain, i, traj, t_end, update_on_failure=True, theta_scale=(0.7, 0.5), ctx_kw=None, **gains):
    from coopmanip.models.arm import inertial_parameters

    def make():
        return AdaptiveController(
            chain.ctx(i, traj, **(ctx_kw or {})),
            AdaptiveGains(**gains),
            theta_i0=theta_scale[0] * inertial_parameters(chain.arms[i]),
            theta_O0=theta_scale[1] * chain.obj.parameters(),
            update_on_failure=update_on_failure,
        )

    return make(), compile_controller(make(), T, t_end)


@pytest.mark.parametrize("name", list(ADAPTIVE_CASES))
def test_adaptive_random_state_sequence(ur5_box, ur5_paper, name, rng):
    """200 random states in time order (the estimates integrate over the jumps) on the
    four-UR5 box with the paper's trajectory, and on the paper's layout, where the object's
    roll is near pi: its canonical quaternion flips sign under the perturbations, so the
    sign track decides."""
    for lname, chain in (("box", ur5_box), ("paper", ur5_paper)):
        i = int(rng.integers(4))
        py, cc = adaptive_pair(chain, i, TRAJ_A, N_STATES * T, **ADAPTIVE_CASES[name])
        Q, DQ = random_states(chain, i, N_STATES, rng)
        assert replay(f"adaptive/{name}/{lname}", py, cc, grid(N_STATES), Q, DQ) == N_STATES
        np.testing.assert_allclose(
            _laws.state(cc.data)["theta_i"], py.theta_i, rtol=0, atol=RTOL * np.abs(py.theta_i).max()
        )


def test_adaptive_sign_tracks_are_exercised(ur5_paper, rng):
    """On the paper's layout (roll near pi) the canonical object quaternion flips sign between
    random states, so the object track decides the sign; along the paper's trajectory the
    desired canonical quaternion flips too (the desired track)."""
    from coopmanip.conventions import quat_from_matrix

    c = ur5_paper
    Q, _ = random_states(c, 0, 50, rng)
    d = c.arms[0].create_data()
    z = np.array([quat_from_matrix((ee_placement(c.arms[0], d, q) * c.grasps[0].X_EO).rotation) for q in Q])
    assert np.any(np.einsum("ij,ij->i", z[:-1], z[1:]) < 0), "expected canonical sign flips between states"
    zd = np.array([TRAJ_A.sample(t).quat for t in np.arange(0.0, 30.0, 0.01)])
    assert np.any(np.einsum("ij,ij->i", zd[:-1], zd[1:]) < 0), "expected the desired canonical sign to flip"


def test_adaptive_long_sequence_through_desired_sign_flips(ur5_paper):
    """A held state over a 20 s stretch of the paper's trajectory at 10 ms: the desired
    canonical quaternion changes sign several times; the track and the estimates carry over."""
    c = ur5_paper
    gains = AdaptiveGains(k_p=5, k_zeta=3, K_v=50, delta=DELTA, gamma_i=1e-3, gamma_O=1e-3, beta_i=1e-3, beta_O=1e-3)
    py = AdaptiveController(c.ctx(1, TRAJ_A), gains)
    ts = [k * 0.01 for k in range(2001)]
    cc = compile_controller(AdaptiveController(c.ctx(1, TRAJ_A), gains), 0.01, 20.0)
    q, dq = c.own(1)
    zd = np.array([TRAJ_A.sample(t).quat for t in ts])
    assert np.sum(np.einsum("ij,ij->i", zd[:-1], zd[1:]) < 0) >= 2
    assert replay("adaptive/desired_sign_flips", py, cc, ts, [q] * len(ts), [dq] * len(ts)) == len(ts)


def record(chain, make, traj, duration, **cfg):
    ctrls = [make(i) for i in range(len(chain.arms))]
    r = simulate(
        chain.plant,
        ctrls,
        chain.q0,
        chain.v0,
        SimulationConfig(duration, log_every=1, **cfg),
        trajectory=traj,
        distribution=chain.dist,
    )
    assert r.status == "completed", r.events
    return r


@pytest.mark.parametrize("error", ["quaternion", "unwinding_free"])
def test_adaptive_recorded_closed_loop(ur5_paper, error):
    """Agent states of a closed-loop run of the paper's scenario (0.2 s, 1 kHz) replayed into a
    fresh Python and a fresh compiled controller of every agent."""
    c = ur5_paper
    gains = AdaptiveGains(k_p=[5, 5, 2], k_zeta=3, K_v=400, delta=DELTA, error=error)
    r = record(c, lambda i: AdaptiveController(c.ctx(i, TRAJ_A), gains), TRAJ_A, 0.2)
    for i in range(4):
        py = AdaptiveController(c.ctx(i, TRAJ_A), gains)
        cc = compile_controller(AdaptiveController(c.ctx(i, TRAJ_A), gains), T, 0.2)
        a = r.agents[i]
        assert replay(f"adaptive/recorded/{error}", py, cc, r.time, a.q, a.dq) == len(r.time)


def test_adaptive_planar(planar, rng):
    c = planar
    traj = planar_trajectory(c.X_WO)
    for i in range(2):
        py, cc = adaptive_pair(c, i, traj, N_STATES * T, k_p=5, k_zeta=5, K_v=[3.5, 0.5, 0.5], delta=DELTA)
        Q, DQ = random_states(c, i, N_STATES, rng)
        assert replay("adaptive/planar", py, cc, grid(N_STATES), Q, DQ) == N_STATES
        assert cc(grid(N_STATES)[-1], Q[-1], DQ[-1]).internals["e_vf"].shape == (3,)


def test_adaptive_projection_boxes(ur5_box, rng):
    """The boxes clip: some estimates end on their bounds (the same on both sides)."""
    from coopmanip.models.arm import inertial_parameters

    c = ur5_box
    th = inertial_parameters(c.arms[0])
    box_i = (0.69 * th - 1e-3, 0.71 * th + 1e-3)
    box_O = (-10.0, 10.0)
    py, cc = adaptive_pair(
        c, 0, TRAJ_A, N_STATES * T, k_p=5, k_zeta=3, K_v=400, gamma_i=50.0, projection=(box_i, box_O)
    )
    Q, DQ = random_states(c, 0, N_STATES, rng)
    assert replay("adaptive/projection", py, cc, grid(N_STATES), Q, DQ) == N_STATES
    on_bound = np.isclose(py.theta_i, box_i[0]) | np.isclose(py.theta_i, box_i[1])
    assert on_bound.sum() > 5


def test_adaptive_singular_configuration(rng):
    """A UR5 near its wrist singularity (q5 -> 0): the same SingularConfigurationError, message
    included (the condition number is printed to 3 digits), and the run goes on after a
    regular configuration; stop time, quantity cond(J) and value on the C++ side."""
    arm = load_arm("ur5")
    d = arm.create_data()
    q = np.array(arm.home())
    for q5 in np.geomspace(1e-2, 1e-6, 200):
        q[4] = q5
        J = task_jacobian(arm, d, q)
        cond = np.linalg.norm(J, 1) * np.linalg.norm(np.linalg.inv(J), 1)
        if 3e4 < cond < 1e6:
            break
    else:
        pytest.fail("no near-singular wrist configuration found")
    X_WO = ee_placement(arm, d, q)
    g = Grasp(pin.SE3.Identity())
    dist = LoadDistribution.create([1.0], [1.0], [g.p_EO_O])
    traj = ConstantPose(X_WO.translation, rpy_from_matrix(X_WO.rotation))
    for make in (
        lambda: AdaptiveController(
            AgentContext(0, arm, g, [g.p_EO_O], dist, box((0.1,) * 3, 1.0), trajectory=traj), AdaptiveGains()
        ),
        lambda: ComputedTorque(AgentContext(0, arm, g, [g.p_EO_O], dist, box((0.1,) * 3, 1.0), trajectory=traj)),
    ):
        py, cc = make(), compile_controller(make(), T, 0.1)
        dq = 0.1 * rng.normal(size=6)
        with pytest.raises(SingularConfigurationError) as e_py:
            py(0.0, q, dq)
        with pytest.raises(SingularConfigurationError) as e_c:
            cc(0.0, q, dq)
        assert str(e_c.value) == str(e_py.value) and "condition number" in str(e_c.value)
        s = cc.stop
        assert (s.kind, s.time, s.quantity) == ("singular_configuration", 0.0, "cond(J)")
        assert s.value == pytest.approx(cond, rel=1e-9)
        # away from the singularity both go on
        q_ok = np.array(arm.home())
        note("adaptive+ct/after_singular", compare_outputs(py(T, q_ok, dq), cc(T, q_ok, dq), "after singular"))


def test_adaptive_user_delta_functions_are_refused(ur5_box):
    c = ur5_box
    gains = AdaptiveGains(delta=(lambda t, q, dq: np.eye(6), lambda t, X, v: np.eye(6)))
    with pytest.raises(NotImplementedError, match="user delta functions"):
        compile_controller(AdaptiveController(c.ctx(0, TRAJ_A), gains), T, 0.1)


def test_fused_regressor_is_the_polarized_one(ur5_box, planar, rng):
    """The adaptive law's fused Slotine-Li regressor (one backward sweep) against helper's
    joint_regressor / task_regressor (three computeJointTorqueRegressor sweeps) and the
    Python task_regressor. 1e-12 relative to the matrix scale: a reordered sum of the same terms."""
    import coopmanip_core as core

    from coopmanip.models.arm import task_regressor

    for arm in (ur5_box.arms[0], planar.arms[1]):
        ca = convert.arm_from_python(arm)
        assert _laws.fused_regressor_applies(ca)
        cd, d = core.ArmData(ca), arm.create_data()
        for _ in range(20):
            q = np.array(arm.home()) + 0.3 * rng.normal(size=arm.nq)
            v, vr, ar = (rng.normal(size=arm.nv) for _ in range(3))
            e = rel_err(_laws.fused_joint_regressor(ca, q, v, vr, ar), core.joint_regressor(ca, cd, q, v, vr, ar))
            assert e <= RTOL
            k = arm.task.dim
            vr_t, ar_t = rng.normal(size=k), rng.normal(size=k)
            Y_py = task_regressor(arm, d, q, v, vr_t, ar_t)
            e2 = rel_err(_laws.fused_task_regressor(ca, q, v, vr_t, ar_t), Y_py)
            assert e2 <= RTOL
            note("fused_regressor", max(e, e2))


# --- PPC ----------------------------------------------------------------------------------------


def ppc_pair(chain, i, traj, t_end, gains=None, ctx_kw=None, update_on_failure=True):
    g = paper_ppc_gains(chain.arms[i].task) if gains is None else gains

    def make():
        return PPCController(chain.ctx(i, traj, **(ctx_kw or {})), g, update_on_failure)

    return make(), compile_controller(make(), T, t_end)


def ppc_random_starts(case, chain, traj, rng, n=N_STATES, sq=0.01, sdq=0.05, steps=3, gains=None):
    """From each random state: initialize at a random grid time, then `steps` steps along
    a small motion (q + k T dq). Returns how many states started (the others were refused
    identically). One controller pair per agent, re-initialized at every state; the pitch
    horizon is 5 s (the Python check samples the trajectory at 20 Hz over it: 60 s would
    cost 0.1 s per start)."""
    if gains is None:
        gains = dataclasses.replace(paper_ppc_gains(chain.arms[0].task), pitch_horizon=5.0)
    pairs = {}
    started = 0
    for s in range(n):
        i = int(rng.integers(len(chain.arms)))
        if i not in pairs:
            pairs[i] = ppc_pair(chain, i, traj, 1.0, gains)
        py, cc = pairs[i]
        py.A_v = None  # Python keeps A_v from a former start when a later one is refused
        q0, _ = chain.own(i)
        q = q0 + sq * rng.normal(size=q0.size)
        dq = sdq * rng.normal(size=q0.size)
        t0 = float(rng.integers(0, 900)) * T
        r_py, r_c = run_both(lambda: py.initialize(t0, q, dq), lambda: cc.initialize(t0, q, dq), f"{case} init {s}")
        if py.A_v is None or cc.stop.stopped:  # refused (compared above)
            assert cc.stop.stopped
            continue
        started += 1
        ts = [t0 + k * T for k in range(steps)]
        # The funnels' amplitudes A_s, A_v are compared through rho_s, rho_v at every step.
        replay(case, py, cc, ts, [q + k * T * dq for k in range(steps)], [dq] * steps, init=False)
    return started


def test_ppc_random_states_paper_layout(ur5_paper, rng):
    assert ppc_random_starts("ppc/random/paper", ur5_paper, TRAJ_P, rng) > 150


def test_ppc_random_states_four_ur5_box(ur5_box, rng):
    """four_ur5_box with the paper's trajectory: its initial pitch error (pi/3 - 0.15 rad)
    makes every start ill-posed (max |theta_d| + rho_theta(0) > pi/2): the same refusal on
    both sides. A trajectory through the box's own pose starts and runs."""
    assert ppc_random_starts("ppc/refusal/box", ur5_box, TRAJ_P, rng, n=20) == 0
    eta0 = rpy_from_matrix(ur5_box.X_WO.rotation)
    traj = EulerSinusoid(
        np.r_[ur5_box.X_WO.translation, eta0], np.r_[0.05, 0.1, 0.02, 0.1, 0.1, 0.1], np.full(6, 0.5), np.zeros(6)
    )
    assert ppc_random_starts("ppc/random/box", ur5_box, traj, rng) > 150


def test_ppc_random_states_planar(planar, rng):
    assert ppc_random_starts("ppc/random/planar", planar, planar_trajectory(planar.X_WO), rng) > 150


def test_ppc_redundant_panda_null_space(pandas, rng):
    """A redundant Panda: tau = J^T u + N^T tau_0; the null-space term is active (and equal)."""
    c = pandas
    eta0 = rpy_from_matrix(c.X_WO.rotation)
    traj = EulerSinusoid(np.r_[c.X_WO.translation, eta0], np.array([0.02] * 3 + [0.05] * 3), np.ones(6), np.zeros(6))
    assert ppc_random_starts("ppc/random/panda", c, traj, rng, sq=0.02, sdq=0.1) > 150
    py, cc = ppc_pair(c, 0, traj, 1.0)
    q, dq = c.own(0)
    q = q + 0.05 * rng.normal(size=7)
    dq = 0.1 * rng.normal(size=7)
    py.initialize(0.0, q, dq)
    cc.initialize(0.0, q, dq)
    out = cc(0.0, q, dq)
    note("ppc/random/panda", compare_outputs(py(0.0, q, dq), out, "panda"))
    J = task_jacobian(c.arms[0], c.arms[0].create_data(), q)
    tau_N = out.tau - J.T @ out.internals["u"]
    assert np.abs(tau_N).max() > 1e-3  # the null-space term is there...
    assert np.abs(np.linalg.pinv(J).T @ tau_N).max() < 1e-9 * np.abs(out.tau).max()  # ...and does no task work


def test_ppc_recorded_closed_loop(ur5_paper):
    c = ur5_paper
    gains = paper_ppc_gains(SPATIAL)
    r = record(c, lambda i: PPCController(c.ctx(i, TRAJ_P), gains), TRAJ_P, 0.2)
    for i in range(4):
        py, cc = ppc_pair(c, i, TRAJ_P, 0.2)
        a = r.agents[i]
        assert replay("ppc/recorded", py, cc, r.time, a.q, a.dq) == len(r.time)


@pytest.mark.parametrize("which", ["pose", "velocity", "pitch"])
def test_ppc_initial_refusals(ur5_paper, which):
    """The refusals of tests/control/test_ppc.py: pose funnel of 0.06 m (e_s[y] = -0.2 m),
    velocity funnel of 0.02 (e_v[y]), the adaptive case's trajectory (pitch reaches pi/2)."""
    c = ur5_paper
    base = paper_ppc_gains(SPATIAL)
    traj = TRAJ_P
    if which == "pose":
        gains = PPCGains(base.g_s, base.g_v, [Funnel(0.05, 0.5, 0.01, "given")] * 6, base.funnels_v)
    elif which == "velocity":
        gains = PPCGains(base.g_s, base.g_v, base.funnels_s, [Funnel(0.01, 0.5, 0.01, "given")] * 6)
    else:
        gains, traj = base, TRAJ_A
    for i in range(4):
        py, cc = ppc_pair(c, i, traj, 0.1, gains)
        q, dq = c.own(i)
        with pytest.raises(FunnelViolation) as e_py:
            py.initialize(0.0, q, dq)
        with pytest.raises(FunnelViolation) as e_c:
            cc.initialize(0.0, q, dq)
        compare_stops(e_py.value, e_c.value, f"refusal {which} agent {i}")
        kind = {"pose": "initial_error_outside", "velocity": "initial_error_outside", "pitch": "ill_posed_pitch"}
        assert cc.stop.kind == kind[which]
        note(f"ppc/refusal/{which}", abs(e_c.value.value - e_py.value.value) / abs(e_py.value.value))
        with pytest.raises(RuntimeError, match="call initialize"):
            cc(0.0, q, dq)


@pytest.mark.parametrize("which", ["pose", "velocity"])
def test_ppc_funnel_exit(ur5_paper, which):
    """Pose: funnels shrinking at 20 1/s with g_s = 1e-6 while the object is held still; they
    cross |e_s[roll]| = |e_s[yaw]| = 0.25 rad at ~15.4 ms (tests/control/test_ppc.py).
    Velocity: a joint-velocity jump at 30 ms leaves the velocity funnel. Same step, time,
    quantity, value (1e-12) and message on both sides."""
    c = ur5_paper
    base = paper_ppc_gains(SPATIAL)
    gains = (
        PPCGains(1e-6, base.g_v, [Funnel(0.09, 20.0, 0.001, "abs")] * 6, base.funnels_v) if which == "pose" else base
    )
    py, cc = ppc_pair(c, 0, TRAJ_P, 0.1, gains)
    q, dq = c.own(0)
    ts = grid(100)
    DQ = [dq if (which == "pose" or t < 0.03) else dq + 5.0 for t in ts]
    py.initialize(0.0, q, dq)
    cc.initialize(0.0, q, dq)
    n = replay(f"ppc/exit/{which}", py, cc, ts, [q] * len(ts), DQ, init=False)
    assert n < len(ts)
    with pytest.raises(FunnelViolation) as e_c:
        cc(ts[n], q, DQ[n])
    s = cc.stop
    assert s.kind == "funnel_left" and s.time == ts[n] and s.value >= 1.0
    assert s.quantity.startswith("e_s[" if which == "pose" else "e_v[")
    assert "left its funnel" in str(e_c.value)
    if which == "pose":
        assert 0.015 <= ts[n] <= 0.017
    else:
        assert ts[n] == pytest.approx(0.03)


def test_ppc_funnel_exit_in_the_loop(ur5_paper):
    """The same stop through coopmanip.sim.runner.simulate: one controller_stop event, equal."""
    c = ur5_paper
    base = paper_ppc_gains(SPATIAL)
    gains = PPCGains(1e-6, base.g_v, [Funnel(0.09, 20.0, 0.001, "abs")] * 6, base.funnels_v)
    events = []
    for compiled in (False, True):
        ctrls = [PPCController(c.ctx(i, TRAJ_P), gains) for i in range(4)]
        if compiled:
            ctrls = [compile_controller(c, T, 0.2) for c in ctrls]
        r = simulate(
            c.plant,
            ctrls,
            c.q0,
            c.v0,
            SimulationConfig(0.2, torque_limits=[np.full(6, 1e9)] * 4),
            trajectory=TRAJ_P,
            distribution=c.dist,
        )
        assert r.status == "stopped"
        (ev,) = [e for e in r.events if e.kind == "controller_stop"]
        events.append(ev)
    a, b = events
    assert (b.time, b.message, b.agent, b.quantity) == (a.time, a.message, a.agent, a.quantity)
    assert b.value == pytest.approx(a.value, rel=RTOL)


# --- computed torque, gravity compensation --------------------------------------------------------


@pytest.mark.parametrize("layout", ["box", "planar"])
def test_computed_torque_random_state_sequence(ur5_box, planar, layout, rng):
    c = ur5_box if layout == "box" else planar
    traj = TRAJ_A if layout == "box" else planar_trajectory(c.X_WO)
    gains = ComputedTorqueGains(K_p=[100, 90, 80, 70, 60, 50], K_d=20)
    for i in range(len(c.arms)):
        py = ComputedTorque(c.ctx(i, traj), gains)
        cc = compile_controller(ComputedTorque(c.ctx(i, traj), gains), T, N_STATES * T)
        Q, DQ = random_states(c, i, N_STATES, rng)
        assert replay(f"computed_torque/{layout}", py, cc, grid(N_STATES), Q, DQ) == N_STATES


@pytest.mark.parametrize("layout", ["box", "planar"])
def test_impedance_random_state_sequence(ur5_box, planar, layout, rng):
    """The impedance baseline (its C++ twin written from its declaration alone), with anisotropic
    gains and the internal-wrench term. The desired motion stays near the chain's pose:
    log3 is ill-conditioned near a half turn, where two implementations differ by their
    round-off over sin(angle)."""
    c = ur5_box if layout == "box" else planar
    traj = planar_trajectory(c.X_WO)
    gains = ImpedanceGains(K=[1500, 1400, 1300, 150, 140, 130], D=[100, 90, 80, 10, 9, 8])
    for i in range(len(c.arms)):
        kw = dict(internal_wrench_O=squeeze(c))
        py = ImpedanceController(c.ctx(i, traj, **kw), gains)
        cc = compile_controller(ImpedanceController(c.ctx(i, traj, **kw), gains), T, N_STATES * T)
        Q, DQ = random_states(c, i, N_STATES, rng)
        assert replay(f"impedance/{layout}", py, cc, grid(N_STATES), Q, DQ) == N_STATES


@pytest.mark.parametrize("layout", ["box", "planar"])
def test_gravity_random_states(ur5_box, planar, layout, rng):
    c = ur5_box if layout == "box" else planar
    for i in range(len(c.arms)):
        py = GravityCompensation(c.ctx(i, None))
        cc = compile_controller(GravityCompensation(c.ctx(i, None)))
        Q, DQ = random_states(c, i, N_STATES, rng)
        # any time: gravity compensation has no desired table
        ts = list(rng.uniform(0.0, 100.0, N_STATES))
        assert replay(f"gravity/{layout}", py, cc, ts, Q, DQ) == N_STATES


# --- announced failures (epoch switch) and the internal-wrench term ---------------------------------


def squeeze(chain, f=5.0):
    """Desired internal wrenches: f N along each tool's approach axis (object axes) and a small moment."""
    out = np.zeros((len(chain.grasps), 6))
    for i, g in enumerate(chain.grasps):
        out[i, :3] = f * g.X_OE.rotation[:, 2]
        out[i, 3:] = 0.1 * f * g.X_OE.rotation[:, 0]
    return out


FAILURES = [(0.05, 1), (0.12, 3)]


@pytest.mark.parametrize("update", [True, False])
@pytest.mark.parametrize("law", ["adaptive", "ppc", "computed_torque", "gravity"])
def test_announced_failures_switch_epochs(ur5_paper, law, update, rng):
    """Agents 1 (0.05 s) and 3 (0.12 s) fail, announced offline; with update_on_failure the
    survivors' blocks change at those times and agent 1's is zero after its own failure; with
    an internal-wrench term. States along a recorded run of 0.2 s, replayed for every agent."""
    c = ur5_paper
    kw = dict(failures=FAILURES, internal_wrench_O=squeeze(c))
    r = record(c, lambda i: PPCController(c.ctx(i, TRAJ_P), paper_ppc_gains(SPATIAL)), TRAJ_P, 0.2)
    for i in range(4):
        if law == "adaptive":
            py, cc = adaptive_pair(c, i, TRAJ_A, 0.2, update, ctx_kw=kw, k_p=5, k_zeta=3, K_v=50, delta=DELTA)
        elif law == "ppc":
            py, cc = ppc_pair(c, i, TRAJ_P, 0.2, ctx_kw=kw, update_on_failure=update)
        elif law == "computed_torque":
            make = lambda: ComputedTorque(c.ctx(i, TRAJ_A, **kw), ComputedTorqueGains(), update)  # noqa: E731
            py, cc = make(), compile_controller(make(), T, 0.2)
        else:
            make = lambda: GravityCompensation(c.ctx(i, None, **kw), update)  # noqa: E731
            py, cc = make(), compile_controller(make())
        starts = cc.law.ctx.epoch_starts
        assert starts == ([-math.inf, 0.05, 0.12] if update else [-math.inf])
        a = r.agents[i]
        assert replay(f"failures/{law}/update={update}", py, cc, r.time, a.q, a.dq) == len(r.time)
        if update:
            B0, B1, B2 = (cc.law.ctx.block_at(t) for t in (0.0, 0.05, 0.12))
            assert B0.any()
            if i == 1:  # its own failure first: zero from 0.05 s on
                assert not B1.any() and not B2.any()
            elif i == 3:  # the others' share changes at 0.05 s; its own failure at 0.12 s
                assert np.abs(B1 - B0).max() > 1e-3 and not B2.any()
            else:
                assert np.abs(B1 - B0).max() > 1e-3 and np.abs(B2 - B1).max() > 1e-3
        assert cc.law.ctx.has_internal


# --- drop-in: the loop ------------------------------------------------------------------------------


@pytest.mark.parametrize("law", ["adaptive", "ppc"])
def test_drop_in_closed_loop(ur5_paper, law):
    """simulate() with the compiled controllers in place of the Python ones: the same run
    (50 ms at 1 kHz). RTOL on the logs as well: the loop feeds each ~1e-15 torque difference
    back through the same Python plant, which over 50 steps of a stable loop does not grow
    it by orders of magnitude (measured ~2e-15)."""
    c = ur5_paper
    if law == "adaptive":
        gains, traj = AdaptiveGains(k_p=[5, 5, 2], k_zeta=3, K_v=400, delta=DELTA), TRAJ_A
        make = lambda i: AdaptiveController(c.ctx(i, traj), gains)  # noqa: E731
    else:
        gains, traj = paper_ppc_gains(SPATIAL), TRAJ_P
        make = lambda i: PPCController(c.ctx(i, traj), gains)  # noqa: E731
    runs = []
    for compiled in (False, True):
        ctrls = [make(i) for i in range(4)]
        if compiled:
            ctrls = [compile_controller(c, T, 0.05) for c in ctrls]
        runs.append(
            simulate(
                c.plant, ctrls, c.q0, c.v0, SimulationConfig(0.05, log_every=1), trajectory=traj, distribution=c.dist
            )
        )
    a, b = runs
    assert a.status == b.status == "completed"
    worst = rel_err(b.object_position, a.object_position)
    for x, y in zip(a.agents, b.agents):
        worst = max(worst, rel_err(y.tau_cmd, x.tau_cmd), rel_err(y.q, x.q))
        for k in x.controller:
            worst = max(worst, rel_err(y.controller[k], x.controller[k]))
    note(f"drop_in/{law}", worst)
    assert worst <= RTOL


# --- no heap allocation in a control step -----------------------------------------------------------

SHIM = r"""
#include <stddef.h>
extern void *__libc_malloc(size_t);
extern void *__libc_calloc(size_t, size_t);
extern void *__libc_realloc(void *, size_t);
extern void *__libc_memalign(size_t, size_t);
static volatile long count = 0;
long coopmanip_alloc_count(void) { return count; }
void *malloc(size_t n) { __atomic_add_fetch(&count, 1, __ATOMIC_RELAXED); return __libc_malloc(n); }
void *calloc(size_t a, size_t b) { __atomic_add_fetch(&count, 1, __ATOMIC_RELAXED); return __libc_calloc(a, b); }
void *realloc(void *p, size_t n) { __atomic_add_fetch(&count, 1, __ATOMIC_RELAXED); return __libc_realloc(p, n); }
void *memalign(size_t a, size_t n) { __atomic_add_fetch(&count, 1, __ATOMIC_RELAXED); return __libc_memalign(a, n); }
void *aligned_alloc(size_t a, size_t n) { __atomic_add_fetch(&count, 1, __ATOMIC_RELAXED); return __libc_memalign(a, n); }
int posix_memalign(void **p, size_t a, size_t n) {
  __atomic_add_fetch(&count, 1, __ATOMIC_RELAXED); *p = __libc_memalign(a, n); return *p ? 0 : 12; }
"""

ALLOC_SCRIPT = r"""
import numpy as np, pinocchio as pin
from coopmanip_core import _laws
from coopmanip.sim.compiled.laws import compile_controller
from coopmanip.control.adaptive import AdaptiveController, AdaptiveGains, PaperDelta
from coopmanip.control.base import AgentContext
from coopmanip.control.computed_torque import ComputedTorque
from coopmanip.control.gravity import GravityCompensation
from coopmanip.control.impedance import ImpedanceController
from coopmanip.control.ppc import PPCController, paper_ppc_gains
from coopmanip.models.grasp import LoadDistribution
from coopmanip.models.layouts import paper_four_ur5, two_planar_widowx
from coopmanip.models.trajectory import paper_simulation_trajectory, ConstantPose
from coopmanip.conventions import rpy_from_matrix
from coopmanip.sim.plant import build_plant, consistent_state
for L, traj, jstar in ((paper_four_ur5(), paper_simulation_trajectory(np.pi / 9), [0.6, 0.4, 0.75, 0.25]),
                       (two_planar_widowx(), None, [0.75, 0.25])):
    if traj is None:
        traj = ConstantPose(L.X_WO.translation, rpy_from_matrix(L.X_WO.rotation))
    n = len(L.arms)
    offs = [g.p_EO_O for g in L.grasps]
    dist = LoadDistribution.create([1.0] * n, jstar, offs)
    q0, v0 = consistent_state(build_plant(L.arms, L.grasps, L.obj), L.X_WO)
    f_int = np.ones((n, 6))
    ctx = AgentContext(0, L.arms[0], L.grasps[0], offs, dist, L.obj, trajectory=traj, failures=[(0.02, 1)],
                       internal_wrench_O=f_int)
    k = L.arms[0].nq
    ts = np.arange(50) * 1e-3
    Q = np.tile(q0[:k], (50, 1)) + 1e-4 * np.sin(np.arange(50))[:, None]
    DQ = np.tile(v0[:k], (50, 1)) + 0.01
    for name, c in (("adaptive", AdaptiveController(ctx, AdaptiveGains(delta=PaperDelta(0.5, 0.3, 0.7, 0.1),
                                                                       projection=((-1e3, 1e3), (-1e3, 1e3))))),
                    ("ppc", PPCController(ctx, paper_ppc_gains(L.arms[0].task))),
                    ("computed_torque", ComputedTorque(ctx)),
                    ("impedance", ImpedanceController(ctx)),
                    ("gravity", GravityCompensation(ctx))):
        cc = compile_controller(c, 1e-3, 0.1)
        print(name, *_laws._count_allocations(cc.law, cc.data, ts, Q, DQ))
# a redundant Panda under PPC: the null-space term (difference, J J^T factorization)
import pinocchio as pin
from coopmanip.models.arm import ee_placement, load_arm
from coopmanip.models.grasp import Grasp
from coopmanip.models.object import box
arm = load_arm("panda")
X = ee_placement(arm, arm.create_data(), arm.home())
g = Grasp(pin.SE3.Identity())
ctx = AgentContext(0, arm, g, [g.p_EO_O], LoadDistribution.create([1.0], [1.0], [g.p_EO_O]), box((0.1,) * 3, 1.0),
                   trajectory=ConstantPose(X.translation, rpy_from_matrix(X.rotation)))
cc = compile_controller(PPCController(ctx, paper_ppc_gains(arm.task)), 1e-3, 0.1)
Q = np.tile(arm.home(), (50, 1)) + 1e-3 * np.sin(np.arange(50))[:, None]
print("ppc_panda", *_laws._count_allocations(cc.law, cc.data, ts, Q, np.full((50, 7), 0.01)))
"""


def test_no_heap_allocation_in_a_step(tmp_path):
    """Count malloc/calloc/realloc/memalign calls inside initialize and 50 steps of every law
    (UR5 and planar, with failures, internal wrench, PaperDelta, projection; a redundant
    Panda under PPC), with a
    counting malloc preloaded into a subprocess and read from inside C++."""
    cc_bin = shutil.which("cc") or shutil.which("gcc")
    if cc_bin is None:
        pytest.skip("no C compiler for the counting malloc")
    src = tmp_path / "shim.c"
    src.write_text(SHIM)
    so = tmp_path / "shim.so"
    subprocess.run([cc_bin, "-O2", "-shared", "-fPIC", str(src), "-o", str(so)], check=True)
    env = dict(os.environ, LD_PRELOAD=str(so))
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(ALLOC_SCRIPT)], env=env, capture_output=True, text=True, check=True
    ).stdout
    rows = [line.split() for line in out.strip().splitlines()]
    assert len(rows) == 11, out
    for name, n_init, n_steps in rows:
        assert (int(n_init), int(n_steps)) == (0, 0), (
            f"{name}: {n_init} allocations in initialize, {n_steps} in 50 steps"
        )


@pytest.mark.parametrize("method", ["moore_penrose", "equal"])
def test_other_distributions(ur5_paper, method, rng):
    """The object-axes block holds for every distribution method with isotropic J*."""
    c = ur5_paper
    dist = LoadDistribution.create([1.0] * 4, [0.6, 0.4, 0.75, 0.25], c.offs, method)
    for i in range(4):
        kw = dict(dist=dist, internal_wrench_O=squeeze(c), failures=FAILURES)
        py = GravityCompensation(c.ctx(i, None, **kw))
        cc = compile_controller(GravityCompensation(c.ctx(i, None, **kw)))
        Q, DQ = random_states(c, i, 50, rng)
        assert replay(f"gravity/{method}", py, cc, [0.0] * 25 + [0.2] * 25, Q, DQ) == 50


def test_anisotropic_J_star_is_refused(ur5_paper):
    c = ur5_paper
    Js = [np.diag([0.6, 0.6, 0.5]), 0.4, 0.75, 0.25]
    dist = LoadDistribution.create([1.0] * 4, Js, c.offs)
    with pytest.raises(NotImplementedError, match="isotropic"):
        compile_controller(GravityCompensation(c.ctx(0, None, dist=dist)))


def test_readings_of_any_layout_and_dtype(ur5_box):
    """Strided or integer readings are converted (copied) on the way in, as numpy would use them."""
    c = ur5_box
    py = GravityCompensation(c.ctx(0, None))
    cc = compile_controller(GravityCompensation(c.ctx(0, None)))
    q, dq = c.own(0)
    wide = np.zeros((6, 2))
    wide[:, 0] = q
    a, b = py(0.0, q, np.zeros(6)), cc(0.0, wide[:, 0], np.zeros(6, dtype=int))
    note("gravity/strided", compare_outputs(a, b, "strided"))
