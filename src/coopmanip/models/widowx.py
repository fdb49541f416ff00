"""The planar three-joint WidowX-like arm of the paper's experiment.

Parameters are the figures from the authors' experiment code (the public
repository MatteoMast/widowx, commit 66f629d; docs/deviations.md); the URDF shipped in ``urdf/`` is the
output of :func:`planar_widowx_urdf` with the defaults (a test checks it).

Assumptions where the facts stop (also in docs/deviations.md):
  * links lie along their local x axis, joints rotate about y; link 1's
    "across" offset is along local z;
  * each link's centre of mass is at half its length, its inertia about the
    centre of mass is ``m L^2 / 12`` about y and z (a slender rod), ~0 about x;
  * rotor mass i belongs to the servo of joint i, which sits at joint i: a
    point mass at the distal end of link i-1 (the first one sits on the base
    and loads nothing);
  * reflected rotor inertias are the joints' armature;
  * the end-effector frame ``ee`` is 0.16036 m along link 3 (gripper included),
    the value the authors' Jacobian uses; link 3's own length is 0.15036 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

__all__ = ["PlanarWidowXParameters", "planar_widowx_urdf", "planar_widowx_link_inertias"]


@dataclass(frozen=True)
class PlanarWidowXParameters:
    l1_along: float = 0.141924
    l1_across: float = -0.047767
    l2: float = 0.14203
    l3: float = 0.15036
    l_ee: float = 0.16036
    link_mass: tuple[float, float, float] = (0.074, 0.061, 0.176)
    rotor_mass: tuple[float, float, float] = (0.142, 0.142, 0.083)
    armature: tuple[float, float, float] = (0.0154, 0.0154, 0.0076)
    effort: tuple[float, float, float] = (3.0, 1.25, 1.25)
    velocity: tuple[float, float, float] = (6.0, 6.0, 6.0)
    # MX-series servos turn 360 deg in joint mode; 0.04 rad kept as margin.
    position_limit: float = 3.1


def _segments(p: PlanarWidowXParameters) -> list[np.ndarray]:
    """Vector from each joint to the link's distal point, in the link frame."""
    return [
        np.array([p.l1_along, 0.0, p.l1_across]),
        np.array([p.l2, 0.0, 0.0]),
        np.array([p.l3, 0.0, 0.0]),
    ]


def planar_widowx_link_inertias(p: PlanarWidowXParameters = PlanarWidowXParameters()) -> list[pin.Inertia]:
    """Spatial inertia of each link (rod + the next servo as a distal point mass), in the link frame."""
    out = []
    seg = _segments(p)
    for i in range(3):
        L = float(np.linalg.norm(seg[i]))
        m = p.link_mass[i]
        rod = m * L**2 / 12.0
        I = pin.Inertia(m, 0.5 * seg[i], np.diag([1e-7, rod, rod]))
        if i + 1 < 3:  # the next joint's servo rides at this link's distal end
            I = I + pin.Inertia(p.rotor_mass[i + 1], seg[i], np.zeros((3, 3)))
        out.append(I)
    return out


#: Shape sizes (m): a bar per link, a servo drum per joint. The same shapes are the link's
#: ``<visual>`` (rendering) and ``<collision>`` (``coopmanip check``'s clearances) elements;
#: they carry no inertia (the ``<inertial>`` is the rod + servo model above).
_BAR_WIDTH = 0.03
_SERVO_RADIUS, _SERVO_LENGTH = 0.022, 0.045


