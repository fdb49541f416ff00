"""``coopmanip sweep``: grids and seeded random sets of scenario variants on a Dask local cluster.

The runs are 0.2 s of paper-exp-adaptive (two planar WidowX, 120 Hz): ~0.1 s each, so these
tests time the sweep machinery (a 2-worker cluster starts in ~2 s), not the physics.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from coopmanip.app.sweep import done_runs, load_sweep, plan_runs, read_runs, sweep
from coopmanip.errors import InputError

pytest.importorskip("distributed")

BASE = """name = "{name}"
scenario = "paper-exp-adaptive"
duration = 0.2
{extra}
[[parameters]]
path = "object.mass"
{mass}
[[parameters]]
path = "arms.0.truth.link_mass_scale"
{scale}
"""


def _write(tmp_path: Path, name="s", extra="", mass="values = [0.05, 0.062, -1.0]", scale="values = [1.0, 1.2]"):
    p = tmp_path / f"{name}.toml"
    p.write_text(BASE.format(name=name, extra=extra, mass=mass, scale=scale))
    return p


def test_a_grid_sweep_on_two_workers_records_every_run_and_its_failures(tmp_path):
    spec, text = load_sweep(_write(tmp_path))
    rows = sweep(spec, text, tmp_path / "out", workers=2)
    df = read_runs(tmp_path / "out")
    assert len(rows) == len(df) == 6 and list(df["run"]) == list(range(6))
    # the grid, first parameter slowest
    assert list(df["param:object.mass"]) == [0.05, 0.05, 0.062, 0.062, -1.0, -1.0]
    assert list(df["param:arms.0.truth.link_mass_scale"]) == [1.0, 1.2] * 3
    ok, bad = df[df["status"] == "completed"], df[df["status"] == "error"]
    assert len(ok) == 4 and len(bad) == 2  # a refused value is a row, not the end of the sweep
    assert all("object.mass" in e and "positive" in e for e in bad["error"])
    assert ok["max_position_error_m"].notna().all() and bad["max_position_error_m"].isna().all()
    # the varied truth reaches the plant: the heavier arm 0 tracks differently
    e = ok.set_index(["param:object.mass", "param:arms.0.truth.link_mass_scale"])["max_position_error_m"]
    assert e[(0.05, 1.0)] != e[(0.05, 1.2)]


def test_the_same_seed_gives_the_same_table(tmp_path):
    extra = 'mode = "random"\nseed = 7\nsamples = 3'
    p = _write(tmp_path, extra=extra, mass="uniform = [0.05, 0.08]", scale="values = [1.0, 1.1, 1.2]")
    spec, text = load_sweep(p)
    a, b = plan_runs(spec), plan_runs(spec)
    assert a == b and len(a) == 3 and all(0.05 <= r.values["object.mass"] <= 0.08 for r in a)
    other = plan_runs(spec.model_copy(update={"seed": 8}))
    assert [r.values for r in other] != [r.values for r in a]
    for d in ("x", "y"):
        sweep(spec, text, tmp_path / d, workers=2)
    x, y = (read_runs(tmp_path / d).drop(columns=["wall_s", "wall_time_s", "realtime_factor"]) for d in ("x", "y"))
    assert x.equals(y)


def test_a_killed_sweep_resumes_with_every_run_exactly_once(tmp_path):
    """SIGKILL the CLI once some rows are written, run it again: every run once, none redone."""
    p = _write(tmp_path, mass="values = [0.05, 0.055, 0.06, 0.062, 0.065, 0.07]", scale="values = [1.0, 1.1]")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "coopmanip.cli", "sweep", str(p), "--out", str(out), "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    t0 = time.monotonic()
    while len(done_runs(out)) < 2 and time.monotonic() - t0 < 120 and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the CLI and its Dask workers
    proc.wait(timeout=30)
    before = {f.name: f.stat().st_mtime_ns for f in (out / "runs.parquet").glob("run-*.parquet")}
    assert 2 <= len(before) < 12, before  # killed midway
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    df = read_runs(out)
    assert sorted(df["run"]) == list(range(12))  # every run exactly once
    after = {f.name: f.stat().st_mtime_ns for f in (out / "runs.parquet").glob("run-*.parquet")}
    assert all(after[n] == t for n, t in before.items())  # finished rows were not redone
    assert not list((out / "runs.parquet").glob(".*"))  # the rerun removed the killed writer's temporary row
    assert f"{12 - len(before)} runs now" in r.stdout


def test_an_interrupted_sweep_says_its_runs_are_kept_and_summarizes_them(tmp_path):
    """Ctrl-C (SIGINT to the process group, as a terminal sends it): exit 130, the rows so far
    kept, a summary page of them, and no traceback."""
    p = _write(tmp_path, mass="values = [0.05, 0.055, 0.06, 0.062, 0.065, 0.07]", scale="values = [1.0, 1.1]")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "coopmanip.cli", "sweep", str(p), "--out", str(out), "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    t0 = time.monotonic()
    while len(done_runs(out)) < 2 and time.monotonic() - t0 < 120 and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err[-2000:]
    assert "the finished runs are kept" in err and "the same command resumes" in err
    assert "Traceback" not in err, err[-2000:]
    n = len(read_runs(out))
    assert 2 <= n < 12 and (out / "summary.html").is_file()
    assert f"{n} of 12 planned runs in the table" in (out / "summary.html").read_text()


def test_bad_sweep_files_are_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "b"\nscenario = "paper-exp-adaptive"\n[[parameters]]\npath = "object.mass"\n')
    with pytest.raises(InputError) as e:
        load_sweep(bad)
    assert "\n" not in str(e.value) and "values" in str(e.value)
    r = subprocess.run(
        [sys.executable, "-m", "coopmanip.cli", "sweep", str(bad), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
