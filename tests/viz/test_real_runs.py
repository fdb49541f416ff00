"""Short real runs of the planar experiment (0.5 s of the Python loop, about 1 s each; 0.1 s of both
loops): the steady metrics, the stop and failure markers, joint names and limits in the result."""

import numpy as np
import pytest

from coopmanip import viz
from coopmanip.app.run import run
from coopmanip.app.scenario import load_scenario
from coopmanip.app.specs import FailureSpec
from coopmanip.io.results import SimulationResult
from coopmanip.viz.markers import is_time_axes


def short(name: str, out, duration: float, implementation: str = "python", **simulation):
    """``name`` run for ``duration`` s into ``out`` (no figures), keeping the result."""
    scn, text = load_scenario(name)
    sim = scn.simulation.model_copy(update={"duration": duration, "implementation": implementation, **simulation})
    return run(scn.model_copy(update={"simulation": sim}), out, text=text, figures=False, keep_result=True)


@pytest.fixture(scope="module")
def stopped(tmp_path_factory):
    # paper-exp-ppc leaves its velocity funnel at 0.225 s (agent 0, e_v[z]): a run stopped early.
    return short("paper-exp-ppc", tmp_path_factory.mktemp("ppc") / "out", 0.5)


@pytest.fixture(scope="module")
def completed(tmp_path_factory):
    return short("paper-exp-adaptive", tmp_path_factory.mktemp("ad") / "out", 0.5)


def test_steady_metrics_are_null_with_the_reason_for_a_run_stopped_early(stopped):
    m = stopped.metrics
    assert m["status"] == "stopped"
    assert m["steady_position_error_m"] is None and m["steady_orientation_error_rad"] is None
    assert m["steady_window_s"] is None
    assert m["steady_reason"] == "run stopped at 0.225 s, before the steady window (last 0.05 s, from 0.45 s) began"
    assert m["max_position_error_m"] > 0  # the other metrics are still there


def test_steady_metrics_of_a_completed_run_are_over_its_window(completed):
    m, r = completed.metrics, completed.result
    assert m["status"] == "completed" and m["steady_reason"] is None
    assert m["steady_window_s"] == pytest.approx([0.45, 0.5])
    tail = r.time >= 0.45
    err = np.linalg.norm(r.object_position - r.desired_position, axis=1)
    assert m["steady_position_error_m"] == pytest.approx(float(err[tail].max()), rel=1e-12)
    assert isinstance(m["steady_orientation_error_rad"], float)


def test_the_stopped_runs_figures_mark_the_stop(stopped):
    r = stopped.result
    (stop,) = [e for e in r.events if e.kind == "controller_stop"]
    figs = {**viz.make_experiment_figures(r, "ppc"), **viz.make_state_figures(r)}
    assert set(figs) == {"errors", "torques", "pose", "internal_wrench", "joints"}
    for name, fig in figs.items():
        axes = [ax for ax in fig.axes if is_time_axes(ax)]
        assert axes, name
        for ax in axes:
            (ln,) = [ln for ln in ax.get_lines() if ln.get_gid() == "stop"]
            np.testing.assert_array_equal(ln.get_xdata(), [stop.time, stop.time])
            assert ax.get_xlim()[1] >= stop.time


def test_joints_against_their_urdf_limits_with_1_based_names(stopped, tmp_path):
    r = SimulationResult.load(stopped.result.save(tmp_path / "r.h5"))  # the attributes survive the file
    a = r.agents[0]
    assert a.attrs["joint_names"] == "joint1,joint2,joint3"
    lo, hi = np.asarray(a.attrs["position_lower"]), np.asarray(a.attrs["position_upper"])
    assert lo.shape == hi.shape == (3,) and np.all(hi > lo)
    assert r.attrs["duration_s"] == 0.5
    fig = viz.make_joint_figure(r)
    ax = fig.axes[0]
    lines = [ln for ln in ax.get_lines() if ln.get_gid() == "agent0"]
    assert [ln.get_label() for ln in lines] == ["1: joint1", "2: joint2", "3: joint3"]
    np.testing.assert_allclose(lines[1].get_ydata(), (a.q[:, 1] - lo[1]) / (hi[1] - lo[1]))
    assert sorted({float(y) for ln in ax.get_lines() if ln.get_gid() == "joint_limit" for y in ln.get_ydata()}) == [
        0.0,
        1.0,
    ]


def test_internal_wrench_figure_draws_the_results_internal_wrench(stopped):
    r = stopped.result
    fig = viz.make_internal_wrench_figure(r)
    axs = np.asarray(fig.axes).reshape(2, r.n_agents)
    for i in range(r.n_agents):
        for row, unit in ((0, "[N]"), (1, "[N m]")):
            ax = axs[row, i]
            assert ax.get_ylabel().endswith(unit) and f"agent {i}" in ax.get_title()
            lines = [ln for ln in ax.get_lines() if ln.get_gid() == f"agent{i}"]
            # the planar task's components only: forces along x and z, the moment about y
            assert [ln.get_label()[-3] for ln in lines] == (["x", "z"] if row == 0 else ["y"])
            for ln in lines:
                c = "xyz".index(ln.get_label()[-3])
                np.testing.assert_array_equal(ln.get_ydata(), r.internal_wrench[:, 6 * i + 3 * row + c])


def test_an_agent_failure_is_marked_on_every_time_plot(tmp_path):
    fail = FailureSpec(agent=1, time=0.1, mode="release")
    out = short("paper-exp-adaptive", tmp_path / "o", 0.3, failures=[fail])
    r = out.result
    (ev,) = r.events_of("agent_failure")
    assert out.metrics["status"] == "completed" and out.metrics["steady_position_error_m"] is not None
    figs = {**viz.make_experiment_figures(r, "adaptive"), **viz.make_state_figures(r)}
    for name, fig in figs.items():
        for ax in [ax for ax in fig.axes if is_time_axes(ax)]:
            (ln,) = [ln for ln in ax.get_lines() if ln.get_gid() == "failure"]
            np.testing.assert_array_equal(ln.get_xdata(), [ev.time, ev.time])
            assert any("agent 1 fails (release)" in t.get_text() for t in ax.texts), name


def test_both_implementations_record_the_same_joint_attributes(tmp_path):
    py = short("paper-exp-adaptive", tmp_path / "py", 0.1).result
    co = short("paper-exp-adaptive", tmp_path / "co", 0.1, implementation="compiled").result
    assert (py.attrs["implementation"], co.attrs["implementation"]) == ("python", "compiled")
    assert py.attrs["duration_s"] == co.attrs["duration_s"] == 0.1
    for a, b in zip(py.agents, co.agents):
        assert a.attrs["joint_names"] == b.attrs["joint_names"]
        for key in ("position_lower", "position_upper"):
            np.testing.assert_array_equal(a.attrs[key], b.attrs[key])
