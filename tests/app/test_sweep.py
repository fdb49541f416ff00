"""``coopmanip sweep``: grids and seeded random sets of scenario variants on a Dask local cluster.

The runs are 0.2 s of paper-exp-adaptive (two planar WidowX, 120 Hz): ~0.1 s each, so these
tests time the sweep machinery (a 2-worker cluster starts in ~2 s), not the physics.
"""

import os
import re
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
    """SIGKILL the CLI once some rows are written (its worker processes end with it), run it again:
    every run once, none redone."""
    p = _write(tmp_path, mass="values = [0.05, 0.055, 0.06, 0.062, 0.065, 0.07]", scale="values = [1.0, 1.1]")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "coopmanip.cli", "sweep", str(p), "--out", str(out), "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    t0 = time.monotonic()
    while len(done_runs(out)) < 2 and time.monotonic() - t0 < 120 and proc.poll() is None:
        time.sleep(0.05)
    import psutil

    workers = psutil.Process(proc.pid).children(recursive=True)
    assert workers
    os.kill(proc.pid, signal.SIGKILL)  # the CLI only: its Dask workers must end with it
    proc.wait(timeout=30)
    _, alive = psutil.wait_procs(workers, timeout=30)
    assert not alive, [w.pid for w in alive]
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


# --- resumes keyed by content, refusals before any work, one sweep per folder (issue 23) ---------------


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    with (
        LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=":0") as c,
        Client(c) as cl,
    ):
        yield cl


def _files(out: Path) -> dict[str, int]:
    return {f.name: f.stat().st_mtime_ns for f in (out / "runs.parquet").glob("run-*.parquet")}


def test_a_changed_sweep_file_reruns_what_changed_and_never_relabels_old_rows(tmp_path, client):
    from coopmanip.app.sweep import variant_key

    out = tmp_path / "out"
    spec, text = load_sweep(_write(tmp_path, mass="values = [0.05, 0.06, 0.07, 0.08]", scale="values = [1.0]"))
    assert len(sweep(spec, text, out, client=client)) == 4
    first = read_runs(out).set_index("param:object.mass")
    kept = _files(out)
    # 0.07 and 0.08 stay (now runs 0 and 1), 0.05 and 0.06 are gone, 0.09 and 0.1 are new
    spec, text = load_sweep(_write(tmp_path, mass="values = [0.07, 0.08, 0.09, 0.1]", scale="values = [1.0]"))
    rows = sweep(spec, text, out, client=client)
    assert sorted(r["param:object.mass"] for r in rows) == [0.09, 0.1]
    df = read_runs(out)
    assert list(df["run"]) == [0, 1, 2, 3] and list(df["param:object.mass"]) == [0.07, 0.08, 0.09, 0.1]
    for m in (0.07, 0.08):  # the same rows, moved to their new index, not run again
        row = df.set_index("param:object.mass").loc[m]
        assert (
            row["wall_s"] == first.loc[m, "wall_s"]
            and row["max_position_error_m"] == first.loc[m, "max_position_error_m"]
        )
    for _, row in df.iterrows():  # every row's key is its own variant's
        values = {"object.mass": row["param:object.mass"], "arms.0.truth.link_mass_scale": 1.0}
        assert row["key"] == variant_key(text, values, spec.duration)
    assert len(_files(out)) == 4 and len(set(_files(out)) & set(kept)) == 0  # (kept rows got their new index)
    # the case: [0.05 .. 0.08] -> [5, 6, 7, 8] runs all four, and the table shows what ran
    spec, text = load_sweep(_write(tmp_path, mass="values = [5.0, 6.0, 7.0, 8.0]", scale="values = [1.0]"))
    assert len(sweep(spec, text, out, client=client)) == 4
    assert list(read_runs(out)["param:object.mass"]) == [5.0, 6.0, 7.0, 8.0]
    # another duration (or base scenario text) is another variant for every row
    assert len(sweep(spec.model_copy(update={"duration": 0.1}), text, out, client=client)) == 4
    assert len(sweep(spec.model_copy(update={"duration": 0.1}), text, out, client=client)) == 0  # all kept


