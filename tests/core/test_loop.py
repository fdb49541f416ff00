"""The compiled sampled-data loop (``coopmanip_core.Loop``, ``simulate`` with
``implementation = "compiled"``) against the Python loop, the oracle.

Each case builds the run twice from the scenario (once per implementation: controllers
carry state) and compares the whole :class:`SimulationResult`: the same rows at the same
times, the same events (kind, time, agent, quantity, message; value to 1e-9), the same
status and attributes (but ``wall_time_s``, ``implementation`` and ``chain_solver``), and the arrays to

    max |x_compiled - x_python| <= 1e-9 * max(1, max |x_python|)

i.e. 1e-9 absolute for the O(1) pose (m, unit quaternion) and joints, relative to the
largest value for torques, wrenches and internals. Why 1e-9 and not bit-identity: both
sides call the same compiled Pinocchio on the same model (``saveToString``), the same
trajectory samples and the same noise, but round differently in the small products
(numpy/OpenBLAS against Eigen), in the projection's Cholesky factor (LAPACK against Eigen)
and in ``tanh`` (numpy against libm): O(1e-16) per step, which the closed loop carries
along over 2000 steps. Measured over 2 s of every built-in scenario: pose <= 1e-12,
torques <= 1e-12 relative (5e-10 N m on the unsaturated ~500 N m of
paper-sim-ppc-earlier as its funnel closes, where r = 2 / (1 - xi^2) amplifies the
velocity error's rounding), internal wrench <= 7e-9 N on ~3000 N. 1e-9 leaves that
margin and still catches any difference of logic (a step off, a missed clip, a wrong
noise sample move results by >= 1e-6).

Each implementation runs its default chain solver: the compiled loop solves spatial
chains block-wise (core/src/blockwise.cpp), the Python loop with Pinocchio's
constraintDynamics; the two agree to ~1e-14 per evaluation (tests/sim/test_blockwise.py),
so these runs also hold the two solvers against each other over a closed loop
(measured: the same bounds as above). ``test_rk3_and_same_solver_parity`` runs both
implementations on the same solver.
"""

import dataclasses
import functools

import numpy as np
import pytest

cc = pytest.importorskip("coopmanip_core")

from coopmanip.app.build import build_run  # noqa: E402
from coopmanip.app.scenario import builtin_scenarios, load_scenario  # noqa: E402
from coopmanip.app.specs import FailureSpec, FunnelSpec  # noqa: E402
from coopmanip.errors import InputError  # noqa: E402
from coopmanip.models.grasp import LoadDistribution  # noqa: E402
from coopmanip.sim import compiled  # noqa: E402
from coopmanip.sim.config import AgentFailure, SensorModel  # noqa: E402
from coopmanip.sim.disturbances import FunctionDisturbance  # noqa: E402
from coopmanip.sim.runner import simulate  # noqa: E402

TOL = 1e-9  # see the module docstring
PLANAR = "paper-exp-adaptive"  # two planar WidowX at 120 Hz: the cheap scene for short cases


def _update(scn, **simulation):
    return scn.model_copy(update={"simulation": scn.simulation.model_copy(update=simulation)})


def run(name, duration, implementation, scenario=None, controller=None, v0=None, progress=None, **config):
    """One run of a built-in scenario; ``scenario`` / ``controller`` update the scenario,
    ``config`` the resolved SimulationConfig, ``v0(rs)`` the initial velocity."""
    scn, text = load_scenario(name)
    if scenario:
        scn = _update(scn, **scenario)
    if controller is not None:
        scn = scn.model_copy(update={"controller": controller})
    rs = build_run(scn, text)
    cfg = dataclasses.replace(rs.config, duration=duration, implementation=implementation, **config)
    return simulate(
        rs.plant,
        rs.controllers,
        rs.q0,
        rs.v0 if v0 is None else v0(rs),
        cfg,
        rs.disturbances,
        rs.trajectory,
        rs.distribution,
        text,
        progress,
    )


