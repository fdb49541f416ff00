"""The sampled-data estimate of the PPC (coopmanip.app.sampled_data) against the law and against runs.

The linearized gain is held against a finite difference of the agents' actual
commands; the chain inertia against the coupled model; the predicted funnel
exit against compiled runs of ``paper-sim-ppc`` at 1, 4 and 10 kHz.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from coopmanip.app.build import build_run
from coopmanip.app.run import run
from coopmanip.app.sampled_data import chain_inertia, ppc_velocity_gain, sampled_data_estimate
from coopmanip.app.scenario import Scenario, load_scenario
from coopmanip.dynamics.coupled import AgentState, coupled_dynamics
from coopmanip.models.arm import inverse_kinematics, task_jacobian
from coopmanip.models.grasp import grasp_jacobian
from coopmanip.sim.runner import simulate


def _variant(scn: Scenario, rate: float | None = None, duration: float | None = None) -> Scenario:
    """``scn`` sampled at ``rate`` (Hz, integration step = control period) and/or over ``duration`` (s)."""
    upd: dict = {"implementation": "compiled"}
    if rate is not None:
        upd.update(dt=1.0 / rate, control_rate=float(rate))
    if duration is not None:
        upd["duration"] = float(duration)
    return scn.model_copy(update={"simulation": scn.simulation.model_copy(update=upd)})


@pytest.fixture(scope="module")
def ppc():
    scn, text = load_scenario("paper-sim-ppc-1khz")
    rs = build_run(scn, text)
    return rs, sampled_data_estimate(rs)


def test_gain_is_the_finite_difference_of_the_agents_commands(ppc):
    """``d (sum_i J_Oi^T u_i) / d v_O = -K`` at the funnel centre (``v_O = v_r``), with ``K = 4 g_v / rho_v^2``."""
    rs, _ = ppc
    t = 2.0
    X = rs.trajectory.sample(t).X  # the chain on the desired pose at t
    qs = []
    for arm, g, s in zip(rs.arms, rs.grasps, rs.plant.q_slices):
        ik = inverse_kinematics(arm, arm.create_data(), X * g.X_OE, rs.q0[s], tol=1e-12)
        assert ik.success
        qs.append(ik.q)
    ctrls = rs.controllers
    ctrl0 = ctrls[0]
    P = ctrl0.task
    # v_r depends on the pose only: read it from one call, then put the object on it.
    v_r = ctrl0(t, qs[0], np.zeros_like(rs.v0[rs.plant.v_slices[0]])).internals["v_r"]
    R = ctrl0.observe(t, qs[0], np.zeros(rs.arms[0].nv)).est.X_WO.rotation

    J_Os = [P.mat(grasp_jacobian(R @ g.p_EO_O)) for g in rs.grasps]

    def joint_velocities(v_O: np.ndarray) -> list[np.ndarray]:
        """Each arm's ``qdot_i = J_i^-1 J_Oi v_O``: the closed chain moving with object twist ``v_O``."""
        return [
            np.linalg.solve(task_jacobian(a, c.data, q), J_O @ v_O) for a, c, q, J_O in zip(rs.arms, ctrls, qs, J_Os)
        ]

    def wrench(v_O: np.ndarray) -> np.ndarray:
        """``sum_i J_Oi^T u_i``: what the agents' commands apply to the object together (N, N m)."""
        dqs = joint_velocities(v_O)
        return sum(J_O.T @ np.asarray(c(t, q, dq).internals["u"]) for c, q, dq, J_O in zip(ctrls, qs, dqs, J_Os))

    assert np.allclose(ctrl0(t, qs[0], joint_velocities(v_r)[0]).internals["e_v"], 0.0, atol=1e-9)  # at the centre
    _, rho_v = ctrl0.rho(t)
    fd = np.empty((P.dim, P.dim))
    for j in range(P.dim):
        h = 1e-5 * rho_v[j]  # xi_v = 1e-5: the cubic term of the law (~xi^2 relative) is far below the tolerance
        dv = np.zeros(P.dim)
        dv[j] = h
        fd[:, j] = (wrench(v_r + dv) - wrench(v_r - dv)) / (2 * h)
    K = ppc_velocity_gain(ctrls, t, R)
    # Erhart-Hirche shares add up to the identity (G^T G_M^+ = I): K is diagonal.
    assert np.allclose(K, np.diag(4.0 * ctrl0.gains.g_v / rho_v**2), rtol=1e-12, atol=1e-9)
    # 1e-6 relative: central differences of a smooth law (O(h^2) and round-off ~1e-16 |f| / h).
    assert np.allclose(-fd, K, rtol=0.0, atol=1e-6 * np.abs(K).max())


