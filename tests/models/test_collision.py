"""Collision geometry: coal distances against hand computations, the robots' bodies, the built-in layouts."""

import coal
import numpy as np
import pinocchio as pin
import pytest

from coopmanip.models.arm import inverse_kinematics, load_arm
from coopmanip.models.collision import arm_geometry, body_distance, object_body, scene_clearances
from coopmanip.models.layouts import four_ur5_box, paper_four_ur5
from coopmanip.models.trajectory import paper_simulation_trajectory
from coopmanip.models.visual import arm_visuals

# GJK/EPA on boxes: coal's default distance tolerance is 1e-6 (relative); 1e-6 m is far below any margin.
TOL = 1e-6


def test_box_box_distance_against_hand_computation():
    a, b = object_body((0.2, 0.2, 0.2)), object_body((0.1, 0.1, 0.1))
    I = pin.SE3.Identity()
    # axis-aligned: gaps 0.5 - 0.1 - 0.05 = 0.35 (x) and 0.3 - 0.1 - 0.05 = 0.15 (y): an edge-to-edge distance
    d = body_distance(a, I, b, pin.SE3(np.eye(3), np.array([0.5, 0.3, 0.0])))
    assert d == pytest.approx(np.hypot(0.35, 0.15), abs=TOL)
    # the small box turned 45 deg about z points an edge at the big one: half diagonal 0.05 sqrt 2
    d = body_distance(a, I, b, pin.SE3(pin.utils.rotate("z", np.pi / 4), np.array([0.5, 0.0, 0.0])))
    assert d == pytest.approx(0.5 - 0.1 - 0.05 * np.sqrt(2), abs=TOL)
    # overlapping by 0.02 m along x: a negative distance (penetration depth)
    d = body_distance(a, I, b, pin.SE3(np.eye(3), np.array([0.13, 0.0, 0.0])))
    assert d == pytest.approx(-0.02, abs=TOL)


def test_ur5_bases_distance_grows_with_their_separation():
    """Two convex base links translated apart along x: the distance grows one for one, and
    at 0.1 m apart (the former built-in layout) they overlap."""

    def base_distance(s):
        g0 = arm_geometry(load_arm("ur5"))
        g1 = arm_geometry(load_arm("ur5", pin.SE3(np.eye(3), np.array([s, 0.0, 0.0]))))
        b0, b1 = g0.bodies[0], g1.bodies[0]
        assert b0.name == b1.name == "base_link" and b0.joint == 0
        return body_distance(b0, b0.placement, b1, b1.placement)

    d3, d5 = base_distance(0.3), base_distance(0.5)
    assert d5 - d3 == pytest.approx(0.2, abs=1e-5)  # GJK on convex hulls
    assert 0.1 < d3 < 0.3  # a UR5 base is about 0.15 m across
    assert base_distance(0.1) < 0


def test_links_holding_the_object_are_the_end_effectors_joint():
    ur5 = arm_geometry(load_arm("ur5"))
    assert {ur5.bodies[k].name for k in ur5.holding} == {"wrist_3_link", "ee_link"}
    panda = arm_geometry(load_arm("panda"))  # fingers locked: they ride on joint 7
    held = {panda.bodies[k].name for k in panda.holding}
    assert {"panda_link7", "panda_hand", "panda_leftfinger", "panda_rightfinger"} == held
    widowx = arm_geometry(load_arm("planar_widowx"))
    assert {widowx.bodies[k].name for k in widowx.holding} == {"link3"}  # bar, servo and gripper


def test_planar_widowx_collides_as_it_looks():
    """The shipped WidowX's collision bodies are its visual shapes: the same links, placements
    and sizes (boxes and cylinders, no mesh: exact, nothing to hull)."""
    arm = load_arm("planar_widowx")
    bodies, shapes = arm_geometry(arm).bodies, arm_visuals(arm)
    assert len(bodies) == len(shapes) == 7  # a bar and a servo drum per link, the gripper on link 3
    for b, v in zip(bodies, shapes):
        assert arm.model.names[b.joint] == v.joint and b.name == v.name.rpartition("_")[0]
        assert np.allclose(b.placement.homogeneous, v.placement.homogeneous, atol=1e-12)
        if v.kind == "box":
            assert isinstance(b.geometry, coal.Box) and np.allclose(b.geometry.halfSide, v.size, atol=1e-12)
        else:
            assert v.kind == "cylinder" and isinstance(b.geometry, coal.Cylinder)
            assert np.allclose([b.geometry.radius, b.geometry.halfLength], v.size, atol=1e-12)


def test_same_base_and_same_grasp_collide():
    L = four_ur5_box()
    a = L.arms[0]
    twin = load_arm("ur5", a.X_WB)
    geoms = [arm_geometry(a), arm_geometry(twin)]
    q = inverse_kinematics(a, a.create_data(), L.X_WO * L.grasps[0].X_OE).q
    found = scene_clearances(geoms, None, np.array([0.0]), [[q, q]], [L.X_WO], 0.01)
    pairs = {(c.first[1], c.second[1]) for c in found}
    assert ("base_link", "base_link") in pairs and ("wrist_3_link", "wrist_3_link") in pairs
    assert all(c.distance < 0 for c in found if c.first[1] == c.second[1])


def test_builtin_four_ur5_layouts_do_not_collide():
    """four_ur5_box at its pose: every pair >= 1 cm apart. paper_four_ur5 along the adaptive
    trajectory (every 5 s here; benchmarks/layout_search.py samples every 0.25 s): no contact
    (its forearms pass within 1 mm of the box, which its scenarios state)."""
    L = four_ur5_box()
    qs = [inverse_kinematics(a, a.create_data(), L.X_WO * g.X_OE).q for a, g in zip(L.arms, L.grasps)]
    geoms = [arm_geometry(a) for a in L.arms]
    assert scene_clearances(geoms, object_body(L.obj.size), np.array([0.0]), [qs], [L.X_WO], 0.01) == []

    L = paper_four_ur5()
    traj = paper_simulation_trajectory(np.pi / 6)
    ts = np.arange(0.0, 40.1, 5.0)
    datas = [a.create_data() for a in L.arms]
    q = [None] * 4
    samples, poses = [], []
    for t in ts:
        X = traj.sample(t).X
        q = [inverse_kinematics(a, d, X * g.X_OE, qi).q for a, d, g, qi in zip(L.arms, datas, L.grasps, q)]
        samples.append(q)
        poses.append(X)
    geoms = [arm_geometry(a) for a in L.arms]
    assert all(c.distance > 0 for c in scene_clearances(geoms, object_body(L.obj.size), ts, samples, poses, 0.01))