def both(name, duration, **kw):
    return run(name, duration, "python", **kw), run(name, duration, "compiled", **kw)


def close(got, want, what):
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape, (what, got.shape, want.shape)
    if want.size == 0:
        return
    assert np.array_equal(np.isnan(got), np.isnan(want)), what
    scale = max(1.0, float(np.nanmax(np.abs(want)))) if np.any(~np.isnan(want)) else 1.0
    err = float(np.nanmax(np.abs(got - want))) if np.any(~np.isnan(want)) else 0.0
    assert err <= TOL * scale, f"{what}: max diff {err:.3g} (scale {scale:.3g})"


def same_events(got, want):
    assert len(got) == len(want), ([e.message for e in got], [e.message for e in want])
    for g, w in zip(got, want):
        assert (g.kind, g.time, g.agent, g.quantity, g.message) == (w.kind, w.time, w.agent, w.quantity, w.message)
        if w.value is None:
            assert g.value is None, g
        else:
            assert abs(g.value - w.value) <= TOL * max(1.0, abs(w.value)), (g, w)


def same_result(got, want):
    """The whole result: rows, arrays, events, status, attributes."""
    assert got.status == want.status
    assert got.scenario == want.scenario
    np.testing.assert_array_equal(got.time, want.time)
    for name in ("object_position", "object_quat_wxyz", "object_twist", "internal_wrench", "constraint_residual"):
        close(getattr(got, name), getattr(want, name), name)
    for name in ("desired_position", "desired_quat_wxyz", "desired_twist"):
        # The compiled run tabulates the trajectory with the vectorized closed forms
        # (models.trajectory.sample_grid): equal to sample(t) to a few ulps of O(1) values.
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=0, atol=1e-14)
    assert len(got.agents) == len(want.agents)
    for i, (g, w) in enumerate(zip(got.agents, want.agents)):
        for name in ("q", "dq", "tau_cmd", "tau", "wrench"):
            close(getattr(g, name), getattr(w, name), f"agent {i} {name}")
        assert list(g.controller) == list(w.controller), i
        for name in w.controller:
            close(g.controller[name], w.controller[name], f"agent {i} controller/{name}")
        assert g.attrs.keys() == w.attrs.keys()
        for k, v in w.attrs.items():
            if k in ("control_tau_cmd_peak", "control_funnel_ratio_max", "control_velocity_funnel_ratio_max"):
                # Statistics of the commands: the commands' bound.
                assert np.array_equal(np.isnan(g.attrs[k]), np.isnan(v)), (i, k)
                close(np.nan_to_num(g.attrs[k]), np.nan_to_num(v), f"agent {i} attrs[{k}]")
            else:
                np.testing.assert_array_equal(g.attrs[k], v, err_msg=f"agent {i} attrs[{k}]")
    same_events(got.events, want.events)
    assert got.attrs["implementation"] == "compiled" and want.attrs["implementation"] == "python"
    # Which solver and how often it ran are the implementation's (the Python loop's default is
    # constraintDynamics); neither may fall back.
    assert got.attrs["blockwise_fallbacks"] == want.attrs["blockwise_fallbacks"] == 0
    skip = {"wall_time_s", "implementation", "implementation_reason", "chain_solver", "blockwise_solves"}
    # Continuous-time control: the step-size rule (err^(-1/5)) carries the error norm's
    # rounding into the step sizes; measured 2e-9 relative on the smallest step.
    sizes = {"continuous_h_min", "continuous_h_max"}
    for k in sizes & want.attrs.keys():
        assert abs(got.attrs[k] - want.attrs[k]) <= 1e-8 * want.attrs[k], k
    assert {k: v for k, v in got.attrs.items() if k not in skip | sizes} == {
        k: v for k, v in want.attrs.items() if k not in skip | sizes
    }


# --- the built-in scenarios ------------------------------------------------------------------


