"""Ready-made closed chains (arms, grasps, object, object pose) for demos and tests.

These are not the paper's scenarios (those are scenario files); they are
small, well-conditioned layouts: every arm is far from singularities and
joint limits at the returned object pose; the robots' collision bodies
(``coopmanip.models.collision``) of ``four_ur5_box`` stay at least 1 cm apart
there, those of ``paper_four_ur5`` do not touch along the paper's trajectory
(see its docstring).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .arm import ArmModel, load_arm
from .grasp import Grasp
from .object import RigidObject, box

__all__ = ["Layout", "four_ur5_box", "ring_of_arms", "two_planar_widowx", "paper_four_ur5"]


@dataclass(frozen=True, eq=False)
class Layout:
    arms: list[ArmModel]
    grasps: list[Grasp]
    obj: RigidObject
    X_WO: pin.SE3


def _yaw(a: float) -> np.ndarray:
    return pin.utils.rotate("z", a)


def four_ur5_box(robot: str = "ur5") -> Layout:
    """Four arms around a 0.6 x 0.3 x 0.1 m, 2 kg box at 0.35 m, tool z pointing into the box."""
    obj = box((0.6, 0.3, 0.1), 2.0)
    X_WO = pin.SE3(_yaw(0.1) @ pin.utils.rotate("y", 0.15), np.array([0.0, 0.0, 0.35]))
    # R_OE on the +x face: tool z along -x of the object, tool x up.
    R_px = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    sides = [(0.3, 0.0), (0.0, 0.15), (-0.3, 0.0), (0.0, -0.15)]
    arms, grasps = [], []
    for k, (x, y) in enumerate(sides):
        a = k * np.pi / 2
        grasps.append(Grasp.from_object_point(np.array([x, y, 0.0]), _yaw(a) @ R_px))
        d = np.hypot(x, y) + 0.45
        p_B = X_WO.rotation @ (d * np.array([np.cos(a), np.sin(a), 0.0])) + X_WO.translation
        p_B[2] = 0.0
        arms.append(load_arm(robot, pin.SE3(_yaw(a + np.pi + 0.1), p_B)))
    return Layout(arms, grasps, obj, X_WO)


def ring_of_arms(n: int, robot: str = "ur5", radius: float = 0.3) -> Layout:
    """``n`` arms evenly around a flat square object (side ``2 radius`` m, 0.1 m thick, 0.5 kg per arm)
    at 0.35 m, each grasping a point of the circle of ``radius`` with its tool z pointing to the centre.

    For scaling studies: the grasp points' centroid is the centre of mass (equal ``m*`` satisfy the
    centroid condition), and every arm reaches its grasp as in :func:`four_ur5_box` (base 0.45 m
    further out). With ``radius = 0.3`` the bases stand 2 pi 0.75 / n m apart (0.29 m for 16 UR5).
    """
    if n < 2:
        raise ValueError("ring_of_arms: at least 2 arms")
    obj = box((2 * radius, 2 * radius, 0.1), 0.5 * n)
    X_WO = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.35]))
    R_px = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    arms, grasps = [], []
    for k in range(n):
        a = 2 * np.pi * k / n
        u = np.array([np.cos(a), np.sin(a), 0.0])
        grasps.append(Grasp.from_object_point(radius * u, _yaw(a) @ R_px))
        p_B = (radius + 0.45) * u
        arms.append(load_arm(robot, pin.SE3(_yaw(a + np.pi + 0.1), p_B)))
    return Layout(arms, grasps, obj, X_WO)


def two_planar_widowx() -> Layout:
    """Two planar WidowX-like arms 0.603 m apart holding the 0.135 m, 62 g cuboid.

    The authors' figures; see docs/deviations.md.
    """
    obj = box((0.135, 0.044, 0.044), 0.062)
    X_WO = pin.SE3(pin.utils.rotate("y", 0.1), np.array([0.3015, 0.0, 0.15]))
    arms = [
        load_arm("planar_widowx"),
        load_arm("planar_widowx", pin.SE3(_yaw(np.pi), np.array([0.603, 0.0, 0.0]))),
    ]
    grasps = [
        Grasp.from_object_point(np.array([-0.0675, 0.0, 0.0]), np.eye(3)),
        Grasp.from_object_point(np.array([0.0675, 0.0, 0.0]), _yaw(np.pi)),
    ]
    return Layout(arms, grasps, obj, X_WO)


def paper_four_ur5(mass: float = 2.0, size: tuple[float, float, float] = (0.3, 0.3, 0.1)) -> Layout:
    """Four UR5 holding a box for the paper's simulation (values the paper leaves open).

    The box (default 0.3 x 0.3 x 0.1 m, 2 kg) is grasped on its +-y faces at
    x = +-0.125 m, tool z into the box, tool x along the box's z. At the paper's
    initial pose (roll -pi) the box's y axis is horizontal, so the desired
    pitch motion turns the box about the grasps' approach axes (UR5 wrist 3).
    Bases stand on the floor (z = 0), facing the box, 0.5 m beyond each grasp
    point along the approach axis and 0.35 m further out along the box's x,
    away from the neighbour on the same side (the two bases of a side stand
    0.825 m apart).

    Chosen by ``benchmarks/layout_search.py`` (grasp spacing, stand-off, splay,
    base height; IK along the whole adaptive trajectory, pitch amplitude pi/6,
    every 0.25 s; collision bodies from the URDF meshes): no layout of this
    family keeps 1 cm between all bodies, because at pitch pi/2 the two grasp
    points of a face stand one above the other and the two forearms must pass
    close to each other or to the box. This one has no contact at any sample
    (smallest clearance 0.6 mm: the forearm of agent 0 and the box at t = 31.8 s), worst
    task-Jacobian condition number 20.8 (2-norm), at least 0.81 rad to every
    joint limit. The former layout (x = +-0.1 m, stand-off 0.55 m, no splay)
    had the two bases of a side 0.1 m apart, overlapping by 0.024 m, and upper
    arm and forearm of neighbours passing 0.125 m through each other. The paper
    scenarios therefore set ``[check] collisions = "warn"`` (a deviation).
    ``X_WO`` is the paper's ``x_O(0) = [-0.225, -0.612, 0.161, -pi, pi/3, 0]``.
    """
    from ..conventions import matrix_from_rpy

    obj = box(size, mass)
    X_WO = pin.SE3(matrix_from_rpy([-np.pi, np.pi / 3, 0.0]), np.array([-0.225, -0.612, 0.161]))
    # The stand-off is measured at the trajectory's mid height, 0.25 m.
    X_ref = pin.SE3(X_WO.rotation, np.array([-0.225, -0.612, 0.25]))
    arms, grasps = [], []
    for sx in (1.0, -1.0):
        for sy in (1.0, -1.0):
            z_E = np.array([0.0, -sy, 0.0])
            x_E = np.array([0.0, 0.0, 1.0])
            R_OE = np.column_stack((x_E, np.cross(z_E, x_E), z_E))
            g = Grasp.from_object_point(np.array([0.125 * sx, size[1] / 2 * sy, 0.0]), R_OE)
            p_E = (X_ref * g.X_OE).translation
            side = np.sign(p_E[1] - X_ref.translation[1])
            out = np.sign(p_E[0] - X_ref.translation[0])
            p_B = np.array([p_E[0] + out * 0.35, p_E[1] + side * 0.5, 0.0])
            grasps.append(g)
            arms.append(load_arm("ur5", pin.SE3(_yaw(-side * np.pi / 2), p_B)))
    return Layout(arms, grasps, obj, X_WO)
