"""Command-line interface ``coopmanip``. The library logs; only this module prints."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from . import __version__


def _demo(_: argparse.Namespace) -> int:
    import pinocchio as pin

    from .models import arm as A
    from .models.grasp import LoadDistribution, distribution_blocks, grasp_matrix
    from .models.layouts import four_ur5_box
    from .models.object import object_gravity

    np.set_printoptions(precision=4, suppress=True)
    ur5 = A.load_arm("ur5")
    d = ur5.create_data()
    q = ur5.home()
    m = ur5.model
    print(f"coopmanip {__version__} on Pinocchio {pin.__version__}")
    print(f"\nUR5 (example-robot-data): {m.nq} joints, end-effector frame {ur5.ee_frame!r}")
    print(f"{'joint':<22}{'lower':>9}{'upper':>9}{'vel':>8}{'effort':>9}{'mass':>9}")
    for j in range(1, m.njoints):
        k = m.idx_qs[j]
        print(
            f"{m.names[j]:<22}{m.lowerPositionLimit[k]:9.3f}{m.upperPositionLimit[k]:9.3f}"
            f"{m.velocityLimit[k]:8.2f}{m.effortLimit[k]:9.1f}{m.inertias[j].mass:9.3f}"
        )
    X = A.ee_placement(ur5, d, q)
    print(f"home q = {q}")
    print(f"X_WE at home: p = {X.translation} m")
    print(f"task Jacobian condition number {A.jacobian_condition(ur5, d, q):.2f}, "
          f"manipulability {A.manipulability(ur5, d, q):.4f}")
    print(f"gravity torque g(q) = {A.gravity_torque(ur5, d, q)} N m")

    L = four_ur5_box()
    offsets = [g.p_EO_O for g in L.grasps]
    dist = LoadDistribution.create([1, 1, 1, 1], [0.6, 0.4, 0.75, 0.25], offsets)
    R = L.X_WO.rotation
    blocks = distribution_blocks(dist, R, offsets)
    G = grasp_matrix([R @ p for p in offsets])
    res = np.abs(G.T @ np.vstack(blocks) - np.eye(6)).max()
    f_O = object_gravity(L.obj.parameters(), R)
    print(f"\nErhart-Hirche load distribution, 4 UR5 holding a {L.obj.mass:.1f} kg box "
          "(m* = 1, J* = 0.6, 0.4, 0.75, 0.25)")
    print(f"max |G^T G_M^+ - I6| = {res:.2e}")
    print(f"object wrench to hold it still f_O = {f_O} [N; N m]")
    for i, B in enumerate(blocks):
        print(f"  agent {i}: u_{i} = J_M{i} f_O = {B @ f_O}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="coopmanip", description=__doc__)
    parser.add_argument("--version", action="version", version=f"coopmanip {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("demo", help="print the UR5 model and a load distribution").set_defaults(func=_demo)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
