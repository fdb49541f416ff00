"""The search behind `coopmanip.models.layouts.paper_four_ur5` (the paper gives no layout), collisions included.

Four UR5 grasp the 0.3 x 0.3 x 0.1 m box on its +-y faces at x = +-a (object
frame), tool z into the box. Each base stands at height h, facing the box, a
stand-off d beyond its grasp point along the approach axis (world y) and a
splay s further out along the box's x (away from its neighbour on the same
side). For each candidate, IK is solved along the adaptive trajectory (pitch
amplitude pi/6, the harder one, every 0.25 s over 40 s, warm-started), and
recorded are: the worst task-Jacobian condition number (2-norm, as
``coopmanip check`` prints it), the smallest joint-limit margin (rad), and the
smallest clearance (m) between the robots' collision bodies (URDF collision
meshes as convex hulls, coal; arm-arm including the bases, arm-object except
each arm's wrist 3 and tool, which hold the box; see
``coopmanip.models.collision``); negative is a penetration depth.

Selection: a candidate is admissible when its clearance is at least 0.02 m
(twice ``coopmanip check``'s margin, against misses between samples). None is:
at pitch pi/2 the box's x axis is vertical, the two grasp points of a face
stand one above the other, and the two forearms of a side pass close to each
other or to the box. Then: no contact (clearance > 0), bases on the floor
(h = 0), smallest worst condition number.

Result (pin 4.1.0, coal 3.0.3; this script's printout):

* the former layout (a = 0.1, d = 0.55, s = 0, h = 0; bases of a side 0.1 m
  apart) collides: base links overlap by 0.024 m, and the upper arm of agent 0
  passes 0.125 m through the forearm of agent 2 (t = 18.8 s);
* without splay (s <= 0.2) every candidate penetrates by 0.05 to 0.14 m; giving
  one arm per side the mirrored shoulder branch (``flip``, the UR5 home's mirror
  image ``MIRRORED_HOME``) does not help (forearms then cross by 0.09 m or more);
  turning the tool about its axis changes only wrist 3;
* with s = 0.35 some candidates do not touch at the samples: chosen a = 0.125, d = 0.5,
  s = 0.35, h = 0: clearance 0.0006 m at the samples (forearm of agent 0 and the
  box, t = 31.8 s), worst condition number 20.8, joint margin 0.81 rad; the best without
  contact at any height is h = -0.1 (clearance 0.006 m, condition 20.3), which
  needs bases below the floor. The paper scenarios state the sub-millimetre clearance
  and set ``[check] collisions = "warn"``.

Run: .venv/bin/python benchmarks/layout_search.py   (about three minutes on one core)
"""

from __future__ import annotations

import dataclasses
import itertools
import time

import numpy as np
import pinocchio as pin

from coopmanip.conventions import matrix_from_rpy
from coopmanip.models.arm import inverse_kinematics, jacobian_condition, load_arm
from coopmanip.models.collision import arm_geometry, object_body, scene_clearances
from coopmanip.models.grasp import Grasp
from coopmanip.models.trajectory import paper_simulation_trajectory

MARGIN = 0.01  # m, as coopmanip check
ADMISSIBLE = 2 * MARGIN  # m
SIZE = (0.3, 0.3, 0.1)


#: The UR5 home's mirror image: the same tool pose with the shoulder offset on the other side
#: (shoulder pan turned by about pi, the lift, elbow and wrists mirrored), from IK started at
#: (pi, -pi + 1.2, -1.6, -pi + 1.9, -pi/2, 0).
MIRRORED_HOME = (3.496, -2.408, -0.872, 1.643, -1.595, -2.788)


def _with_home(arm, home):
    """``arm`` whose IK warm start (home) is ``home``: IK then follows that branch."""
    return dataclasses.replace(arm, description=dataclasses.replace(arm.description, home=tuple(home)))


