"""The manipulated object: a rigid body with Newton-Euler terms in the world frame.

The object frame ``O`` is (nominally) at the centre of mass. The twist is
``v_O = [pdot_O; omega_O]`` in world axes, ``pdot_O`` the velocity of the
origin of ``O``. With the 10 standard inertial parameters about ``O``
(mass ``m``, first moment ``h = m c``, rotational inertia ``I_O``, all in
``O`` axes; Pinocchio's ``toDynamicParameters`` order) and ``h_W = R h``,
``I_W = R I_O R^T``:

    M_O = [[m I3, -S(h_W)], [S(h_W), I_W]]
    C_O = [[0, -S(omega) S(h_W)], [S(omega) S(h_W), S(omega) I_W + S(S(h_W) pdot)]]
    g_O = [-m a_g; -S(h_W) a_g]

``C_O v_O`` reproduces the Newton-Euler bias terms, and ``Mdot_O - 2 C_O`` is
skew-symmetric (derivation in docs/conventions.md, Models), so the Slotine-Li regressor
``Y_O(R, v, v_r, a_r) theta_O = M_O a_r + C_O(v) v_r + g_O`` is exact for the
adaptive law. With ``h = 0`` these are the paper's ``diag(m I3, I_W)`` terms.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..conventions import skew
from ..errors import InputError

__all__ = [
    "RigidObject",
    "box",
    "object_mass_matrix",
    "object_coriolis_matrix",
    "object_gravity",
    "object_regressor",
    "GRAVITY_W",
]

GRAVITY_W = np.array([0.0, 0.0, -9.81])
GRAVITY_W.setflags(write=False)  # a shared default argument: read-only


@dataclass(frozen=True, eq=False)
class RigidObject:
    """Rigid body with ``mass`` (kg) and ``inertia`` about its centre of mass in ``O`` axes (kg m^2).

    ``com`` (m, ``O`` axes) is the centre of mass relative to the frame ``O``;
    zero for the paper's model, non-zero for a "true" object whose centre of
    mass the controllers do not know exactly.
    """

    mass: float
    inertia: np.ndarray
    com: np.ndarray = field(default_factory=lambda: np.zeros(3))
    name: str = "object"
    size: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        I = np.asarray(self.inertia, dtype=float)
        object.__setattr__(self, "inertia", I)
        object.__setattr__(self, "com", np.asarray(self.com, dtype=float))
        if not (np.isfinite(self.mass) and self.mass > 0):
            raise InputError(f"object mass must be a positive number of kg, got {self.mass!r}")
        if I.shape != (3, 3) or not np.all(np.isfinite(I)) or not np.allclose(I, I.T, atol=1e-12):
            raise InputError("object inertia must be a finite symmetric 3x3 matrix in kg m^2")
        ev = np.linalg.eigvalsh(I)
        if ev[0] <= 0 or ev[2] > ev[0] + ev[1] + 1e-12 * max(ev[2], 1.0):
            raise InputError(
                f"object inertia eigenvalues {ev} are not a physical rigid body's "
                "(need positive values obeying the triangle inequality)"
            )

    def spatial_inertia(self) -> pin.Inertia:
        """Pinocchio ``Inertia`` about the frame ``O``."""
        return pin.Inertia(self.mass, self.com, self.inertia)

    def parameters(self) -> np.ndarray:
        """``theta_O``: ``[m, m c, Ixx, Ixy, Iyy, Ixz, Iyz, Izz]`` about ``O`` (Pinocchio order)."""
        return np.array(self.spatial_inertia().toDynamicParameters())

    @staticmethod
    def from_parameters(theta: np.ndarray, name: str = "object") -> RigidObject:
        I = pin.Inertia.FromDynamicParameters(np.asarray(theta, dtype=float))
        return RigidObject(I.mass, I.inertia, I.lever, name)


def box(size: tuple[float, float, float], mass: float, name: str = "box") -> RigidObject:
    """Homogeneous cuboid of edge lengths ``size`` (m, along O's x, y, z) and ``mass`` (kg)."""
    a, b, c = (float(s) for s in size)
    if min(a, b, c) <= 0:
        raise InputError(f"box size must be three positive lengths in m, got {size!r}")
    I = mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    return RigidObject(float(mass), I, np.zeros(3), name, (a, b, c))


def _h_I_world(theta: np.ndarray, R: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    m = theta[0]
    h = R @ theta[1:4]
    Ixx, Ixy, Iyy, Ixz, Iyz, Izz = theta[4:10]
    I_O = np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]])
    return m, h, R @ I_O @ R.T


