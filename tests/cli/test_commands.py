"""The CLI commands end to end: list, show, check, run, plot, reproduce (short), and the report in Chromium."""

import json
import os
import shutil
import subprocess

import pytest
from matplotlib.image import imread

from coopmanip.app.scenario import builtin_scenarios
from coopmanip.cli import main
from coopmanip.io.results import SimulationResult

BUILTIN = [
    "authors-exp-ppc",
    "paper-exp-adaptive",
    "paper-exp-ppc",
    "paper-sim-adaptive",
    "paper-sim-impedance",
    "paper-sim-ppc",
    "paper-sim-ppc-1khz",
    "paper-sim-ppc-earlier",
]
METRIC_KEYS = {
    "scenario",
    "backend",
    "controller",
    "sim_time_s",
    "wall_time_s",
    "realtime_factor",
    "max_position_error_m",
    "max_orientation_error_rad",
    "steady_position_error_m",
    "steady_orientation_error_rad",
    "funnel_ratio_max",
    "velocity_funnel_ratio_max",
    "torque_ratio_max",
    "torque_peak_Nm",
    "saturated_fraction",
    "internal_wrench_rms",
    "constraint_residual_max",
}


def test_builtin_names():
    assert builtin_scenarios() == BUILTIN


def test_list_and_show(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert all(n in out for n in BUILTIN)
    assert main(["show", "paper-sim-ppc", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["controller"]["g_s"] == 0.005 and data["controller"]["g_v"] == 10.0
    assert data["deviations"], "every built-in scenario states its deviations"


@pytest.mark.parametrize("name", BUILTIN)
def test_builtin_scenarios_are_feasible(name, capsys):
    assert main(["check", name]) == 0
    out = capsys.readouterr().out
    assert "feasible" in out and "FAIL" not in out


def test_run_writes_results_metrics_and_figures(base_text, write, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(write(base_text)), "--out", str(out)]) == 0
    assert (out / "results.h5").is_file() and (out / "metrics.json").is_file()
    m = json.loads((out / "metrics.json").read_text())
    assert METRIC_KEYS <= set(m)
    assert m["status"] == "completed" and m["funnel_ratio_max"] is None
    assert m["max_position_error_m"] < 1e-9  # gravity compensation holds the object exactly
    r = SimulationResult.load(out / "results.h5")
    assert len(r.time) == 50 and r.agents[0].attrs["robot"] == "planar_widowx"
    assert "tiny" in r.scenario
    pngs = sorted(p.stem for p in (out / "figures").glob("*.png"))
    assert pngs and pngs == sorted(p.stem for p in (out / "figures").glob("*.pdf"))
    # plot redraws the run's own set from the file, under the same names, and nothing beside it
    own = sorted(p.name for p in (out / "figures").iterdir())
    assert own and all(n.startswith("tiny_") for n in own)
    assert main(["plot", str(out / "results.h5"), "--out", str(tmp_path / "fig")]) == 0
    assert sorted(p.name for p in (tmp_path / "fig").iterdir() if not p.name.startswith(".")) == own
    assert main(["plot", str(out / "results.h5")]) == 0  # into the run's own figures/: replaced, not doubled
    assert sorted(p.name for p in (out / "figures").iterdir() if not p.name.startswith(".")) == own
    # --duration overrides the scenario; with --overwrite a run into an existing folder replaces its files
    assert main(["run", str(write(base_text)), "--out", str(out), "--duration", "0.02", "--overwrite"]) == 0
    assert json.loads((out / "metrics.json").read_text())["sim_time_s"] == pytest.approx(0.02, abs=1e-3)
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == [".coopmanip-manifest.json"]


def test_stopped_run_writes_results_and_exits_1(base_text, write, tmp_path, capsys):
    text = base_text.replace(
        '[controller]\nkind = "gravity_compensation"',
        '[controller]\nkind = "ppc"\ng_s = 1e-6\ng_v = 1e-6\n'
        "funnels_s = { value = 0.01, decay = 50.0, rho_inf = 1e-4 }\n"
        "funnels_v = { value = 1.0, decay = 0.1, rho_inf = 1.0 }",
    )
    out = tmp_path / "stopped"
    code = main(["run", str(write(text)), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 1 and "left its funnel" in err
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "stopped" and m["events"][0]["kind"] == "controller_stop"


def screenshot(html, tmp_path):
    chromium = shutil.which("chromium")
    if chromium is None:
        pytest.fail("chromium is not installed: run `make system-deps-test`; CI installs it before the tests")
    shot = tmp_path / "report.png"
    flags = [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
    ]
    p = subprocess.run(
        [
            chromium,
            *flags,
            f"--user-data-dir={tmp_path / 'profile'}",
            f"--screenshot={shot}",
            "--window-size=1280,3000",
            html.resolve().as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "HOME": str(tmp_path)},
    )
    assert p.returncode == 0 and shot.exists(), p.stderr[-2000:]
    return imread(shot)


@pytest.mark.slow
def test_reproduce_pipeline_short(tmp_path, capsys):
    """Every built-in scenario for 0.5 % of its duration: files, claims, report rendered by Chromium."""
    out = tmp_path / "repro"
    assert main(["reproduce", "--out", str(out), "--duration-scale", "0.005"]) == 0
    for n in BUILTIN:
        assert (out / n / "results.h5").is_file() and (out / n / "metrics.json").is_file()
        assert any((out / n / "figures").glob("*.png"))
    claims = json.loads((out / "claims.json").read_text())
    assert len(claims) >= 9 and all(c["holds"] in (True, False) for c in claims)
    names = [c["claim"] for c in claims]
    assert any("ill-posed" in n for n in names) and any("internal forces" in n for n in names)
    # The pi/2-pitch claim does not depend on the duration: PPC refuses, the adaptive law runs.
    assert next(c for c in claims if "ill-posed" in c["claim"])["holds"] is True
    html = out / "report.html"
    text = html.read_text()
    assert "data:image/png;base64," in text and "http://" not in text and "https://" not in text
    # Every claim names its control model and links each figure that shows it (all but the check-only one).
    import re

    for c in claims:
        assert c["control_model"]
        for f in c["figures"]:
            assert re.search(rf'<a href="#fig-\d+">{re.escape(f)}</a>', text), f
    assert sum(bool(c["figures"]) for c in claims) >= len(claims) - 1
    # The control-rate study: its table and figure in the report, its JSON next to it.
    assert "<th>rate Hz</th><th>predicted exit s</th><th>simulated exit s</th>" in text
    assert "rate_study_exit_vs_rate.png" in text and (out / "rate-study" / "rate_study.json").is_file()
    img = screenshot(html, tmp_path)
    assert img.shape[1] == 1280 and (img[..., :3] < 0.95).any(axis=2).mean() > 0.02
    assert not [p for p in tmp_path.iterdir() if ".partial-" in p.name]


def test_readme_example_scenario_is_valid(tmp_path, capsys):
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    toml = re.search(r"```toml\n(.*?)```", readme, re.S).group(1)
    path = tmp_path / "readme.toml"
    path.write_text(toml)
    assert main(["check", str(path)]) == 0
