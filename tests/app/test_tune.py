"""``coopmanip tune``: the search space, the scoring of a candidate by its worst sample, the tuned
file, and real tunings on a Dask local cluster (Optuna's seeded TPE through ask/tell).

The end-to-end tunings run 1 s of paper-exp-adaptive (two planar WidowX at 120 Hz, ~0.3 s a
run) on one 2-worker cluster shared by the module, so they time the machinery, not the physics.
"""

import dataclasses
import json
import tomllib

import numpy as np
import pytest

from coopmanip.app.scenario import load_scenario, parse_scenario
from coopmanip.app.sweep import SweepRun, run_one
from coopmanip.app.tune import CONSTRAINTS, score_trial, settings_for, tune, tune_scenario
from coopmanip.app.tune_space import default_gains, parse_gain, tuned_text
from coopmanip.cli import main
from coopmanip.errors import InputError

pytest.importorskip("optuna")


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    with (
        LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster,
        Client(cluster) as c,
    ):
        yield c


def _data(name):
    scn, _ = load_scenario(name)
    return scn.model_dump(mode="json")


# --- the search space ------------------------------------------------------------------------


def test_a_gain_is_a_factor_on_its_value_or_absolute_bounds_for_a_scalar():
    data = _data("paper-exp-adaptive")  # K_v = [3.5, 0.5, 0.5], k_p = 50
    kv = parse_gain("controller.K_v", data)
    assert kv.factor and (kv.low, kv.high) == (0.1, 10.0) and kv.baseline == 1.0
    assert kv.values(2.0) == {"controller.K_v": [7.0, 1.0, 1.0]}
    kp = parse_gain("controller.k_p=10:200", data)
    assert not kp.factor and kp.baseline == 50.0 and kp.values(80.0) == {"controller.k_p": 80.0}
    kp = parse_gain("controller.k_p=x0.5:2", data)
    assert kp.factor and (kp.low, kp.high) == (0.5, 2.0)
    # a default (not written in the file) is tunable: the validated scenario has it
    assert parse_gain("controller.beta_i", data).bases == (1.0,)


@pytest.mark.parametrize(
    "text, words",
    [
        ("controller.K_v=1:5", "is a list; tune it as one factor"),
        ("controller.nothing", "has no 'controller.nothing'"),
        ("controller.kind", "only positive numbers"),
        ("controller.k_p=0:5", "0 < LO < HI"),
        ("controller.k_p=5:1", "0 < LO < HI"),
        ("controller.k_p=a:b", "LO:HI"),
    ],
)
def test_a_bad_gain_is_one_line_naming_it(text, words):
    with pytest.raises(InputError, match="--gain") as e:
        parse_gain(text, _data("paper-exp-adaptive"))
    assert words in str(e.value) and "\n" not in str(e.value)


def test_the_default_gains_per_controller_and_funnels_one_or_per_component():
    ppc = _data("paper-sim-ppc-1khz")  # one funnel table each
    gs = default_gains(ppc)
    assert [g.path for g in gs] == [
        "controller.g_s",
        "controller.g_v",
        "controller.funnels_s.*.decay",
        "controller.funnels_v.*.decay",
    ]
    assert gs[2].targets == ("controller.funnels_s.decay",) and gs[2].bases == (0.5,)
    # per-component funnels: one factor on every decay
    funnel = ppc["controller"]["funnels_s"]
    ppc["controller"]["funnels_s"] = [dict(funnel, decay=0.1 * (k + 1)) for k in range(6)]
    g = default_gains(ppc)[2]
    assert g.targets == tuple(f"controller.funnels_s.{k}.decay" for k in range(6))
    assert g.values(2.0)["controller.funnels_s.5.decay"] == pytest.approx(1.2, rel=1e-15)
    assert [g.path for g in default_gains(_data("paper-exp-adaptive"))] == [
        "controller.k_p",
        "controller.k_zeta",
        "controller.K_v",
        "controller.gamma_i",
        "controller.gamma_O",
    ]


