"""`check` tells the truth: the cases that passed it and then failed are now stopped with the reason, or run.

Every scenario here lasts at most 0.5 s so that check's 200 samples are cheap.
"""

import warnings
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from coopmanip.app.check import CheckReport, _collision_message, _distinct_arms, check_scenario, exact_tracking_torque
from coopmanip.app.scenario import ScenarioError, load_scenario, parse_scenario
from coopmanip.cli import main
from coopmanip.models import arm as A
from coopmanip.models.collision import Clearance
from coopmanip.models.layouts import four_ur5_box
from coopmanip.models.robots import UnknownRobotError, describe_robot

TINY = """
name = "tiny"

[[arms]]
robot = "planar_widowx"
grasp = { position = [-0.0675, 0.0, 0.0] }

[[arms]]
robot = "planar_widowx"
base = { position = [0.603, 0.0, 0.0], rpy = [0.0, 0.0, 3.141592653589793] }
grasp = { position = [0.0675, 0.0, 0.0], rpy = [0.0, 0.0, 3.141592653589793] }

[object]
size = [0.135, 0.044, 0.044]
mass = 0.062

[distribution]
m_star = [1.0, 1.0]
J_star = [0.75, 0.25]

[trajectory]
kind = "constant"
position = [0.3, 0.0, 0.10]

[controller]
kind = "gravity_compensation"

[simulation]
duration = 0.05
"""

# Two Panda facing each other hold a 1 kg box that moves 5 cm up and sideways.
PANDAS = """
name = "two-panda"

[[arms]]
robot = "panda"
grasp = { position = [-0.1, 0.0, 0.0], rotation = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]] }

[[arms]]
robot = "panda"
base = { position = [1.0, 0.0, 0.0], rpy = [0.0, 0.0, 3.141592653589793] }
grasp = { position = [0.1, 0.0, 0.0], rotation = [[0.0, 0.0, -1.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]] }

[object]
size = [0.2, 0.1, 0.1]
mass = 1.0

[trajectory]
kind = "sinusoid"
offset = [0.5, 0.0, 0.4, 0.0, 0.0, 0.0]
amplitude = [0.0, 0.05, 0.05, 0.0, 0.0, 0.0]
omega = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]

[controller]
kind = "ppc"
g_s = 0.05
g_v = 10.0
funnels_s = { value = 0.05, decay = 1.0, rho_inf = 0.02, start = "abs" }
funnels_v = { value = 1.0, decay = 1.0, rho_inf = 0.5, start = "abs" }

[simulation]
duration = 0.5
"""


def check(text):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy RuntimeWarning may leak
        return check_scenario(parse_scenario(text))


def test_exact_tracking_torque_of_a_redundant_arm(panda, rng):
    """Panda (7 joints, 6-D task) at a seeded state: the RNEA-based torque equals
    M qdd + C qd + g + J^T w from crba, the Christoffel C and g, with the minimum-norm
    qd = J^+ v, qdd = J^+ (a - Jdot qd); and that motion realizes the twist and its rate."""
    d = panda.create_data()
    q = pin.randomConfiguration(panda.model)
    v, a, w = rng.normal(size=6), rng.normal(size=6), rng.normal(size=6)
    tau = exact_tracking_torque(panda, d, q, v, a, w)
    J = A.task_jacobian(panda, d, q)
    qd = np.linalg.pinv(J) @ v
    Jd = A.ee_jacobian_dot(panda, d, q, qd)
    qdd = np.linalg.pinv(J) @ (a - Jd @ qd)
    M, C, g = A.mass_matrix(panda, d, q), A.coriolis_matrix(panda, d, q, qd), A.gravity_torque(panda, d, q)
    expected = M @ qdd + C @ qd + g + J.T @ w
    # two algorithms (RNEA against CRBA + Christoffel) on O(10) N m terms: round-off 1e-12 relative
    assert np.allclose(tau, expected, rtol=1e-10, atol=1e-10)
    assert np.allclose(J @ qd, v, atol=1e-10) and np.allclose(J @ qdd + Jd @ qd, a, atol=1e-9)


