"""Continuous-time control (coopmanip.sim.continuous): the controllers inside an adaptive integrator.

What must hold:
* the sampled-data loop converges to it as the control period T -> 0, at O(T) (a zero-order
  hold is a first-order perturbation of the continuous law): the object-position difference
  at 10 kHz is 2.5-6x the one at 40 kHz (4 for exact O(T));
* its integrator meets its tolerance: on a loop with a known solution-free check (the
  passive chain), Dormand-Prince agrees with a fine fixed-step RK4 to a few rtol, and
  tightening rtol tightens the agreement;
* the implicit methods integrate the same right-hand side: Radau agrees with Dormand-Prince;
* the adaptive law's rate form is its sampled form without the Euler step;
* a controller's stop is located to STOP_RESOLUTION, not at a stage that lies off the solution;
* what it cannot do is refused in one line.
"""

import dataclasses

import numpy as np
import pytest
from chains import held_chain

from coopmanip.app.build import build_run
from coopmanip.app.scenario import load_scenario
from coopmanip.control.base import ControllerStop, ControlOutput
from coopmanip.errors import InputError
from coopmanip.sim.config import SensorModel, SimulationConfig
from coopmanip.sim.continuous import STOP_RESOLUTION
from coopmanip.sim.runner import simulate


def _run(name, duration, **config):
    scn, text = load_scenario(name)
    rs = build_run(scn, text)
    cfg = dataclasses.replace(rs.config, duration=duration, **config)
    return simulate(
        rs.plant, rs.controllers, rs.q0, rs.v0, cfg, rs.disturbances, rs.trajectory, rs.distribution, text
    ), rs


def _continuous(name, duration, implementation="python", **config):
    kw = dict(control="continuous", control_rate=None, dt=1e-3, log_every=1, implementation=implementation)
    return _run(name, duration, **(kw | config))[0]


def _sampled(name, duration, rate, implementation="compiled"):
    kw = dict(control="sampled", control_rate=rate, dt=1.0 / rate, log_every=int(rate / 1000), scheme="rk4")
    return _run(name, duration, implementation=implementation, **kw)[0]


@pytest.mark.parametrize("name", ["paper-sim-ppc", "paper-sim-adaptive"])
def test_sampled_control_converges_to_continuous_at_first_order(name):
    pytest.importorskip("coopmanip_core")
    T = 0.05
    c = _continuous(name, T)
    assert c.status == "completed", c.events
    errs = {}
    for f in (10_000.0, 40_000.0):
        s = _sampled(name, T, f)
        np.testing.assert_allclose(s.time, c.time, rtol=0, atol=1e-12)
        errs[f] = np.abs(s.object_position - c.object_position).max()
    ratio = errs[10_000.0] / errs[40_000.0]
    assert 2.5 < ratio < 6.0, errs


def _passive(four_ur5, rtol):
    plant, q0, v0, ctrls, dist, _ = held_chain(four_ur5)
    zero = [lambda t, q, dq: np.zeros(len(q)) for _ in ctrls]
    v0 = np.zeros_like(v0)
    cfg = SimulationConfig(0.3, dt=1e-2, control="continuous", rtol=rtol, atol=rtol * 1e-2)
    return simulate(plant, zero, q0, v0, cfg), (plant, zero, q0, v0)


def test_dopri5_meets_its_tolerance_on_the_passive_chain(four_ur5):
    """The chain collapsing under gravity: Dormand-Prince (logging grid 10 ms, so that the
    tolerance and not the grid limits its steps) against RK4 at h = 0.1 ms (RK4's own error
    there ~3e-11 m: 2e-12 m at 0.05 ms, h^4), at two tolerances."""
    coarse, (plant, zero, q0, v0) = _passive(four_ur5, 1e-6)
    fine, _ = _passive(four_ur5, 1e-10)
    ref = simulate(plant, zero, q0, v0, SimulationConfig(0.3, dt=1e-4, log_every=100))
    assert np.array_equal(np.round(ref.time, 12), np.round(fine.time, 12))
    e_coarse = np.abs(coarse.object_position - ref.object_position).max()
    e_fine = np.abs(fine.object_position - ref.object_position).max()
    travel = np.abs(ref.object_position - ref.object_position[0]).max()
    assert travel > 0.05  # the object falls by centimetres: the test has something to measure
    # Per step the estimate keeps the position error near atol + rtol |dq| (2e-8 m at rtol 1e-6,
    # 10 ms steps of ~1 cm); 30 steps sum to 6e-7 m. Measured: 1.1e-7 m, and 4.6e-9 m at 1e-10.
    n = coarse.attrs["continuous_steps"]
    assert e_coarse < n * (1e-8 + 1e-6 * 0.01), (e_coarse, n)
    assert e_fine < e_coarse / 10, (e_fine, e_coarse)
    assert fine.attrs["continuous_steps"] > coarse.attrs["continuous_steps"] >= 30


