"""Never lose a user's data, and say what happened (issue 11): output folders refused / overwritten
with the user's files kept, one writer per folder, killed runs' staging folders named and cleaned,
SIGINT / SIGTERM keep the simulated part as "interrupted" (exit 130), a closed pipe ends quietly,
the help documents the exit codes, the summary is rounded with units.

The subprocess tests run the real executable on the planar ``paper-exp-adaptive`` scenario (about
3 simulated s per wall s here) and are bounded by timeouts."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from coopmanip.cli import _summary, main
from coopmanip.io.outputs import MANIFEST
from coopmanip.io.results import SimulationResult

CLI = [sys.executable, "-m", "coopmanip.cli"]
LONG = "paper-exp-adaptive"  # planar, cheap; 70 s planned, so any --duration below is a real cut


def start(tmp_path, *args, log="run.err"):
    """The CLI in a subprocess, stderr to a file (read by :func:`wait_for`)."""
    err = open(tmp_path / log, "w")
    p = subprocess.Popen([*CLI, *args], stdout=subprocess.PIPE, stderr=err, text=True)
    err.close()
    return p


def wait_for(tmp_path, text, p, log="run.err", timeout=30.0):
    """Wait until ``text`` appears in the subprocess's stderr file (fail on exit or timeout)."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if text in (tmp_path / log).read_text():
            return
        if p.poll() is not None:
            pytest.fail(f"exited {p.returncode} before {text!r}: {(tmp_path / log).read_text()[-2000:]}")
        time.sleep(0.05)
    p.kill()
    pytest.fail(f"no {text!r} within {timeout} s")


def finish(p, timeout=60):
    try:
        out, _ = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        p.communicate()
        pytest.fail("the run did not end in time")
    return p.returncode, out


def run_cli(capsys, *args):
    code = main(list(args))
    cap = capsys.readouterr()
    return code, cap.out, cap.err


# --- --out: refused, --overwrite keeps the user's files ---------------------------------------


@pytest.mark.slow  # 7-11 s here, with the machine shared
def test_existing_out_is_refused_and_overwrite_keeps_the_users_files(base_text, write, tmp_path, capsys):
    path, out = str(write(base_text)), tmp_path / "run"
    assert run_cli(capsys, "run", path, "--out", str(out), "--no-figures")[0] == 0
    before = (out / "results.h5").read_bytes()
    code, _, err = run_cli(capsys, "run", path, "--out", str(out), "--duration", "0.02")
    assert code == 2 and err.count("\n") == 1 and err.startswith("coopmanip: error: --out")
    assert "--overwrite" in err
    assert (out / "results.h5").read_bytes() == before  # untouched
    mine = out / "figures" / "my_annotated.png"
    mine.parent.mkdir()
    mine.write_bytes(b"the user's figure")
    (out / "README.txt").write_text("my notes")
    code, _, _ = run_cli(capsys, "run", path, "--out", str(out), "--duration", "0.02", "--overwrite")
    assert code == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["sim_time_s"] == pytest.approx(0.02, abs=1e-3)  # the new run's results
    assert mine.read_bytes() == b"the user's figure" and (out / "README.txt").read_text() == "my notes"
    drawn = json.loads((out / MANIFEST).read_text())["files"]
    assert {"metrics.json", "results.h5"} < set(drawn) and "figures/my_annotated.png" not in drawn
    assert any(f.startswith("figures/") for f in drawn)
    # a run without figures removes the figures coopmanip drew, and only those
    code, _, _ = run_cli(capsys, "run", path, "--out", str(out), "--duration", "0.02", "--overwrite", "--no-figures")
    assert code == 0
    assert sorted(p.name for p in (out / "figures").iterdir()) == ["my_annotated.png"]
    assert json.loads((out / MANIFEST).read_text())["files"] == ["metrics.json", "results.h5"]
    assert not [p for p in tmp_path.rglob("*") if ".partial-" in p.name or p.name.endswith(".lock")]


# --- one writer per folder ------------------------------------------------------------------------