def test_every_controller_kind_with_default_gains_names_gains_its_spec_has():
    """DEFAULT_GAINS against the controller specs: each default path is a field of its kind."""
    from coopmanip.app.controllers import CONTROLLERS
    from coopmanip.app.tune_space import DEFAULT_GAINS

    for kind, paths in DEFAULT_GAINS.items():
        fields = CONTROLLERS[kind].model_fields
        for path in paths:
            assert path.split(".")[1] in fields, (kind, path)


def test_the_tuned_file_keeps_the_comments_and_sets_exactly_the_tuned_values():
    scn, text = load_scenario("paper-sim-ppc-1khz")
    values = {"controller.g_v": 2.5, "controller.funnels_v.decay": 0.25, "controller.k_posture": 3.0}
    out = tuned_text(text, values, "ppc-tuned", "gains tuned (test)")
    # comments and layout kept: every comment line of the original is still there
    comments = [line for line in text.splitlines() if line.lstrip().startswith("#")]
    assert all(c in out.splitlines() for c in comments)
    new = parse_scenario(out, "tuned")
    assert new.name == "ppc-tuned" and new.deviations[-1] == "gains tuned (test)"
    assert new.deviations[:-1] == scn.deviations
    assert new.description == scn.description + (
        " Tuned by coopmanip tune: g_v = 2.5, funnels_v.decay = 0.25, k_posture = 3 (the last deviation)."
    )
    assert new.controller.g_v == 2.5 and new.controller.funnels_v.decay == 0.25
    assert new.controller.k_posture == 3.0  # a default, now written in the file
    # nothing else moved
    a, b = tomllib.loads(text), tomllib.loads(out)
    for d in (a, b):
        d.pop("name"), d.pop("deviations"), d.pop("description")
        d["controller"].pop("g_v"), d["controller"].pop("k_posture", None)
        d["controller"]["funnels_v"].pop("decay")
    assert a == b


# --- scoring a candidate ---------------------------------------------------------------------


def _settings(**kw):
    scn, _ = load_scenario("paper-exp-adaptive")
    return settings_for(scn, gains=["controller.k_p"], duration=10.0, **kw)


def _row(status="completed", steady=1e-3, err=0.01, torque=0.5, t=10.0, clipped=0, error=""):
    return {
        "status": status,
        "error": error,
        "steady_position_error_m": steady,
        "max_position_error_m": err,
        "torque_ratio_max": torque,
        "sim_time_s": t,
        "clipped_calls": clipped,
    }


