"""End-to-end real-time factor of each built-in scenario against its bare physics.

For each scenario: the full closed loop (controllers, disturbances, logging)
for DURATION simulated seconds, then the same plant alone (zero torque, no
disturbances, no logging beyond the runner's own) for the same time, in the
same process, one after the other. Prints wall time per simulated second,
the real-time factor and the ratio closed-loop / bare physics. Targets (issue 5,
one core): paper-sim-adaptive at >= 25x real time and within 3x of its bare physics.

Run: .venv/bin/python benchmarks/realtime.py [DURATION]
"""

from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np

from coopmanip.app.build import build_run
from coopmanip.app.scenario import builtin_scenarios, load_scenario
from coopmanip.sim.runner import simulate


def zero(n):
    return lambda t, q, dq: np.zeros(n)


def main(duration: float = 2.0) -> None:
    print(f"{duration:g} s simulated per scenario; wall time per simulated second (lower is better)")
    print(f"{'scenario':<24}{'closed loop':>13}{'bare plant':>12}{'x real time':>13}{'loop/plant':>12}  status")
    for name in builtin_scenarios():
        scn, text = load_scenario(name)
        rs = build_run(scn, text)
        cfg = dataclasses.replace(rs.config, duration=duration)
        t0 = time.perf_counter()
        r = simulate(rs.plant, rs.controllers, rs.q0, rs.v0, cfg, rs.disturbances, rs.trajectory, rs.distribution)
        loop = (time.perf_counter() - t0) / max(r.time[-1] + cfg.dt, 1e-9)
        t0 = time.perf_counter()
        rb = simulate(
            rs.plant,
            [zero(a.nv) for a in rs.arms],
            rs.q0,
            rs.v0,
            dataclasses.replace(cfg, failures=[], log_every=max(cfg.log_every, 10)),
        )
        bare = (time.perf_counter() - t0) / max(rb.time[-1] + cfg.dt, 1e-9)
        print(f"{name:<24}{loop:12.3f}s{bare:11.3f}s{1 / loop:13.3f}{loop / bare:12.2f}  {r.status}")
    print("target paper-sim-adaptive: x real time >= 25 and loop/plant <= 3")


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 2.0)
