"""Real-time factors of the compiled core against the Python reference and the bare plant, in one run.

Run: .venv/bin/python benchmarks/realtime.py [--python-seconds S] [--ppc40k] [--skip-scaling]
(needs `make core`; one process, one thread: OMP/OPENBLAS threads are set to 1 below).

What it prints (issue 9's targets; absolute numbers swing up to 2x with machine load, the
ratios are measured in the same run):

1. ``paper-sim-adaptive`` (4 UR5, 1 kHz, 40 s): the whole compiled run (target >= 10x real
   time), and the Python implementation over the first ``--python-seconds`` (default 4 s; the
   full 40 s takes minutes), compared per simulated second (target: compiled >= 15x faster).
2. The compiled whole loop against the bare compiled plant of the same scene (zero torque, no
   logging, the same steps, ``coopmanip_core._core._step_n``): target <= 1.5x. Printed twice:
   without the scene's disturbances, and with them (they are part of the plant's forcing,
   evaluated at every integration stage, not of the control loop).
3. The per-agent control step inside the loop, (loop - disturbed plant) / (agents x control
   instants): this charges the agents with the loop's logging and sensors too, so it is an
   upper bound (targets: adaptive <= 8 us, PPC <= 3 us on UR5). ``benchmarks/core_laws.py``
   times the laws alone.
4. With ``--ppc40k``: ``paper-sim-ppc-1khz`` (``paper-sim-ppc`` sampled) at 40 kHz control (dt = 25 us)
   for the full 40 s (target: under 3 minutes). ``--continuous``: ``paper-sim-ppc`` in continuous time.
5. Scaling: 2, 4, 8, 16 UR5 around a flat box (``models.layouts.ring_of_arms``), the adaptive
   law holding it still, wall time per simulated second (should grow no worse than linearly),
   with each chain solver.
6. The chain solver alone: one dynamics evaluation and one plant step (RK4 + projection) of
   the same chains, block-wise (``sim/blockwise.py``, ``core/src/blockwise.cpp``, the
   compiled default) against Pinocchio's ``constraintDynamics``.

Items 1-3 run the compiled loop's default solver (block-wise); item 1 also times it on
``constraintDynamics``, the solver these targets were first measured with.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import time  # noqa: E402

import coopmanip_core as cc  # noqa: E402
import numpy as np  # noqa: E402

from coopmanip.app.build import build_run  # noqa: E402
from coopmanip.app.scenario import load_scenario  # noqa: E402
from coopmanip.control.adaptive import AdaptiveController, AdaptiveGains  # noqa: E402
from coopmanip.control.base import AgentContext  # noqa: E402
from coopmanip.conventions import rpy_from_matrix  # noqa: E402
from coopmanip.models.grasp import LoadDistribution  # noqa: E402
from coopmanip.models.layouts import ring_of_arms  # noqa: E402
from coopmanip.models.trajectory import ConstantPose  # noqa: E402
from coopmanip.sim.compiled import convert  # noqa: E402
from coopmanip.sim.config import SimulationConfig  # noqa: E402
from coopmanip.sim.plant import build_plant, consistent_state  # noqa: E402
from coopmanip.sim.runner import simulate  # noqa: E402


def timed_run(name: str, implementation: str, duration: float | None = None, **changes):
    """(wall s, simulated s, result, setup) of a built-in scenario; ``changes`` replace config fields."""
    scn, text = load_scenario(name)
    rs = build_run(scn, text)
    cfg = dataclasses.replace(rs.config, implementation=implementation, **changes)
    if duration is not None:
        cfg = dataclasses.replace(cfg, duration=duration)
    t0 = time.perf_counter()
    r = simulate(rs.plant, rs.controllers, rs.q0, rs.v0, cfg, rs.disturbances, rs.trajectory, rs.distribution)
    wall = time.perf_counter() - t0
    return wall, float(r.time[-1] + cfg.dt), r, rs, cfg


def bare_plant(rs, cfg, n_steps: int, disturbances: bool = False) -> float:
    """Wall time (s) of ``n_steps`` compiled plant steps at zero torque on the run's scene
    (with the scene's disturbances, evaluated at every stage as in the run, when asked)."""
    plant = convert.plant_from_python(rs.plant, cfg.solver())
    data = plant.create_data()
    forcing = convert.forcing_from_python(
        rs.plant, list(rs.disturbances) if disturbances else [], np.zeros(rs.plant.model.nv)
    )
    t0 = time.perf_counter()
    cc._core._step_n(plant, data, 0.0, rs.q0, rs.v0, cfg.dt, forcing, n_steps, cfg.scheme, cfg.project)
    return time.perf_counter() - t0


def loop_against_plant(name: str) -> None:
    wall, sim, r, rs, cfg = timed_run(name, "compiled")
    n_steps = int(round(sim / cfg.dt))
    plant = bare_plant(rs, cfg, n_steps)
    plant_d = bare_plant(rs, cfg, n_steps, disturbances=True)
    n_ctrl = n_steps // cfg.control_every
    per_agent = (wall - plant_d) / (len(rs.arms) * n_ctrl) * 1e6
    print(
        f"  {name}: compiled loop {wall:.2f} s for {sim:.3g} s simulated ({sim / wall:.1f}x real time, "
        f"{r.status}); bare compiled plant {plant:.2f} s, with the scene's disturbances {plant_d:.2f} s; "
        f"loop / plant = {wall / plant:.2f} ({wall / plant_d:.2f} with disturbances); "
        f"per-agent step inside the loop <= {per_agent:.1f} us"
    )


def ring_run(n: int, duration: float, implementation: str, solver: str | None = None) -> float:
    """Wall time per simulated second of ``n`` UR5 holding the ring's box with the adaptive law."""
    L = ring_of_arms(n)
    plant = build_plant(L.arms, L.grasps, L.obj)
    q0, v0 = consistent_state(plant, L.X_WO)
    offs = [g.p_EO_O for g in L.grasps]
    dist = LoadDistribution.create([1.0] * n, [1.0] * n, offs)
    traj = ConstantPose(L.X_WO.translation, rpy_from_matrix(L.X_WO.rotation))
    gains = AdaptiveGains(k_p=5.0, k_zeta=3.0, K_v=50.0)
    ctrls = [
        AdaptiveController(AgentContext(i, a, g, offs, dist, L.obj, trajectory=traj), gains)
        for i, (a, g) in enumerate(zip(L.arms, L.grasps))
    ]
    cfg = SimulationConfig(duration, log_every=10, implementation=implementation, chain_solver=solver)
    t0 = time.perf_counter()
    r = simulate(plant, ctrls, q0, v0, cfg, trajectory=traj, distribution=dist)
    assert r.status == "completed", r.events
    return (time.perf_counter() - t0) / duration


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--python-seconds", type=float, default=4.0)
    ap.add_argument("--ppc40k", action="store_true", help="also run paper-sim-ppc at 40 kHz for 40 s (2-3 min)")
    ap.add_argument(
        "--continuous",
        action="store_true",
        help="also run paper-sim-ppc in continuous time (its built-in control model) for 40 s (~2 min), "
        "and 0.3 s of it in both implementations",
    )
    ap.add_argument("--skip-scaling", action="store_true")
    args = ap.parse_args()

    print("1. paper-sim-adaptive (4 UR5, 1 kHz control, its scheme at 1 ms)")
    wall_c, sim_c, r_c, _, _ = timed_run("paper-sim-adaptive", "compiled")
    wall_p, sim_p, _, _, _ = timed_run("paper-sim-adaptive", "python", duration=args.python_seconds)
    per_c, per_p = wall_c / sim_c, wall_p / sim_p
    print(
        f"  compiled: {wall_c:.2f} s for {sim_c:.3g} s simulated = {1 / per_c:.1f}x real time ({r_c.status}; "
        "target >= 10x)"
    )
    print(f"  python:   {wall_p:.2f} s for {sim_p:.3g} s simulated = {1 / per_p:.2f}x real time")
    print(f"  compiled / python speed-up per simulated second: {per_p / per_c:.1f}x (target >= 15x)")
    other = "rk4" if r_c.attrs["scheme"] == "rk3" else "rk3"
    wall_o, sim_o, r_o, _, _ = timed_run("paper-sim-adaptive", "compiled", scheme=other)
    dp = float(np.abs(r_o.object_position - r_c.object_position).max())
    print(
        f"  compiled with {other} instead of {r_c.attrs['scheme']}: {wall_o:.2f} s = {sim_o / wall_o:.1f}x real time; "
        f"object position differs by at most {dp:.2g} m"
    )
    wall_k, sim_k, r_k, _, _ = timed_run("paper-sim-adaptive", "compiled", chain_solver="constraint_dynamics")
    print(
        f"  compiled on constraintDynamics: {wall_k:.2f} s = {sim_k / wall_k:.1f}x real time ({r_k.status}); "
        f"block-wise is {wall_k / sim_k / per_c:.2f}x faster"
    )

    print("2-3. whole compiled loop against the bare compiled plant (zero torque), same scene and steps")
    for name in ("paper-sim-adaptive", "paper-sim-ppc-1khz"):  # paper-sim-ppc itself runs in continuous time
        loop_against_plant(name)
    print("  targets: loop / plant <= 1.5; per-agent step adaptive <= 8 us, PPC <= 3 us")

    if args.ppc40k:
        print("4. paper-sim-ppc at 40 kHz control (dt = 25 us), full 40 s, RK4 and RK3")
        for scheme in ("rk4", "rk3"):
            wall, sim, r, _, _ = timed_run(
                "paper-sim-ppc-1khz", "compiled", dt=25e-6, control_rate=40e3, log_every=400, scheme=scheme
            )
            ev = "; ".join(e.message for e in r.events) or "no events"
            print(f"  {scheme}: {wall:.1f} s wall for {sim:.3g} s simulated ({r.status}: {ev}); target < 180 s")

    if args.continuous:
        print("4b. paper-sim-ppc in continuous time (Dormand-Prince, the laws at every stage), 40 s compiled")
        wall, sim, r, _, _ = timed_run("paper-sim-ppc", "compiled")
        a = r.attrs
        print(
            f"  {wall:.1f} s wall for {sim:.3g} s simulated ({r.status}); {a['continuous_steps']} steps, "
            f"{a['continuous_rejected']} rejected, {a['continuous_evaluations']} evaluations"
        )
        w_p, s_p, _, _, _ = timed_run("paper-sim-ppc", "python", duration=0.3)
        w_c, s_c, _, _, _ = timed_run("paper-sim-ppc", "compiled", duration=0.3)
        print(f"  first 0.3 s: Python {w_p:.2f} s, compiled {w_c:.3f} s: {w_p / w_c:.1f}x")

    if not args.skip_scaling:
        print("5. scaling: n UR5 around a box, adaptive law, 1 kHz, compiled, wall s per simulated s")
        print(f"  {'n':>3} {'block-wise':>11} {'per arm':>8} {'vs linear':>10} {'constraintDyn':>14} {'vs linear':>10}")
        base: dict[str, float] = {}
        for n in (2, 4, 8, 16):
            row = []
            for solver in ("blockwise", "constraint_dynamics"):
                w = ring_run(n, 2.0, "compiled", solver)
                base.setdefault(solver, w / 2)
                row.append((w, w / (base[solver] * n)))
            (wb, lb), (wk, lk) = row
            print(f"  {n:>3} {wb:11.3f} {wb / n:8.4f} {lb:9.2f}x {wk:14.3f} {lk:9.2f}x")

    print("6. the chain solver alone (compiled): one dynamics evaluation / one RK4 step with projection, us")
    for n in (2, 4, 8, 16):
        L = ring_of_arms(n)
        plant = build_plant(L.arms, L.grasps, L.obj)
        q, v = consistent_state(plant, L.X_WO)
        cells = []
        for solver in ("blockwise", "constraint_dynamics"):
            cp = convert.plant_from_python(plant, solver)
            d = cp.create_data()
            f = convert.forcing_from_python(plant, [], np.zeros(plant.model.nv))
            tau = np.zeros(plant.model.nv)
            k = 2000 // n
            t0 = time.perf_counter()
            cc._core._constraint_dynamics_n(cp, d, q, v, tau, k)
            t1 = time.perf_counter()
            cc._core._step_n(cp, d, 0.0, q, v, 1e-3, f, k, "rk4", True)
            t2 = time.perf_counter()
            cells.append(((t1 - t0) / k * 1e6, (t2 - t1) / k * 1e6))
        (eb, sb), (ek, sk) = cells
        print(
            f"  {n:>2} UR5: block-wise {eb:7.1f} / {sb:7.1f}; constraintDynamics {ek:7.1f} / {sk:7.1f}; "
            f"ratio {ek / eb:.2f} / {sk / sb:.2f}"
        )


if __name__ == "__main__":
    main()