#: Parity horizon per built-in (s): 2 s, but for the two that run in continuous time, where
#: the Python reference is slow (paper-sim-ppc: ~4 s per 0.2 s; paper-sim-ppc-earlier, 20x
#: stiffer on a 0.1 ms grid: ~7 s per 0.05 s). Their sampled variants are run below.
PARITY_HORIZON = {"paper-sim-ppc-earlier": 0.05, "paper-sim-ppc": 0.2}

#: paper-sim-ppc-earlier as it ran before it went continuous: sampled at 2 kHz (it stops at 1.149 s).
EARLIER_2KHZ = dict(control="sampled", control_rate=2000.0, dt=0.0005, log_every=20, duration=2.0)


@functools.cache
def builtin_pair(name):
    return both(name, PARITY_HORIZON.get(name, 2.0))


#: The built-ins the compiled core runs: not those that ask for the Python implementation
#: (authors-exp-ppc: the authors' PPC options and static friction have no C++ twin).
COMPILED_BUILTINS = [n for n in builtin_scenarios() if load_scenario(n)[0].simulation.implementation != "python"]


@pytest.mark.parametrize("name", COMPILED_BUILTINS)
def test_builtin_scenario_matches_the_python_loop(name):
    want, got = builtin_pair(name)
    assert len(want.time) > 0
    same_result(got, want)
    # Each on its default solver: block-wise in C++ for spatial chains, constraintDynamics in Python.
    spatial = len(want.attrs["task_coordinates"].split(",")) == 6
    assert got.attrs["chain_solver"] == ("blockwise" if spatial else "constraint_dynamics")
    assert want.attrs["chain_solver"] == "constraint_dynamics"


@pytest.mark.parametrize(
    "name, t_stop, scenario", [("paper-exp-ppc", 0.225, None), ("paper-sim-ppc-earlier", 1.149, EARLIER_2KHZ)]
)
def test_controller_stops_where_the_python_loop_stops(name, t_stop, scenario):
    """On the same chain solver the compiled loop stops at the reference's instant; on its
    default solver (block-wise, spatial chains) within 10 control periods of it: the exit is
    a blow-up (the sampled loop's K T / I > 2: the velocity error grows ~1.2x per 0.5 ms
    sample from ~1.10 s on) that grows a 1e-14 difference (measured 3 ms = 6 periods apart on
    paper-sim-ppc-earlier at 2 kHz; on the same solver the rows agree to 1e-12 until 1.127 s),
    while planar chains use one solver on both sides."""
    want, got = both(name, 2.0, scenario=scenario, chain_solver="constraint_dynamics")
    default = run(name, 2.0, "compiled", scenario=scenario)
    assert got.status == want.status == default.status == "stopped"
    for res, tol in ((want, 1e-12), (got, 1e-12), (default, 10 * default.attrs["control_period_s"])):
        stops = [e for e in res.events if e.kind == "controller_stop"]
        assert len(stops) == 1 and stops[0].time == pytest.approx(t_stop, abs=tol), (res.attrs["chain_solver"], stops)
        assert stops[0].quantity.startswith("e_v[") and stops[0].value > 1.0


def test_earlier_ppc_sampled_at_2khz_parity():
    """paper-sim-ppc-earlier sampled at 2 kHz, unsaturated, over 0.5 s (it blows up from ~1.10 s on)."""
    want, got = both("paper-sim-ppc-earlier", 0.5, scenario=EARLIER_2KHZ)
    same_result(got, want)


def test_unsaturated_and_saturated_torques():
    # paper-sim-ppc-earlier runs unsaturated: its commands exceed the 150 N m it records.
    _, got = builtin_pair("paper-sim-ppc-earlier")
    assert max(np.abs(a.tau).max() for a in got.agents) > 150.0
    assert all(np.array_equal(a.tau, a.tau_cmd) for a in got.agents)
    # Tight limits on the planar arms: clipped when saturating, recorded but not applied when not.
    lim = [np.full(3, 0.4), np.full(3, 0.3)]
    for saturate in (True, False):
        want, got = both(PLANAR, 0.4, torque_limits=lim, saturate=saturate)
        same_result(got, want)
        over = [np.abs(a.tau_cmd) > l for a, l in zip(got.agents, lim)]
        assert any(o.any() for o in over)
        for a, l, o in zip(got.agents, lim, over):
            np.testing.assert_array_equal(a.attrs["torque_limit"], l)
            if saturate:
                assert np.all(np.abs(a.tau) <= l) and np.array_equal(a.tau[~o], a.tau_cmd[~o])
            else:
                assert np.array_equal(a.tau, a.tau_cmd)


