"""Run metrics (coopmanip.app.metrics) of a run that left a funnel."""

import dataclasses

import numpy as np

from coopmanip.app.build import build_run
from coopmanip.app.metrics import compute_metrics
from coopmanip.app.scenario import load_scenario
from coopmanip.sim.runner import simulate


def test_a_run_that_left_a_funnel_reports_the_exit_ratio():
    """The printed experiment PPC leaves a funnel within 0.3 s. The control call that found the
    exit is not in the per-call statistics (it returned no torque), so without the stop event the
    largest ratio would read as a kept funnel (< 1); the metric is the exit's ratio, >= 1."""
    scn, text = load_scenario("paper-exp-ppc")
    rs = build_run(scn, text)
    cfg = dataclasses.replace(rs.config, duration=0.5)
    r = simulate(rs.plant, rs.controllers, rs.q0, rs.v0, cfg, rs.disturbances, rs.trajectory, rs.distribution)
    assert r.status == "stopped"
    (stop,) = [e for e in r.events if e.kind == "controller_stop"]
    key = {"e_s": "funnel_ratio_max", "e_v": "velocity_funnel_ratio_max"}[stop.quantity.split("[")[0]]
    attr = {
        "funnel_ratio_max": "control_funnel_ratio_max",
        "velocity_funnel_ratio_max": "control_velocity_funnel_ratio_max",
    }
    before = max(float(a.attrs[attr[key]]) for a in r.agents if np.isfinite(a.attrs[attr[key]]))
    m = compute_metrics(r, scn.name, "ppc")
    assert before < 1.0 <= stop.value  # the statistics alone say "kept"
    assert m[key] == stop.value
