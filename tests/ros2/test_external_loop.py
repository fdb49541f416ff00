"""The compiled loop with its agents outside it (``external = True``, what the ROS 2 plant node runs)
against the same loop with the laws inside it (what ``coopmanip run`` runs), without ROS.

Each agent here is what ``coopmanip ros2 agent`` runs (:class:`coopmanip.ros2.agent.AgentController`
on a bundle written by ``write_bundle``, through the compiled core's own bundle reader), fed
the readings the loop hands out and answering with its command and outputs: only the transport
is missing. Every logged array, every event and the control statistics must be bit-identical
(tolerance 0): the same C++ plant steps, the same sensor code reads, the same law runs on
the same doubles (the bundle's numbers round-trip exactly, its grid gives the loop's own
``t = (k control_every) dt``). The scenarios cover encoder rounding with ``control_every = 8``
(paper-exp-adaptive), a controller stop and its logged tail (paper-exp-ppc), and sensor noise,
a one-sample delay, disturbances and an announced release (paper-sim-adaptive modified).
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("coopmanip_core")

from coopmanip.app.build import build_run  # noqa: E402
from coopmanip.app.bundles import write_bundle  # noqa: E402
from coopmanip.app.run import with_duration  # noqa: E402
from coopmanip.app.scenario import load_scenario, parse_scenario  # noqa: E402
from coopmanip.ros2.agent import AgentController, load_bundle  # noqa: E402
from coopmanip.sim.compiled.loop import build_loop, loop_result, simulate_compiled  # noqa: E402

NOISY = """
[simulation.sensor]
noise_q_std = 1e-4
noise_dq_std = 1e-3
delay_samples = 1
seed = 7

[[simulation.failures]]
agent = 2
time = 0.1
mode = "release"
"""


def _setup(name: str, duration: float, extra: str = ""):
    scn, text = load_scenario(name)
    if extra:
        scn = parse_scenario(text + extra)
        text = text + extra
    return build_run(with_duration(scn, duration), text)


def _external(rs, tmp_path):
    """The run with every agent a bundle's AgentController outside the loop."""
    cfg = rs.config
    agents = [
        AgentController(load_bundle(write_bundle(rs, i, tmp_path / f"agent{i}")), f"/agent{i}")
        for i in range(rs.plant.n_agents)
    ]
    loop, noise, limits = build_loop(
        rs.plant, rs.controllers, rs.q0, rs.v0, cfg, rs.disturbances, rs.distribution, external=True
    )
    E = cfg.control_every
    while not loop.ended:
        k = loop.k
        n = max(1, min(E, cfg.n_steps - k))
        noise.provide(loop, k, n)
        loop.run(n)
        if not loop.awaiting:
            continue
        for i, r in enumerate(loop.readings()):
            if r is None:
                continue
            out = agents[i].step(*r)
            if out is None:
                s = agents[i].stop
                loop.stop_by_agent(i, s.kind, s.message, s.time, s.value, s.quantity)
                break
            loop.set_command(i, *out)
        if not loop.ended:
            loop.run(n)
    return loop_result(rs.plant, loop, cfg, rs.trajectory, rs.text, 0.0, limits, rs.controllers)


def _arrays(r) -> dict:
    out = {
        "time": r.time,
        "position": r.object_position,
        "quat": r.object_quat_wxyz,
        "twist": r.object_twist,
        "internal_wrench": r.internal_wrench,
        "residual": r.constraint_residual,
    }
    for i, a in enumerate(r.agents):
        out |= {f"{i}/{f}": getattr(a, f) for f in ("q", "dq", "tau_cmd", "tau", "wrench")}
        out |= {f"{i}/controller/{k}": v for k, v in a.controller.items()}
    return out


@pytest.mark.parametrize(
    "name, duration, extra",
    [("paper-exp-adaptive", 0.5, ""), ("paper-exp-ppc", 0.4, ""), ("paper-sim-adaptive", 0.2, NOISY)],
    ids=["encoder-every8", "stop-tail", "noise-delay-release"],
)
def test_external_agents_equal_the_loop_bit_for_bit(tmp_path, name, duration, extra):
    rs = _setup(name, duration, extra)
    cfg = rs.config
    ref = simulate_compiled(
        rs.plant, rs.controllers, rs.q0, rs.v0, cfg, rs.disturbances, rs.trajectory, rs.distribution, rs.text
    )
    got = _external(_setup(name, duration, extra), tmp_path)  # fresh controllers: nothing shared
    A, B = _arrays(ref), _arrays(got)
    assert A.keys() == B.keys()
    for k in A:
        np.testing.assert_array_equal(B[k], A[k], err_msg=k)
    assert got.status == ref.status
    assert [(e.time, e.kind, e.message, e.agent) for e in got.events] == [
        (e.time, e.kind, e.message, e.agent) for e in ref.events
    ]
    for a, b in zip(ref.agents, got.agents):
        assert {k: str(v) for k, v in a.attrs.items()} == {k: str(v) for k, v in b.attrs.items()}
    if name == "paper-exp-ppc":  # the stop happened, with its tail of every step logged
        assert ref.status == "stopped" and ref.events[-1].kind == "controller_stop"
    if extra:
        assert any(e.kind == "agent_failure" for e in ref.events)


