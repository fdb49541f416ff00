"""The search behind `coopmanip.models.layouts.paper_four_ur5` (the paper gives no layout).

Four UR5 grasp the box on its +-y faces at x = +-a, y = +-b (object frame),
tool z into the box; each base stands on the floor at height h, a stand-off d
beyond its grasp point along the approach axis. For each candidate, IK is
solved along the adaptive trajectory (pitch amplitude pi/6, the harder one,
every 0.5 s over 40 s, warm-started) and the worst task-Jacobian condition
number (1-norm) and the smallest joint-limit margin are recorded. Prints the
candidates ranked by the worst condition number.

Run: .venv/bin/python benchmarks/layout_search.py
"""

from __future__ import annotations

import itertools

import numpy as np
import pinocchio as pin

from coopmanip.conventions import matrix_from_rpy
from coopmanip.models.arm import inverse_kinematics, jacobian_condition, load_arm
from coopmanip.models.grasp import Grasp
from coopmanip.models.trajectory import paper_simulation_trajectory


def candidate(a: float, b: float, d: float, h: float):
    X_ref = pin.SE3(matrix_from_rpy([-np.pi, np.pi / 3, 0.0]), np.array([-0.225, -0.612, 0.25]))
    arms, grasps = [], []
    for sx in (1.0, -1.0):
        for sy in (1.0, -1.0):
            z_E, x_E = np.array([0.0, -sy, 0.0]), np.array([0.0, 0.0, 1.0])
            g = Grasp.from_object_point(
                np.array([sx * a, sy * b, 0.0]), np.column_stack((x_E, np.cross(z_E, x_E), z_E))
            )
            p_E = (X_ref * g.X_OE).translation
            side = np.sign(p_E[1] - X_ref.translation[1])
            arms.append(
                load_arm(
                    "ur5", pin.SE3(pin.utils.rotate("z", -side * np.pi / 2), np.array([p_E[0], p_E[1] + side * d, h]))
                )
            )
            grasps.append(g)
    return arms, grasps


def evaluate(arms, grasps, ts, traj) -> tuple[float, float]:
    datas = [a.create_data() for a in arms]
    qs = [None] * len(arms)
    worst, margin = 0.0, np.inf
    for t in ts:
        X = traj.sample(t).X
        for i, (arm, d, g) in enumerate(zip(arms, datas, grasps)):
            r = inverse_kinematics(arm, d, X * g.X_OE, qs[i], tol=1e-9, max_iter=300)
            if not r.success:
                return np.inf, -np.inf
            qs[i] = r.q
            worst = max(worst, jacobian_condition(arm, d, r.q))
            margin = min(margin, float(np.min(np.minimum(r.q - arm.position_lower, arm.position_upper - r.q))))
    return worst, margin


def main() -> None:
    traj = paper_simulation_trajectory(np.pi / 6)
    ts = np.arange(0.0, 40.0 + 1e-9, 0.5)
    rows = []
    for a, b, d, h in itertools.product([0.1, 0.15], [0.1, 0.15], [0.45, 0.55, 0.65], [-0.1, 0.0, 0.1]):
        w, m = evaluate(*candidate(a, b, d, h), ts, traj)
        rows.append((w, m, a, b, d, h))
    rows.sort()
    print(f"{'worst cond':>11}{'min margin rad':>16}{'a':>6}{'b':>6}{'d':>6}{'h':>6}")
    for w, m, a, b, d, h in rows:
        print(f"{w:11.2f}{m:16.3f}{a:6.2f}{b:6.2f}{d:6.2f}{h:6.2f}")
    print("paper_four_ur5 uses a = 0.1, b = 0.15 (box half-width), d = 0.55, h = 0")


if __name__ == "__main__":
    main()