# --- failures, sensors, drift, divergence ----------------------------------------------------------


def test_limp_and_release_failures():
    # Four UR5: agent 1 goes limp (announced: the others recompute J_Mi), agent 2 lets go (unannounced).
    failures = [
        FailureSpec(agent=1, time=0.1, mode="limp", announced=True),
        FailureSpec(agent=2, time=0.15, mode="release", announced=False),
    ]
    want, got = both("paper-sim-adaptive", 0.25, scenario={"failures": failures})
    same_result(got, want)
    kinds = [(e.kind, e.agent, e.time) for e in got.events]
    assert ("agent_failure", 1, 0.1) in kinds and ("agent_failure", 2, 0.15) in kinds
    t = got.time
    assert np.all(got.agents[1].tau[t >= 0.1] == 0) and np.all(got.agents[2].tau_cmd[t >= 0.15] == 0)
    # A released grasp transmits nothing.
    assert np.all(got.agents[2].wrench[t >= 0.15] == 0)


@pytest.mark.parametrize(
    "sensor",
    [
        SensorModel(
            noise_q_std=2e-4, noise_dq_std=5e-3, encoder_resolution=0.0015339807878856412, delay_samples=1, seed=11
        ),
        SensorModel(noise_dq_std=1e-2, seed=5),
        SensorModel(noise_q_std=1e-3, seed=2, delay_samples=1),
    ],
)
def test_sensor_noise_quantization_and_delay(sensor):
    # A failure half-way: the failed agent stops reading (and drawing noise) from then on.
    want, got = both(PLANAR, 0.4, sensor=sensor, failures=(AgentFailure(1, 0.2, "limp"),))
    same_result(got, want)
    clean = run(PLANAR, 0.4, "compiled", failures=(AgentFailure(1, 0.2, "limp"),))
    assert np.abs(got.agents[0].tau_cmd - clean.agents[0].tau_cmd).max() > 1e-6  # the sensors matter


def test_noise_over_many_chunks():
    # 4 UR5 at 1 kHz with noise on both readings: more control instants than one chunk.
    sensor = SensorModel(noise_q_std=1e-5, noise_dq_std=1e-4, seed=3)
    want, got = both("paper-sim-ppc-1khz", 1.2, sensor=sensor)
    same_result(got, want)


def test_constraint_drift_is_reported_once():
    # Without the projection the welds open slowly (Baumgarte only): ~7e-12 after 0.3 s.
    want, got = both(PLANAR, 0.3, project=False, drift_tolerance=3e-12)
    same_result(got, want)
    drift = [e for e in got.events if e.kind == "constraint_drift"]
    assert len(drift) == 1 and drift[0].value > 3e-12 and 0 < drift[0].time < 0.3
    assert got.constraint_residual[-1] > 3e-12  # still above: reported once


def test_non_finite_state():
    def v0(rs):
        v = rs.v0.copy()
        v[0] = 1e30
        return v

    limp = tuple(AgentFailure(i, 0.0) for i in range(2))
    want, got = both(PLANAR, 0.05, v0=v0, failures=limp)
    same_result(got, want)
    assert got.status == "diverged" and got.events[-1].kind == "non_finite"


