"""The ROS 2 transport's speed on loopback: the lockstep loop, the round trip, the agent's own step.

Run: .venv/bin/python benchmarks/ros2_loop.py [--ticks N] [--duration-2 S] [--duration-4 S]

1. Lockstep ticks per second of ``coopmanip ros2 run`` (the plant node here, one agent process
   per arm, every tick waiting for every command): ``paper-exp-adaptive`` (2 planar arms, 120 Hz
   grid) and ``paper-sim-adaptive`` (4 UR5, 1 kHz grid); start-up (discovery, the first tick)
   excluded (the run's ``ros2_startup_s``), real-time factor against each grid's own rate.
2. Round trip joint state -> command with one agent process (``coopmanip ros2 agent`` on agent
   0 of ``paper-sim-adaptive``, a UR5, 1 kHz grid): this script publishes ``/bench/joint_states``
   and times until ``/bench/effort_controller/commands`` arrives (time.perf_counter_ns), one
   message outstanding, ``--ticks`` times; the readings are the in-process run's logged states.
   Median and p99 against the 1 ms budget of a 1 kHz loop.
3. The agent's own step on the same readings inside C++ (``_time_steps``, steady_clock around
   ``step`` only): what of the round trip is the law, and what is rclpy and DDS.

Every ratio is of numbers measured in this run (these machines are noisy: 2 cores, shared).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from coopmanip.app.build import build_run
from coopmanip.app.bundles import write_bundle
from coopmanip.app.run import run, with_duration
from coopmanip.app.scenario import load_scenario
from coopmanip.io.results import SimulationResult
from coopmanip.ros2 import interface as itf
from coopmanip.ros2.agent import load_bundle
from coopmanip.ros2.launch import hold_domain, ros2_run


def lockstep(name: str, duration: float, tmp: Path) -> dict:
    r = ros2_run(name, tmp / f"lockstep-{name}", duration=duration, figures=False)
    a = SimulationResult.load(tmp / f"lockstep-{name}" / "results.h5").attrs
    ticks, wall = int(a["ros2_ticks"]), float(a["ros2_lockstep_s"])
    period = float(a["control_period_s"])
    assert r.outcome.status == "completed", r.outcome.status
    return {
        "agents": int(a["ros2_processes"]),
        "ticks_per_s": ticks / wall,
        "tick_ms": 1e3 * wall / ticks,
        "grid_hz": 1.0 / period,
        "realtime": (ticks / wall) * period,
        "startup_s": float(a["ros2_startup_s"]),
    }


def readings(duration: float, tmp: Path):
    """Agent 0's logged (q, dq) of an in-process paper-sim-adaptive run, and its bundle."""
    scn, text = load_scenario("paper-sim-adaptive")
    scn = with_duration(scn, duration)
    out = run(scn, tmp / "inproc", text=text, figures=False, keep_result=True)
    res = out.result
    rs = build_run(scn, text)
    bundle = write_bundle(rs, 0, tmp / "bundle0")
    return res.agents[0].q, res.agents[0].dq, bundle


def round_trip(bundle: Path, Q, DQ, ticks: int) -> np.ndarray:
    """Per-tick joint state -> command times (ns) through one agent process."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    names = list(load_bundle(bundle).joints)
    with hold_domain() as d:
        env = os.environ | {"ROS_DOMAIN_ID": str(d), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        agent = subprocess.Popen(
            [sys.executable, "-m", "coopmanip.cli", "ros2", "agent", str(bundle), "--ns", "/bench"],
            env=env,
            stderr=subprocess.DEVNULL,
        )
        ctx = Context()
        rclpy.init(context=ctx, domain_id=d, signal_handler_options=SignalHandlerOptions.NO)
        got: list[int] = []
        try:
            node = rclpy.create_node("bench", context=ctx)
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(node)
            pub = node.create_publisher(JointState, "/bench/joint_states", itf.qos())
            node.create_subscription(
                Float64MultiArray, "/bench/effort_controller/commands", lambda m: got.append(1), itf.qos()
            )
            deadline = time.monotonic() + 60
            while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
                ex.spin_once(timeout_sec=0.05)
            time.sleep(0.5)  # let the agent's publishers match too
            out = np.empty(ticks, dtype=np.int64)
            for k in range(ticks):
                r = k % len(Q)
                msg = JointState(name=names, position=itf.float_array(Q[r]), velocity=itf.float_array(DQ[r]))
                n0 = len(got)
                t0 = time.perf_counter_ns()
                pub.publish(msg)
                while len(got) == n0:
                    ex.spin_once(timeout_sec=1.0)
                out[k] = time.perf_counter_ns() - t0
        finally:
            ctx.try_shutdown()
            agent.terminate()
            agent.wait(timeout=10)
    return out


def agent_step(bundle: Path, Q, DQ, ticks: int) -> np.ndarray:
    """The bundle's law stepped inside C++ on the same readings (ns per step)."""
    from coopmanip_core import _laws

    b = load_bundle(bundle)
    n = min(ticks, len(Q))
    ts = np.array([b.instant(k) for k in range(n)])
    return _laws._time_steps(
        b.law, b.law.create_data(), ts, np.ascontiguousarray(Q[:n]), np.ascontiguousarray(DQ[:n]), 3
    )[1:].ravel()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=2000, help="round trips timed (default 2000)")
    ap.add_argument("--duration-2", type=float, default=10.0, help="paper-exp-adaptive's run (s; 120 Hz)")
    ap.add_argument("--duration-4", type=float, default=2.0, help="paper-sim-adaptive's run (s; 1 kHz)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        print("lockstep loop (ros2 run; start-up excluded):")
        rows = [
            lockstep("paper-exp-adaptive", args.duration_2, tmp),
            lockstep("paper-sim-adaptive", args.duration_4, tmp),
        ]
        for r in rows:
            print(
                f"  {r['agents']} agents: {r['ticks_per_s']:.0f} ticks/s ({r['tick_ms']:.2f} ms/tick; grid "
                f"{r['grid_hz']:.0f} Hz: {r['realtime']:.2f}x real time), start-up {r['startup_s']:.2f} s"
            )
        print(f"  4 agents / 2 agents, time per tick: {rows[1]['tick_ms'] / rows[0]['tick_ms']:.2f}")
        Q, DQ, bundle = readings(max(args.ticks / 1000.0, 0.5) + 0.01, tmp)
        rt = round_trip(bundle, Q, DQ, args.ticks) / 1e3  # us
        step = agent_step(bundle, Q, DQ, args.ticks) / 1e3
        med, p99 = np.median(rt), np.percentile(rt, 99)
        print(f"round trip joint state -> command, 1 agent (UR5, adaptive), {args.ticks} ticks:")
        print(f"  median {med:.0f} us, p99 {p99:.0f} us, max {rt.max():.0f} us")
        print(f"  against the 1000 us budget of 1 kHz: median {med / 1e3:.2f}, p99 {p99 / 1e3:.2f}")
        print(f"  agent's own step inside C++: median {np.median(step):.1f} us, p99 {np.percentile(step, 99):.1f} us")
        print(f"  step / round trip (median): {np.median(step) / med:.3f}; the rest is rclpy, serialization and DDS")


if __name__ == "__main__":
    main()