def object_mass_matrix(theta: np.ndarray, R_WO: np.ndarray) -> np.ndarray:
    """``M_O`` (6x6) for parameters ``theta`` at orientation ``R_WO``."""
    m, h, I = _h_I_world(theta, R_WO)
    M = np.zeros((6, 6))
    M[:3, :3] = m * np.eye(3)
    M[:3, 3:] = -skew(h)
    M[3:, :3] = skew(h)
    M[3:, 3:] = I
    return M


def object_coriolis_matrix(theta: np.ndarray, R_WO: np.ndarray, v_O: np.ndarray) -> np.ndarray:
    """``C_O(v_O)`` (6x6) in the form with ``Mdot_O - 2 C_O`` skew."""
    _, h, I = _h_I_world(theta, R_WO)
    pd, w = v_O[:3], v_O[3:]
    Sw, Sh = skew(w), skew(h)
    C = np.zeros((6, 6))
    C[:3, 3:] = -Sw @ Sh
    C[3:, :3] = Sw @ Sh
    C[3:, 3:] = Sw @ I + skew(Sh @ pd)
    return C


def object_gravity(theta: np.ndarray, R_WO: np.ndarray, gravity_W: np.ndarray = GRAVITY_W) -> np.ndarray:
    """``g_O`` (6,): the wrench at ``O`` that balances gravity, world axes (N, N m)."""
    m, h, _ = _h_I_world(theta, R_WO)
    return np.concatenate((-m * gravity_W, -np.cross(h, gravity_W)))


def _inertia_map(a: np.ndarray) -> np.ndarray:
    """``L(a)`` with ``I a = L(a) [Ixx, Ixy, Iyy, Ixz, Iyz, Izz]`` for symmetric ``I``."""
    x, y, z = a
    return np.array([[x, y, 0.0, z, 0.0, 0.0], [0.0, x, y, 0.0, z, 0.0], [0.0, 0.0, 0.0, x, y, z]])


def object_regressor(
    R_WO: np.ndarray,
    v_O: np.ndarray,
    v_r: np.ndarray,
    a_r: np.ndarray,
    gravity_W: np.ndarray = GRAVITY_W,
) -> np.ndarray:
    """``Y_O`` (6x10): ``Y_O theta_O = M_O a_r + C_O(v_O) v_r + g_O`` (world axes).

    Closed form of the terms above, grouped by parameter (m; h; I_O). The
    tests check it against the matrices themselves.
    """
    pd, w = v_O[:3], v_O[3:]
    pdr, wr = v_r[:3], v_r[3:]
    al, aa = a_r[:3] - gravity_W, a_r[3:]
    Sw = skew(w)
    Y = np.zeros((6, 10))
    Y[:3, 0] = al
    # h columns (h_W = R h): linear [S(alpha) + S(w) S(w_r)] h_W,
    # angular [-S(a - a_g) - S(w) S(pdot_r) + S(w_r) S(pdot)] h_W.
    Y[:3, 1:4] = (skew(aa) + Sw @ skew(wr)) @ R_WO
    Y[3:, 1:4] = (-skew(al) - Sw @ skew(pdr) + skew(wr) @ skew(pd)) @ R_WO
    # I columns: R L(R^T alpha) + S(w) R L(R^T w_r).
    Y[3:, 4:10] = R_WO @ _inertia_map(R_WO.T @ aa) + Sw @ R_WO @ _inertia_map(R_WO.T @ wr)
    return Y