def test_a_candidate_is_scored_by_its_worst_sample():
    s = _settings(max_torque_ratio=0.9)
    sc = score_trial([_row(steady=1e-3, torque=0.5), _row(steady=4e-3, torque=0.8)], s)
    assert sc.feasible and sc.objective == 4e-3 and sc.torque_ratio == 0.8
    assert sc.constraints == pytest.approx((np.log(0.8 / 0.9), 0.0, 0.0, 0.0), abs=1e-15)
    assert sc.completed == sc.samples == 2
    # one command over the margin: infeasible by the log of the excess
    sc = score_trial([_row(torque=0.95), _row()], s)
    assert not sc.feasible and sc.constraints[0] == pytest.approx(np.log(0.95 / 0.9), abs=1e-15)
    # a sample stopped at 2.5 of 10 s: no steady error, scored by its largest error; 75 % missing
    sc = score_trial([_row(), _row(status="stopped", steady=None, err=0.2, t=2.5)], s)
    assert not sc.feasible and sc.objective == 0.2 and sc.survived == 0.25
    assert sc.constraints[1] == pytest.approx(75.0) and sc.completed == 1
    # finishing comes first: stopping at 90 % weighs more than a command 100x over the limit
    stops = score_trial([_row(status="stopped", steady=None, t=9.0, torque=0.5)], s)
    over = score_trial([_row(torque=90.0)], s)
    assert sum(stops.constraints) > sum(over.constraints) > 0
    # an invalid candidate (the scenario refused it) never ran
    bad = {"status": "error", "error": "invalid scenario: controller.k_p: must be positive"}
    sc = score_trial([bad], s)
    assert not sc.feasible and sc.constraints[1] == 100.0 and sc.constraints[0] > 0 and sc.errors == (bad["error"],)
    # PPC with on_funnel_exit = "clip": a clipped ratio is a kept funnel only in name
    sc = score_trial([_row(clipped=3)], s)
    assert not sc.feasible and sc.constraints[2] == 3.0
    # sampled PPC: the check's sampled-data margin must stay below 2 (only when asked)
    rows = [_row() | {"sampled_margin_max": 1.5}, _row() | {"sampled_margin_max": 2.2}]
    assert score_trial(rows, s).feasible and score_trial(rows, s).sampled_margin == 2.2
    ppc = dataclasses.replace(s, sampled_margin=True)
    sc = score_trial(rows, ppc)
    assert not sc.feasible and sc.constraints[3] == pytest.approx(np.log(2.2 / 2.0), abs=1e-15)
    assert score_trial(rows[:1], ppc).feasible
    assert CONSTRAINTS == ("c_torque", "c_completed", "c_clipped", "c_sampled")


def test_the_sampled_data_margin_is_constrained_for_sampled_ppc_only():
    for name, expected in [("paper-sim-ppc-1khz", True), ("paper-sim-ppc", False), ("paper-exp-adaptive", False)]:
        scn, _ = load_scenario(name)
        assert settings_for(scn, trials=1, duration=0.1).sampled_margin is expected, name


def test_settings_refuse_what_cannot_be_tuned(tmp_path):
    with pytest.raises(InputError, match="--objective"):
        _settings(objective="happiness")
    with pytest.raises(InputError, match="--trials"):
        _settings(trials=0)
    unc = tmp_path / "u.toml"
    unc.write_text(
        'name = "u"\nscenario = "paper-exp-adaptive"\n[[parameters]]\npath = "controller.k_p"\nvalues = [1.0]\n'
    )
    with pytest.raises(InputError, match="controller.k_p, which is also tuned"):
        _settings(uncertainty=unc)


# --- real tunings ----------------------------------------------------------------------------

SHORT = """
[simulation]
duration = 2.0
"""


@pytest.fixture(scope="module")
def short_scenario(tmp_path_factory):
    """paper-exp-adaptive over 2 s (so that verifying the tuned gains is cheap), with an
    uncertainty sweep file: arm 0's true links 1.0x or 1.3x the model's mass."""
    tmp = tmp_path_factory.mktemp("tune")
    _, text = load_scenario("paper-exp-adaptive")
    data = tomllib.loads(text)
    text = text.replace(f"duration = {data['simulation']['duration']}", "duration = 2.0", 1)
    path = tmp / "short.toml"
    path.write_text(text)
    unc = tmp / "unc.toml"
    unc.write_text(
        'name = "unc"\nscenario = "short.toml"\n'
        '[[parameters]]\npath = "arms.0.truth.link_mass_scale"\nvalues = [1.0, 1.3]\n'
    )
    return path, unc


