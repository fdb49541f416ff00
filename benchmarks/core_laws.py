"""Per-agent control-step time of the compiled laws (coopmanip_core) against the Python
reference, on a UR5 agent of ``paper_four_ur5``: adaptive and PPC.

Run: PYTHONPATH=<where coopmanip_core is installed> .venv/bin/python benchmarks/core_laws.py [--passes N]

States are realistic: each law's own closed-loop run of the paper's scenario (0.25 s,
1 kHz, exact sensing, Python controllers) is logged, and agent 0's logged
``(t_k, q_k, qdot_k)`` are replayed in order at their own times into a fresh controller
per pass (the adaptive estimates evolve, the PPC funnels hold as in the run). Four ways,
all from this one run:

* ``python``: the Python controller's ``__call__`` (``time.perf_counter_ns`` around each call);
* ``C++ wrapper``: ``CompiledController.__call__`` (the drop-in: returns a ``ControlOutput``
  with fresh numpy arrays), timed the same way;
* ``C++ step``: the bare binding ``_laws.step(law, data, t, q, dq)`` (outputs stay in C++);
* ``C++ inside``: ``_laws._time_steps``: the same steps in a C++ loop, each timed with
  ``steady_clock`` (no Python at all): the number the targets (adaptive <= 8 us, PPC <= 3 us)
  are about.

The first call of a pass (initialize; PPC: funnels) is not timed. The garbage collector is
off while timing. Reported: median and p99 per call (us), the ratios python / C++ and
C++ inside / target. Numbers swing up to 2x with load on the 2-core machines; compare the
ratios of one run.
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import time

import numpy as np
import pinocchio  # noqa: F401  (before coopmanip_core: libpinocchio_default.so)

from coopmanip.sim.config import SimulationConfig
from coopmanip.sim.runner import simulate

try:
    from coopmanip_core import _laws
    from coopmanip_core.agents import compile_controller
except ImportError as e:  # pragma: no cover
    raise SystemExit(f"coopmanip_core with the compiled laws is not importable ({e}); build core/ first") from e

# The same layout and laws as benchmarks/controller_step.py (run from this folder).
from controller_step import factories, setup  # noqa: E402

TARGET_US = {"adaptive": 8.0, "ppc": 3.0}
RUN_S = 0.25
DT = 1e-3


def record_states(plant, q0, v0, dist, make, traj):
    ctrls = [make(i) for i in range(plant.n_agents)]
    r = simulate(
        plant,
        ctrls,
        q0,
        v0,
        SimulationConfig(RUN_S, dt=DT, torque_limits=[np.full(6, 1e9)] * 4),
        trajectory=traj,
        distribution=dist,
    )
    if r.status != "completed":
        raise RuntimeError(f"state recording run {r.status}: {r.events}")
    a = r.agents[0]
    return np.asarray(r.time), np.ascontiguousarray(a.q), np.ascontiguousarray(a.dq)


def time_calls(call, init, ts, qs, dqs) -> np.ndarray:
    """ns per call of call(t, q, dq) over the sequence, after init(t0, q0, dq0) (untimed)."""
    init(ts[0], qs[0], dqs[0])
    out = np.empty(len(ts))
    clock = time.perf_counter_ns
    for k in range(len(ts)):
        t, q, dq = float(ts[k]), qs[k], dqs[k]
        t0 = clock()
        call(t, q, dq)
        out[k] = clock() - t0
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--passes", type=int, default=20, help="replays of the recorded states (C++ ways)")
    ap.add_argument("--python-passes", type=int, default=3, help="replays for the (slow) Python controller")
    args = ap.parse_args(argv)

    wall0 = time.perf_counter()
    L, offs, dist, plant, q0, v0 = setup()
    facs = factories(L, offs, dist)
    states = {name: record_states(plant, q0, v0, dist, make, traj) for name, (make, traj) in facs.items()}
    n = len(states["ppc"][0])
    print(
        f"control step time, agent 0 (UR5) of paper_four_ur5; states of {RUN_S} s closed-loop runs replayed "
        f"({n} timed calls per pass; C++ {args.passes} passes, Python {args.python_passes})"
    )
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}, load average {os.getloadavg()[0]:.2f}")

    rows = {}
    for name, (make, _) in facs.items():
        ts, qs, dqs = states[name]
        # Parity sanity check on the first states (the tests do the real one).
        py, cc = make(0), compile_controller(make(0), DT, RUN_S)
        py.initialize(ts[0], qs[0], dqs[0])
        cc.initialize(ts[0], qs[0], dqs[0])
        worst = max(
            np.abs(cc(t, q, dq).tau - (tp := py(t, q, dq).tau)).max() / np.abs(tp).max()
            for t, q, dq in zip(ts[:20], qs[:20], dqs[:20])
        )
        res = {}
        gc.disable()
        try:
            res["python"] = np.concatenate(
                [time_calls((c := make(0)).__call__, c.initialize, ts, qs, dqs) for _ in range(args.python_passes)]
            )
            w = []
            for _ in range(args.passes):
                c = compile_controller(make(0), DT, RUN_S)
                w.append(time_calls(c.__call__, c.initialize, ts, qs, dqs))
            res["C++ wrapper"] = np.concatenate(w)
            c = compile_controller(make(0), DT, RUN_S)
            law, data = c.law, c.data
            res["C++ step"] = np.concatenate(
                [
                    time_calls(lambda t, q, dq: _laws.step(law, data, t, q, dq), c.initialize, ts, qs, dqs)
                    for _ in range(args.passes)
                ]
            )
            res["C++ inside"] = c.time_steps(ts, qs, dqs, passes=args.passes).ravel()
        finally:
            gc.enable()
        rows[name] = (res, worst)

    print(f"\n{'law':<9} {'way':<12} {'median us':>10} {'p99 us':>9} {'python/this':>12} {'this/target':>12}")
    for name, (res, worst) in rows.items():
        py_med = np.median(res["python"])
        for way, s in res.items():
            med, p99 = np.median(s) * 1e-3, np.percentile(s, 99) * 1e-3
            tgt = f"{med / TARGET_US[name]:11.2f}x" if way == "C++ inside" else ""
            print(f"{name:<9} {way:<12} {med:10.2f} {p99:9.2f} {py_med * 1e-3 / med:11.1f}x {tgt:>12}")
        print(
            f"{'':<9} (target inside C++: {TARGET_US[name]:.0f} us; |tau_C++ - tau_py| / |tau_py| <= {worst:.1e} "
            "on the first 20 states)"
        )
    print(f"\ntotal wall time {time.perf_counter() - wall0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
