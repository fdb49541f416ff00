"""The decentralized impedance baseline on the planar two-WidowX chain: with the nominal object it
holds the desired pose exactly; with a heavier payload it settles where the springs carry the
unmodelled weight, ``dz = -dm g / sum K_z`` (two arms in parallel, symmetric grasps: no rotation)."""

from __future__ import annotations

import numpy as np
import pytest

from coopmanip.control.base import AgentContext
from coopmanip.control.impedance import ImpedanceController, ImpedanceGains
from coopmanip.conventions import rpy_from_matrix
from coopmanip.models.grasp import LoadDistribution
from coopmanip.models.layouts import two_planar_widowx
from coopmanip.models.object import GRAVITY_W, box
from coopmanip.models.trajectory import ConstantPose
from coopmanip.sim.config import SimulationConfig
from coopmanip.sim.plant import build_plant, consistent_state
from coopmanip.sim.runner import simulate

K_Z = 300.0  # N/m per end effector


def held(extra_mass: float, duration: float = 3.0):
    """The chain at rest at the layout pose, desired pose the same, true payload heavier by ``extra_mass``."""
    L = two_planar_widowx()
    offs = [g.p_EO_O for g in L.grasps]
    dist = LoadDistribution.create([1.0, 1.0], [1.0, 1.0], offs, "erhart_hirche")
    traj = ConstantPose(L.X_WO.translation.copy(), rpy_from_matrix(L.X_WO.rotation))
    true_obj = box((0.135, 0.044, 0.044), L.obj.mass + extra_mass) if extra_mass else L.obj
    plant = build_plant(L.arms, L.grasps, true_obj)
    q0, v0 = consistent_state(plant, L.X_WO)
    gains = ImpedanceGains(K=[K_Z] * 3 + [5.0] * 3, D=[10.0] * 3 + [0.2] * 3)
    ctrls = [
        ImpedanceController(AgentContext(i, a, gr, offs, dist, L.obj, trajectory=traj), gains)
        for i, (a, gr) in enumerate(zip(L.arms, L.grasps))
    ]
    r = simulate(plant, ctrls, q0, v0, SimulationConfig(duration, dt=1e-3), trajectory=traj, distribution=dist)
    assert r.status == "completed" and not r.events
    return r, traj


def test_the_nominal_object_is_held_exactly():
    """Arm gravity and the nominal object's weight compensated, zero error: nothing moves (1e-9 m:
    the integrator's round-off over 1000 steps, measured 3e-13)."""
    r, traj = held(0.0, duration=1.0)
    assert np.abs(r.object_position - traj.p).max() < 1e-9
    assert np.abs(r.agents[0].controller["e"]).max() < 1e-9


def test_an_unmodelled_payload_settles_on_the_springs():
    """20 g more than the nominal 62 g: the springs carry 0.196 N, dz = -dm g / (2 K_z) = -0.327 mm
    (1 % tolerance: after 3 s the transient has decayed to below 1e-4 of it, measured 0.02 % off)."""
    dm = 0.02
    r, traj = held(dm)
    dz = r.object_position[-1] - traj.p
    want = dm * GRAVITY_W[2] / (2 * K_Z)
    assert dz[2] == pytest.approx(want, rel=1e-2)
    assert abs(dz[0]) < 1e-2 * abs(want)  # symmetric grasps: no sideways drift
    e_z = r.agents[0].controller["e"][-1, 2]  # the agent's own error carries the deflection
    assert e_z == pytest.approx(-want, rel=1e-2)