def test_a_tuning_over_an_uncertainty_set_writes_a_reproducible_tuned_scenario(client, short_scenario, tmp_path):
    path, unc = short_scenario
    scn, text = load_scenario(str(path))
    s = settings_for(scn, trials=6, seed=3, duration=1.0, uncertainty=unc)
    assert s.uncertainty == ({"arms.0.truth.link_mass_scale": 1.0}, {"arms.0.truth.link_mass_scale": 1.3})
    assert s.verify_duration == 2.0
    out = tmp_path / "tuned.toml"
    done = tune_scenario(scn, text, out, s, client=client)
    r = done.result
    trials, runs = r.trials, r.runs
    # every (trial, sample) ran exactly once, then the verification's two samples
    search = runs[runs["phase"] == "search"]
    assert sorted(zip(search["trial"], search["sample"])) == [(t, u) for t in range(6) for u in range(2)]
    assert sorted(runs[runs["phase"] == "verify"]["sample"]) == [0, 1]
    assert (runs["param:arms.0.truth.link_mass_scale"] == runs["sample"].map({0: 1.0, 1: 1.3})).all()
    # trial 0 is the scenario's own gains
    base = trials.iloc[0]
    assert all(base[f"x:{g.path}"] == 1.0 for g in s.gains)
    assert json.loads(base["value:controller.K_v"]) == list(scn.controller.K_v)
    # each trial's score is its worst sample's row
    for t, rows in search.groupby("trial"):
        row = trials[trials["trial"] == t].iloc[0]
        assert row["objective"] == rows["steady_position_error_m"].max()
        assert row["torque_ratio"] == rows["torque_ratio_max"].max()
    # the tuned trial is the best feasible one, and within the torque margin
    feasible = trials[trials["feasible"]]
    assert r.best is not None and r.best == int(feasible.loc[feasible["objective"].idxmin(), "trial"])
    assert r.best_score.torque_ratio <= s.max_torque_ratio
    assert r.best_score.objective <= r.baseline.objective or not r.baseline.feasible
    # the tuned file is that candidate: run again outside the tuning, it gives the same numbers
    assert done.tuned == out and (done.evidence / "tuned.toml").read_text() == out.read_text()
    tuned, tuned_text_ = load_scenario(str(out))
    assert tuned.name == f"{scn.name}-tuned" and "coopmanip tune" in tuned.deviations[-1]
    for key, v in r.best_values.items():
        assert np.all(np.asarray(getattr(tuned.controller, key.split(".")[-1])) == np.asarray(v))
    again = run_one(tuned_text_, SweepRun(0, s.uncertainty[1]), 1.0)
    best_rows = search[(search["trial"] == r.best) & (search["sample"] == 1)].iloc[0]
    assert again["steady_position_error_m"] == best_rows["steady_position_error_m"]
    assert again["torque_ratio_max"] == best_rows["torque_ratio_max"]
    # the evidence says the same
    ev = json.loads((done.evidence / "tune.json").read_text())
    assert ev["best_trial"] == r.best and ev["baseline"]["objective"] == r.baseline.objective
    assert ev["verify"]["samples"] == 2 and (done.evidence / "tune.png").stat().st_size > 10_000


def test_the_same_seed_gives_the_same_trials(client, short_scenario, tmp_path):
    path, _ = short_scenario
    scn, text = load_scenario(str(path))
    s = settings_for(scn, gains=["controller.k_p", "controller.K_v"], trials=4, seed=11, duration=0.5, verify=False)
    a = tune(s, text, tmp_path / "a", client=client).trials.drop(columns="wall_s")
    b = tune(s, text, tmp_path / "b", client=client).trials.drop(columns="wall_s")
    assert a.equals(b)
    assert a["x:controller.k_p"].nunique() == 4  # the sampler moved