def candidate(
    a: float, d: float, s: float, flip: tuple[int, ...] = (), roll: float = 0.0, b: float = SIZE[1] / 2, h: float = 0.0
):
    """Arms and grasps of one candidate (the construction of ``paper_four_ur5``); the arms
    numbered in ``flip`` start from the mirrored home."""
    X_ref = pin.SE3(matrix_from_rpy([-np.pi, np.pi / 3, 0.0]), np.array([-0.225, -0.612, 0.25]))
    arms, grasps = [], []
    for sx in (1.0, -1.0):
        for sy in (1.0, -1.0):
            z_E, x_E = np.array([0.0, -sy, 0.0]), np.array([0.0, 0.0, 1.0])
            R_OE = np.column_stack((x_E, np.cross(z_E, x_E), z_E)) @ pin.utils.rotate("z", roll)
            g = Grasp.from_object_point(np.array([sx * a, sy * b, 0.0]), R_OE)
            p_E = (X_ref * g.X_OE).translation
            side = np.sign(p_E[1] - X_ref.translation[1])
            out = np.sign(p_E[0] - X_ref.translation[0])
            p_B = np.array([p_E[0] + out * s, p_E[1] + side * d, h])
            arm = load_arm("ur5", pin.SE3(pin.utils.rotate("z", -side * np.pi / 2), p_B))
            arms.append(_with_home(arm, MIRRORED_HOME) if len(arms) in flip else arm)
            grasps.append(g)
    return arms, grasps


def evaluate(arms, grasps, ts, traj) -> tuple[float, float, float, str]:
    """Worst condition number, smallest joint margin (rad), smallest clearance (m) and its pair."""
    datas = [a.create_data() for a in arms]
    qs: list = [None] * len(arms)
    worst, margin = 0.0, np.inf
    samples, poses = [], []
    for t in ts:
        X = traj.sample(t).X
        for i, (arm, d, g) in enumerate(zip(arms, datas, grasps)):
            r = inverse_kinematics(arm, d, X * g.X_OE, qs[i], tol=1e-9, max_iter=500)
            if not r.success:
                return np.inf, -np.inf, -np.inf, f"IK fails at t = {t:.1f} s"
            qs[i] = r.q
            J = jacobian_condition(arm, d, r.q)
            worst = max(worst, J)
            margin = min(margin, float(np.min(np.minimum(r.q - arm.position_lower, arm.position_upper - r.q))))
        samples.append([q.copy() for q in qs])
        poses.append(X)
    geoms = [arm_geometry(a) for a in arms]
    # everything closer than 5 cm, so that the smallest clearance is known even when admissible
    cl = scene_clearances(geoms, object_body(SIZE), ts, samples, poses, 0.05)
    if not cl:
        return worst, margin, 0.05, "all >= 0.05"
    c = cl[0]
    return worst, margin, c.distance, f"{c.first} {c.second} t={c.time:.1f}"


def main() -> None:
    traj = paper_simulation_trajectory(np.pi / 6)
    ts = np.arange(0.0, 40.0 + 1e-9, 0.25)
    rows = []
    t0 = time.perf_counter()
    grid = itertools.product([0.1, 0.125, 0.15], [0.45, 0.5, 0.55], [0.0, 0.1, 0.2, 0.3, 0.35, 0.4], [-0.1, 0.0, 0.1])
    for a, d, s, h in grid:
        w, m, c, pair = evaluate(*candidate(a, d, s, h=h), ts, traj)
        rows.append((c < ADMISSIBLE, w, m, c, a, d, s, h, pair))
    # admissible first, then no contact on the floor, then no contact, then the rest; by condition number
    rows.sort(key=lambda r: (r[0], not (r[3] > 0 and r[7] == 0.0), not r[3] > 0, r[1]))
    print(f"{len(rows)} candidates in {time.perf_counter() - t0:.0f} s; admissible: clearance >= {ADMISSIBLE} m")
    print(
        f"{'admissible':>10}{'worst cond':>11}{'margin rad':>11}{'clear m':>9}{'a':>6}{'d':>6}{'s':>6}{'h':>6}  closest"
    )
    for bad, w, m, c, a, d, s, h, pair in rows:
        print(f"{'no' if bad else 'yes':>10}{w:11.2f}{m:11.3f}{c:9.3f}{a:6.3f}{d:6.2f}{s:6.2f}{h:6.2f}  {pair}")
    print("former paper_four_ur5: a = 0.1, d = 0.55, s = 0, h = 0 ->", evaluate(*candidate(0.1, 0.55, 0.0), ts, traj))
    print("paper_four_ur5: a = 0.125, d = 0.5, s = 0.35, h = 0 ->", evaluate(*candidate(0.125, 0.5, 0.35), ts, traj))
    print("flip (mirrored shoulder, agent 0): ", evaluate(*candidate(0.125, 0.5, 0.35, flip=(0,)), ts, traj))


if __name__ == "__main__":
    main()