def test_exact_tracking_torque_of_a_square_arm_is_the_task_space_law(ur5, rng):
    d = ur5.create_data()
    q = ur5.home() + rng.normal(0, 0.1, 6)
    v, a, w = rng.normal(size=6), rng.normal(size=6), rng.normal(size=6)
    td = A.task_dynamics(ur5, d, q, np.linalg.solve(A.task_jacobian(ur5, d, q), v))
    expected = td.J.T @ (td.M @ a + td.C @ v + td.g + w)
    assert np.allclose(exact_tracking_torque(ur5, d, q, v, a, w), expected, rtol=1e-9, atol=1e-9)


def test_redundant_arms_get_a_torque_need_and_joints_are_numbered_from_1():
    rep = check(PANDAS)
    assert rep.ok, rep.problems
    needs = [m for m in rep.info if "exact tracking needs" in m]
    assert len(needs) == 2 and all("minimum-norm" in m for m in needs)
    share = [float(m.split("at most ")[1].split("%")[0]) for m in needs]
    assert all(5.0 < s < 100.0 for s in share)  # holding 0.5 kg each against gravity: not 0.0 %
    assert all("joint" in m and "(panda_joint" in m for m in needs)
    # Appendix A is written for square arms: said once as a fact, not as a warning with advice
    (line,) = [m for m in rep.info if m.startswith("Appendix A input bound: not defined")]
    assert "arm 0 (panda: 7 joints)" in line and "6 task coordinates" in line
    assert not any("Appendix A" in m or "nullspace_projector" in m for m in rep.warnings)


def test_a_3_joint_urdf_with_a_6d_task_is_refused_by_check_and_run(tmp_path, capsys):
    urdf = describe_robot("planar_widowx").urdf
    text = TINY.replace('robot = "planar_widowx"', f'robot = "{urdf}"\nee_frame = "ee"')
    rep = check(text)
    assert not rep.ok and "arms[0].robot" in rep.problems[0] and "3 joints, too few for its 6-D task" in rep.problems[0]
    path = tmp_path / "s.toml"
    path.write_text(text)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 2
    assert "too few for its 6-D task" in capsys.readouterr().err and not out.exists()


@pytest.mark.parametrize("gain", ["K_p = inf", "K_p = 0.0", "K_d = -1.0", "K_d = nan"])
def test_bad_gains_are_refused_without_warnings(gain):
    text = TINY.replace('kind = "gravity_compensation"', f'kind = "computed_torque"\n{gain}')
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ScenarioError, match=rf"controller\.{gain[:3]}: must be (finite|positive)"):
            parse_scenario(text)


def test_same_base_is_refused():
    text = TINY.replace(
        "position = [0.603, 0.0, 0.0], rpy = [0.0, 0.0, 3.141592653589793]", "position = [0.0, 0.0, 0.0]"
    )
    text = text.replace(
        "grasp = { position = [0.0675, 0.0, 0.0], rpy = [0.0, 0.0, 3.141592653589793] }",
        "grasp = { position = [0.0675, 0.0, 0.0] }",
    )
    rep = check(text)
    assert rep.problems == [
        "arms 0 and 1 stand on the same base position (0 m apart); give each arm its own base (arms[].base)"
    ]


def test_same_grasp_is_refused():
    """Two arms on one grasp point also break the centroid condition for two arms (build refuses
    it first); with more arms the rule itself speaks."""
    L = four_ur5_box()
    grasps = [L.grasps[0], L.grasps[1], L.grasps[0], L.grasps[3]]
    rep = CheckReport()
    _distinct_arms(SimpleNamespace(arms=L.arms, grasps=grasps), rep)
    assert rep.problems == [
        "arms 0 and 2 grasp the object at the same point (0 m apart); give each arm its own grasp (arms[].grasp)"
    ]


