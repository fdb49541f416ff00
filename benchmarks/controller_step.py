"""Per-agent controller step time (one call ``controller(t, q_i, qdot_i)``) on a UR5
agent of ``paper_four_ur5``, against the targets 15 us (adaptive) and 8 us (PPC).

Run: .venv/bin/python benchmarks/controller_step.py [--passes N] [--pyinstrument]

States are realistic: each controller's own closed-loop run of the paper's
scenario (0.25 s, 1 kHz, exact sensing) is logged, and agent 0's logged
``(t_k, q_k, qdot_k)`` are replayed, in order and at their own times, into a
fresh controller per pass (so the adaptive estimates evolve and the PPC funnels
hold as in the run). The first call of each pass (PPC: funnel set-up and the
60 s pitch check) is not timed. Each timed call is wrapped in
``time.perf_counter_ns`` (overhead ~0.1 us, included); the garbage collector
is off while timing. Reported: median and p99 per call in microseconds and as
ratios to the target, all measured in this run; then a deterministic profile
(cProfile) of one pass: where the time goes.

* adaptive: ``AdaptiveController`` with ``AdaptiveGains(k_p=[5, 5, 2], k_zeta=3,
  K_v=400, delta=PaperDelta(0.5, 0.3, 0.7, 0.1))``, trajectory
  ``paper_simulation_trajectory(pi/6)``.
* PPC: ``PPCController`` with ``paper_ppc_gains``, trajectory
  ``paper_simulation_trajectory(pi/9)``.
"""

from __future__ import annotations

import argparse
import cProfile
import gc
import io
import pstats
import sys
import time

import numpy as np

from coopmanip.control.adaptive import AdaptiveController, AdaptiveGains, PaperDelta
from coopmanip.control.base import AgentContext
from coopmanip.control.ppc import PPCController, paper_ppc_gains
from coopmanip.models.grasp import LoadDistribution
from coopmanip.models.layouts import paper_four_ur5
from coopmanip.models.trajectory import paper_simulation_trajectory
from coopmanip.sim.config import SimulationConfig
from coopmanip.sim.plant import build_plant, consistent_state
from coopmanip.sim.runner import simulate

TARGET_US = {"adaptive": 15.0, "ppc": 8.0}
RUN_S = 0.25


def setup():
    L = paper_four_ur5()
    offs = [g.p_EO_O for g in L.grasps]
    dist = LoadDistribution.create([1] * 4, [0.6, 0.4, 0.75, 0.25], offs)
    plant = build_plant(L.arms, L.grasps, L.obj)
    q0, v0 = consistent_state(plant, L.X_WO)
    return L, offs, dist, plant, q0, v0


def factories(L, offs, dist):
    """name -> (make(i) -> controller, trajectory)."""
    tr_a = paper_simulation_trajectory(np.pi / 6)
    tr_p = paper_simulation_trajectory(np.pi / 9)
    ag = AdaptiveGains(k_p=[5, 5, 2], k_zeta=3, K_v=400, delta=PaperDelta(0.5, 0.3, 0.7, 0.1))
    pg = paper_ppc_gains(L.arms[0].task)

    def ctx(i, traj):
        return AgentContext(i, L.arms[i], L.grasps[i], offs, dist, L.obj, trajectory=traj)

    return {
        "adaptive": (lambda i: AdaptiveController(ctx(i, tr_a), ag), tr_a),
        "ppc": (lambda i: PPCController(ctx(i, tr_p), pg), tr_p),
    }


def record_states(plant, q0, v0, dist, make, traj):
    ctrls = [make(i) for i in range(plant.n_agents)]
    r = simulate(
        plant,
        ctrls,
        q0,
        v0,
        SimulationConfig(RUN_S, torque_limits=[np.full(6, 1e9)] * 4),
        trajectory=traj,
        distribution=dist,
    )
    if r.status != "completed":
        raise RuntimeError(f"state recording run {r.status}: {r.events}")
    a = r.agents[0]
    return r.time, a.q, a.dq


def time_pass(make, ts, qs, dqs) -> np.ndarray:
    c = make(0)
    c(ts[0], qs[0], dqs[0])  # set-up call, not timed
    out = np.empty(len(ts) - 1)
    clock = time.perf_counter_ns
    for k in range(1, len(ts)):
        t, q, dq = ts[k], qs[k], dqs[k]
        t0 = clock()
        c(t, q, dq)
        out[k - 1] = clock() - t0
    return out * 1e-3  # us


