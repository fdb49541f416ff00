"""Wall time per simulated second: the Pinocchio plant against bare MuJoCo, same scene.

Run: .venv/bin/python benchmarks/plant_vs_mujoco.py [sim_seconds]

Scene: the four-UR5 chain holding the 2 kg box (``four_ur5_box``), started at
rest at the layout's object pose and held by constant *static holding
torques* computed here from the plant model (not zero torque): the
minimum-norm solution ``(tau, lambda)`` of the closed-chain statics
``g(q) = S^T tau + J_c^T lambda`` (``g`` = Pinocchio's generalized gravity,
``S`` selects the arm joints, the object's free-flyer gets no torque,
``J_c`` the grasp-constraint Jacobian). Both engines therefore simulate a
chain that should stay still. The equilibrium is open-loop unstable
(perturbations grow ~70x per second): the printed drift is each engine's
initial mismatch grown for the horizon. Pinocchio starts from round-off
(1e-14); MuJoCo from the quasi-static sag of its soft welds (~2e-7 m), so at
1 s it has drifted ~1e-6 m and, past ~2 s, the chain visibly falls (keep the
horizon at a few seconds at most if you change it).

* Pinocchio plant: :func:`coopmanip.sim.integrate.step`, scheme ``"rk4"``,
  projection onto the constraints after every step, h = 1 ms (four
  ``constraintDynamics`` calls + one projection per step, all from Python).
* MuJoCo: the model of :func:`coopmanip.sim.mujoco_scene.build_mujoco`
  (RK4, h = 1 ms, soft welds), ``mj_step`` in a bare loop with the torques
  in ``qfrc_applied``; no per-step state conversion.

Each engine is timed over the full horizon ``n_repeat`` times after a short
warm-up; the best run is reported (wall time, ``time.perf_counter``).
"""

from __future__ import annotations

import platform
import sys
import time

import mujoco
import numpy as np
import pinocchio as pin

from coopmanip.models.layouts import four_ur5_box
from coopmanip.sim.integrate import step
from coopmanip.sim.mujoco_scene import build_mujoco, get_state, set_state
from coopmanip.sim.plant import PlantModel, build_plant, consistent_state, constraint_residual, object_pose

H = 1e-3  # s


def holding_torques(plant: PlantModel, q: np.ndarray) -> tuple[np.ndarray, float]:
    """Arm torques (N m, plant nv with zero object entries) holding the chain still at ``q``.

    Returns the torques and the residual of the statics (N / N m), which is
    round-off if the closed chain can be held at all.
    """
    m, d = plant.model, plant.model.createData()
    g = pin.computeGeneralizedGravity(m, d, q)
    pin.computeJointJacobians(m, d, q)
    Jc = []
    for cm in plant.constraints:
        cd = cm.createData()
        cm.calc(m, d, cd)
        Jc.append(pin.getConstraintJacobian(m, d, cm, cd))
    Jc = np.vstack(Jc)
    n_arm = plant.object_v.start
    S_T = np.zeros((m.nv, n_arm))
    S_T[:n_arm, :n_arm] = np.eye(n_arm)
    K = np.hstack((S_T, Jc.T))
    # Minimum norm over (tau, lambda): the chain is over-actuated, and the
    # internal-force part of lambda is free; any exact solution holds it.
    x = np.linalg.lstsq(K, g, rcond=None)[0]
    tau = np.zeros(m.nv)
    tau[:n_arm] = x[:n_arm]
    return tau, float(np.abs(K @ x - g).max())


def run_plant(plant, q0, v0, tau, n_steps):
    data = plant.create_data()

    def hold(t, q, v):
        return tau, None

    q, v = q0.copy(), v0.copy()
    t0 = time.perf_counter()
    for k in range(n_steps):
        r = step(plant, data, k * H, q, v, H, hold, scheme="rk4", project=True)
        q, v = r.q, r.v
    return time.perf_counter() - t0, q, v


def run_mujoco(scene, q0, v0, tau, n_steps):
    m = scene.model
    d = mujoco.MjData(m)
    set_state(scene, d, q0, v0)
    d.qfrc_applied[scene.mj_v] = tau[scene.plant_v]
    mujoco.mj_forward(m, d)
    t0 = time.perf_counter()
    for _ in range(n_steps):
        mujoco.mj_step(m, d)
    wall = time.perf_counter() - t0
    return wall, d


def main(sim_seconds: float = 1.0, n_repeat: int = 3) -> None:
    L = four_ur5_box()
    plant = build_plant(L.arms, L.grasps, L.obj)
    scene = build_mujoco(plant, H)
    q0, v0 = consistent_state(plant, L.X_WO)
    tau, statics_res = holding_torques(plant, q0)
    n = int(round(sim_seconds / H))

    # Warm-up (imports, caches, first-call allocations) outside the timed runs.
    run_plant(plant, q0, v0, tau, 5)
    run_mujoco(scene, q0, v0, tau, 5)

    t_pin, t_mj = np.inf, np.inf
    for _ in range(n_repeat):
        w, q_pin, _ = run_plant(plant, q0, v0, tau, n)
        t_pin = min(t_pin, w)
        w, d = run_mujoco(scene, q0, v0, tau, n)
        t_mj = min(t_mj, w)
    q_mj, _ = get_state(scene, d)

    X0 = object_pose(plant, q0)
    drift = {}
    for name, q in (("pinocchio", q_pin), ("mujoco", q_mj)):
        X = object_pose(plant, q)
        drift[name] = (
            float(np.linalg.norm(X.translation - X0.translation)),
            float(np.linalg.norm(pin.log3(X0.rotation.T @ X.rotation))),
        )
    weld_pos, weld_rot = constraint_residual(plant, plant.create_data(), q_mj)

    print(
        f"plant_vs_mujoco: four_ur5_box, {sim_seconds:g} s simulated at h = {H * 1e3:g} ms ({n} steps), "
        f"best of {n_repeat}"
    )
    print(
        f"  python {platform.python_version()}, mujoco {mujoco.__version__}, pinocchio {pin.__version__}, "
        f"{platform.machine()}"
    )
    print(
        f"  torques: static holding torques from the plant (min-norm closed-chain statics, "
        f"residual {statics_res:.1e}), max |tau| = {np.abs(tau).max():.2f} N m"
    )
    print(f"  {'engine':<34s} {'wall s / sim s':>15s} {'x real time':>12s} {'object drift at the end':>26s}")
    rows = (
        ("Pinocchio plant (rk4 + projection)", t_pin, drift["pinocchio"]),
        ("MuJoCo mj_step (RK4, soft welds)", t_mj, drift["mujoco"]),
    )
    for name, wall, (dp, dth) in rows:
        print(f"  {name:<34s} {wall / sim_seconds:15.4f} {sim_seconds / wall:12.1f} {dp:12.2e} m {dth:9.2e} rad")
    print(f"  ratio Pinocchio / MuJoCo: {t_pin / t_mj:.1f}x")
    print(f"  MuJoCo weld closure at the end (Pinocchio's measure): {weld_pos:.1e} m, {weld_rot:.1e} rad")


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 1.0)