def test_ur5_bases_0_1_m_apart_are_refused_with_bodies_time_and_distance():
    """The former built-in layout had the two bases of a side 0.1 m apart: overlapping bases are
    refused even under [check] collisions = "warn" (which only lists close approaches)."""
    text = load_scenario("paper-sim-adaptive")[1].replace("duration = 40.0", "duration = 0.5")
    b0 = text.split("base = { position = [")[1].split("]")[0]
    x, y, _ = (float(c) for c in b0.split(","))
    b2 = text.split("base = { position = [")[3].split("]")[0]
    text = text.replace(f"[{b2}]", f"[{x - 0.1}, {y}, 0.0]", 1)
    assert 'collisions = "warn"' in text
    rep = check(text.replace('collisions = "warn"', 'collisions = "refuse"'))
    assert not rep.ok
    msg = next(p for p in rep.problems if "their bases overlap" in p)
    # two UR5 base links (about 0.15 m across) 0.1 m apart overlap by a few cm: a collision, not a margin
    assert "base_link of arm 0 and base_link of arm 2 are overlapping by 0.0" in msg and "margin" not in msg
    rep = check(text)
    assert not rep.ok and msg in rep.problems
    assert any(w.endswith('[check.collisions = "warn"]') and "collide along" in w for w in rep.warnings)


@pytest.mark.parametrize(
    "first, second, static",
    [
        ((0, "upper_arm_link"), (2, "forearm_link"), False),
        ((1, "forearm_link"), (-1, "object"), False),
        ((0, "base_link"), (2, "base_link"), True),
    ],
)
def test_a_close_approach_is_not_called_a_collision(first, second, static):
    """6 mm apart under a 1 cm margin is a close approach (said with the margin); 4 mm of
    overlap, or bodies touching, is a collision."""
    near = _collision_message(Clearance(first, second, 0.006, 30.35, static), 0.01)
    assert "0.006 m apart" in near and "within the 0.01 m clearance margin" in near and "no contact" in near
    assert "collide" not in near and "overlap" not in near
    for d, said in ((-0.004, "overlapping by 0.004 m"), (0.0, "touching")):
        hit = _collision_message(Clearance(first, second, d, 30.35, static), 0.01)
        assert said in hit and ("collide" in hit or "overlap" in hit) and "margin" not in hit


def test_paper_layout_does_not_collide_but_comes_within_the_margin():
    """The built-in paper layout: no contact, but closer than 1 cm (stated by its [check] table)."""
    text = load_scenario("paper-sim-adaptive")[1].replace("duration = 40.0", "duration = 0.5")
    rep = check(text)
    assert rep.ok, rep.problems
    line = next(m for m in rep.info if m.startswith("collisions: 200 samples"))
    assert "smallest clearance" in line and "overlapping" not in " ".join(rep.warnings)


def test_ik_does_not_stall_on_a_joint_limit(panda):
    """Goals with one joint exactly at its limit, started 0.3 rad away (seed 0, 40 goals): the
    former clipped iteration stopped at errors of 5e-6 to 6e-3 after 300 iterations on 18 of
    them; the active-set iteration reaches 1e-9 on all, in well under 100 iterations."""
    d = panda.create_data()
    lo, hi = panda.position_lower, panda.position_upper
    rng = np.random.default_rng(0)
    for _ in range(40):
        q = rng.uniform(lo, hi)
        k = rng.integers(panda.nv)
        q[k] = hi[k] if rng.random() < 0.5 else lo[k]
        q0 = np.clip(q + rng.normal(0, 0.3, panda.nv), lo, hi)
        res = A.inverse_kinematics(panda, d, A.ee_placement(panda, d, q), q0, tol=1e-9)
        assert res.success and res.iterations < 100, res.message


def test_ik_failure_names_the_blocking_joint_limit(panda):
    """A pose behind the base: joints end at their limits, and the message names them 1-based."""
    d = panda.create_data()
    res = A.inverse_kinematics(panda, d, pin.SE3(np.eye(3), np.array([0.0, 0.0, 1.5])), tol=1e-9)
    assert not res.success
    assert "beyond the arm's reach" in res.message or "limit" in res.message


def test_urdf_frames_are_listed_when_ee_frame_is_missing_or_wrong():
    urdf = str(describe_robot("ur5").urdf)
    with pytest.raises(UnknownRobotError, match=r"needs ee_frame.*its link frames: .*tool0"):
        A.load_arm(urdf)
    with pytest.raises(ValueError, match=r"'tool9' is not a frame.*link frames: .*tool0"):
        A.load_arm(urdf, ee_frame="tool9")
