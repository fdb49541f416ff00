"""The shipped planar WidowX-like URDF is the one built from the authors' figures."""

from importlib import resources

import numpy as np
import pinocchio as pin

from coopmanip.models import arm as A
from coopmanip.models.widowx import PlanarWidowXParameters, planar_widowx_urdf


def test_shipped_urdf_is_generated_from_the_parameters():
    shipped = (resources.files("coopmanip.models") / "urdf" / "planar_widowx.urdf").read_text()
    assert shipped == planar_widowx_urdf()


def test_planar_arm_matches_the_facts(planar):
    p = PlanarWidowXParameters()
    m = planar.model
    masses = [m.inertias[j].mass for j in range(1, 4)]
    # Link i carries the servo of joint i+1 at its distal end; link 3 carries none.
    assert np.allclose(masses, np.add(p.link_mass, [p.rotor_mass[1], p.rotor_mass[2], 0.0]))
    # Link 2: rod CoM at l2/2 plus the joint-3 servo at l2.
    c2 = (p.link_mass[1] * p.l2 / 2 + p.rotor_mass[2] * p.l2) / masses[1]
    assert np.isclose(m.inertias[2].lever[0], c2)
    d = planar.create_data()
    # Stretched out along x at q = 0: reach = |L1| along the offset, then l2, then l_ee.
    X = A.ee_placement(planar, d, np.zeros(3))
    assert np.allclose(X.translation, [p.l1_along + p.l2 + p.l_ee, 0.0, p.l1_across], atol=1e-12)
    # Every joint turns about y: the task Jacobian rows (x, z, pitch) hold all motion.
    q = np.array([0.3, -0.7, 0.4])
    J = A.ee_jacobian(planar, d, q)
    assert np.abs(J[[1, 3, 5]]).max() < 1e-14
    assert np.allclose(J[4], 1.0)
    assert planar.task.dim == 3 and planar.task.coordinate_names == ("x", "z", "pitch")


def test_planar_rotation_sign_convention(planar):
    """Positive joint motion is positive pitch about +y (R_y)."""
    d = planar.create_data()
    R = A.ee_placement(planar, d, np.array([0.2, 0.0, 0.0])).rotation
    assert np.allclose(R, pin.utils.rotate("y", 0.2))
