"""Ready-made layouts: the ring of arms used by the scaling benchmark is a valid closed chain."""

import numpy as np
import pytest

from coopmanip.models.arm import jacobian_condition
from coopmanip.models.grasp import check_centroid_condition
from coopmanip.models.layouts import ring_of_arms
from coopmanip.sim.plant import build_plant, consistent_state, constraint_residual


@pytest.mark.parametrize("n", [2, 3, 8])
def test_ring_of_arms_is_a_well_conditioned_closed_chain(n):
    L = ring_of_arms(n)
    offsets = [g.p_EO_O for g in L.grasps]
    check_centroid_condition(np.ones(n), offsets)  # raises when equal m* break the centroid condition
    plant = build_plant(L.arms, L.grasps, L.obj)
    data = plant.create_data()
    q0, _ = consistent_state(plant, L.X_WO)
    # IK to 1e-12 (consistent_state's tolerance): every grasp closes to round-off
    assert max(constraint_residual(plant, data, q0)) < 1e-12
    for i, arm in enumerate(L.arms):
        # far from singular: the paper's layouts stay below 30, check refuses above 100
        assert jacobian_condition(arm, arm.create_data(), q0[plant.q_slices[i]]) < 30