def test_an_interrupted_tuning_resumes_with_its_finished_runs_and_ends_as_if_never_stopped(
    client, short_scenario, tmp_path
):
    path, unc = short_scenario
    scn, text = load_scenario(str(path))
    s = settings_for(scn, gains=["controller.k_p", "controller.K_v"], trials=4, seed=5, duration=0.5, uncertainty=unc)
    whole = tune_scenario(scn, text, tmp_path / "whole.toml", s, client=client).result

    def stop_after(n):
        def progress(done, total):
            if done == n:
                raise KeyboardInterrupt

        return progress

    out = tmp_path / "t.toml"
    with pytest.raises(KeyboardInterrupt):
        tune_scenario(scn, text, out, s, client=client, progress=stop_after(5))
    ev = tmp_path / "t-evidence"
    assert not out.exists() and not (ev / "tune.json").exists()
    kept = len(list((ev / "runs.parquet").glob("run-*.parquet")))
    assert kept >= 4  # two whole trials (2 samples each), maybe part of the third
    # other options cannot resume it
    other = settings_for(
        scn, gains=["controller.k_p", "controller.K_v"], trials=4, seed=6, duration=0.5, uncertainty=unc
    )
    with pytest.raises(InputError, match="unfinished tuning with other settings"):
        tune_scenario(scn, text, out, other, client=client)
    r = tune_scenario(scn, text, out, s, client=client).result
    assert r.runs_reused == kept
    assert r.trials.drop(columns="wall_s").equals(whole.trials.drop(columns="wall_s"))
    assert len(r.runs) == len(whole.runs) and r.runs["run"].is_unique
    assert out.read_text() == (tmp_path / "whole.toml").read_text().replace("whole-evidence", "t-evidence")
    # finished: a second run refuses instead of redoing it
    with pytest.raises(InputError, match="exists"):
        tune_scenario(scn, text, out, s, client=client)


def test_no_feasible_candidate_writes_the_evidence_and_no_tuned_file(client, short_scenario, tmp_path):
    path, _ = short_scenario
    scn, text = load_scenario(str(path))
    # 1e-4 of the limits: the arms cannot even hold the object up
    s = settings_for(scn, gains=["controller.k_p"], trials=2, duration=0.3, max_torque_ratio=1e-4)
    out = tmp_path / "none.toml"
    done = tune_scenario(scn, text, out, s, client=client)
    assert done.tuned is None and not out.exists()
    assert done.result.best is None and not done.result.trials["feasible"].any()
    assert json.loads((done.evidence / "tune.json").read_text())["best"] is None