@pytest.mark.slow  # 7-11 s here, with the machine shared
def test_a_second_concurrent_run_fails_at_once_and_the_first_completes(tmp_path):
    out = tmp_path / "o"
    duration = 15.0  # about 5 s of simulation: the second command starts and ends within it
    first = start(tmp_path, "-v", "run", LONG, "--out", str(out), "--duration", str(duration), "--no-figures")
    wait_for(tmp_path, "simulating", first)  # the first holds the lock from here on
    t0 = time.monotonic()
    second = subprocess.run(
        [*CLI, "run", LONG, "--out", str(out), "--overwrite", "--no-figures"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert second.returncode == 2 and time.monotonic() - t0 < 20
    assert second.stderr.count("\n") == 1 and "another coopmanip command" in second.stderr
    assert f"pid {first.pid}" in second.stderr
    assert first.poll() is None, "the second must fail while the first still runs"
    code, _ = finish(first)
    assert code == 0
    r = SimulationResult.load(out / "results.h5")
    m = json.loads((out / "metrics.json").read_text())
    assert r.status == m["status"] == "completed"
    assert m["sim_time_s"] == pytest.approx(duration, abs=0.02)  # complete: the first run's whole duration
    assert sorted(json.loads((out / MANIFEST).read_text())["files"]) == ["metrics.json", "results.h5"]


# --- killed runs ------------------------------------------------------------------------------


def kill_mid_run(tmp_path, out, log, *extra):
    """SIGKILL a run into ``out`` while it simulates; its staging folder (beside ``out``, or in it
    when ``out`` exists)."""
    args = ["-v", "run", LONG, "--out", str(out), "--duration", "60", "--no-figures", *extra]
    p = start(tmp_path, *args, log=log)
    wait_for(tmp_path, "simulating", p, log=log)
    p.send_signal(signal.SIGKILL)
    finish(p)
    home = out if out.is_dir() else out.parent
    partials = [q for q in home.iterdir() if q.name.startswith(f".{out.name}.partial-{p.pid}-")]
    assert len(partials) == 1, list(home.iterdir())
    return partials[0]


def test_a_killed_run_leaves_a_staging_folder_that_is_named_and_cleaned(base_text, write, tmp_path, capsys):
    out = tmp_path / "o"
    stale = kill_mid_run(tmp_path, out, "kill1.err")
    assert not out.exists()  # nothing under the final name
    code, _, err = run_cli(capsys, "run", str(write(base_text)), "--out", str(out), "--no-figures")
    assert code == 0 and str(stale) in err and "coopmanip clean" in err and stale.exists()
    code, stdout, _ = run_cli(capsys, "clean", str(out))
    assert code == 0 and str(stale) in stdout and not stale.exists()
    assert not (tmp_path / ".o.lock").exists()  # the killed run's lock file went with its lock
    assert (out / "results.h5").is_file()  # clean leaves the folder's files alone
    assert run_cli(capsys, "clean", str(out))[1].startswith("nothing to clean")
    # the lock of a SIGKILLed process is free: --overwrite runs and removes the new leftover
    stale = kill_mid_run(tmp_path, out, "kill2.err", "--overwrite")
    assert (out / "results.h5").is_file() and stale.parent == out
    code, _, err = run_cli(capsys, "run", str(write(base_text)), "--out", str(out), "--overwrite", "--no-figures")
    assert code == 0 and str(stale) in err and not stale.exists()
    assert not [q for q in tmp_path.rglob("*") if ".partial-" in q.name]


# --- SIGINT / SIGTERM -----------------------------------------------------------------------


def python_implementation(tmp_path) -> str:
    """LONG as a TOML file that asks for the Python implementation of the loop."""
    from coopmanip.app.scenario import load_scenario

    text = load_scenario(LONG)[1]
    assert text.count("\n[simulation]\n") == 1
    path = tmp_path / "python.toml"
    path.write_text(text.replace("\n[simulation]\n", '\n[simulation]\nimplementation = "python"\n'))
    return str(path)


@pytest.mark.parametrize(
    "sig, implementation", [(signal.SIGINT, None), (signal.SIGTERM, "python")], ids=["SIGINT-default", "SIGTERM-python"]
)
def test_an_interrupted_run_keeps_what_was_simulated(sig, implementation, tmp_path):
    """SIGINT / SIGTERM mid-run, in the default (compiled when installed) and the Python loop."""
    out, duration = tmp_path / "o", 60.0
    scenario = LONG if implementation is None else python_implementation(tmp_path)
    p = start(tmp_path, "-v", "run", scenario, "--out", str(out), "--duration", str(duration))
    wait_for(tmp_path, "simulating", p)
    time.sleep(1.0)  # about 3 simulated s
    p.send_signal(sig)
    code, stdout = finish(p, timeout=30)
    err = (tmp_path / "run.err").read_text()
    assert code == 130, err[-2000:]
    assert "Traceback" not in err and f"the partial result is in {out}" in err
    r = SimulationResult.load(out / "results.h5")
    m = json.loads((out / "metrics.json").read_text())
    assert r.status == m["status"] == "interrupted"
    assert implementation is None or r.attrs["implementation"] == implementation
    assert 0.0 < r.time[-1] < duration and np.all(np.diff(r.time) > 0)
    assert m["sim_time_s"] == pytest.approx(r.time[-1] + r.attrs["dt"])
    assert np.all(np.isfinite(r.object_position))  # only finished steps are logged
    assert "status" in stdout and "interrupted" in stdout
    assert not (out / "figures").exists()  # no figures for a partial run
    assert not [q for q in tmp_path.rglob("*") if ".partial-" in q.name]


@pytest.mark.parametrize("implementation", ["python", "compiled"])
def test_simulate_returns_the_steps_done_when_interrupted(implementation):
    """KeyboardInterrupt between steps (Python) or chunks (compiled) ends simulate() with
    status "interrupted" and the logged prefix of the run, equal to the same run not interrupted."""
    from coopmanip.app.build import build_run
    from coopmanip.app.run import with_duration
    from coopmanip.app.scenario import load_scenario
    from coopmanip.sim.runner import simulate

    scn, text = load_scenario(LONG)
    scn = with_duration(scn, 1.0)
    sim = scn.simulation.model_copy(update={"implementation": implementation})
    scn = scn.model_copy(update={"simulation": sim})

    def go(progress):
        rs = build_run(scn, text)
        args = (rs.plant, rs.controllers, rs.q0, rs.v0, rs.config, rs.disturbances, rs.trajectory, rs.distribution)
        return simulate(*args, text, progress)

    def stop_at_half(frac):
        if frac >= 0.5:
            raise KeyboardInterrupt

    cut, whole = go(stop_at_half), go(None)
    assert cut.status == "interrupted" and whole.status == "completed"
    assert cut.attrs["implementation"] == implementation
    n = len(cut.time)
    assert 0 < n < len(whole.time) and 0.4 < cut.time[-1] < 0.6
    # the same steps as the uninterrupted run (same seed): exactly equal, sample by sample
    np.testing.assert_array_equal(cut.time, whole.time[:n])
    np.testing.assert_array_equal(cut.object_position, whole.object_position[:n])
    np.testing.assert_array_equal(cut.agents[1].tau, whole.agents[1].tau[:n])


# --- a closed pipe, -v anywhere, help --------------------------------------------------------------


@pytest.mark.parametrize("args", [["list"], ["show", "--json", "paper-sim-ppc"], ["--help"]])
def test_a_closed_pipe_ends_quietly(args):
    """The reader is gone before the first write (as `coopmanip list | true`): no traceback."""
    p = subprocess.Popen([*CLI, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()
    try:
        _, err = p.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        p.kill()
        pytest.fail("no exit")
    assert p.returncode == 0 and err == b"", err.decode()[-2000:]


def test_a_closed_pipe_through_a_shell_head(tmp_path):
    cmd = " ".join([*CLI, "show", "--json", "paper-sim-ppc"]) + " 2>err.txt | head -1; echo ${PIPESTATUS[0]}"
    p = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert p.stdout.splitlines() == ["{", "0"]
    assert (tmp_path / "err.txt").read_text() == ""


@pytest.mark.parametrize("argv", [["-v", "list"], ["list", "-v"], ["list", "--verbose"]])
def test_verbose_anywhere(argv, capsys):
    assert main(argv) == 0 and "paper-exp-adaptive" in capsys.readouterr().out


def test_verbose_after_run_options(base_text, write, tmp_path, capsys):
    code = main(["run", str(write(base_text)), "--out", str(tmp_path / "o"), "--no-figures", "-v"])
    assert code == 0


def test_help_documents_exit_codes_and_each_verb_has_an_example(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    for code, word in [("0", "done"), ("1", "stopped by a controller"), ("2", "bad input"), ("3", "internal")]:
        assert any(line.split()[:1] == [code] and word in line for line in text.splitlines()), code
    assert "130  interrupted" in text
    for verb in [
        "list",
        "show",
        "check",
        "run",
        "reproduce",
        "plot",
        "compare",
        "export-mjcf",
        "animate",
        "clean",
        "demo",
    ]:
        with pytest.raises(SystemExit):
            main([verb, "--help"])
        h = capsys.readouterr().out
        example = h.split("example:\n", 1)[1].splitlines()[0]
        assert example.strip().startswith(f"coopmanip {verb}"), (verb, h)
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    assert "--overwrite" in capsys.readouterr().out


# --- the summary ---------------------------------------------------------------------------------


def test_summary_is_rounded_with_units_and_names_missing_values():
    m = {
        "status": "stopped",
        "controller": "adaptive",
        "sim_time_s": 0.2250000001,
        "wall_time_s": 1.23456,
        "realtime_factor": 0.18225,
        "max_position_error_m": 0.8278883157403158,
        "steady_position_error_m": None,
        "steady_reason": "run stopped at 0.225 s, before the steady window began",
        "max_orientation_error_rad": 0.0123456789,
        "steady_orientation_error_rad": None,
        "funnel_ratio_max": None,
        "velocity_funnel_ratio_max": None,
        "torque_ratio_max": 0.51234,
        "torque_ratio_urdf_max": 0.25617,
        "torque_peak_Nm": [1.23456, 0.98765],
        "saturated_fraction": 0.0123,
        "internal_wrench_rms": 3.7812345,
        "constraint_residual_max": 7.2612345e-13,
        "events": [{"kind": "agent_failure", "message": "agent 1 failed (release) at t = 0.1 s", "time": 0.1}],
    }
    s = _summary(m)
    assert "None" not in s and "0.8278883157403158" not in s
    assert "0.8279 / n/a (run stopped at 0.225 s, before the steady window began) m" not in s
    assert "0.8279 m / n/a (run stopped at 0.225 s" in s
    assert "0.01235 rad / n/a (" in s
    assert "n/a (no funnels (adaptive))" in s
    assert "3.78 (N and N m)" in s and "7.26e-13 (m or rad)" in s
    assert "1.23, 0.988 N m" in s and "1.23 %" in s and "0.2250 s" not in s and "0.225 s /" in s
    assert "agent 1 failed (release)" in s
    # complete values: "a / b unit"
    m |= {"steady_position_error_m": 1.23456e-4, "steady_orientation_error_rad": 2.5e-3}
    s = _summary(m)
    assert "0.8279 / 0.0001235 m" in s and "0.01235 / 0.0025 rad" in s


def test_reproduce_out_is_refused_before_any_work_and_names_stale_folders(tmp_path, capsys):
    out = tmp_path / "paper"
    out.mkdir()
    (out / "mine.txt").write_text("mine")
    stale = tmp_path / ".paper.partial-999999999-dead0000"  # no such pid (above Linux's pid_max)
    stale.mkdir()
    code, _, err = run_cli(capsys, "reproduce", "--out", str(out))
    assert code == 2 and "--overwrite" in err and "mine.txt" in err and str(stale) in err
    assert "coopmanip clean" in err and stale.exists() and (out / "mine.txt").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == [".paper.partial-999999999-dead0000", "paper"]


def test_an_interrupted_reproduce_ends_at_once_and_writes_nothing(tmp_path):
    """SIGTERM to the main process only: its worker processes are stopped too (no waiting for
    their scenarios) and the staging folder with their partial runs is removed."""
    out = tmp_path / "paper"
    p = start(tmp_path, "-v", "reproduce", "--out", str(out), "--jobs", "2")
    wait_for(tmp_path, "simulating", p)
    t0 = time.monotonic()
    p.send_signal(signal.SIGTERM)
    code, _ = finish(p, timeout=30)
    err = (tmp_path / "run.err").read_text()
    assert code == 130 and time.monotonic() - t0 < 15, err[-2000:]
    assert err.rstrip().endswith("coopmanip: interrupted; nothing was written") and "Traceback" not in err
    assert sorted(q.name for q in tmp_path.iterdir()) == ["run.err"]


# --- never orphaned, never locked out (issue 23) -------------------------------------------------------


@pytest.mark.slow  # 10 s: reproduce starts its pool and first scenarios
def test_a_killed_reproduce_takes_its_workers_with_it_and_leaves_the_folder_free(tmp_path):
    """SIGKILL to the main process only: its forked pool workers end with it (PR_SET_PDEATHSIG)
    and hold no lock, so the next command into the folder is not refused as "writing there"."""
    import psutil

    out = tmp_path / "paper"
    p = start(tmp_path, "-v", "reproduce", "--out", str(out), "--jobs", "2")
    wait_for(tmp_path, "simulating", p, timeout=60)
    workers = psutil.Process(p.pid).children(recursive=True)
    assert len(workers) >= 2
    p.send_signal(signal.SIGKILL)
    finish(p)
    _, alive = psutil.wait_procs(workers, timeout=10)
    assert not alive, [w.cmdline() for w in alive]
    r = subprocess.run([*CLI, "clean", str(out)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and f".paper.partial-{p.pid}-" in r.stdout, r.stderr
    assert sorted(q.name for q in tmp_path.iterdir()) == ["run.err"]


def test_a_forked_child_does_not_inherit_the_output_lock(tmp_path):
    from coopmanip.io.outputs import discard_output, prepare_output

    st = prepare_output(tmp_path / "o")
    fd = st.lock.fd
    pid = os.fork()
    if pid == 0:  # the child: its copy of the lock's descriptor is closed at the fork
        try:
            os.fstat(fd)
            code = 1
        except OSError:
            code = 0
        os._exit(code)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0
    os.fstat(fd)  # the parent still holds it
    discard_output(st)


def test_a_lock_whose_owner_is_dead_is_stale_and_taken_over(tmp_path, caplog):
    """A leftover process holds the folder's flock, but the PID in the lock file is dead (the
    command that took it was killed): the next command takes the lock over."""
    from coopmanip.io.outputs import BusyOutput, commit_output, prepare_output

    lock = tmp_path / ".o.lock"
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD_LOCK, str(lock), "999999999"], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        st = prepare_output(tmp_path / "o")  # not BusyOutput
        assert st.lock.took_over == "999999999" and "taken over" in caplog.text
        (st.path / "f.txt").write_text("x")
        commit_output(st)
        assert (tmp_path / "o" / "f.txt").read_text() == "x"
        # a live owner still blocks (the folder exists now: its lock is inside it)
        holder2 = subprocess.Popen(
            [sys.executable, "-c", HOLD_LOCK, str(tmp_path / "o" / ".o.lock"), "self"],
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            assert holder2.stdout.readline().strip() == "locked"
            with pytest.raises(BusyOutput, match=f"pid {holder2.pid}"):
                prepare_output(tmp_path / "o", overwrite=True)
        finally:
            holder2.kill()
            holder2.wait()
    finally:
        holder.kill()
        holder.wait()


#: Lock ``argv[1]`` (flock, as coopmanip does), write ``argv[2]`` (a PID, or "self") into it, wait.
HOLD_LOCK = """
import fcntl, os, sys, time
fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT, 0o644)
fcntl.flock(fd, fcntl.LOCK_EX)
os.write(fd, (str(os.getpid()) if sys.argv[2] == "self" else sys.argv[2]).encode() + b"\\n")
print("locked", flush=True)
time.sleep(120)
"""