def test_stop_at_the_first_control_instant():
    # PPC funnels far tighter than the initial error: FunnelViolation from initialize at t = 0.
    scn, _ = load_scenario("paper-exp-ppc")
    tight = scn.controller.model_copy(update={"funnels_s": FunnelSpec(value=1e-9, decay=1.0, rho_inf=1e-9)})
    want, got = both("paper-exp-ppc", 0.1, controller=tight)
    same_result(got, want)
    assert got.status == "stopped" and len(got.time) == 0
    assert got.events[-1].kind == "controller_stop" and got.events[-1].time == 0.0


def test_non_finite_torque_command():
    def v0(rs):
        v = rs.v0.copy()
        v[rs.plant.v_slices[1]] = np.nan  # agent 1 reads NaN velocities: its command is NaN
        return v

    want, got = both(PLANAR, 0.05, v0=v0)
    same_result(got, want)
    e = got.events[-1]
    assert (e.kind, e.agent, e.quantity, e.value) == ("controller_stop", 1, "tau_cmd", None)


def test_semi_implicit_euler_and_the_other_laws():
    from coopmanip.app.controllers import CONTROLLERS

    ComputedTorqueSpec, GravityCompensationSpec = CONTROLLERS["computed_torque"], CONTROLLERS["gravity_compensation"]
    want, got = both(PLANAR, 0.3, controller=ComputedTorqueSpec(kind="computed_torque"), scheme="semi_implicit_euler")
    same_result(got, want)
    assert list(got.agents[0].controller) == ["e", "u"]
    spec = GravityCompensationSpec(
        kind="gravity_compensation", internal_wrench=[[0.0, 0.0, 0.5, 0.0, 0.0, 0.0], [0.0, 0.0, -0.5, 0.0, 0.0, 0.0]]
    )
    failures = [FailureSpec(agent=0, time=0.15, mode="limp", announced=True)]
    want, got = both(PLANAR, 0.3, controller=spec, scenario={"failures": failures})
    same_result(got, want)


@pytest.mark.parametrize("solver", ["blockwise", "constraint_dynamics"])
def test_rk3_and_same_solver_parity(solver):
    """Kutta's RK3 on the spatial chain, both implementations on the same chain solver."""
    want, got = both("paper-sim-adaptive", 0.5, scheme="rk3", chain_solver=solver)
    same_result(got, want)
    assert got.attrs["chain_solver"] == want.attrs["chain_solver"] == solver
    assert got.attrs["scheme"] == "rk3"


def test_chunks_and_progress_do_not_change_the_run():
    calls = []
    a = run(PLANAR, 0.6, "compiled", progress=calls.append)
    b = run(PLANAR, 0.6, "compiled")
    np.testing.assert_array_equal(a.object_position, b.object_position)
    np.testing.assert_array_equal(a.agents[0].tau, b.agents[0].tau)
    assert calls[-1] == 1.0 and calls == sorted(calls) and len(calls) > 2


def test_loop_is_exported():
    assert compiled.available()[0]
    assert cc.Loop is cc.loop.Loop


# --- what the compiled loop refuses -----------------------------------------------------------------


@functools.cache
def _setup():
    scn, text = load_scenario(PLANAR)
    return build_run(scn, text)


def _refused(match, controllers=None, disturbances=None, distribution=None, **config):
    rs = _setup()
    cfg = dataclasses.replace(rs.config, duration=0.05, **config)
    with pytest.raises(InputError, match=match) as e:
        compiled.simulate_compiled(
            rs.plant,
            rs.controllers if controllers is None else controllers,
            rs.q0,
            rs.v0,
            cfg,
            rs.disturbances if disturbances is None else disturbances,
            rs.trajectory,
            rs.distribution if distribution is None else distribution,
        )
    msg = str(e.value)
    assert "\n" not in msg and 'implementation = "python"' in msg


def test_refuses_plain_function_controllers():
    zero = [lambda t, q, dq: np.zeros(len(q))] * 2
    _refused("no compiled twin for the controller function", controllers=zero, implementation="compiled")