def profile_pass(make, ts, qs, dqs, top: int) -> str:
    c = make(0)
    c(ts[0], qs[0], dqs[0])
    pr = cProfile.Profile()
    pr.enable()
    for k in range(1, len(ts)):
        c(ts[k], qs[k], dqs[k])
    pr.disable()
    s = io.StringIO()
    st = pstats.Stats(pr, stream=s)
    total = st.total_tt
    n = len(ts) - 1
    rows = []
    for (file, line, func), (cc, nc, tt, ct, _) in st.stats.items():
        short = file.split("site-packages/")[-1].split("src/")[-1]
        rows.append((tt, ct, nc, f"{short}:{line}({func})" if line else func))
    rows.sort(reverse=True)
    lines = [
        f"  cProfile of one pass ({n} calls; profiled time {total / n * 1e6:.1f} us/call incl. profiler overhead)",
        f"  {'own %':>6} {'own us/call':>11} {'cum us/call':>11} {'calls/step':>10}  function",
    ]
    for tt, ct, nc, name in rows[:top]:
        lines.append(f"  {100 * tt / total:6.1f} {tt / n * 1e6:11.2f} {ct / n * 1e6:11.2f} {nc / n:10.1f}  {name}")
    # Cumulative time of the project's own functions: the pipeline stages.
    own = [r for r in rows if r[3].startswith("coopmanip/")]
    own.sort(key=lambda r: -r[1])
    lines.append("  project functions by cumulative time:")
    for tt, ct, nc, name in own[:top]:
        lines.append(f"  {100 * ct / total:6.1f}% {ct / n * 1e6:9.2f} us/call  {name}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--passes", type=int, default=20, help="replays of the recorded states per controller")
    ap.add_argument("--top", type=int, default=14, help="rows of the profile tables")
    ap.add_argument("--pyinstrument", action="store_true", help="also print a pyinstrument call tree (if installed)")
    args = ap.parse_args(argv)

    wall0 = time.perf_counter()
    L, offs, dist, plant, q0, v0 = setup()
    facs = factories(L, offs, dist)
    states = {name: record_states(plant, q0, v0, dist, make, traj) for name, (make, traj) in facs.items()}
    print(
        f"controller step time, agent 0 (UR5) of paper_four_ur5; states replayed from {RUN_S} s closed-loop "
        f"runs ({len(states['ppc'][0]) - 1} timed calls per pass, {args.passes} passes)"
    )
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}")
    results = {}
    for name, (make, _) in facs.items():
        ts, qs, dqs = states[name]
        time_pass(make, ts[:50], qs[:50], dqs[:50])  # warm-up
        gc.disable()
        try:
            samples = np.concatenate([time_pass(make, ts, qs, dqs) for _ in range(args.passes)])
        finally:
            gc.enable()
        results[name] = samples
    print(
        f"\n{'controller':<10} {'median us':>10} {'p99 us':>9} {'target us':>10} {'median/target':>14} "
        f"{'p99/target':>11}"
    )
    for name, s in results.items():
        med, p99, tgt = np.median(s), np.percentile(s, 99), TARGET_US[name]
        print(f"{name:<10} {med:10.1f} {p99:9.1f} {tgt:10.1f} {med / tgt:14.1f}x {p99 / tgt:10.1f}x")
    print("(ratios > 1: slower than the target by that factor)")

    print("\nwhere the time goes")
    for name, (make, _) in facs.items():
        ts, qs, dqs = states[name]
        print(f"\n[{name}]")
        print(profile_pass(make, ts, qs, dqs, args.top))
    if args.pyinstrument:
        try:
            from pyinstrument import Profiler
        except ImportError:
            print("\npyinstrument not installed; skipped")
        else:
            for name, (make, _) in facs.items():
                ts, qs, dqs = states[name]
                c = make(0)
                c(ts[0], qs[0], dqs[0])
                p = Profiler(interval=1e-4)
                p.start()
                for _ in range(3):
                    for k in range(1, len(ts)):
                        c(ts[k], qs[k], dqs[k])
                p.stop()
                print(f"\n[{name}] pyinstrument")
                print(p.output_text(unicode=False, color=False, show_all=False))
    print(f"\ntotal wall time {time.perf_counter() - wall0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