def test_chain_inertia_is_the_coupled_models(ppc):
    """``M_O + sum_i J_Oi^T Lambda_i J_Oi`` equals dynamics.coupled's ``M~`` (square arms: same formula, 1e-9)."""
    rs, _ = ppc
    qs = [rs.q0[s] for s in rs.plant.q_slices]
    datas = [a.create_data() for a in rs.arms]
    cd = coupled_dynamics(
        [AgentState(a, d, g, q, np.zeros(a.nv)) for a, d, g, q in zip(rs.arms, datas, rs.grasps, qs)], rs.obj_true
    )
    R = cd.X_WO.rotation
    M = chain_inertia(rs.arms, datas, qs, [R @ g.p_EO_O for g in rs.grasps], rs.obj_true, R)
    assert np.allclose(M, cd.M, rtol=1e-9, atol=1e-9 * np.abs(cd.M).max())


def test_minimum_rate_is_consistent(ppc):
    """At the minimum rate the largest margin is 2; 2 % above it is never crossed, 2 % below it is."""
    rs, est = ppc
    f = est.min_control_rate
    at = sampled_data_estimate(rs, control_rate=f)
    assert at is not None
    assert at.max_margin == pytest.approx(2.0, rel=1e-9)
    assert max(at.margins) <= 2.0 * (1 + 1e-9)
    above = sampled_data_estimate(rs, control_rate=1.02 * f)
    below = sampled_data_estimate(rs, control_rate=0.98 * f)
    assert above is not None and below is not None
    assert above.predicted_exit is None and below.predicted_exit is not None
    # The refined maximum is the maximum: a grid twice as fine finds nothing larger (1e-4 relative).
    fine = sampled_data_estimate(rs, n_samples=399, control_rate=f)
    assert fine is not None and max(fine.margins) <= 2.0 * (1 + 1e-4)


def test_not_for_other_controllers():
    scn, text = load_scenario("paper-sim-adaptive")
    assert sampled_data_estimate(build_run(_variant(scn, duration=0.5), text)) is None


def test_check_warns_metrics_record_it_and_the_1khz_run_exits_as_predicted(tmp_path):
    """The whole pipeline at the scenario's 1 kHz: check's warning names the axis, the predicted exit and
    the minimum rate; metrics.json holds the estimate; the run stops within 10 % of the prediction."""
    scn, text = load_scenario("paper-sim-ppc-1khz")
    out = run(_variant(scn, duration=4.5), tmp_path / "out", text=text, figures=False)
    line = next(w for w in out.warnings if w.startswith("sampled-data PPC"))
    sd = json.loads((tmp_path / "out" / "metrics.json").read_text())["sampled_data"]
    assert sd["control_rate_hz"] == 1000.0 and sd["below_minimum"] and sd["exit_axis"] == "pitch"
    assert {a["axis"] for a in sd["axes"]} == {"x", "y", "z", "roll", "pitch", "yaw"}
    pred = sd["predicted_exit_s"]
    assert "pitch" in line and f"{pred:.2f} s" in line and f"{sd['min_control_rate_hz']:.4g} Hz" in line
    (stop,) = out.stops
    assert stop.quantity == "e_v[pitch]"
    # 10 %: the tolerance; the crossing of 2 (a necessary condition) comes first.
    assert abs(stop.time - pred) <= 0.10 * stop.time and pred <= stop.time


def test_short_run_has_no_crossing():
    """The estimate covers the run's duration only: 0.5 s at 1 kHz stays below 2."""
    scn, text = load_scenario("paper-sim-ppc-1khz")
    est = sampled_data_estimate(build_run(_variant(scn, duration=0.5), text), n_samples=20)
    assert est is not None and est.predicted_exit is None and not est.below_minimum
    assert est.to_dict()["predicted_exit_s"] is None and est.max_margin < 2.0


@pytest.mark.slow
@pytest.mark.parametrize("rate", [4000.0, 10000.0])
def test_predicted_exit_within_10_percent_of_the_run(ppc, rate):
    """``T lambda_max(M~^-1 K)`` first reaching 2 predicts the simulated funnel exit to 10 % (1 kHz: above).

    Each compiled run lasts 15 % past the prediction. It is a necessary condition
    at the funnel centre: the exit follows the crossing once the period-2
    oscillation has grown, so the prediction is also no later than the exit.
    """
    rs0, _ = ppc
    scn = rs0.scenario
    pred = sampled_data_estimate(build_run(_variant(scn, rate), rs0.text), control_rate=rate)
    assert pred is not None and pred.predicted_exit is not None and pred.exit_axis == "pitch"
    rs = build_run(_variant(scn, rate, 1.15 * pred.predicted_exit), rs0.text)
    res = simulate(rs.plant, rs.controllers, rs.q0, rs.v0, rs.config, rs.disturbances, rs.trajectory, rs.distribution)
    stop = next(e for e in res.events if e.kind == "controller_stop")
    assert stop.quantity == "e_v[pitch]"
    assert abs(stop.time - pred.predicted_exit) <= 0.10 * stop.time
    assert pred.predicted_exit <= stop.time