def test_refuses_user_disturbances():
    d = [FunctionDisturbance(obj=lambda t, q, v: np.zeros(6))]
    _refused("no compiled twin for the disturbance FunctionDisturbance", disturbances=d, implementation="compiled")


def test_refuses_the_mujoco_backend():
    _refused('backend "mujoco"', backend="mujoco", implementation="python")


def test_refuses_anisotropic_J_star():
    rs = _setup()
    offs = [g.p_EO_O for g in rs.grasps]
    aniso = LoadDistribution.create([1.0, 1.0], [np.diag([1.0, 2.0, 3.0])] * 2, offs, "erhart_hirche")
    _refused("anisotropic J\\*", distribution=aniso, implementation="compiled")


# --- no heap allocation per step --------------------------------------------------------------------

ALLOC_CHILD = r"""
import ctypes, dataclasses, numpy as np
import pinocchio
import coopmanip_core as cc
from coopmanip.sim.compiled import convert  # noqa: E402
from coopmanip.app.build import build_run
from coopmanip.app.scenario import load_scenario
from coopmanip.sim.compiled import build_loop
from coopmanip.sim.config import SensorModel
lib = ctypes.CDLL(None)
lib.alloc_count_stop.restype = ctypes.c_long

def counted(f):
    lib.alloc_count_start(); f(); return lib.alloc_count_stop()

out = []
cases = [
    ("paper-sim-adaptive", {}),  # 4 UR5, adaptive with delta, the paper's disturbances, 1 kHz
    ("paper-sim-ppc", {}),  # continuous-time control: Dormand-Prince, the laws at every stage
    ("paper-sim-ppc-1khz", {}),
    ("paper-exp-adaptive", {"sensor": SensorModel(1e-4, 1e-3, 1e-3, 1, 3)}),  # noise, encoder, delay
]
for name, changes in cases:
    rs = build_run(*load_scenario(name))
    cfg = dataclasses.replace(rs.config, duration=0.5, implementation="compiled", log_every=1, **changes)
    loop, noise, _ = build_loop(rs.plant, rs.controllers, rs.q0, rs.v0, cfg, rs.disturbances, rs.distribution)
    noise.provide(loop, 0, cfg.n_steps)
    loop.run(3)  # initialize, first steps
    n1 = counted(lambda: loop.run(1))
    n101 = counted(lambda: loop.run(101))
    assert not loop.ended and not loop.events, loop.events
    plant = convert.plant_from_python(rs.plant); pd = plant.create_data()
    tau = np.zeros(rs.plant.model.nv)
    cc._core._constraint_dynamics_n(plant, pd, rs.q0, rs.v0, tau, 3)  # warm up
    b1 = counted(lambda: cc._core._constraint_dynamics_n(plant, pd, rs.q0, rs.v0, tau, 1))
    b101 = counted(lambda: cc._core._constraint_dynamics_n(plant, pd, rs.q0, rs.v0, tau, 101))
    out.append(((n101 - n1) / 100, (b101 - b1) / 100))
print("LOOP_ALLOCS", out)
"""


def test_loop_step_does_not_allocate(tmp_path):
    """Heap allocations per loop step (control, sensors, plant step, logging) beyond the four
    dynamics evaluations of Pinocchio's constraintDynamics (which allocates internally, as
    under the Python reference; see test_core_alloc.py): none."""
    import os
    import shutil
    import subprocess
    import sys

    from test_core_alloc import SHIM

    if shutil.which("cc") is None:
        pytest.skip("no C compiler for the malloc-counting shim")
    src = tmp_path / "count.c"
    src.write_text(SHIM)
    so = tmp_path / "libcount.so"
    subprocess.run(["cc", "-shared", "-fPIC", "-O1", "-o", str(so), str(src)], check=True)
    env = dict(os.environ, LD_PRELOAD=str(so))
    r = subprocess.run([sys.executable, "-c", ALLOC_CHILD], env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("LOOP_ALLOCS")][0]
    allocs = eval(line.split(" ", 1)[1])
    assert [loop - 4 * bare for loop, bare in allocs] == [0.0] * len(allocs), allocs  # RK4: 4 evaluations


