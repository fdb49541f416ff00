"""What an agent failure does, with and without the survivors' load-distribution update.

Four UR5 hold the box of `four_ur5_box` at a constant pose; agent 1 fails at
0.3 s, either going limp (still grasping, zero torque) or letting go. Each
controller runs once with the failure announced offline (survivors recompute
J_Mi without agent 1) and once without the update. Prints the worst and final
object position error after the failure.

Run: .venv/bin/python benchmarks/failure_update.py
"""

from __future__ import annotations

import numpy as np

from coopmanip.control.adaptive import AdaptiveController, AdaptiveGains
from coopmanip.control.base import AgentContext
from coopmanip.control.gravity import GravityCompensation
from coopmanip.control.ppc import Funnel, PPCController, PPCGains
from coopmanip.conventions import rpy_from_matrix
from coopmanip.models.grasp import LoadDistribution
from coopmanip.models.layouts import four_ur5_box
from coopmanip.models.trajectory import ConstantPose
from coopmanip.sim.config import AgentFailure, SimulationConfig
from coopmanip.sim.plant import build_plant, consistent_state
from coopmanip.sim.runner import simulate

T_FAIL, DURATION = 0.3, 1.0


def main() -> None:
    L = four_ur5_box()
    offs = [g.p_EO_O for g in L.grasps]
    dist = LoadDistribution.create([1] * 4, [0.6, 0.4, 0.75, 0.25], offs)
    plant = build_plant(L.arms, L.grasps, L.obj)
    q0, v0 = consistent_state(plant, L.X_WO)
    hold = ConstantPose(L.X_WO.translation, rpy_from_matrix(L.X_WO.rotation))
    ppc = PPCGains(0.05, 10.0, [Funnel(0.05, 0.5, 0.02, "abs")] * 6, [Funnel(0.5, 0.5, 0.3, "abs")] * 6)
    makers = {
        "gravity compensation": lambda ctx, u: GravityCompensation(ctx, u),
        "PPC": lambda ctx, u: PPCController(ctx, ppc, u),
        "adaptive": lambda ctx, u: AdaptiveController(ctx, AdaptiveGains(k_p=5, k_zeta=3, K_v=50), update_on_failure=u),
    }
    print(f"agent 1 fails at t = {T_FAIL} s; object position error after the failure (m)")
    print(f"{'controller':<22}{'mode':<9}{'update':<8}{'status':<11}{'worst':>11}{'final':>11}")
    for mode in ("limp", "release"):
        for name, make in makers.items():
            for update in (True, False):
                ctrls = [
                    make(AgentContext(i, a, g, offs, dist, L.obj, trajectory=hold, failures=[(T_FAIL, 1)]), update)
                    for i, (a, g) in enumerate(zip(L.arms, L.grasps))
                ]
                r = simulate(
                    plant,
                    ctrls,
                    q0,
                    v0,
                    SimulationConfig(DURATION, log_every=10, failures=[AgentFailure(1, T_FAIL, mode)]),
                    trajectory=hold,
                    distribution=dist,
                )
                err = np.linalg.norm(r.object_position - L.X_WO.translation, axis=1)[r.time >= T_FAIL]
                print(
                    f"{name:<22}{mode:<9}{'yes' if update else 'no':<8}{r.status:<11}{err.max():11.3e}{err[-1]:11.3e}"
                )


if __name__ == "__main__":
    main()
