"""Ready-made closed chains (arms, grasps, object, object pose) for demos and tests.

These are not the paper's scenarios (those are scenario files); they are
small, well-conditioned layouts: every arm is far from singularities and
joint limits at the returned object pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .arm import ArmModel, load_arm
from .grasp import Grasp
from .object import RigidObject, box

__all__ = ["Layout", "four_ur5_box", "two_planar_widowx"]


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


def two_planar_widowx() -> Layout:
    """Two planar WidowX-like arms 0.603 m apart holding the 0.135 m, 62 g cuboid (NOTES.md)."""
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