# --- continuous-time control (coopmanip/sim/continuous.py against core/src/continuous.cpp) ---


@pytest.mark.parametrize("name", ["paper-sim-adaptive"])
def test_continuous_control_parity(name):
    """Dormand-Prince with the laws at every stage, both implementations (paper-sim-ppc, which
    runs in continuous time, is in the built-ins' parity above; here the adaptive law's
    continuous state, its estimates, is integrated with the plant): the same accepted
    and rejected steps (the step-size rule sees the same error norms), hence the same rows to
    the module's bounds. Measured over 0.3 s: pose 1e-14, torques 1e-10 relative; the smallest
    step (13-17 us) equal to 2e-9 relative: err^(-1/5) of the error norm carries its rounding
    into the step sizes. The compiled laws sample
    the trajectory's closed form (DesiredTrajectoryTable.sinusoid), not a table."""
    kw = dict(scenario=dict(control="continuous", control_rate=None, log_every=1, dt=1e-3))
    p, c = both(name, 0.2, **kw)
    assert p.status == c.status == "completed"
    assert p.attrs["continuous_steps"] == c.attrs["continuous_steps"] > 200
    same_result(c, p)


def test_continuous_analytic_trajectory_equals_sample():
    from coopmanip.sim.compiled.convert import analytic_trajectory

    scn, text = load_scenario("paper-sim-ppc")
    traj = build_run(scn, text).trajectory
    tab = analytic_trajectory(traj)
    for t in np.random.default_rng(0).uniform(0, 40, 20):
        want, got = traj.sample(t), tab.sample(t)
        for k in ("p", "R", "quat", "eta", "v", "a"):
            np.testing.assert_allclose(got[k], getattr(want, k), rtol=0, atol=1e-14, err_msg=k)


def _run_loop_in_calls(rs, cfg, n_per_call: int):
    """The compiled loop run to its end in calls of ``n_per_call`` grid steps; the calls it took,
    the grid step after the first call, and its logged object positions."""
    loop, noise, _ = compiled.build_loop(rs.plant, rs.controllers, rs.q0, rs.v0, cfg, rs.disturbances, rs.distribution)
    calls, first_k = 0, None
    while not loop.ended:
        n = max(1, min(n_per_call, cfg.n_steps - loop.k))
        noise.provide(loop, loop.k, n)
        loop.run(n)
        calls += 1
        first_k = loop.k if first_k is None else first_k
    logs = loop.logs()
    return calls, first_k, np.hstack([logs["time"][:, None], logs["position"], logs["agents"][0]["tau_cmd"]])


def test_continuous_run_returns_within_its_step_cap():
    """In continuous time one ``run(n)`` call takes at most kStepsPerRun = 1000 accepted
    Dormand-Prince steps, however many grid steps it is asked for (a stiff stretch returns to
    Python, where Ctrl-C is seen), and stopping between steps changes nothing: the rows equal
    those of calls of one grid step, bit for bit. paper-sim-ppc with rtol 1e-11, atol 1e-13
    takes 2236 steps over 0.6 s (635 with its own 1e-6, 1e-8), about 7000 over 2 s, so a single
    call for all 2 s must stop early."""
    rs = build_run(*load_scenario("paper-sim-ppc"))
    cfg = dataclasses.replace(rs.config, duration=2.0, implementation="compiled", rtol=1e-11, atol=1e-13)
    calls, first_k, whole = _run_loop_in_calls(rs, cfg, cfg.n_steps)
    assert calls > 1 and first_k < cfg.n_steps, (calls, first_k)
    rs = build_run(*load_scenario("paper-sim-ppc"))
    _, _, stepped = _run_loop_in_calls(rs, cfg, 1)
    np.testing.assert_array_equal(whole, stepped)


