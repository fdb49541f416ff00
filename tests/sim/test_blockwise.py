"""The block-wise chain solver against Pinocchio's constraintDynamics (two algorithms must agree).

Both solve the same equations (Pinocchio's LOCAL CONTACT_6D welds with their
Baumgarte terms); they differ in the order of the floating-point operations
only. Tolerances: accelerations and grasp wrenches to 1e-12 normwise relative
(measured ~1e-14 on these well-conditioned chains: task-Jacobian condition
numbers < 20, so no more than ~100 ulp are lost in either factorization);
projections to 1e-12 absolute on O(1) configurations and velocities.

The states are random and *not* on the closed-chain manifold (the arms'
joints perturbed by ~0.01 rad, random velocities off ``J_c v = 0``), so the
Baumgarte position and velocity terms and the drift terms all act.
"""

import numpy as np
import pinocchio as pin
import pytest

from coopmanip.models.layouts import four_ur5_box, ring_of_arms, two_planar_widowx
from coopmanip.sim.plant import (
    ArmTruth,
    build_plant,
    consistent_state,
    forward_dynamics,
    project_to_constraints,
    set_active_grasps,
)

REL = 1e-12
N_STATES = 200


def weld_jacobian(plant, data, q):
    """Pinocchio's constraint Jacobian of the active welds at ``q``."""
    m, d = plant.model, data.pin_data
    pin.computeJointJacobians(m, d, q)
    for cm, cd in zip(data._cms, data._cds):
        cm.calc(m, d, cd)
    return pin.getConstraintsJacobian(m, d, data._cms, data._cds)


def rel(a, b):
    return np.linalg.norm(a - b) / max(1.0, np.linalg.norm(b))


class ran_blockwise:
    """Asserts that the block-wise solver itself solved every call in the block (``n`` calls):
    the solve falls back to constraintDynamics where an arm's block is not positive definite,
    which would make the comparison one of constraintDynamics with itself."""

    def __init__(self, data, n):
        self.data, self.n = data, n

    def __enter__(self):
        self.solves, self.fallbacks = self.data.blockwise_solves, self.data.blockwise_fallbacks

    def __exit__(self, *exc):
        if exc[0] is None:
            assert self.data.blockwise_solves - self.solves == self.n
            assert self.data.blockwise_fallbacks == self.fallbacks, "the block-wise solve fell back"


def plants(layout, truth=None):
    truths = [truth] * len(layout.arms) if truth is not None else None
    p = build_plant(layout.arms, layout.grasps, layout.obj, truths)
    return p, p.create_data("blockwise"), p.create_data("constraint_dynamics")


@pytest.fixture(scope="module")
def ur5_chain():
    L = four_ur5_box()
    truth = ArmTruth(link_mass_scale=1.1, viscous_friction=0.3, coulomb_friction=0.1, armature=[0.05] * 6)
    p, db, dc = plants(L, truth)
    q0, _ = consistent_state(p, L.X_WO)
    return p, db, dc, q0


def random_state(rng, plant, q0, spread=1e-2):
    q = pin.integrate(plant.model, q0, spread * rng.standard_normal(plant.model.nv))
    v = 0.5 * rng.standard_normal(plant.model.nv)
    tau = 5.0 * rng.standard_normal(plant.model.nv)
    return q, v, tau, rng.standard_normal(6)


def test_blockwise_is_chosen_for_spatial_chains_only(ur5_chain):
    plant, db, dc, _ = ur5_chain
    assert db.layout is not None and dc.layout is None
    assert plant.chain_solver("blockwise") == "blockwise"
    P = two_planar_widowx()
    planar = build_plant(P.arms, P.grasps, P.obj)
    assert planar.chain_solver("blockwise") == "constraint_dynamics"
    assert planar.create_data("blockwise").layout is None
    with pytest.raises(ValueError, match="unknown"):
        plant.chain_solver("lu")


def test_dynamics_agree_at_random_states(rng, ur5_chain):
    plant, db, dc, q0 = ur5_chain
    worst = 0.0
    with ran_blockwise(db, N_STATES):
        for _ in range(N_STATES):
            q, v, tau, w = random_state(rng, plant, q0)
            a = forward_dynamics(plant, db, q, v, tau, w)
            b = forward_dynamics(plant, dc, q, v, tau, w)
            worst = max(worst, rel(a.a, b.a), rel(a.wrench_O, b.wrench_O), rel(a.wrench_E, b.wrench_E))
    assert worst <= REL, worst
    assert dc.blockwise_solves == 0  # constraintDynamics' data never solves block-wise


