"""The claims table of report.html: per claim the paper statement, our number, the control model,
the verdict and links to the figures that show it, with captions naming the paper's figures; and
the control-rate study's table. The claims' evaluation is replaced by fixed claims (the real ones
need full runs: ``tests/cli/test_commands.py`` runs ``reproduce`` end to end)."""

from __future__ import annotations

import re
from pathlib import Path
from types import SimpleNamespace

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from coopmanip.app import claims as claims_mod
from coopmanip.app.claims import _CLAIM_FIGURES, PAPER_FIGURES, control_model, evaluate_claims, figure_captions
from coopmanip.app.rate_study import RatePrediction, RateRun, assemble_study
from coopmanip.viz.report import Claim, write_report

STATEMENTS = [
    "Adaptive: the pose errors converge (simulation)",
    "PPC: pose and velocity errors stay inside their funnels (simulation)",
    "Earlier PPC: better transient (smaller pose error)",
    "PPC is ill-posed when the pitch reaches pi/2, the adaptive law is not",
]


def _png(path: Path) -> Path:
    fig = Figure(figsize=(2, 1))
    FigureCanvasAgg(fig)
    fig.savefig(path, format="png")
    return path


def _figures(tmp_path: Path) -> dict[str, list[Path]]:
    names = {n for ns in _CLAIM_FIGURES.values() for n in ns} | set(PAPER_FIGURES)
    return {"all": [_png(tmp_path / n) for n in sorted(names)]}


def _result(period: float, **attrs) -> SimpleNamespace:
    return SimpleNamespace(attrs={"control_period_s": period, **attrs})


def test_control_model_from_the_runs_attributes():
    assert control_model(_result(1e-3)) == "sampled, ZOH at 1 kHz"
    assert control_model(_result(5e-4)) == "sampled, ZOH at 2 kHz"
    assert control_model(_result(1 / 120)) == "sampled, ZOH at 120 Hz"
    assert control_model(_result(1e-3, control="continuous")) == "continuous"


def test_claims_table_has_every_column_and_a_link_per_figure(tmp_path, monkeypatch):
    monkeypatch.setattr(claims_mod, "_evaluate", lambda r, m: [Claim(s, "0.5", True) for s in STATEMENTS])
    results = {
        "paper-sim-adaptive": _result(1e-3),
        "paper-sim-ppc": _result(1e-3),
        "paper-sim-ppc-earlier": _result(5e-4),
    }
    figures = _figures(tmp_path)
    cs = evaluate_claims(results, {}, figures)  # type: ignore[arg-type]
    by = {c.claim: c for c in cs}
    assert by[STATEMENTS[0]].control_model == "paper-sim-adaptive: sampled, ZOH at 1 kHz"
    assert by[STATEMENTS[2]].control_model == (
        "paper-sim-ppc-earlier: sampled, ZOH at 2 kHz; paper-sim-ppc: sampled, ZOH at 1 kHz"
    )
    assert by[STATEMENTS[3]].control_model.startswith("PPC: check only")
    assert [p.name for p in by[STATEMENTS[1]].figures] == list(_CLAIM_FIGURES[STATEMENTS[1]])
    assert "rate_study_exit_vs_rate.png" in [p.name for p in by[STATEMENTS[1]].figures]
    assert by[STATEMENTS[3]].figures == []  # a check, no figure

    pred = RatePrediction(40.0, {1000.0: 3.75}, ((1000.0, 3.75),), 17553.0, "pitch")
    study = assemble_study([RateRun(1000.0, "stopped", 3.92, "e_v[pitch]", 3.92, 40.0, 3.0)], pred)
    html = write_report(
        tmp_path / "report.html",
        "t",
        cs,
        figures=figures,
        captions=figure_captions(figures),
        tables={"Control-rate study": study.table()},
    ).read_text()
    assert (
        "<th>#</th><th>Paper statement</th><th>Our number</th><th>Control model</th>"
        "<th>Verdict</th><th>Note</th><th>Figures</th>" in html
    )
    for n, c in enumerate(cs, 1):
        row = re.search(rf'<tr id="claim-{n}">(.*?)</tr>', html, re.S).group(1)
        cells = re.findall(r"<td[^>]*>(.*?)</td>", row, re.S)
        assert len(cells) == 7 and cells[3] == c.control_model
        links = re.findall(r'<a href="#(fig-\d+)">([^<]+)</a>', cells[6])
        assert [name for _, name in links] == [p.name for p in c.figures]
        for anchor, _ in links:  # every link lands on an embedded figure
            assert re.search(rf'<figure id="{anchor}"><img src="data:image/png;base64,', html)
    # Captions name the paper figure each of ours regenerates.
    assert "paper-sim-ppc_velocity_errors.png: regenerates the paper&#x27;s Fig. ppc_velocity_errors" in html
    assert "earlier_tau_first_ms_earlier_torques.png: regenerates the paper&#x27;s Fig. ppc_tau_comp" in html
    assert "rate_study_exit_vs_rate.png: Funnel exit of paper-sim-ppc against control rate" in html
    assert "No paper figure" in html
    # The study's table.
    assert "<h2>Control-rate study</h2>" in html
    assert "<th>rate Hz</th><th>predicted exit s</th><th>simulated exit s</th>" in html
    assert "<td>1000</td><td>3.750</td><td>3.920</td>" in html


