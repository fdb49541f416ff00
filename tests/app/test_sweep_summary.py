"""The sweep summary (``DIR/summary.html``): the success criteria and their Wilson intervals, the
levels of the parameters (values, quantile bins, text), the ``[summary]`` table, and the page as
headless Chromium shows it after a tiny real sweep."""

import json
import math
import re

import numpy as np
import pandas as pd
import pytest
from matplotlib.image import imread
from scipy.stats import binomtest, norm

from coopmanip.app.sweep import SummarySpec, SweepSpec, load_sweep, read_runs, sweep, write_row
from coopmanip.app.sweep_summary import level_labels, summarize, wilson, write_summary
from coopmanip.errors import InputError


def _spec(parameters, mode="grid", **summary) -> SweepSpec:
    return SweepSpec(
        name="t",
        scenario="paper-exp-ppc",
        mode=mode,
        samples=20,
        parameters=parameters,
        summary=SummarySpec(**summary),
    )


# --- Wilson intervals ------------------------------------------------------------------------


@pytest.mark.parametrize("k,n", [(0, 1), (1, 1), (0, 12), (1, 12), (7, 12), (12, 12), (37, 100)])
@pytest.mark.parametrize("confidence", [0.9, 0.95])
def test_wilson_interval_is_scipys_and_contains_the_rate(k, n, confidence):
    r = wilson(k, n, confidence)
    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    assert (r.low, r.high) == (ci.low, ci.high)
    assert r.low <= k / n <= r.high and r.rate == k / n
    # The score interval's closed form: centre (k + z^2/2) / (n + z^2), half-width
    # z / (n + z^2) * sqrt(k (n - k) / n + z^2 / 4).
    z = norm.ppf(0.5 + confidence / 2)
    c, h = (k + z * z / 2) / (n + z * z), z / (n + z * z) * math.sqrt(k * (n - k) / n + z * z / 4)
    assert r.low == pytest.approx(max(0.0, c - h), abs=1e-12) and r.high == pytest.approx(min(1.0, c + h), abs=1e-12)


def test_wilson_of_no_run_is_nan_and_12_of_12_is_n_over_n_plus_z2():
    assert math.isnan(wilson(0, 0).rate) and math.isnan(wilson(0, 0).low)
    z2 = norm.ppf(0.975) ** 2
    assert wilson(12, 12).low == pytest.approx(12 / (12 + z2), rel=1e-12)  # 0.7575: the page's "75.8 %"


# --- the criteria on a hand-made table -------------------------------------------------------

NAN = float("nan")
# run: status, funnel ratio, velocity funnel ratio, clipped calls, torque ratio, steady pos [m] / ori [rad]
ROWS = [
    (0, "completed", 0.5, 0.6, 0, 0.9, 0.001, 0.01),  # passes everything
    (1, "completed", 1.2, 0.6, 3, 1.0, 0.004, 0.02),  # left a funnel (clipped); torque exactly at the limit passes
    (2, "completed", 0.5, 0.99, 0, 1.5, 0.006, 0.02),  # torque over; steady position 6 mm > 5 mm
    (3, "stopped", 0.8, 0.9, 0, 0.5, NAN, NAN),  # stopped: no steady error, funnels not kept
    (4, "diverged", NAN, NAN, 0, NAN, NAN, NAN),  # nothing measured: fails all
    (5, "error", NAN, NAN, NAN, NAN, NAN, NAN),  # not simulated: not in the denominators
    (6, "completed", 0.7, 0.7, 0, 0.8, 0.002, 0.06),  # steady orientation 0.06 rad > 0.05
]
COLS = [
    "run",
    "status",
    "funnel_ratio_max",
    "velocity_funnel_ratio_max",
    "clipped_calls",
    "torque_ratio_max",
    "steady_position_error_m",
    "steady_orientation_error_rad",
]


def _table(rows=ROWS, cols=COLS, **params) -> pd.DataFrame:
    t = pd.DataFrame(rows, columns=cols)
    t["error"] = [
        "invalid scenario: object.mass: must be a positive number of kg" if s == "error" else "" for s in t["status"]
    ]
    for k, v in params.items():
        t[k] = v
    return t


def _rates(sm) -> dict[str, tuple[int, int] | None]:
    return {c.key: None if c.rate is None else (c.rate.k, c.rate.n) for c in sm.criteria}


