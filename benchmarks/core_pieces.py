"""The compiled core (coopmanip_core) against the Python reference, piece by piece, in one run.

Run: .venv/bin/python benchmarks/core_pieces.py [--repeat N]   (needs `make core`)

Per arm (UR5 of ``four_ur5_box``, planar WidowX of ``two_planar_widowx``), at seeded
random non-singular states: the task Jacobian J, the task-space dynamics
(``task_dynamics``: J, Jdot, J^-1, M_i, C_i, g_i), the task-space regressor Y_i
(``task_regressor``), and both together (what an adaptive agent needs per step).
Per plant (four UR5 + box, two planar WidowX + cuboid; friction, the paper's agent and
object disturbances at every stage, projection on): one ``step`` with RK4 and with
semi-implicit Euler at h = 1 ms.

Columns: Python reference; C++ called from Python (one binding call per piece, numpy in
and out); C++ inside C++ (the same piece looped in C++, ``_arm_terms_n`` / ``_step_n``:
what a C++ caller pays). Median over ``--repeat`` calls (``perf_counter_ns`` around each
call, GC off), in microseconds, and the ratio Python / C++. Absolute numbers swing up to
2x with machine load; the ratios are from the same run. A parity check of the timed
outputs is printed alongside (max normwise relative difference).
"""

from __future__ import annotations

import argparse
import gc
import statistics
import time

import coopmanip_core as cc
import numpy as np

from coopmanip.models import arm as A
from coopmanip.models.layouts import four_ur5_box, two_planar_widowx
from coopmanip.sim import plant as P
from coopmanip.sim.compiled import convert  # noqa: E402
from coopmanip.sim.disturbances import PaperAgentDisturbance, PaperObjectDisturbance
from coopmanip.sim.integrate import step

H = 1e-3


def median_us(fn, repeat: int, per: int = 1) -> float:
    """Median wall time of ``fn()`` in us, divided by ``per`` (calls made inside ``fn``)."""
    fn()  # warm up
    ts = []
    gc.disable()
    try:
        for _ in range(repeat):
            t0 = time.perf_counter_ns()
            fn()
            ts.append(time.perf_counter_ns() - t0)
    finally:
        gc.enable()
    return statistics.median(ts) / 1e3 / per


