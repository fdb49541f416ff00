"""Shared test set-up: a closed chain at its layout pose held by gravity compensation."""

from coopmanip.control.base import AgentContext
from coopmanip.control.gravity import GravityCompensation
from coopmanip.models.grasp import LoadDistribution
from coopmanip.sim.plant import build_plant, consistent_state


def held_chain(layout):
    """``(plant, q0, v0, controllers, distribution, X_WO)`` for ``(arms, grasps, obj, X_WO)``."""
    arms, grasps, obj, X_WO = layout
    offs = [g.p_EO_O for g in grasps]
    dist = LoadDistribution.create([1.0] * len(arms), [0.6, 0.4, 0.75, 0.25][: len(arms)], offs)
    plant = build_plant(arms, grasps, obj)
    q0, v0 = consistent_state(plant, X_WO)
    ctrls = [GravityCompensation(AgentContext(i, a, g, offs, dist, obj)) for i, (a, g) in enumerate(zip(arms, grasps))]
    return plant, q0, v0, ctrls, dist, X_WO