def test_success_counts_on_a_known_table():
    from coopmanip.app.sweep import ParameterSpec

    spec = _spec([ParameterSpec(path="controller.g_v", values=[1.0])])
    t = _table(**{"param:controller.g_v": 1.0})
    sm = summarize(t, spec)
    assert _rates(sm) == {"completed": (4, 6), "funnels": (3, 6), "torques": (4, 6), "steady": (2, 6), "all": (1, 6)}
    assert list(sm.passed.index[sm.passed["all"]]) == [0]
    assert sm.statuses == {"completed": 4, "diverged": 1, "error": 1, "stopped": 1}
    assert sm.n_simulated == 6 and sm.n_errors == 1
    assert sm.errors.to_dict("records") == [{"run": 5, "controller.g_v": "1", "error": t.loc[5, "error"]}]
    # Each rate's interval is SciPy's at the spec's confidence.
    funnels = next(c for c in sm.criteria if c.key == "funnels").rate
    ci = binomtest(3, 6).proportion_ci(confidence_level=0.95, method="wilson")
    assert (funnels.low, funnels.high) == (ci.low, ci.high)
    # A parameter with one value: one level holding every simulated run.
    (p,) = sm.parameters
    assert list(p.success.query("criterion == 'steady'")[["level", "k", "n"]].itertuples(index=False)) == [("1", 2, 6)]


def test_thresholds_come_from_the_summary_table():
    from coopmanip.app.sweep import ParameterSpec

    params = [ParameterSpec(path="controller.g_v", values=[1.0])]
    t = _table(**{"param:controller.g_v": 1.0})
    loose = summarize(t, _spec(params, steady_orientation_error_rad=0.1, torque_ratio=2.0, confidence=0.9))
    assert _rates(loose) == {"completed": (4, 6), "funnels": (3, 6), "torques": (5, 6), "steady": (3, 6), "all": (2, 6)}
    steady = next(c for c in loose.criteria if c.key == "steady")
    assert "0.1 rad" in steady.rule and "5 mm" in steady.rule and steady.rate.confidence == 0.9
    # Without funnel ratios (not PPC) "funnels kept" does not apply and "all" is the other three.
    plain = summarize(t.drop(columns=["funnel_ratio_max", "velocity_funnel_ratio_max"]), _spec(params))
    assert _rates(plain) == {"completed": (4, 6), "funnels": None, "torques": (4, 6), "steady": (2, 6), "all": (2, 6)}
    assert "funnels" not in plain.passed
    # Columns no run reported (all stopped early: no steady errors at all) fail, not crash.
    bare = summarize(t.drop(columns=["steady_position_error_m", "steady_orientation_error_rad"]), _spec(params))
    assert _rates(bare)["steady"] == (0, 6) and "steady_position_error_m" not in bare.metrics


# --- parameters ------------------------------------------------------------------------------


def test_uniform_parameters_are_cut_into_quantile_bins():
    from coopmanip.app.sweep import ParameterSpec

    p = ParameterSpec(path="simulation.sensor.noise_q_std", uniform=(0.0, 1e-3))
    x = pd.Series(np.random.default_rng(3).permutation(np.linspace(0.0, 1e-3, 20)))
    labels, levels, grouping = level_labels(x, p)
    assert grouping == "bin" and len(levels) == 5  # at most 5 bins, at least 4 runs each
    assert labels.value_counts().tolist() == [4] * 5
    assert (levels["lo"].to_numpy()[1:] > levels["hi"].to_numpy()[:-1]).all()  # ordered, not overlapping
    for v, lab in zip(x, labels):
        lv = levels.set_index("level").loc[lab]
        assert lv.lo <= v <= lv.hi
    # 9 runs: 2 bins (4 and 5 runs); 3 runs: one bin.
    assert sorted(level_labels(x[:9], p)[0].value_counts()) == [4, 5]
    assert len(level_labels(x[:3], p)[1]) == 1
    # A grid parameter has one level per value, in the file's order, even when the table is in another.
    g = ParameterSpec(path="simulation.control_rate", values=[960.0, 120.0, 480.0])
    labels, levels, grouping = level_labels(pd.Series([120.0, 480.0, 960.0, 120.0]), g)
    assert grouping == "value" and list(levels["level"]) == ["960", "120", "480"]
    assert list(labels) == ["120", "480", "960", "120"]
    # Labels have 4 significant digits, more only where two values would read the same.
    close = ParameterSpec(path="controller.g_v", values=[1.00001, 1.00002, 2.0 / 3.0])
    assert list(level_labels(pd.Series([1.00001, 1.00002, 2.0 / 3.0]), close)[1]["level"]) == [
        "1.00001",
        "1.00002",
        "0.666667",
    ]
    assert list(level_labels(pd.Series([2.0 / 3.0, 0.062]), g)[0]) == ["0.6667", "0.062"]


