"""The control-rate study's figure (coopmanip.viz.rate_study), from a synthetic study dict."""

from __future__ import annotations

import numpy as np

from coopmanip.viz.rate_study import CAPTION, make_rate_study_figure, rate_study_figure

RATES = np.geomspace(500.0, 50000.0, 20)
F_MIN = 17600.0


def study() -> dict:
    pts = [(1000.0, 3.92, 3.75), (4000.0, 5.99, 5.90), (10000.0, 8.41, 8.32), (40000.0, None, None)]
    return {
        "duration_s": 40.0,
        "min_control_rate_hz": F_MIN,
        "points": [{"rate_hz": f, "simulated_exit_s": s, "predicted_exit_s": p, "duration_s": 40.0} for f, s, p in pts],
        "curve": [{"rate_hz": float(f), "predicted_exit_s": None if f > F_MIN else 3.0 + f / 2000.0} for f in RATES],
    }


def _line(ax, gid):
    return next(ln for ln in ax.get_lines() if ln.get_gid() == gid)


def test_figure_has_the_points_the_curve_and_the_minimum_rate():
    fig = make_rate_study_figure(study())
    (ax,) = fig.axes
    assert ax.get_xscale() == "log"
    assert "(Hz)" in ax.get_xlabel() and "(s)" in ax.get_ylabel()
    sim = _line(ax, "simulated")
    assert list(sim.get_xdata()) == [1000.0, 4000.0, 10000.0] and list(sim.get_ydata()) == [3.92, 5.99, 8.41]
    no_exit = _line(ax, "no_exit")  # the full-duration run, drawn at its duration
    assert list(no_exit.get_xdata()) == [40000.0] and list(no_exit.get_ydata()) == [40.0]
    assert any(t.get_text() == "no exit" for t in ax.texts)
    curve = _line(ax, "predicted")
    # The curve's rates below the minimum rate and the simulated rates' own predictions.
    assert len(curve.get_xdata()) == int((RATES <= F_MIN).sum()) + 3
    assert "K T / I = 2" in curve.get_label()
    assert list(_line(ax, "min_rate").get_xdata()) == [F_MIN, F_MIN]
    assert any("K T / I reaches 2" in t.get_text().replace("\n", " ") for t in fig.texts)
    assert "K T / I reaches 2" in CAPTION


def test_figure_is_written(tmp_path):
    files = rate_study_figure(study(), tmp_path)
    assert [f.name for f in files] == ["rate_study_exit_vs_rate.png", "rate_study_exit_vs_rate.pdf"]
    assert all(f.stat().st_size > 1000 for f in files)