@pytest.mark.parametrize(
    "params, words",
    [
        ('path = "object.mass"\nvalues = [0.05]\n[[parameters]]\npath = "object.mass"\nvalues = [0.07]', "given twice"),
        (
            'path = "object"\nvalues = [{ mass = 1.0 }]\n[[parameters]]\npath = "object.mass"\nvalues = [0.07]',
            "lies inside",
        ),
        ('path = "arms.99.x"\nvalues = [1]', "is not an index of a list of 2"),
        ('path = "arms.0.x"\nvalues = [1]', "the scenario has no field arms[0].x"),
        ('path = "controller.g_zz"\nvalues = [1]', "no field controller.g_zz"),
        (
            f'path = "object.mass"\nvalues = [{", ".join(["0.05"] * 400)}]\n[[parameters]]\n'
            f'path = "arms.0.truth.link_mass_scale"\nvalues = [{", ".join(["1.0"] * 300)}]',
            "plans 1.2e+05 runs (400 x 300)",
        ),
    ],
    ids=["duplicate", "overlap", "index", "unknown key", "unknown gain", "grid too large"],
)
def test_bad_parameters_are_refused_in_one_line_before_any_cluster(params, words, tmp_path, capsys):
    from coopmanip.cli import main

    p = tmp_path / "bad.toml"
    p.write_text(f'name = "b"\nscenario = "paper-exp-adaptive"\nduration = 0.2\n[[parameters]]\n{params}\n')
    with pytest.raises(InputError, match=re.escape(words)):
        load_sweep(p)
    assert main(["sweep", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err and not (tmp_path / "o").exists()


def test_one_sweep_per_folder_and_a_folder_of_other_files_needs_overwrite(tmp_path, client):
    from coopmanip.io.outputs import BusyOutput, claim_folder

    spec, text = load_sweep(_write(tmp_path, mass="values = [0.05]", scale="values = [1.0]"))
    out = tmp_path / "out"
    held = claim_folder(out, overwrite=False, ours=lambda rel: True, kind="x")  # another sweep writing there
    try:
        assert out.is_dir()  # created at once, locked beside it and inside it
        with pytest.raises(BusyOutput, match=f"pid {os.getpid()}"):
            sweep(spec, text, out, client=client)
        with pytest.raises(BusyOutput):  # a run too, though the folder exists now
            from coopmanip.io.outputs import prepare_output

            prepare_output(out, overwrite=True)
    finally:
        held.release()
    assert not out.exists()  # nothing was written: the folder it made is gone
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match=r"not a sweep's \(notes.txt\).*--overwrite"):
        sweep(spec, text, out, client=client)
    assert sweep(spec, text, out, client=client, overwrite=True) and (out / "notes.txt").read_text() == "mine"
    rows = _files(out)
    assert len(sweep(spec, text, out, client=client, overwrite=True)) == 1  # started over: run again
    assert (out / "notes.txt").read_text() == "mine" and set(_files(out)) == set(rows)


def _closed_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_bad_workers_and_schedulers_are_one_line_before_anything_starts(tmp_path, capsys, monkeypatch):
    import socket
    import threading

    import coopmanip.app.cluster as cluster
    from coopmanip.cli import main

    p = _write(tmp_path, mass="values = [0.05]", scale="values = [1.0]")
    # a port that accepts and answers, but not Dask's protocol (an HTTP server's reply)
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen()

    def answer():
        while True:
            try:
                conn, _ = srv.accept()
            except OSError:
                return
            conn.sendall(b"HTTP/1.0 400 Bad Request\r\n\r\n")

    threading.Thread(target=answer, daemon=True).start()
    monkeypatch.setattr(cluster, "HANDSHAKE_TIMEOUT", 1.0)
    cases = [
        (["--workers", "0"], "--workers 0: give a whole number"),
        (["--workers", "-1"], "--workers -1"),
        (["--workers", "100000"], "from 1 to"),
        (["--scheduler", "notanaddress"], "tcp://HOST:PORT"),
        (["--scheduler", f"tcp://127.0.0.1:{_closed_port()}"], "connection refused"),
        (["--scheduler", f"tcp://127.0.0.1:{srv.getsockname()[1]}"], "no Dask scheduler answered there within 1 s"),
    ]
    try:
        for args, words in cases:
            for verb in (
                ["sweep", str(p), "--out", str(tmp_path / "o")],
                ["tune", "paper-exp-adaptive", "--out", str(tmp_path / "t.toml")],
            ):
                assert main([*verb, *args]) == 2, (verb, args)
                err = capsys.readouterr().err
                assert err.count("\n") == 1 and words in err, err
    finally:
        srv.close()
    assert sorted(q.name for q in tmp_path.iterdir()) == ["s.toml"]  # nothing written, no evidence folder


def test_a_scheduler_off_this_machine_without_tls_gets_a_warning():
    from coopmanip.app.cluster import parse_scheduler, scheduler_warnings

    (w,) = scheduler_warnings("tcp://10.1.2.3:8786")
    assert "not TLS" in w and "unpickle" in w and "docs/sweeps.md" in w
    assert scheduler_warnings("10.1.2.3:8786") == [w]  # tcp:// by default
    for quiet in ("tls://10.1.2.3:8786", "tcp://127.0.0.1:8786", "tcp://localhost:8786", "tcp://[::1]:8786", None):
        assert scheduler_warnings(quiet) == []
    assert parse_scheduler("tcp://[::1]:8786").host == "::1"


def test_the_local_cluster_listens_on_loopback_only():
    from urllib.parse import urlparse

    from coopmanip.app.cluster import dask_client

    with dask_client(1) as c:
        info = c.scheduler_info()
        assert info["address"].startswith("tcp://127.0.0.1:")
        assert info["workers"] and all(w.startswith("tcp://127.0.0.1:") for w in info["workers"])
        assert urlparse(c.dashboard_link).hostname == "127.0.0.1"