def test_list_valued_parameters_are_text_levels_and_numbers_are_correlated():
    from coopmanip.app.sweep import ParameterSpec

    coms = [[0.0, 0.0, 0.0], [0.03, 0.0, 0.0]]
    spec = _spec(
        [ParameterSpec(path="object.mass", values=[1.0, 2.0, 3.0]), ParameterSpec(path="object.com", values=coms)]
    )
    rows = [(k, "completed", 0.5, 0.5, 0, 0.1 * (k + 1), 0.001 * (k + 1), 0.01) for k in range(6)]
    t = _table(rows=rows)
    t["param:object.mass"] = [1.0, 1.0, 2.0, 2.0, 3.0, 3.0]
    t["param:object.com"] = [np.array(coms[k % 2]) for k in range(6)]  # as Parquet gives a list column back
    t.loc[5, "steady_position_error_m"] = 0.01  # over 5 mm: the [0.03, 0, 0] runs pass 2 of 3
    sm = summarize(t, spec)
    mass, com = sm.parameters
    assert not mass.categorical and com.categorical
    assert list(sm.runs["param:object.com"]) == ["[0, 0, 0]", "[0.03, 0, 0]"] * 3
    s = com.success.query("criterion == 'steady'")
    assert list(s[["level", "k", "n"]].itertuples(index=False)) == [("[0, 0, 0]", 3, 3), ("[0.03, 0, 0]", 2, 3)]
    assert list(sm.correlations.columns) == ["object.mass"]  # text parameters have no rank correlation
    # torque ratio rises with the run index, as the mass does (with ties): Spearman's rho of ranks
    rho = sm.correlations.loc["torque_ratio_max", "object.mass"]
    from scipy.stats import spearmanr

    assert rho == pytest.approx(spearmanr(t["param:object.mass"], t["torque_ratio_max"]).statistic) and rho > 0.9
    assert math.isnan(sm.correlations.loc["funnel_ratio_max", "object.mass"])  # a constant metric


# --- the [summary] table -----------------------------------------------------------------------

SWEEP = """name = "tiny"
scenario = "paper-exp-adaptive"
duration = {duration}
[[parameters]]
path = "object.mass"
values = [0.05, 0.062, -1.0]
{summary}
"""