def test_the_cli_refuses_bad_input_in_one_line_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "t.toml"
    for args, words in [
        (["--gain", "controller.nothing"], "--gain controller.nothing"),
        (["--objective", "happiness"], "--objective happiness"),
        (["--factor-range", "10:1"], "--factor-range"),
        (["--max-torque-ratio", "0"], "--max-torque-ratio"),
    ]:
        code = main(["tune", "paper-exp-adaptive", "--out", str(out), *args])
        err = capsys.readouterr().err
        assert code == 2 and words in err and len(err.strip().splitlines()) == 1, err
    out.write_text("keep me")
    assert main(["tune", "paper-exp-adaptive", "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err and out.read_text() == "keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.toml"]


UNCERTAINTY = 'name = "u"\nscenario = "paper-exp-adaptive"\nduration = 0.2\n[[parameters]]\n{}\n'


@pytest.mark.parametrize(
    "parameter, words",
    [
        ('path = "arms.99.truth.link_mass_scale"\nvalues = [1.0]', "'99' is not an index of a list of 2"),
        ('path = "object.colour"\nvalues = [1.0]', "the scenario has no field object.colour"),
        (
            'path = "object.mass"\nvalues = [0.062, -1.0]',
            "sample 1 (object.mass = -1.0): object.mass: must be a positive",
        ),
        (
            'path = "arms.1.base.position"\nvalues = [[3.0, 0.0, 0.0]]',
            "sample 0 (arms.1.base.position = [3.0, 0.0, 0.0]): agent 1 (planar_widowx): cannot reach",
        ),
        (
            'path = "object"\nvalues = [{ mass = 1.0 }]\n[[parameters]]\npath = "object.mass"\nvalues = [1.0]',
            "lies inside",
        ),
    ],
    ids=["index", "unknown key", "bad value", "unreachable", "overlap"],
)
def test_a_bad_uncertainty_file_is_refused_in_one_line_before_the_first_trial(parameter, words, tmp_path, capsys):
    unc = tmp_path / "u.toml"
    unc.write_text(UNCERTAINTY.format(parameter))
    args = ["tune", "paper-exp-adaptive", "--out", str(tmp_path / "t.toml"), "--uncertainty", str(unc), "--trials", "2"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["u.toml"]  # no cluster, no evidence folder


def test_a_tuned_gain_inside_an_uncertain_table_is_refused():
    scn, _ = load_scenario("paper-exp-adaptive")
    gains = ["controller.k_p"]
    with pytest.raises(InputError, match="controller.k_p, which is also tuned"):
        dataclasses.replace(
            settings_for(scn, gains=gains, trials=1, duration=0.2), uncertainty=({"controller": {"k_p": 2.0}},)
        )


# --- the shipped tuning ----------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, duration",
    [("paper-sim-ppc-1khz-tuned", 40.0), ("two-panda-ppc-tuned", 20.0)],
)
def test_the_shipped_tuned_ppc_keeps_its_funnels_at_1khz_where_the_untuned_gains_fail(name, duration):
    """The shipped tunings (docs/tuning.md) over their full duration at 1 kHz: every error inside
    its funnel, every command within 0.9 of the limits (the tuning's margin), and the sampled-data
    check agrees that the velocity loop's margin T lambda_max stays below 2. Untuned, the paper's
    gains leave a funnel near 3.9 s (four UR5) and 3.8 s (two Pandas, where the check asks 90 kHz)."""
    from pathlib import Path

    from coopmanip.app.build import build_run
    from coopmanip.app.check import check_run
    from coopmanip.app.metrics import compute_metrics
    from coopmanip.sim.runner import simulate

    path = Path(__file__).parents[2] / "examples" / f"{name}.toml"
    scn, text = load_scenario(str(path))
    assert scn.simulation.control_rate in (None, 1000.0) and scn.simulation.dt == 1e-3
    assert scn.simulation.duration == duration
    ev = json.loads((path.parent / f"{name}-evidence" / "tune.json").read_text())
    assert ev["tuned_values"]["controller.g_v"] == scn.controller.g_v
    rs = build_run(scn, text)
    report = check_run(rs)
    assert report.sampled_data is not None and report.sampled_data.predicted_exit is None
    assert report.sampled_data.max_margin < 2.0
    r = simulate(rs.plant, rs.controllers, rs.q0, rs.v0, rs.config, rs.disturbances, rs.trajectory, rs.distribution)
    m = compute_metrics(r, scn.name, "ppc")
    assert r.status == "completed" and m["metrics_over"] == "every control call"
    assert m["funnel_ratio_max"] < 1.0 and m["velocity_funnel_ratio_max"] < 1.0
    assert m["torque_ratio_max"] <= 0.9
    # the tuning's own numbers: the same run, bit for bit
    assert m["steady_position_error_m"] == ev["best"]["objective"]
    assert m["torque_ratio_max"] == ev["best"]["torque_ratio"]
    assert report.sampled_data.max_margin == ev["best"]["sampled_margin"]


def test_a_runs_sampled_data_margin_is_the_checks():
    """run_one(margin=True) adds coopmanip check's sampled-data estimate of the same variant."""
    from coopmanip.app.build import build_run
    from coopmanip.app.check import check_run
    from coopmanip.app.scenario import Scenario
    from coopmanip.app.sweep import variant_text

    _, text = load_scenario("paper-exp-ppc")
    values = {"controller.g_v": 0.5}
    row = run_one(text, SweepRun(0, values), 0.3, margin=True)
    scn = Scenario.model_validate_json(variant_text(text, values, 0.3), strict=True)
    est = check_run(build_run(scn, text)).sampled_data
    assert est is not None and row["sampled_margin_max"] == est.max_margin
    assert row["sampled_min_rate_hz"] == est.min_control_rate
    assert "sampled_margin_max" not in run_one(text, SweepRun(0, values), 0.3)
