"""Worst residual of every model identity over seeded random states (for release notes).

Run: .venv/bin/python benchmarks/identity_residuals.py [n_states]
The tests assert these identities with stated tolerances; this prints the
measured worst case so regressions in accuracy are visible.
"""

from __future__ import annotations

import sys

import numpy as np
import pinocchio as pin

from coopmanip import conventions as cv
from coopmanip.dynamics.coupled import AgentState, coupled_dynamics
from coopmanip.models import arm as A
from coopmanip.models.chain import solve_chain_state
from coopmanip.models.grasp import LoadDistribution, distribution_matrix, grasp_matrix, internal_wrench_projector
from coopmanip.models.layouts import four_ur5_box, two_planar_widowx
from coopmanip.models.object import box, object_coriolis_matrix, object_gravity, object_mass_matrix, object_regressor

H = 1e-6


def main(n: int = 50) -> None:
    rng = np.random.default_rng(0)
    worst: dict[str, float] = {}

    def rec(name: str, val: float) -> None:
        worst[name] = max(worst.get(name, 0.0), float(val))

    for _ in range(n):
        z1, z2 = cv.quat_normalize(rng.normal(size=4)), cv.quat_normalize(rng.normal(size=4))
        rec(
            "quat product = rotation product",
            np.abs(
                cv.matrix_from_quat(cv.quat_product(z1, z2)) - cv.matrix_from_quat(z1) @ cv.matrix_from_quat(z2)
            ).max(),
        )
        eta = np.array([rng.uniform(-3, 3), np.sign(rng.normal()) * (np.pi / 2 - 1e-3), rng.uniform(-3, 3)])
        R = cv.matrix_from_rpy(eta)
        rec(
            "rpy round trip, 1e-3 rad from pitch +-pi/2 (matrix)",
            np.abs(cv.matrix_from_rpy(cv.rpy_from_matrix(R)) - R).max(),
        )
        rec("rpy round trip, 1e-3 rad from pitch +-pi/2 (angles)", np.abs(cv.rpy_from_matrix(R) - eta).max())
        th = rng.uniform(-1.5, 1.5)
        J = cv.representation_jacobian(np.array([0.0, th, 0.0]))
        s = abs(np.sin(th))
        rec("||J_O|| formula (relative)", abs(np.linalg.norm(J, 2) / np.sqrt((s + 1) / (1 - s * s)) - 1))
        rec("||J_O^-1|| formula (relative)", abs(np.linalg.norm(np.linalg.inv(J), 2) / np.sqrt(1 + s) - 1))

    for name in ("ur5", "panda", "planar_widowx"):
        arm = A.load_arm(name)
        d = arm.create_data()
        theta = A.inertial_parameters(arm)
        for _ in range(n):
            q = arm.home() + rng.uniform(-0.5, 0.5, arm.nv)
            v, vr, ar = (rng.normal(size=arm.nv) for _ in range(3))
            Jfd = (A.ee_placement(arm, d, q + H * v).translation - A.ee_placement(arm, d, q - H * v).translation) / (
                2 * H
            )
            rec(f"{name}: J v vs FD (linear)", np.abs(A.ee_jacobian(arm, d, q)[:3] @ v - Jfd).max())
            Jd = (A.ee_jacobian(arm, d, q + H * v) - A.ee_jacobian(arm, d, q - H * v)) / (2 * H)
            rec(f"{name}: Jdot vs FD", np.abs(A.ee_jacobian_dot(arm, d, q, v) - Jd).max())
            Md = (A.mass_matrix(arm, d, q + H * v) - A.mass_matrix(arm, d, q - H * v)) / (2 * H)
            N = Md - 2 * A.coriolis_matrix(arm, d, q, v)
            rec(f"{name}: joint Mdot - 2C skew (FD)", np.abs(N + N.T).max())
            rhs = A.mass_matrix(arm, d, q) @ ar + A.coriolis_matrix(arm, d, q, v) @ vr + A.gravity_torque(arm, d, q)
            rec(
                f"{name}: joint Y theta = M a_r + C v_r + g",
                np.abs(A.joint_regressor(arm, d, q, v, vr, ar) @ theta - rhs).max(),
            )
            if not arm.is_redundant:
                td = A.task_dynamics(arm, d, q, v)
                Mt = (A.task_dynamics(arm, d, q + H * v, v).M - A.task_dynamics(arm, d, q - H * v, v).M) / (2 * H)
                N = Mt - 2 * td.C
                rec(f"{name}: task Mdot - 2C skew (FD, relative)", np.abs(N + N.T).max() / np.abs(td.M).max())
                k = arm.task.dim
                vt, at = rng.normal(size=k), rng.normal(size=k)
                rec(
                    f"{name}: task Y theta = M a_r + C v_r + g",
                    np.abs(A.task_regressor(arm, d, q, v, vt, at) @ theta - (td.M @ at + td.C @ vt + td.g)).max(),
                )

    for _ in range(n):
        b = box(tuple(rng.uniform(0.05, 0.5, 3)), rng.uniform(0.5, 3))
        th = b.parameters()
        th[1:4] = rng.normal(size=3) * 0.05 * th[0]
        R = pin.exp3(rng.normal(size=3))
        v, vr, ar = (rng.normal(size=6) for _ in range(3))
        w = v[3:]
        Md = (object_mass_matrix(th, pin.exp3(w * H) @ R) - object_mass_matrix(th, pin.exp3(-w * H) @ R)) / (2 * H)
        N = Md - 2 * object_coriolis_matrix(th, R, v)
        rec("object Mdot - 2C skew (FD)", np.abs(N + N.T).max())
        rhs = object_mass_matrix(th, R) @ ar + object_coriolis_matrix(th, R, v) @ vr + object_gravity(th, R)
        rec("object Y theta = M a_r + C v_r + g", np.abs(object_regressor(R, v, vr, ar) @ th - rhs).max())
        m = rng.uniform(0.3, 2, 4)
        P = rng.normal(size=(4, 3)) * 0.3
        P -= (m[:, None] * P).sum(0) / m.sum()
        Js = [np.eye(3) * j for j in rng.uniform(0.2, 1, 4)]
        for method in ("erhart_hirche", "moore_penrose", "equal"):
            dist = LoadDistribution.create(m, Js, list(P), method)
            G = grasp_matrix([R @ p for p in P])
            GM = distribution_matrix(dist, R, list(P))
            rec(f"G^T G_M^+ = I6 ({method})", np.abs(G.T @ GM - np.eye(6)).max())
            rec(f"G^T (I - G_M^+ G^T) = 0 ({method})", np.abs(G.T @ internal_wrench_projector(G, GM)).max())

    for lay in (four_ur5_box(), two_planar_widowx()):
        task = lay.arms[0].task
        datas = [a.create_data() for a in lay.arms]
        for _ in range(max(3, n // 10)):
            v_O = task.lift(task.vec(rng.normal(size=6) * 0.5))
            st = solve_chain_state(lay.arms, datas, lay.grasps, lay.X_WO, v_O)
            for a, d, g, q, v in zip(lay.arms, datas, lay.grasps, st.q, st.v):
                X_WE = A.ee_placement(a, d, q)
                rec(
                    f"{task.name}: object pose from each agent",
                    np.abs((X_WE * g.X_EO).homogeneous - lay.X_WO.homogeneous).max(),
                )
            ag = lambda qs: [AgentState(a, d, g, q, v) for a, d, g, q, v in zip(lay.arms, datas, lay.grasps, qs, st.v)]
            cd = coupled_dynamics(ag(st.q), lay.obj)
            Mp = coupled_dynamics(ag([q + H * v for q, v in zip(st.q, st.v)]), lay.obj).M
            Mm = coupled_dynamics(ag([q - H * v for q, v in zip(st.q, st.v)]), lay.obj).M
            N = (Mp - Mm) / (2 * H) - 2 * cd.C
            rec(f"{task.name}: Lemma 1, M~dot - 2C~ skew (FD, relative)", np.abs(N + N.T).max() / np.abs(cd.M).max())

    width = max(len(k) for k in worst)
    for k, val in worst.items():
        print(f"{k:<{width}}  {val:.2e}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 50)
