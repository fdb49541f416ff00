"""Figures show what happened: stop and failure markers, every agent, unique panel labels, no offset
tick labels, zoom insets over no data. Synthetic results, figures built in memory (nothing saved)."""

import re

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import ScalarFormatter
from synthetic_results import FAIL_T, STOP_T, make_result

from coopmanip import viz
from coopmanip.viz.markers import is_time_axes

_NOT_DATA = ("stop", "failure", "event", "torque_limit", "joint_limit")


def all_figures(kind: str, **kw) -> dict:
    r = make_result(kind, **kw)
    figs = {f"generic_{n}": f for n, f in viz.make_generic_figures(r).items()}
    if kind == "adaptive":
        figs |= {f"adaptive_{n}": f for n, f in viz.make_adaptive_figures(r).items()}
        figs |= {f"exp_{n}": f for n, f in viz.make_experiment_figures(r, "adaptive").items()}
    else:
        figs |= {f"ppc_{n}": f for n, f in viz.make_ppc_figures(r).items()}
        figs |= {f"exp_{n}": f for n, f in viz.make_experiment_figures(r, "ppc").items()}
    return figs


@pytest.fixture(scope="module", params=["adaptive", "ppc"])
def figures(request):
    return all_figures(request.param)


def time_axes(fig):
    return [ax for ax in fig.axes if is_time_axes(ax)]


def test_every_time_axes_marks_the_stop_and_the_failure(figures):
    for name, fig in figures.items():
        axes = time_axes(fig)
        assert axes, name
        for ax in axes:
            for gid, t in (("stop", STOP_T), ("failure", FAIL_T)):
                (ln,) = [ln for ln in ax.get_lines() if ln.get_gid() == gid]
                np.testing.assert_array_equal(ln.get_xdata(), [t, t])
                assert ax.get_xlim()[0] <= t <= ax.get_xlim()[1], (name, gid)
            texts = [t.get_text() for t in ax.texts if t.get_gid() == "event_label"]
            assert any(s.startswith("stop: agent 0 (") for s in texts), (name, texts)
            assert any("agent 1 fails (release)" in s for s in texts), (name, texts)


def test_a_completed_run_has_no_markers():
    r = make_result("ppc", stopped=False)
    for fig in viz.make_generic_figures(r).values():
        for ax in fig.axes:
            assert not [ln for ln in ax.get_lines() if ln.get_gid() in ("stop", "failure", "event")]


def test_every_agent_has_a_line(figures):
    for name, fig in figures.items():
        if name.endswith("_pose"):  # the object's pose: no agent in it
            continue
        gids = {ln.get_gid() for ax in fig.axes for ln in ax.get_lines()}
        assert {"agent0", "agent1", "agent2"} <= gids, (name, gids)


def test_panel_labels_are_unique(figures):
    for name, fig in figures.items():
        labels = [m.group(0) for ax in fig.axes if (m := re.match(r"\([a-z]\)", ax.get_title()))]
        assert len(labels) == len(set(labels)), (name, labels)
    # The adaptive error figure is labelled (a) to (d).
    r = make_result("adaptive")
    fig = viz.make_adaptive_figures(r)["errors"]
    assert [ax.get_title()[:3] for ax in fig.axes if ax.get_gid() != "zoom_inset"] == ["(a)", "(b)", "(c)", "(d)"]


def test_no_axis_may_use_an_offset(figures):
    # Structural (no drawing, which takes ~1 s a figure): every linear axis, insets included, has offsets off.
    for name, fig in figures.items():
        for ax in fig.axes:
            for axis in (ax.xaxis, ax.yaxis):
                fmt = axis.get_major_formatter()
                if isinstance(fmt, ScalarFormatter):
                    assert fmt.get_useOffset() is False, (name, ax.get_title())


def test_the_scalar_quaternion_panel_would_need_an_offset_and_has_none():
    # e_phi within 1e-6 of 1: matplotlib's default would label the axis "1e-6 + 9.99999e-1".
    fig = viz.make_adaptive_figures(make_result("adaptive"))["errors"]
    fig.canvas.draw()
    ax = fig.axes[1]
    assert ax.get_title().startswith("(b) quaternion error")
    lo, hi = ax.get_ylim()
    assert 1 - 1e-5 < lo < hi < 1 + 1e-5
    assert ax.yaxis.get_major_formatter().offset == 0
    assert "+" not in ax.yaxis.get_offset_text().get_text()
    # The control: the same line on a default axes does get an offset.
    plain = Figure()
    FigureCanvasAgg(plain)
    pax = plain.subplots()
    pax.plot(*ax.get_lines()[0].get_data())
    plain.canvas.draw()
    assert pax.yaxis.get_major_formatter().offset != 0


def _data_in(ax, bbox) -> int:
    """Drawn data vertices of ``ax`` (display coordinates) strictly inside ``bbox``."""
    pts = [np.column_stack((ln.get_xdata(), ln.get_ydata())) for ln in ax.get_lines() if ln.get_gid() not in _NOT_DATA]
    pts += [p.vertices for c in ax.collections for p in c.get_paths()]
    P = np.concatenate([np.asarray(p, float).reshape(-1, 2) for p in pts])
    D = ax.transData.transform(P[np.isfinite(P).all(axis=1)])
    return int(((D[:, 0] > bbox.x0) & (D[:, 0] < bbox.x1) & (D[:, 1] > bbox.y0) & (D[:, 1] < bbox.y1)).sum())


@pytest.mark.parametrize("fill", [False, True])
def test_zoom_insets_cover_no_data(fill):
    r = make_result("adaptive")
    if fill:  # data everywhere: no free corner, the y range must make room
        rng = np.random.default_rng(1)
        for a in r.agents:
            a.controller["e_p"] = rng.uniform(-1, 1, size=a.controller["e_p"].shape)
    figs = {
        "errors": viz.make_adaptive_figures(r)["errors"],
        "pose": viz.make_ppc_figures(make_result("ppc"))["pose_errors"],
    }
    n = 0
    for name, fig in figs.items():
        fig.canvas.draw()
        for ax in fig.axes:
            for ins in [a for a in ax.child_axes if a.get_gid() == "zoom_inset"]:
                assert _data_in(ax, ins.get_window_extent()) == 0, (name, ax.get_title())
                n += 1
    assert n == 4 + 3  # four adaptive error panels, three PPC pose error panels