def _shapes(seg: np.ndarray, gripper: float) -> list[tuple[str, str, str]]:
    """``(origin, geometry, material)`` elements of one link's shapes: a bar from the joint to
    the distal point, the joint's servo drum (axis y), and for the last link the gripper out
    to ``ee``."""
    L = float(np.linalg.norm(seg))
    pitch = float(np.arctan2(-seg[2], seg[0]))  # rotation about y taking x onto the segment
    c = 0.5 * seg
    out = [
        (
            f'<origin xyz="{c[0]:.9g} {c[1]:.9g} {c[2]:.9g}" rpy="0 {pitch:.9g} 0"/>',
            f'<geometry><box size="{L:.9g} {_BAR_WIDTH} {_BAR_WIDTH}"/></geometry>',
            '<material name="widowx_link"><color rgba="0.15 0.15 0.17 1"/></material>',
        ),
        (
            '<origin xyz="0 0 0" rpy="1.57079632679 0 0"/>',
            f'<geometry><cylinder radius="{_SERVO_RADIUS}" length="{_SERVO_LENGTH}"/></geometry>',
            '<material name="widowx_servo"><color rgba="0.55 0.55 0.6 1"/></material>',
        ),
    ]
    if gripper > 0:
        out.append(
            (
                f'<origin xyz="{L + 0.5 * gripper:.9g} 0 0" rpy="0 0 0"/>',
                f'<geometry><box size="{gripper:.9g} {1.5 * _BAR_WIDTH} {0.5 * _BAR_WIDTH}"/></geometry>',
                '<material name="widowx_gripper"><color rgba="0.75 0.75 0.78 1"/></material>',
            )
        )
    return out


def _visuals(seg: np.ndarray, gripper: float) -> list[str]:
    """The link's ``<visual>`` elements, then its ``<collision>`` elements: the same shapes."""
    shapes = _shapes(seg, gripper)
    out = []
    for origin, geometry, material in shapes:
        out += ["    <visual>", f"      {origin}", f"      {geometry}", f"      {material}", "    </visual>"]
    for origin, geometry, _ in shapes:
        out += ["    <collision>", f"      {origin}", f"      {geometry}", "    </collision>"]
    return out


def planar_widowx_urdf(p: PlanarWidowXParameters = PlanarWidowXParameters()) -> str:
    """URDF text of the planar arm."""
    seg = _segments(p)
    inert = planar_widowx_link_inertias(p)
    origins = [np.zeros(3), seg[0], seg[1]]
    parts = ['<?xml version="1.0"?>', '<robot name="planar_widowx">', '  <link name="base_link"/>']
    parent = "base_link"
    for i in range(3):
        I = inert[i]
        Ic = I.inertia
        c = I.lever
        o = origins[i]
        parts += [
            f'  <joint name="joint{i + 1}" type="revolute">',
            f'    <parent link="{parent}"/>',
            f'    <child link="link{i + 1}"/>',
            f'    <origin xyz="{o[0]:.9g} {o[1]:.9g} {o[2]:.9g}" rpy="0 0 0"/>',
            '    <axis xyz="0 1 0"/>',
            f'    <limit lower="{-p.position_limit}" upper="{p.position_limit}" '
            f'effort="{p.effort[i]}" velocity="{p.velocity[i]}"/>',
            '    <dynamics damping="0" friction="0"/>',
            "  </joint>",
            f'  <link name="link{i + 1}">',
            "    <inertial>",
            f'      <origin xyz="{c[0]:.12g} {c[1]:.12g} {c[2]:.12g}" rpy="0 0 0"/>',
            f'      <mass value="{I.mass:.12g}"/>',
            f'      <inertia ixx="{Ic[0, 0]:.12g}" ixy="{Ic[0, 1]:.12g}" ixz="{Ic[0, 2]:.12g}" '
            f'iyy="{Ic[1, 1]:.12g}" iyz="{Ic[1, 2]:.12g}" izz="{Ic[2, 2]:.12g}"/>',
            "    </inertial>",
            *_visuals(seg[i], p.l_ee - p.l3 if i == 2 else 0.0),
            "  </link>",
        ]
        parent = f"link{i + 1}"
    parts += [
        '  <joint name="ee_joint" type="fixed">',
        '    <parent link="link3"/>',
        '    <child link="ee"/>',
        f'    <origin xyz="{p.l_ee:.9g} 0 0" rpy="0 0 0"/>',
        "  </joint>",
        '  <link name="ee"/>',
        "</robot>",
        "",
    ]
    return "\n".join(parts)
