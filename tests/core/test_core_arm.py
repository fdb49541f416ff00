"""Per-arm terms of the compiled core against the Python reference (coopmanip.models.arm).

The Python implementation is the oracle. Both sides run the same Pinocchio model
(handed over as ``saveToString``) and the same compiled Pinocchio algorithms
(libpinocchio_default.so of the ``pin`` wheel); they differ only in the dense linear
algebra around them (numpy/OpenBLAS against Eigen: inverse, products, summation order).

Tolerance: 1e-12 *normwise relative*, ``max|C++ - Python| / max(max|Python|, tiny)``
per term and state, over 200 seeded random states per arm. Why normwise: entries that
cancel to ~0 (e.g. Coriolis terms at small v, Jacobian entries of aligned axes) carry
the rounding of the large ones, so entrywise relative errors are meaningless there.
Why 1e-12: the products are exact up to a few ulps (~1e-15); the task-space terms go
through J^-1, whose rounding grows with the condition number (< max_condition = 1e4
where the terms are defined): eps * cond ~ 2e-12 at the very edge, ~1e-14 typically;
the worst measured over these states is printed by benchmarks/core_pieces.py and is
far below the bound. Pinocchio-only outputs (placement, Jacobians, M, C, g, the
joint regressor) are in fact bit-identical.
"""

import numpy as np
import pinocchio as pin
import pytest

cc = pytest.importorskip("coopmanip_core")
from coopmanip.sim.compiled import available, convert  # noqa: E402

available()  # the C++ code raises coopmanip's own exceptions from here on

from coopmanip.models import arm as A  # noqa: E402

N_STATES = 200
REL = 1e-12  # normwise relative, see the module docstring


def rel_err(got, ref) -> float:
    got, ref = np.asarray(got, dtype=float), np.asarray(ref, dtype=float)
    assert got.shape == ref.shape
    scale = max(float(np.abs(ref).max()), 1e-300)
    return float(np.abs(got - ref).max()) / scale


def random_state(arm, rng):
    lo, hi = arm.position_lower, arm.position_upper
    lo, hi = np.maximum(lo, -np.pi), np.minimum(hi, np.pi)
    q = rng.uniform(lo, hi)
    v, v_r, a_r = rng.normal(size=arm.nv), rng.normal(size=arm.task.dim), rng.normal(size=arm.task.dim)
    return q, v, v_r, a_r


@pytest.fixture(scope="module", params=["ur5", "planar_widowx", "panda"])
def arm_pair(request):
    # A base away from the origin exercises the placement folded into the model.
    arm = A.load_arm(request.param, pin.SE3(pin.utils.rotate("z", 0.7), np.array([0.1, -0.2, 0.05])))
    return arm, convert.arm_from_python(arm)


def test_model_travels_exactly(arm_pair):
    arm, carm = arm_pair
    assert (carm.nq, carm.nv, carm.ee_frame_id, tuple(carm.rows)) == (arm.nq, arm.nv, arm.ee_frame_id, arm.task.rows)
    assert carm.is_redundant == arm.is_redundant
    # Inertial parameters and armature come out of the deserialized model bit for bit.
    assert np.array_equal(cc.inertial_parameters(carm), A.inertial_parameters(arm))


def test_joint_space_terms(arm_pair):
    arm, carm = arm_pair
    pd, cd = arm.create_data(), carm.create_data()
    rng = np.random.default_rng(20261213)
    worst = {}
    for _ in range(N_STATES):
        q, v, _, _ = random_state(arm, rng)
        v_r, a_r = rng.normal(size=arm.nv), rng.normal(size=arm.nv)
        pairs = {
            "ee_placement": (cc.ee_placement(carm, cd, q).homogeneous, A.ee_placement(arm, pd, q).homogeneous),
            "ee_jacobian": (cc.ee_jacobian(carm, cd, q), A.ee_jacobian(arm, pd, q)),
            "ee_jacobian_dot": (cc.ee_jacobian_dot(carm, cd, q, v), A.ee_jacobian_dot(arm, pd, q, v)),
            "ee_twist": (cc.ee_twist(carm, cd, q, v), A.ee_twist(arm, pd, q, v)),
            "mass_matrix": (cc.mass_matrix(carm, cd, q), A.mass_matrix(arm, pd, q)),
            "coriolis_matrix": (cc.coriolis_matrix(carm, cd, q, v), A.coriolis_matrix(arm, pd, q, v)),
            "gravity_torque": (cc.gravity_torque(carm, cd, q), A.gravity_torque(arm, pd, q)),
            "joint_regressor": (
                cc.joint_regressor(carm, cd, q, v, v_r, a_r),
                A.joint_regressor(arm, pd, q, v, v_r, a_r),
            ),
            "task_jacobian": (cc.task_jacobian(carm, cd, q), A.task_jacobian(arm, pd, q)),
        }
        for k, (got, ref) in pairs.items():
            worst[k] = max(worst.get(k, 0.0), rel_err(got, ref))
    bad = {k: e for k, e in worst.items() if not e < REL}
    assert not bad, f"{arm.name}: {bad}"