def test_a_fallback_is_counted(ur5_chain):
    """At an arm's kinematic singularity (wrist joint 5 at 0: two axes aligned, the weld Jacobian
    loses rank) the block is not positive definite: the solve falls back, and it is counted."""
    plant, db, _, q0 = ur5_chain
    q = q0.copy()
    q[plant.q_slices[0]] = [0.0, -1.0, 1.5, -0.5, 0.0, 0.0]
    before = db.blockwise_fallbacks
    forward_dynamics(plant, db, q, np.zeros(plant.model.nv), np.zeros(plant.model.nv))
    assert db.blockwise_fallbacks == before + 1


def test_released_grasps(rng, ur5_chain):
    """An agent that let go: its arm moves freely, its wrench row is zero, the rest still agree."""
    plant, db, dc, q0 = ur5_chain
    for active in ([False, True, True, True], [True, False, True, False], [False] * 4):
        set_active_grasps(plant, db, active)
        set_active_grasps(plant, dc, active)
        try:
            with ran_blockwise(db, 20):
                for _ in range(20):
                    q, v, tau, w = random_state(rng, plant, q0)
                    a = forward_dynamics(plant, db, q, v, tau, w)
                    b = forward_dynamics(plant, dc, q, v, tau, w)
                    assert rel(a.a, b.a) <= REL and rel(a.wrench_O, b.wrench_O) <= REL
                    assert not np.any(a.wrench_O[~np.array(active)])
        finally:
            set_active_grasps(plant, db, [True] * 4)
            set_active_grasps(plant, dc, [True] * 4)


def test_redundant_arms(rng):
    """Three 7-dof Panda arms (D_i = A M^-1 A^T from a 6 x 7 block): states need not close the chain."""
    L = ring_of_arms(3, robot="panda")
    plant, db, dc = plants(L)
    assert plant.chain_solver("blockwise") == "blockwise"
    q0 = np.concatenate([a.home() for a in L.arms] + [pin.SE3ToXYZQUAT(L.X_WO)])
    for _ in range(50):
        q, v, tau, w = random_state(rng, plant, q0, spread=0.3)
        with ran_blockwise(db, 1):
            a = forward_dynamics(plant, db, q, v, tau, w)
        b = forward_dynamics(plant, dc, q, v, tau, w)
        # Random Panda configurations are less well conditioned than a layout's: scale the
        # bound by the condition number of J_c J_c^T (91-273 here; measured
        # rel <= 2e-16 cond, so 1e-14 cond keeps a 50x margin).
        Jc = weld_jacobian(plant, dc, q)
        tol = 1e-14 * np.linalg.cond(Jc @ Jc.T)
        assert rel(a.a, b.a) <= tol and rel(a.wrench_E, b.wrench_E) <= tol, (rel(a.a, b.a), tol)


def test_many_arms(rng):
    L = ring_of_arms(8)
    plant, db, dc = plants(L)
    q0, _ = consistent_state(plant, L.X_WO)
    with ran_blockwise(db, 20):
        for _ in range(20):
            q, v, tau, w = random_state(rng, plant, q0)
            a = forward_dynamics(plant, db, q, v, tau, w)
            b = forward_dynamics(plant, dc, q, v, tau, w)
            assert rel(a.a, b.a) <= REL and rel(a.wrench_O, b.wrench_O) <= REL


def test_projections_agree(rng, ur5_chain):
    """The same Gauss-Newton iterates and velocity projection (Woodbury on the object block)."""
    plant, db, dc, q0 = ur5_chain
    for spread in (1e-4, 1e-6, 0.0):
        for _ in range(20):
            q, v, _, _ = random_state(rng, plant, q0, spread)
            qb, vb = project_to_constraints(plant, db, q, v)
            qc, vc = project_to_constraints(plant, dc, q, v)
            assert np.abs(qb - qc).max() <= 1e-12 and np.abs(vb - vc).max() <= 1e-12 * max(1, np.abs(vc).max())