def rel(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


def row(name, t_py, t_c, t_in, parity):
    inner = f"{t_in:9.2f}" if t_in is not None else "        -"
    ratio_in = f"{t_py / t_in:7.1f}x" if t_in is not None else "       -"
    print(f"  {name:<30s} {t_py:9.2f} {t_c:9.2f} {inner}   {t_py / t_c:6.1f}x {ratio_in}   {parity:8.1e}")


def header(title):
    print(f"\n{title}")
    print(f"  {'piece':<30s} {'Python':>9s} {'C++/Py':>9s} {'C++/C++':>9s}   {'Py/C++':>7s} {'Py/inner':>8s}   parity")
    print(f"  {'':<30s} {'us':>9s} {'us':>9s} {'us':>9s}")


def arm_states(arm, n, rng):
    d = arm.create_data()
    out = []
    while len(out) < n:
        lo, hi = np.maximum(arm.position_lower, -np.pi), np.minimum(arm.position_upper, np.pi)
        q = rng.uniform(lo, hi)
        v, v_r, a_r = rng.normal(size=arm.nv), rng.normal(size=arm.task.dim), rng.normal(size=arm.task.dim)
        try:
            A.task_dynamics(arm, d, q, v)
        except A.SingularConfigurationError:
            continue
        out.append((q, v, v_r, a_r))
    return out


def bench_arm(arm, repeat, rng):
    carm = convert.arm_from_python(arm)
    pd, cd = arm.create_data(), carm.create_data()
    states = arm_states(arm, 16, rng)
    it = {"k": 0}

    def s():
        it["k"] = (it["k"] + 1) % len(states)
        return states[it["k"]]

    header(f"arm {arm.name} (nv = {arm.nv}, task dim {arm.task.dim}, {carm.nparams} parameters)")
    q, v, v_r, a_r = states[0]
    pieces = [
        (
            "J (task_jacobian)",
            lambda: A.task_jacobian(arm, pd, s()[0]),
            lambda: cc.task_jacobian(carm, cd, s()[0]),
            rel(cc.task_jacobian(carm, cd, q), A.task_jacobian(arm, pd, q)),
        ),
        (
            "M, C, g, J, J^-1 (task_dynamics)",
            lambda: A.task_dynamics(arm, pd, *s()[:2]),
            lambda: cc.task_dynamics(carm, cd, *s()[:2]),
            max(
                rel(getattr(cc.task_dynamics(carm, cd, q, v), k), getattr(A.task_dynamics(arm, pd, q, v), k))
                for k in "MCg"
            ),
        ),
        (
            "Y (task_regressor)",
            lambda: A.task_regressor(arm, pd, *s()),
            lambda: cc.task_regressor(carm, cd, *s()),
            rel(cc.task_regressor(carm, cd, q, v, v_r, a_r), A.task_regressor(arm, pd, q, v, v_r, a_r)),
        ),
    ]
    for name, f_py, f_c, par in pieces:
        row(name, median_us(f_py, repeat), median_us(f_c, repeat), None, par)

    def both_py():
        x = s()
        A.task_regressor(arm, pd, *x)
        A.task_dynamics(arm, pd, x[0], x[1])

    def both_c():
        x = s()
        cc.task_regressor(carm, cd, *x)
        cc.task_dynamics(carm, cd, x[0], x[1])

    n_in = 20  # calls per timed batch; the median is over batches
    t_in = median_us(lambda: cc._core._arm_terms_n(carm, cd, q, v, v_r, a_r, n_in), max(repeat // 5, 20), n_in)
    row("Y + task_dynamics (agent step)", median_us(both_py, repeat), median_us(both_c, repeat), t_in, 0.0)


def bench_plant(which, repeat, rng):
    L = four_ur5_box() if which == "ur5" else two_planar_widowx()
    n = len(L.arms)
    truth = [P.ArmTruth(link_mass_scale=1.1, viscous_friction=0.3, coulomb_friction=0.1, coulomb_smoothing=0.02)] * n
    plant = P.build_plant(L.arms, L.grasps, L.obj, truth)
    cp = convert.plant_from_python(plant)
    pd, cd = plant.create_data(), cp.create_data()
    task = plant.arms[0].task
    k = task.dim
    q0, v0 = P.consistent_state(plant, L.X_WO, task.lift(task.vec(rng.normal(size=6) * 0.3)))
    tau = rng.normal(size=plant.model.nv)
    tau[plant.object_v] = 0.0
    dists = [PaperAgentDisturbance(1, [1.0] * k, 2.0, 0.3), PaperObjectDisturbance([0.8] * k, 1.5, 0.1)]

    def forcing(t, q, v):  # the forcing closure of coopmanip.sim.runner.simulate
        tt = np.zeros(plant.model.nv)
        m = plant.object_v.start
        tt[:m] = tau[:m]
        w = None
        for d in dists:
            jt = d.joint_torque(plant, t, q, v)
            if jt is not None:
                tt[:m] += jt[:m]
            ow = d.object_wrench(plant, t, q, v)
            if ow is not None:
                w = ow if w is None else w + ow
        return tt, w

    F = convert.forcing_from_python(plant, dists, tau)
    header(
        f"plant {which}: {n} arms + object, nq = {plant.model.nq}, nv = {plant.model.nv}, "
        f"{6 * n} constraint rows, friction + paper disturbances, projection on"
    )
    for scheme in ("rk4", "semi_implicit_euler"):
        r_py = step(plant, pd, 0.0, q0, v0, H, forcing, scheme)
        r_c = cc.step(cp, cd, 0.0, q0, v0, H, F, scheme)
        par = max(rel(r_c.q, r_py.q), rel(r_c.v, r_py.v))
        t_py = median_us(lambda: step(plant, pd, 0.0, q0, v0, H, forcing, scheme), repeat)
        t_c = median_us(lambda: cc.step(cp, cd, 0.0, q0, v0, H, F, scheme), repeat)
        n_in = 10  # steps per timed batch; the median is over batches
        t_in = median_us(
            lambda: cc._core._step_n(cp, cd, 0.0, q0, v0, H, F, n_in, scheme, True), max(repeat // 2, 20), n_in
        )
        row(f"step {scheme}", t_py, t_c, t_in, par)
    tz = np.zeros(plant.model.nv)
    t_cd = median_us(lambda: cc._core._constraint_dynamics_n(cp, cd, q0, v0, tz, 10), max(repeat, 20), 10)
    print(f"  (one constrainedAcceleration inside C++, i.e. Pinocchio's constraintDynamics + friction: {t_cd:.2f} us)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1000, help="timed calls per piece (default 1000)")
    args = ap.parse_args()
    rng = np.random.default_rng(20261213)
    print(f"coopmanip_core against the Python reference; pin {cc.pin_version}; median of {args.repeat} calls")
    bench_arm(four_ur5_box().arms[0], args.repeat, rng)
    bench_arm(two_planar_widowx().arms[0], args.repeat, rng)
    bench_plant("ur5", max(args.repeat // 5, 50), rng)
    bench_plant("planar", max(args.repeat // 5, 50), rng)


if __name__ == "__main__":
    main()