@pytest.mark.parametrize("seed", range(3))
def test_logged_rows_closed_form_matches_python(seed):
    """The C++ loop counts its logged rows in closed form (LoopModel::loggedBetween, no loop over
    up to 1e8 steps); it must equal SimulationConfig.logged_rows and the brute-force count of
    SimulationConfig.logged over random grids (log_every, dt, log_dense_until, duration), the
    dense boundary included when log_dense_until is an exact multiple of dt."""
    rng = np.random.default_rng(seed)
    rs = build_run(*load_scenario("paper-exp-adaptive"))
    for _ in range(6):
        dt = float(rng.choice([1 / 1200, 1 / 2400, 1 / 6000]))  # whole steps of its 120 Hz control
        dense = float(rng.choice([0.0, 0.01, 0.0173, 7 * dt, rng.uniform(0, 0.05)]))
        cfg = dataclasses.replace(
            rs.config,
            dt=dt,
            duration=float(rng.uniform(0.02, 0.08)),
            log_every=int(rng.integers(1, 40)),
            log_dense_until=dense,
            implementation="compiled",
        )
        brute = sum(cfg.logged(k) for k in range(cfg.n_steps))
        loop, _, _ = compiled.build_loop(rs.plant, rs.controllers, rs.q0, rs.v0, cfg, rs.disturbances, rs.distribution)
        assert loop.model.n_logged == cfg.logged_rows() == brute, (cfg.dt, cfg.log_every, dense, cfg.duration)


TAIL_CHILD = r"""
import ctypes, dataclasses
from coopmanip.app.build import build_run
from coopmanip.app.scenario import load_scenario
from coopmanip.sim.compiled import build_loop
lib = ctypes.CDLL(None)
lib.alloc_count_stop.restype = ctypes.c_long
rs = build_run(*load_scenario("paper-exp-adaptive"))
out = []
for rate in (120.0, 0.25):  # a tail of 50 steps of 1/120 s, then of 50 control periods of 4 s
    dt = 1.0 / 1200.0
    cfg = dataclasses.replace(rs.config, dt=dt, control_rate=rate, duration=400.0, log_every=100000,
                              implementation="compiled")
    loop, noise, _ = build_loop(rs.plant, rs.controllers, rs.q0, rs.v0, cfg, rs.disturbances, rs.distribution)
    LoopData = type(loop.data)
    LoopData(loop.model, rs.q0, rs.v0)  # warm up (first-call caches)
    lib.alloc_count_start()
    data = LoopData(loop.model, rs.q0, rs.v0)  # the C++ run state: logs, tail, agents' data
    out.append((cfg.tail_steps(), lib.alloc_count_stop()))
print("TAIL_ALLOCS", out)
"""


def test_the_stop_tail_costs_no_allocation_per_step(tmp_path):
    """The C++ loop keeps the steps of the last 50 control periods for a stop (issue 23: a slow
    control rate on a fine step makes millions). They live in a few flat blocks: building a loop
    whose run state has a tail 480 times longer (50 x 4 s at 1200 Hz: 240000 steps) makes the same
    number of heap allocations, so construction stays short and cannot hide from Ctrl-C."""
    import os
    import shutil
    import subprocess
    import sys

    from test_core_alloc import SHIM

    if shutil.which("cc") is None:
        pytest.skip("no C compiler for the malloc-counting shim")
    src = tmp_path / "count.c"
    src.write_text(SHIM)
    so = tmp_path / "libcount.so"
    subprocess.run(["cc", "-shared", "-fPIC", "-O1", "-o", str(so), str(src)], check=True)
    env = dict(os.environ, LD_PRELOAD=str(so))
    r = subprocess.run([sys.executable, "-c", TAIL_CHILD], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    (short, n_short), (long, n_long) = eval(
        next(ln for ln in r.stdout.splitlines() if ln.startswith("TAIL_ALLOCS"))[12:]
    )
    assert (short, long) == (50 * 10, 50 * 4800)
    assert n_short > 0  # (the shim counts: the state allocates its blocks)
    assert n_long == n_short, (n_short, n_long)