def test_ppc_claims_of_a_run_without_funnel_ratios_say_so_and_do_not_hold():
    """A null funnel ratio (a run that measured none) reads "n/a" and counts as outside."""
    from coopmanip.app.claims import _experiment_ppc_claim, _ppc_claims

    m = {
        "status": "completed",
        "funnel_ratio_max": None,
        "velocity_funnel_ratio_max": 0.5,
        "sim_time_s": 2.0,
        "torque_ratio_max": 0.5,
        "events": [],
    }
    funnels = _ppc_claims(m, " (simulation)", "continuous")[0]
    assert funnels.holds is False and "pose n/a, velocity 0.5 " in funnels.measured
    exp = _experiment_ppc_claim(m)
    assert exp.holds is False and "pose n/a" in exp.measured


def _ppc_metrics(status: str, t: float, torque: float, velocity: float) -> dict:
    return {
        "status": status,
        "funnel_ratio_max": 0.916,
        "velocity_funnel_ratio_max": velocity,
        "sim_time_s": t,
        "torque_ratio_max": torque,
        "events": [],
    }


def test_a_verdict_says_why_from_the_numbers_it_was_decided_on():
    """The 1 kHz run stopped at 3.92 s with a torque ratio of 0.941: the torque claim does not hold
    because the run stopped, and its note says so (and that 0.941 is within the limit); the
    continuous run completed its 40 s: no word of stopping. A ratio above 1 is named as the reason."""
    from coopmanip.app.claims import _ppc_claims

    funnels, torques = _ppc_claims(_ppc_metrics("stopped", 3.92, 0.941, 1.44), " (sampled)", "sampled")
    assert torques.holds is False
    assert torques.note.startswith("the run stopped at 3.92 s: not shown over the whole run; ")
    assert "max |tau_cmd| / 150 N m 0.941 <= 1" in torques.note
    assert funnels.holds is False and "max |e|/rho velocity 1.44 >= 1: a funnel was left" in funnels.note
    funnels, torques = _ppc_claims(_ppc_metrics("completed", 40.0, 0.94, 0.958), " (simulation)", "continuous")
    assert funnels.holds is True and torques.holds is True
    for c in (funnels, torques):
        assert c.note.startswith("the run completed its 40 s") and "stopped" not in c.note and ">" not in c.note
    (_, over) = _ppc_claims(_ppc_metrics("completed", 40.0, 1.24, 0.958), "", "continuous")
    assert over.holds is False and over.note.startswith("max |tau_cmd| / 150 N m 1.24 > 1")


def test_the_internal_forces_criterion_is_not_circular(rng):
    """The claim's criterion, G_M^+ = W G (G^T W G)^-1: the paper's Erhart-Hirche distribution meets
    it to round-off for random grasps and orientations, while Moore-Penrose, another right inverse
    of G^T (so (I - G_M^+ G^T) G_M^+ = 0 too), misses it by O(1) when the weights differ."""
    import numpy as np

    from coopmanip.app.claims import _weighted_pseudo_inverse
    from coopmanip.conventions import matrix_from_rpy
    from coopmanip.models.grasp import LoadDistribution, distribution_matrix, grasp_matrix

    P = rng.normal(scale=0.2, size=(4, 3))
    P -= P.mean(0)  # the centroid condition with m* = 1
    for _ in range(5):
        R = matrix_from_rpy(rng.uniform(-3, 3, 3))
        G = grasp_matrix([R @ p for p in P])
        eh = LoadDistribution.create([1.0] * 4, [0.6, 0.4, 0.75, 0.25], list(P), "erhart_hirche")
        mp = LoadDistribution.create([1.0] * 4, [0.6, 0.4, 0.75, 0.25], list(P), "moore_penrose")
        ref = _weighted_pseudo_inverse(eh, R, G)
        assert np.abs(G.T @ distribution_matrix(mp, R, list(P)) - np.eye(6)).max() < 1e-12  # a right inverse
        assert np.abs(distribution_matrix(eh, R, list(P)) - ref).max() / np.abs(ref).max() < 1e-12
        assert np.abs(distribution_matrix(mp, R, list(P)) - ref).max() / np.abs(ref).max() > 1e-2