def test_task_space_terms(arm_pair):
    arm, carm = arm_pair
    pd, cd = arm.create_data(), carm.create_data()
    rng = np.random.default_rng(20261214)
    worst, refused = {}, 0
    for _ in range(N_STATES):
        q, v, v_r, a_r = random_state(arm, rng)
        try:
            td = A.task_dynamics(arm, pd, q, v)
            Y = A.task_regressor(arm, pd, q, v, v_r, a_r)
        except A.SingularConfigurationError as e:
            # The same refusal, the same message, and coopmanip's own exception type.
            refused += 1
            with pytest.raises(A.SingularConfigurationError) as c1:
                cc.task_dynamics(carm, cd, q, v)
            with pytest.raises(A.SingularConfigurationError) as c2:
                cc.task_regressor(carm, cd, q, v, v_r, a_r)
            assert str(c1.value) == str(e) == str(c2.value)
            continue
        ctd = cc.task_dynamics(carm, cd, q, v)
        for k in ("J", "Jdot", "J_inv", "M", "C", "g"):
            worst[k] = max(worst.get(k, 0.0), rel_err(getattr(ctd, k), getattr(td, k)))
        worst["task_regressor"] = max(
            worst.get("task_regressor", 0.0), rel_err(cc.task_regressor(carm, cd, q, v, v_r, a_r), Y)
        )
    if arm.is_redundant:
        assert refused == N_STATES  # panda: task-space terms are refused, as in Python
        return
    assert refused < N_STATES // 2
    bad = {k: e for k, e in worst.items() if not e < REL}
    assert not bad, f"{arm.name}: {bad}"


def test_regressor_identity_in_cpp(ur5):
    """Y_i theta = M_i a_r + C_i v_r + g_i on the C++ side alone (1e-10 relative:
    an identity between two differently rounded computations of size ~|M| |a_r|)."""
    carm = convert.arm_from_python(ur5)
    cd = carm.create_data()
    rng = np.random.default_rng(3)
    theta = cc.inertial_parameters(carm)
    for _ in range(20):
        q, v, v_r, a_r = random_state(ur5, rng)
        try:
            td = cc.task_dynamics(carm, cd, q, v)
        except cc.SingularConfigurationError:
            continue
        lhs = cc.task_regressor(carm, cd, q, v, v_r, a_r) @ theta
        rhs = td.M @ a_r + td.C @ v_r + td.g
        assert rel_err(lhs, rhs) < 1e-10


def test_bad_sizes_are_refused(ur5):
    carm = convert.arm_from_python(ur5)
    cd = carm.create_data()
    with pytest.raises(ValueError, match="size"):
        cc.mass_matrix(carm, cd, np.zeros(5))
    with pytest.raises(ValueError):
        cc.ArmModel("not a model", 1, [0, 1, 2, 3, 4, 5])


def test_import_refuses_another_pin_version():
    """The extension links to the wheel's unversioned libpinocchio_default.so: importing it
    under another `pin` version must fail with one clear line."""
    import subprocess
    import sys

    code = "import pinocchio; pinocchio.__version__ = '0.0.1'\nimport coopmanip_core"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode != 0
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("ImportError: coopmanip_core was built against pin ") and "0.0.1" in last
