"""The ROS 2 verbs end to end, every agent in its own OS process (rclpy, Fast DDS on loopback).

* ``ros2 run`` equals ``run``: every dataset of results.h5 to 1e-12 (the issue's bound; the
  transport moves doubles as bytes and the loop is the same, so the difference is 0), the
  same events and status, one agent process per arm;
* an agent process killed mid-run: the plant reports it (``agent_lost``, naming the agent
  and the tick) and stops, results written, no process left;
* a wrong joint order: the agent refuses in one line (exit 2);
* a plant without agents: the first tick times out (``agent_timeout``), the run stops cleanly;
* two runs at once: separate domains, neither hears the other, identical results.

Every subprocess has a timeout; tests hold a domain id (``hold_domain``) so that they never
share one with a concurrent test or run. In CI (``CI`` set) a missing rclpy fails the module
instead of skipping it: ``make test`` installs the ros2 extra.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

try:
    import rclpy  # noqa: F401
except ImportError:
    if os.environ.get("CI"):
        raise
    pytest.skip("rclpy is not installed (the ros2 extra: make test installs it)", allow_module_level=True)

pytest.importorskip("coopmanip_core")

from coopmanip.app.run import run  # noqa: E402
from coopmanip.ros2.launch import hold_domain  # noqa: E402

#: The issue's bound on every dataset; the measured difference is exactly 0.
TOL = 1e-12


def _cli(*args, env=None, timeout=240) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "coopmanip.cli", *args], capture_output=True, text=True, timeout=timeout, env=env
    )


def _datasets(path: Path) -> dict:
    out: dict = {}
    with h5py.File(path) as f:
        f.visititems(lambda n, o: out.__setitem__(n, o[()]) if isinstance(o, h5py.Dataset) else None)
        attrs = dict(f.attrs)
    return out | {"@attrs": attrs}


def _assert_same_run(ros: Path, ref: Path) -> dict:
    A, B = _datasets(ref / "results.h5"), _datasets(ros / "results.h5")
    ra, rb = A.pop("@attrs"), B.pop("@attrs")
    assert A.keys() == B.keys()
    worst = 0.0
    for k, a in A.items():
        b = B[k]
        if a.dtype.kind == "f":
            assert a.shape == b.shape, k
            assert np.array_equal(np.isnan(a), np.isnan(b)), k
            d = float(np.nanmax(np.abs(a - b))) if a.size else 0.0
            assert d <= TOL, f"{k}: max |ros2 - run| = {d:.3g}"
            worst = max(worst, d)
        else:
            assert np.array_equal(a, b), k
    assert rb["transport"] == "ros2" and "transport" not in ra
    assert rb["implementation"] == ra["implementation"] == "compiled"
    ma, mb = (json.loads((d / "metrics.json").read_text()) for d in (ref, ros))
    assert (mb["status"], mb["events"]) == (ma["status"], ma["events"])
    assert (mb["transport"], ma["transport"]) == ("ros2", "in_process")
    return {"worst": worst, "attrs": rb}


@pytest.mark.slow
@pytest.mark.parametrize("name, duration, n", [("paper-exp-adaptive", "0.5", 2), ("paper-sim-adaptive", "0.2", 4)])
def test_ros2_run_equals_run(tmp_path, name, duration, n):
    ref = tmp_path / "run"
    run(name, ref, duration=float(duration), figures=False)
    r = _cli("ros2", "run", name, "--out", str(tmp_path / "ros2"), "--duration", duration, "--no-figures")
    assert r.returncode == 0, r.stderr
    got = _assert_same_run(tmp_path / "ros2", ref)
    assert got["attrs"]["ros2_processes"] == n
    assert r.stderr.count("process: ended by the run") == n  # one OS process per agent, each ended cleanly


def _children(pid: int) -> list[int]:
    """Processes whose parent is ``pid`` (from /proc)."""
    out = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                ppid = int((p / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            if ppid == pid:
                out.append(int(p.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
def test_killed_agent_stops_the_run_and_leaves_no_process(tmp_path):
    out = tmp_path / "ros2"
    cmd = ["ros2", "run", "paper-exp-adaptive", "--out", str(out), "--duration", "60", "--no-figures"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "coopmanip.cli", *cmd, "--timeout", "20"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        agents: list[int] = []
        while len(agents) < 2 and time.monotonic() < deadline and proc.poll() is None:
            agents = [c for c in _children(proc.pid) if b"ros2" in Path(f"/proc/{c}/cmdline").read_bytes()]
            time.sleep(0.2)
        assert len(agents) == 2, "the agents did not start"
        time.sleep(6.0)  # let it run: startup, then ticks (60 s at 120 Hz lasts far longer than this)
        victim = max(agents)  # started second: agent 1
        os.kill(victim, signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1, stderr
    m = json.loads((out / "metrics.json").read_text())
    lost = [e for e in m["events"] if e["kind"] == "agent_lost"]
    assert len(lost) == 1 and lost[0]["agent"] == 1, m["events"]
    assert "signal SIGKILL" in lost[0]["message"] and "control tick" in lost[0]["message"]
    assert m["status"] == "stopped" and 0 < m["sim_time_s"] < 60
    assert "agent 1 (/agent1)" in stderr
    assert not any(_alive(p) for p in agents)  # agent 0 ended by the run, agent 1 killed: none left


def _env(domain: int) -> dict:
    return os.environ | {"ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


def test_plant_without_agents_times_out_cleanly(tmp_path):
    out = tmp_path / "sim"
    with hold_domain() as d:
        t0 = time.monotonic()
        r = _cli(
            "ros2", "sim", "paper-exp-adaptive", "--out", str(out), "--duration", "0.5", "--no-figures",
            "--startup-timeout", "2", env=_env(d), timeout=120,
        )  # fmt: skip
        took = time.monotonic() - t0
    assert r.returncode == 1, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    ev = [e for e in m["events"] if e["kind"] == "agent_timeout"]
    assert m["status"] == "stopped" and len(ev) == 1 and ev[0]["agent"] == 0
    assert "control tick 0" in ev[0]["message"] and "within 2 s" in ev[0]["message"]
    assert "agent 0 (/agent0) sent no command" in r.stderr
    assert took < 100  # it ended on its own (2 s of waiting plus start-up), long before the subprocess timeout


def test_wrong_joint_order_is_refused_in_one_line(tmp_path, monkeypatch):
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState

    from coopmanip.ros2 import interface as itf

    bundle = tmp_path / "b0"
    assert _cli("export-bundle", "paper-exp-adaptive", "--agent", "0", "-o", str(bundle)).returncode == 0
    with hold_domain() as d:
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        agent = subprocess.Popen(
            [sys.executable, "-m", "coopmanip.cli", "ros2", "agent", str(bundle), "--ns", "/left"],
            env=_env(d),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        ctx = Context()
        rclpy.init(context=ctx, domain_id=d, signal_handler_options=SignalHandlerOptions.NO)
        try:
            node = rclpy.create_node("tester", context=ctx)
            pub = node.create_publisher(JointState, "/left/joint_states", itf.qos())
            joints = ["joint1", "joint2", "joint3"]
            deadline = time.monotonic() + 90
            while agent.poll() is None and time.monotonic() < deadline:
                if pub.get_subscription_count() > 0:
                    pub.publish(JointState(name=joints[::-1], position=[0.0] * 3, velocity=[0.0] * 3))
                time.sleep(0.2)
        finally:
            ctx.try_shutdown()
            if agent.poll() is None:
                agent.kill()
        _, stderr = agent.communicate(timeout=30)
    assert agent.returncode == 2, stderr
    errors = [x for x in stderr.splitlines() if x.startswith("coopmanip: error:")]
    assert len(errors) == 1 and "/left/joint_states at tick 0: joints ['joint3', 'joint2', 'joint1']" in errors[0]
    assert "same names, same order" in errors[0]


@pytest.mark.slow
def test_two_runs_at_once_do_not_hear_each_other(tmp_path):
    """Two runs with the same namespaces and joint names but different laws (adaptive, PPC): a
    message heard across would put the other law's command (and outputs of another layout) into
    a plant; each run must instead equal its own in-process run."""
    runs = {"a": "paper-exp-adaptive", "b": "paper-exp-ppc"}
    procs = {
        k: subprocess.Popen(
            [sys.executable, "-m", "coopmanip.cli", "ros2", "run", name, "--out", str(tmp_path / k)]
            + ["--duration", "0.3", "--no-figures"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for k, name in runs.items()
    }
    outs = {k: p.communicate(timeout=240) for k, p in procs.items()}
    assert [procs[k].returncode for k in runs] == [0, 1], outs  # the PPC run stops at 0.225 s, as in-process
    domains = {int(outs[k][0].split("ROS 2 domain ")[1].split(",")[0]) for k in runs}
    assert len(domains) == 2  # each run held its own domain
    for k, name in runs.items():
        run(name, tmp_path / f"{k}-ref", duration=0.3, figures=False)
        _assert_same_run(tmp_path / k, tmp_path / f"{k}-ref")
