"""The authors' experiment PPC (control/ppc_authors.py; MatteoMast/widowx, windowx_PPC.py at commit
66f629d): the paper's law wrapped with xi clipping instead of stopping, the Coulomb friction
feed-forward and the torque-norm stop, on the planar two-WidowX chain; the implementation
decision (a Python-only law); the built-in ``authors-exp-ppc`` and its schema.

Every controller here is called directly at chosen states (no simulation), so each test
takes well under a second.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from coopmanip.app.build import build_run
from coopmanip.app.scenario import builtin_scenarios, load_scenario, parse_scenario
from coopmanip.control.base import AgentContext
from coopmanip.control.common import estimate_object
from coopmanip.control.ppc import Funnel, FunnelViolation, PPCController, PPCGains, pose_error, transformed_error
from coopmanip.control.ppc_authors import AuthorsPPCController, AuthorsPPCGains, TorqueNormStop, friction_direction
from coopmanip.conventions import rpy_from_matrix
from coopmanip.errors import InputError
from coopmanip.models.grasp import LoadDistribution
from coopmanip.models.layouts import two_planar_widowx
from coopmanip.models.trajectory import ConstantPose
from coopmanip.sim import compiled
from coopmanip.sim.plant import build_plant, consistent_state
from coopmanip.sim.runner import simulate

XI_S, XI_V = 0.9999, 0.99
TAU_COMP = (0.4, 0.7, 0.2)


@pytest.fixture(scope="module")
def chain():
    """The planar two-WidowX chain at rest at its layout pose, the desired pose that pose."""
    L = two_planar_widowx()
    offs = [g.p_EO_O for g in L.grasps]
    dist = LoadDistribution.create([1.0, 1.0], [1.0, 1.0], offs, "equal")
    plant = build_plant(L.arms, L.grasps, L.obj)
    q0, _ = consistent_state(plant, L.X_WO)
    traj = ConstantPose(L.X_WO.translation.copy(), rpy_from_matrix(L.X_WO.rotation))
    ctx = AgentContext(0, L.arms[0], L.grasps[0], offs, dist, L.obj, trajectory=traj)
    return ctx, q0[plant.q_slices[0]]


def gains(**kw) -> AuthorsPPCGains:
    # Narrow funnels (mm, mrad) so that a small joint perturbation leaves them.
    g = AuthorsPPCGains(
        0.07,
        14.0,
        [Funnel(0.004, 0.5, 0.001), Funnel(0.004, 0.5, 0.001), Funnel(0.04, 0.5, 0.01)],
        [Funnel(5.0, 0.1, 2.0)] * 3,
    )
    return dataclasses.replace(g, **kw)


def started(ctx, q0, **kw) -> AuthorsPPCController:
    c = AuthorsPPCController(ctx, gains(**kw))
    c.initialize(0.0, q0, np.zeros(3))
    return c


def test_clip_equals_stop_inside_the_funnels(chain, rng):
    """Inside the funnels clipping changes nothing: the same torques to round-off, nothing clipped."""
    ctx, q0 = chain
    stop, clip = started(ctx, q0), started(ctx, q0, on_funnel_exit="clip")
    for _ in range(20):
        q, dq = q0 + rng.uniform(-2e-5, 2e-5, 3), rng.uniform(-1e-3, 1e-3, 3)
        a, b = stop(0.1, q, dq), clip(0.1, q, dq)
        assert np.all(np.abs(a.internals["e_s"]) < a.internals["rho_s"])
        assert np.array_equal(a.tau, b.tau)
        assert np.array_equal(b.internals["xi_clipped"], [0.0, 0.0])
    assert clip.clipped_calls == 0


def test_clip_never_raises_and_bounds_the_command(chain, rng):
    """Outside the funnels the printed law stops; clipping goes on with |xi_s| <= 0.9999,
    |xi_v| <= 0.99: the command is bounded by g_v ||J^T J_M|| r(0.99) eps(0.99) / min rho_v."""
    ctx, q0 = chain
    stop, clip = started(ctx, q0), started(ctx, q0, on_funnel_exit="clip")
    _, eps_max, r_max = transformed_error(np.array([XI_V]), np.array([1.0]))
    n_out = 0
    for _ in range(30):
        q, dq = q0 + rng.uniform(-0.05, 0.05, 3), rng.uniform(-5.0, 5.0, 3)
        out = clip(1.0, q, dq)
        e_s, rho_s = out.internals["e_s"], out.internals["rho_s"]
        xi_v = out.internals["e_v"] / out.internals["rho_v"]
        outside = np.any(np.abs(e_s) >= rho_s) or np.any(np.abs(xi_v) >= 1.0)
        if outside:
            n_out += 1
            with pytest.raises(FunnelViolation):
                stop(1.0, q, dq)
        n_s = np.count_nonzero(np.abs(e_s) / rho_s > XI_S)
        n_v = np.count_nonzero(np.abs(xi_v) > XI_V)
        assert np.array_equal(out.internals["xi_clipped"], [n_s, n_v])
        est = estimate_object(ctx.arm, clip.ppc.data, ctx.grasp, q, dq)
        J = ctx.arm.task.rows_of(est.J)
        J_M = ctx.arm.task.mat(clip.ppc.observe.dist.block(1.0, est.X_WO.rotation))
        bound = 14.0 * np.linalg.norm(J.T @ J_M, 2) * r_max[0] * eps_max[0] / np.min(out.internals["rho_v"])
        assert np.all(np.isfinite(out.tau))
        assert np.linalg.norm(out.tau) <= bound * np.sqrt(3) * (1 + 1e-12)
    assert n_out >= 20  # the perturbations do leave the funnels
    assert clip.clipped_calls == n_out


def test_a_clipping_run_reports_its_clipped_calls():
    """In the loop: the calls that clipped are counted over every control call, per agent
    (results attrs control_clipped_calls) and in metrics.json (clipped_calls), and the
    funnel ratios show the exit."""
    from coopmanip.app.metrics import compute_metrics
    from coopmanip.sim.config import SimulationConfig

    L = two_planar_widowx()
    offs = [g.p_EO_O for g in L.grasps]
    dist = LoadDistribution.create([1.0, 1.0], [1.0, 1.0], offs, "equal")
    plant = build_plant(L.arms, L.grasps, L.obj)
    q0, v0 = consistent_state(plant, L.X_WO)
    # The desired pose is the start; with funnels of 5 mm shrinking to 1 mm the chain, which
    # sags at first (no gravity compensation), leaves them within the run.
    traj = ConstantPose(L.X_WO.translation.copy(), rpy_from_matrix(L.X_WO.rotation))
    g = gains(on_funnel_exit="clip")
    ctrls = [
        AuthorsPPCController(AgentContext(i, a, gr, offs, dist, L.obj, trajectory=traj), g)
        for i, (a, gr) in enumerate(zip(L.arms, L.grasps))
    ]
    r = simulate(plant, ctrls, q0, v0, SimulationConfig(0.1, dt=1e-3), trajectory=traj, distribution=dist)
    assert r.status == "completed" and not r.events
    n = [int(a.attrs["control_clipped_calls"]) for a in r.agents]
    assert n == [c.clipped_calls for c in ctrls] and min(n) > 0
    m = compute_metrics(r, "clip", "ppc")
    assert m["clipped_calls"] == sum(n) and m["funnel_ratio_max"] > 1.0


def test_friction_feedforward_sign_and_magnitude(chain, rng):
    """tau_ff - tau = tau_comp sign(qdot_des), and qdot_des moves the object straight back:
    x_O(q + h qdot_des) - x_O(q) = -h e_s to first order (finite difference of the agent's
    own kinematics, independent of the formula)."""
    ctx, q0 = chain
    plain, ff = started(ctx, q0), started(ctx, q0, friction_feedforward=TAU_COMP)
    P = ctx.arm.task
    for _ in range(10):
        q, dq = q0 + rng.uniform(-2e-4, 2e-4, 3), np.zeros(3)
        a, b = plain(0.2, q, dq), ff(0.2, q, dq)
        qd = b.internals["qdot_des"]
        assert np.allclose(b.tau - a.tau, np.asarray(TAU_COMP) * np.sign(qd), atol=1e-15)
        assert np.allclose(np.abs(b.tau - a.tau), TAU_COMP)
        e_s = a.internals["e_s"]

        def x_O(qq):
            est = estimate_object(ctx.arm, plain.ppc.data, ctx.grasp, qq, dq)
            return pose_error(P, est.X_WO.translation, est.X_WO.rotation, np.zeros(3), np.zeros(3))[0]

        h = 1e-3  # the step h qdot_des is ~1e-6 rad: round-off and curvature both below 1e-6 relative
        step = (x_O(q + h * qd) - x_O(q - h * qd)) / (2 * h)
        assert np.allclose(step, -e_s, rtol=1e-6, atol=1e-9 * np.abs(e_s).max())


def test_friction_direction_of_a_known_case():
    """With J = J_Oi = I the direction is -e_s itself."""
    from coopmanip.models.task import PLANAR_XZ_PITCH

    e = np.array([0.01, -0.02, 0.03])
    qd = friction_direction(PLANAR_XZ_PITCH, np.eye(3), np.eye(3), np.zeros(3), e)
    assert np.allclose(qd, -e)


def test_torque_norm_stop_raises_at_the_first_call_above(chain):
    """Along a growing error the stop comes at the first call whose |J^T u| exceeds the limit
    (the feed-forward is not counted, as in the authors' code), with time, quantity and value."""
    ctx, q0 = chain
    free = started(ctx, q0, on_funnel_exit="clip", friction_feedforward=TAU_COMP)
    free_plain = started(ctx, q0, on_funnel_exit="clip")
    qs = [q0 + np.array([0.0, 1.0, -1.0]) * d for d in np.linspace(0.0, 2e-3, 21)]
    t = 0.5
    norms = [float(np.linalg.norm(free_plain(t, q, np.zeros(3)).tau)) for q in qs]
    assert norms == sorted(norms) and norms[0] < norms[-1]
    limit = 0.5 * (norms[10] + norms[11])
    stopper = started(ctx, q0, on_funnel_exit="clip", friction_feedforward=TAU_COMP, torque_norm_stop=limit)
    for k, q in enumerate(qs[:11]):
        assert np.array_equal(stopper(t, q, np.zeros(3)).tau, free(t, q, np.zeros(3)).tau)
    with pytest.raises(TorqueNormStop) as e:
        stopper(t, qs[11], np.zeros(3))
    assert e.value.time == t and e.value.quantity == "|tau|"
    assert e.value.value == pytest.approx(norms[11], rel=1e-12) and e.value.value > limit
    assert "torque_norm_stop" in str(e.value) and "\n" not in str(e.value)


def test_the_default_is_the_printed_law(chain, rng):
    """With its options off the wrapper is the paper's law: the same commands, bit for bit, and
    the paper law's internals only."""
    ctx, q0 = chain
    g = gains()
    assert (g.on_funnel_exit, g.friction_feedforward, g.torque_norm_stop) == ("stop", None, None)
    paper = PPCController(ctx, PPCGains(g.g_s, g.g_v, g.funnels_s, g.funnels_v))
    paper.initialize(0.0, q0, np.zeros(3))
    wrapped = started(ctx, q0)
    for _ in range(10):
        q, dq = q0 + rng.uniform(-2e-5, 2e-5, 3), rng.uniform(-1e-3, 1e-3, 3)
        a, b = paper(0.1, q, dq), wrapped(0.1, q, dq)
        assert np.array_equal(a.tau, b.tau) and list(a.internals) == list(b.internals)
        assert all(np.array_equal(a.internals[k], b.internals[k]) for k in a.internals)


@pytest.mark.parametrize(
    "kw, field",
    [
        ({"on_funnel_exit": "warn"}, "on_funnel_exit"),
        ({"xi_s_max": 1.0}, "xi_s_max"),
        ({"xi_v_max": 0.0}, "xi_v_max"),
        ({"friction_feedforward": (-0.1, 0.0, 0.0)}, "friction_feedforward"),
        ({"torque_norm_stop": 0.0}, "torque_norm_stop"),
    ],
)
def test_bad_options_are_refused_in_one_line(kw, field):
    with pytest.raises(InputError, match=field) as e:
        gains(**kw)
    assert "\n" not in str(e.value)


def test_the_authors_law_has_no_compiled_twin(chain):
    """The decision names the law, whatever its options; the paper's law has a twin."""
    from coopmanip.sim.compiled.laws import no_compiled_form

    ctx, _ = chain
    assert no_compiled_form(AuthorsPPCController(ctx, gains())) == "the ppc_authors law"
    assert no_compiled_form(PPCController(ctx, PPCGains(0.07, 14.0, gains().funnels_s, gains().funnels_v))) == ""


@pytest.mark.skipif(not compiled.available()[0], reason="the compiled core is not installed")
def test_a_compiled_run_of_the_authors_law_is_refused(chain):
    L = two_planar_widowx()
    ctx, _ = chain
    plant = build_plant(L.arms, L.grasps, L.obj)
    q0, v0 = consistent_state(plant, L.X_WO)
    ctrls = [
        AuthorsPPCController(dataclasses.replace(ctx, index=i, arm=a, grasp=g), gains(torque_norm_stop=10.0))
        for i, (a, g) in enumerate(zip(L.arms, L.grasps))
    ]
    from coopmanip.sim.config import SimulationConfig

    cfg = SimulationConfig(0.01, dt=1e-3, implementation="compiled")
    with pytest.raises(InputError, match="no compiled twin for the ppc_authors law") as e:
        simulate(plant, ctrls, q0, v0, cfg, distribution=ctx.distribution)
    assert "\n" not in str(e.value)


# --- the built-in scenario -------------------------------------------------------------------


def test_authors_scenario_is_built_in_with_the_authors_numbers():
    assert "authors-exp-ppc" in builtin_scenarios()
    scn, text = load_scenario("authors-exp-ppc")
    rs = build_run(scn, text)
    c0, c1 = rs.controllers
    for i, c in enumerate(rs.controllers):
        c.initialize(0.0, rs.q0[rs.plant.q_slices[i]], np.zeros(3))
    g0 = c0.gains
    assert isinstance(c0, AuthorsPPCController)
    assert (g0.g_s, g0.g_v, g0.on_funnel_exit, g0.torque_norm_stop) == (0.07, 14.0, "clip", 10.0)
    assert (g0.xi_s_max, g0.xi_v_max) == (XI_S, XI_V)
    assert np.array_equal(c0.tau_comp, TAU_COMP) and np.array_equal(c1.tau_comp, [0.3, 0.6, 0.15])
    rho_s, rho_v = c0.rho(0.0)
    assert np.allclose(rho_s, [0.1, 0.1, 1.0]) and np.allclose(rho_v, [30.0, 30.0, 50.0])
    assert np.allclose(c0.rho(1e6)[0], [0.02, 0.02, 0.1]) and np.allclose(c0.rho(1e6)[1], [22.0, 22.0, 30.0])
    assert rs.distribution.method == "equal"
    assert rs.config.implementation == "python" and rs.config.control_period == pytest.approx(1 / 120)
    # The desired z starts at the initial pose and the arms stand 0.603 m apart.
    assert rs.trajectory.sample(0.0).p == pytest.approx(rs.X_WO0.translation, abs=1e-12)
    assert rs.arms[1].X_WB.translation[0] == 0.603
    sf = rs.plant.static_friction
    assert sf is not None and np.allclose(sf.coulomb, [0.4, 0.7, 0.2, 0.3, 0.6, 0.15])
    assert np.allclose(sf.static, 1.25 * sf.coulomb)
    assert len(scn.deviations) >= 5


def test_authors_scenario_refuses_the_compiled_core():
    """Asked for the compiled core, the scenario is refused before anything runs, in one line."""
    text = load_scenario("authors-exp-ppc")[1].replace('implementation = "python"', 'implementation = "compiled"')
    if not compiled.available()[0]:
        pytest.skip("the compiled core is not installed")
    with pytest.raises(InputError) as e:
        build_run(parse_scenario(text), text)
    msg = str(e.value)
    assert "static_friction" in msg and 'implementation = "python"' in msg and "\n" not in msg


def test_left_open_the_implementation_is_the_python_one_with_the_reason():
    """A scenario that leaves the implementation open runs the reference when it uses what the
    compiled core lacks, and says why (the decision's reason, recorded in the results)."""
    text = load_scenario("authors-exp-ppc")[1].replace('implementation = "python"\n', "")
    rs = build_run(parse_scenario(text), text)
    assert rs.config.implementation == "python"
    if compiled.available()[0]:
        assert "static joint friction" in rs.decision.reason and "the ppc_authors law" in rs.decision.reason
        assert rs.config.implementation_reason == rs.decision.reason
    no_friction = text.replace("static_friction = [0.5, 0.875, 0.25], ", "").replace(
        "static_friction = [0.375, 0.75, 0.1875], ", ""
    )
    rs = build_run(parse_scenario(no_friction), no_friction)
    assert rs.plant.static_friction is None and rs.config.implementation == "python"
    if compiled.available()[0]:
        assert rs.decision.reason == "no compiled twin for the ppc_authors law"


def test_one_feedforward_list_per_agent_must_match_the_agents():
    text = load_scenario("authors-exp-ppc")[1].replace(
        "friction_feedforward = [[0.4, 0.7, 0.2], [0.3, 0.6, 0.15]]", "friction_feedforward = [[0.4, 0.7, 0.2]]"
    )
    with pytest.raises(InputError, match="friction_feedforward: 1 lists for 2 agents"):
        build_run(parse_scenario(text), text)