def test_bundle_grid_is_the_loops_time(tmp_path):
    """Tick k of a bundle is at (k control_every) dt, bit for bit the loop's t = k_step dt, not k T."""
    rs = _setup("paper-exp-adaptive", 0.5)
    b = load_bundle(write_bundle(rs, 1, tmp_path / "b"))
    cfg = rs.config
    assert (b.dt, b.control_every, b.control_period) == (cfg.dt, 8, cfg.control_period)
    ticks = range(cfg.n_steps // 8)
    # (for control_every = 8 also k T; for e.g. 3, k (3 dt) and (3 k) dt differ in the last bit)
    assert all(b.instant(k) == (k * 8) * cfg.dt for k in ticks)
    assert b.joints == tuple(rs.arms[1].model.names[1:]) and b.agent == 1 and b.kind == "adaptive"


def test_agent_refuses_other_joints(tmp_path):
    rs = _setup("paper-exp-adaptive", 0.5)
    c = AgentController(load_bundle(write_bundle(rs, 0, tmp_path / "b")), "/left")
    names = list(c.bundle.joints)
    q = np.zeros(len(names))
    assert c.reading(names[::-1], q, q) is None
    assert c.error.startswith("/left/joint_states at tick 0: joints [") and "same order" in c.error
    c.error = ""
    assert c.reading(names, q[:-1], q) is None and "positions" in c.error
    assert c.reading(names, q, q) is not None


def test_agent_stop_is_the_loops_event(tmp_path):
    """A stop found by the agent (PPC leaving its funnel) becomes the event the loop records itself."""
    rs = _setup("paper-exp-ppc", 0.4)
    ref = simulate_compiled(
        rs.plant, rs.controllers, rs.q0, rs.v0, rs.config, rs.disturbances, rs.trajectory, rs.distribution
    )
    stop = ref.events[-1]
    assert stop.kind == "controller_stop" and math.isfinite(stop.value)
    got = _external(_setup("paper-exp-ppc", 0.4), tmp_path)
    e = got.events[-1]
    assert (e.kind, e.message, e.agent, e.value, e.quantity) == (
        stop.kind,
        stop.message,
        stop.agent,
        stop.value,
        stop.quantity,
    )


def _cli(*args, env=None, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", "coopmanip.cli", *args], capture_output=True, text=True, timeout=timeout, env=env
    )


def test_export_bundle_cli(tmp_path):
    out = tmp_path / "b0"
    r = _cli("export-bundle", "paper-exp-adaptive", "--agent", "0", "-o", str(out), "--duration", "1")
    assert r.returncode == 0, r.stderr
    assert "agent 0, adaptive law" in r.stdout and "8 x dt" in r.stdout
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == ["agent.txt", "model.txt"]
    b = load_bundle(out)
    assert b.control_every == 8 and b.nv == 3
    r = _cli("export-bundle", "paper-exp-adaptive", "--agent", "0", "-o", str(out))
    assert r.returncode == 2 and "already holds files" in r.stderr


@pytest.mark.parametrize(
    "args, needle",
    [
        (["paper-exp-adaptive", "--agent", "2"], "--agent 2: the scenario has 2 arms"),
        (["examples/custom-law/hold.toml", "--agent", "0"], 'controller.kind = "custom"'),
    ],
)
def test_export_bundle_refusals(tmp_path, args, needle):
    out = tmp_path / "b"
    r = _cli("export-bundle", *args, "-o", str(out))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and lines[0].startswith("coopmanip: error: ")
    assert not out.exists()


def test_ros2_verbs_without_rclpy_say_how_to_install(tmp_path):
    code = (
        "import sys; sys.modules['rclpy'] = None; from coopmanip.cli import main; "
        f"sys.exit(main(['ros2', 'run', 'paper-exp-adaptive', '--out', {str(tmp_path / 'o')!r}]))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and 'pip install "coopmanip[ros2]"' in lines[0]
    assert not (tmp_path / "o").exists()
