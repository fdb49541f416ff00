"""Desired trajectories: the vectorized grid equals sample() at every time."""

import numpy as np
import pytest

from coopmanip.models.trajectory import ConstantPose, MinimumJerkWaypoints, paper_simulation_trajectory, sample_grid

FIELDS = ("p", "R", "quat", "eta", "eta_dot", "v", "a")


@pytest.mark.parametrize(
    "traj",
    [
        paper_simulation_trajectory(np.pi / 6),
        ConstantPose(np.array([0.3, 0.0, 0.1]), np.array([0.2, -0.4, 3.0])),
        MinimumJerkWaypoints(
            (0.0, 1.0, 2.5), ((0, 0, 0), (0.1, 0.2, 0.0), (0, 0, 0.3)), ((0, 0, 0), (0.5, 0, 3), (0, 0, -3))
        ),
    ],
    ids=["sinusoid", "constant", "waypoints"],
)
def test_grid_equals_samples(traj, rng):
    ts = np.sort(rng.uniform(-0.5, 40.0, 400))
    g = sample_grid(traj, ts)
    for k, t in enumerate(ts):
        s = traj.sample(float(t))
        for name in FIELDS:
            # the closed forms evaluated elementwise (vectorized sin/cos, another quaternion
            # extraction): a few ulps of O(1) quantities
            assert np.allclose(getattr(g, name)[k], getattr(s, name), rtol=0, atol=1e-14), (name, t)
    assert np.all(g.quat[:, 0] >= 0) and np.allclose(np.linalg.norm(g.quat, axis=1), 1, atol=1e-15)