def test_the_summary_table_is_validated_by_field(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(SWEEP.format(duration=0.5, summary='[summary]\nmetrics = ["torque_ratio_max", "torque_ration"]'))
    with pytest.raises(InputError) as e:
        load_sweep(p)
    msg = str(e.value)
    assert msg.startswith(f"sweep file {p}: summary.metrics: unknown metric 'torque_ration'") and "\n" not in msg
    p.write_text(SWEEP.format(duration=0.5, summary="[summary]\nconfidence = 1.5"))
    with pytest.raises(InputError, match=r"summary\.confidence"):
        load_sweep(p)
    p.write_text(SWEEP.format(duration=0.5, summary="[summary]\nsteady_position_error = 0.01"))
    with pytest.raises(InputError, match=r"summary\.steady_position_error: remove it"):
        load_sweep(p)
    # The defaults, and the spec's JSON (sweep.json) gives the same spec back.
    p.write_text(SWEEP.format(duration=0.5, summary=""))
    spec, _ = load_sweep(p)
    assert spec.summary == SummarySpec(
        steady_position_error_m=0.005, steady_orientation_error_rad=0.05, torque_ratio=1.0, confidence=0.95
    )
    dumped = json.dumps(spec.model_dump(mode="json"))
    assert SweepSpec.model_validate_json(dumped, strict=True) == spec


# --- pages of odd tables ------------------------------------------------------------------------


def _folder(tmp_path, spec: SweepSpec, rows: list[dict]):
    (tmp_path / "runs.parquet").mkdir(parents=True)
    (tmp_path / "sweep.json").write_text(json.dumps(spec.model_dump(mode="json")))
    for r in rows:
        write_row(tmp_path / "runs.parquet", r)
    return tmp_path


def test_pages_of_empty_all_error_and_single_run_sweeps(tmp_path):
    from coopmanip.app.sweep import ParameterSpec

    spec = _spec([ParameterSpec(path="object.mass", values=[1.0, -1.0])], metrics=["steady_position_error_m"])
    with pytest.raises(InputError, match="sweep.json: No such file"):
        write_summary(tmp_path)  # not a sweep's folder
    empty = write_summary(_folder(tmp_path / "empty", spec, []))
    text = empty.read_text(encoding="utf-8")
    assert "Nothing has run yet" in text and "0 of 2 planned runs" in text and "<img" not in text

    errors = [
        {"run": k, "param:object.mass": m, "status": "error", "error": "x <y>", "wall_s": 0.1}
        for k, m in enumerate([1.0, -1.0])
    ]
    text = write_summary(_folder(tmp_path / "err", spec, errors)).read_text(encoding="utf-8")
    # reasons listed (escaped), with the values that gave them
    assert "<tr><td>1</td><td>-1</td><td>x &lt;y&gt;</td></tr>" in text and "x <y>" not in text
    assert "No run was simulated" in text and re.search(r"<td>completed</td><td[^>]*>0 / 0</td>", text)

    one = [{"run": 0, "param:object.mass": 1.0, "status": "stopped", "error": "", "wall_s": 0.1, "sim_time_s": 0.2}]
    text = write_summary(_folder(tmp_path / "one", spec, one)).read_text(encoding="utf-8")
    assert re.search(r"<td>completed</td><td[^>]*>0 / 1</td><td[^>]*>0 %</td><td[^>]*>0 % to 79.3 %</td>", text)
    # The chosen metric no run reported is named, not drawn.
    assert "No finite value in any run: steady_position_error_m" in text


# --- a real sweep, its page in Chromium ---------------------------------------------------------


def test_a_real_sweep_summary_in_chromium(tmp_path, capsys, chromium):
    pytest.importorskip("distributed")
    from coopmanip.cli import main

    path = tmp_path / "tiny.toml"
    path.write_text(
        SWEEP.format(
            duration=0.5, summary="[summary]\nsteady_position_error_m = 0.5\nsteady_orientation_error_rad = 1.0"
        )
    )
    spec, text = load_sweep(path)
    out = tmp_path / "out"
    sweep(spec, text, out, workers=1)
    table = read_runs(out)
    assert list(table["status"]) == ["completed", "completed", "error"]
    # Every metric column a run writes is one [summary] metrics may name (the list is in sync).
    from coopmanip.app.metrics import SCALAR_METRICS

    assert set(table.columns) - {"run", "key", "status", "error", "param:object.mass"} <= set(SCALAR_METRICS)
    page = write_summary(out)
    assert page == out / "summary.html"
    html = page.read_text(encoding="utf-8")
    assert html.startswith("<!DOCTYPE html>") and "default-src 'none'" in html
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*(https?:|//|file:)""", html, re.I)
    assert not re.search(r"<script|<link|@import|<iframe", html, re.I)

    dom = chromium("--dump-dom", page.resolve().as_uri()).stdout
    success = re.search(r'<table class="success">(.*?)</table>', dom, re.S).group(1)
    cells = {
        re.sub("<[^>]+>", "", r[0]): [re.sub("<[^>]+>", "", c) for c in r[1:]]
        for r in (re.findall(r"<td[^>]*>(.*?)</td>", row) for row in re.findall(r"<tr>(.*?)</tr>", success, re.S))
        if r
    }
    torques = int((table["torque_ratio_max"] <= 1).sum())
    assert cells["completed"][:2] == ["2 / 2", "100 %"]  # the refused mass is an error row, not a run
    assert cells["funnels kept"][:2] == ["n/a", "n/a"]  # the adaptive law has no funnels
    assert cells["torques within limits"][0] == f"{torques} / 2"
    assert cells["steady error under threshold"][0] == "2 / 2" and "500 mm" in cells["steady error under threshold"][3]
    lo = binomtest(2, 2).proportion_ci(method="wilson").low
    assert cells["completed"][2] == f"{100 * lo:.1f} % to 100 %"
    assert "object.mass: must be a positive number" in dom and len(re.findall(r"<img ", dom)) == 3

    shot = tmp_path / "shot.png"
    chromium(f"--screenshot={shot}", "--window-size=1000,1400", page.resolve().as_uri())
    rgb = imread(shot)[..., :3]
    assert rgb.shape[:2] == (1400, 1000) and rgb.std() > 0.05  # not one colour
    assert ((rgb < 0.5).all(axis=2)).mean() > 0.005  # dark text drawn

    # The CLI on the finished sweep runs nothing and rewrites the page; --no-summary leaves it.
    page.unlink()
    assert main(["sweep", str(path), "--out", str(out)]) == 0
    assert f"summary: {page}" in capsys.readouterr().out and page.is_file()
    page.unlink()
    assert main(["sweep", str(path), "--out", str(out), "--no-summary"]) == 0
    assert not page.exists() and "summary:" not in capsys.readouterr().out