def test_radau_integrates_the_same_right_hand_side():
    d = _continuous("paper-sim-ppc", 0.01)
    r = _continuous("paper-sim-ppc", 0.01, integrator="radau")
    assert r.status == "completed"
    # both within their rtol = 1e-6 of the solution: positions of ~0.7 m agree to ~1e-6
    assert np.abs(r.object_position - d.object_position).max() < 2e-6
    assert np.abs(r.agents[0].tau_cmd - d.agents[0].tau_cmd).max() < 1e-3 * np.abs(d.agents[0].tau_cmd).max()


def test_adaptive_rate_is_the_sampled_law_without_the_euler_step():
    scn, text = load_scenario("paper-sim-adaptive")
    rs = build_run(scn, text)
    c = rs.controllers[0]
    i = 0
    q, dq = rs.q0[rs.plant.q_slices[i]], rs.v0[rs.plant.v_slices[i]] + 0.01
    c.initialize(0.0, q, dq)
    out = c(0.0, q, dq)
    x = c.law_state()
    rng = np.random.default_rng(3)
    x1 = x + 0.01 * rng.standard_normal(x.size)
    out_rate, xdot = c.rate(0.002, q, dq, x1)
    c.set_law_state(x1)
    out_call = c(0.002, q, dq)  # no pending step after set_law_state: the same estimates
    np.testing.assert_allclose(out_rate.tau, out_call.tau, rtol=0, atol=1e-12)
    pending = np.concatenate(c._pending[1])
    np.testing.assert_allclose(xdot, pending, rtol=0, atol=1e-12)
    assert np.abs(out.tau - out_call.tau).max() > 1e-6  # the perturbed state matters


def test_a_stop_is_located_to_the_stop_resolution(four_ur5):
    plant, q0, v0, ctrls, dist, _ = held_chain(four_ur5)
    t_stop = 0.01234567

    def stopping(inner):
        def f(t, q, dq):
            if t >= t_stop:
                raise ControllerStop(f"scripted stop at t = {t:.9f} s", t, "t", t)
            return inner(t, q, dq)

        return f

    ctrls = [stopping(c) for c in ctrls]
    r = simulate(plant, ctrls, q0, v0, SimulationConfig(0.05, control="continuous"))
    assert r.status == "stopped"
    (e,) = r.events
    assert t_stop <= e.time <= t_stop + 2 * STOP_RESOLUTION
    assert r.time[-1] <= t_stop  # rows only on the grid before the stop


def _config_errors():
    return [
        (dict(backend="mujoco"), "backend"),
        (dict(control_rate=500.0), "control_rate"),
        (dict(sensor=SensorModel(noise_q_std=1e-4)), "sensor"),
        (dict(rtol=0.0), "rtol"),
    ]


@pytest.mark.parametrize(("fields", "named"), _config_errors())
def test_what_continuous_control_cannot_do_is_refused_in_one_line(fields, named):
    with pytest.raises(InputError) as e:
        SimulationConfig(1.0, control="continuous", **fields)
    msg = str(e.value)
    assert "\n" not in msg and named in msg


def test_the_compiled_core_refuses_an_implicit_integrator():
    """Radau / BDF run in the Python implementation only: the decision refuses them, naming the integrator."""
    from coopmanip.sim.compiled import available, decide

    if not available()[0]:
        pytest.skip("the compiled core is not installed")
    with pytest.raises(InputError) as e:
        decide("compiled", [], control="continuous", integrator="radau")
    msg = str(e.value)
    assert "\n" not in msg and 'integrator "radau"' in msg and 'implementation = "python"' in msg
    assert decide(None, [], control="continuous", integrator="radau").implementation == "python"


def test_failure_times_are_stepped_to_exactly(four_ur5):
    from coopmanip.sim.config import AgentFailure

    plant, q0, v0, ctrls, dist, _ = held_chain(four_ur5)
    seen = []

    def watch(inner, i):
        def f(t, q, dq):
            seen.append((i, t))
            return ControlOutput(np.asarray(inner(t, q, dq).tau))

        return f

    ctrls = [watch(c, i) for i, c in enumerate(ctrls)]
    cfg = SimulationConfig(0.02, control="continuous", failures=[AgentFailure(1, 0.0104321)])
    r = simulate(plant, ctrls, q0, v0, cfg)
    assert r.status == "completed"
    (e,) = r.events
    assert e.kind == "agent_failure" and e.time == 0.0104321
    assert max(t for i, t in seen if i == 1) <= 0.0104321
