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
    "MASS_RANGE",
    "SIZE_RANGE",
    "MIN_INERTIA",
    "MAX_COM_OFFSET",
    "mass_problem",
    "size_problem",
]

GRAVITY_W = np.array([0.0, 0.0, -9.81])
GRAVITY_W.setflags(write=False)  # a shared default argument: read-only


#: Object masses (kg) a run accepts. Below 0.1 g the object's inertia sits at the closed chain's
#: round-off beside the arms' links (a 1e-8 kg box diverges at its first step); above 100 t it is
#: no payload of any arm coopmanip models (a typo's extra zeros).
MASS_RANGE = (1e-4, 1e5)
#: Box edge lengths (m): from 1 mm (a smaller grasped body is a point for these arms) to 10 m.
SIZE_RANGE = (1e-3, 10.0)
#: The smallest principal moment of inertia (kg m^2) accepted: a 0.1 g, 1 mm cube has 1.7e-11;
#: below, the chain's mass matrix loses the object's rotation to round-off.
MIN_INERTIA = 1e-12
#: The centre of mass lies at most this far (m) from the object frame.
MAX_COM_OFFSET = 10.0


def mass_problem(mass: float) -> str | None:
    """Why ``mass`` (kg) is not an object's mass (:data:`MASS_RANGE`), or None."""
    lo, hi = MASS_RANGE
    if not (np.isfinite(mass) and mass > 0):
        return f"must be a positive number of kg, not {mass!r}"
    if mass < lo:
        return (
            f"{mass:g} kg is below {lo:g} kg: so light an object's inertia is lost to the closed chain's "
            "round-off beside the arms' links (the run diverges); give at least 0.1 g"
        )
    if mass > hi:
        return f"{mass:g} kg is above {hi:g} kg (100 t), no payload of any arm coopmanip models; check the units"
    return None


def size_problem(size) -> str | None:
    """Why ``size`` (three edge lengths, m) is not a box's (:data:`SIZE_RANGE`), or None."""
    lo, hi = SIZE_RANGE
    if len(size) != 3 or not all(np.isfinite(s) and s > 0 for s in size):
        return f"must be three positive lengths in m, not {tuple(size)!r}"
    if not all(lo <= s <= hi for s in size):
        return (
            f"edge lengths {tuple(float(s) for s in size)} m: each must be within [{lo:g}, {hi:g}] m "
            "(a smaller body is a point for these arms, a larger one no object they carry; check the units)"
        )
    return None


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
        why = mass_problem(self.mass)
        if why is not None:
            raise InputError(f"{self.name} mass: {why}")
        if I.shape != (3, 3) or not np.all(np.isfinite(I)) or not np.allclose(I, I.T, atol=1e-12):
            raise InputError(f"{self.name} inertia must be a finite symmetric 3x3 matrix in kg m^2")
        ev = np.linalg.eigvalsh(I)
        if ev[0] <= 0 or ev[2] > ev[0] + ev[1] + 1e-12 * max(ev[2], 1.0):
            raise InputError(
                f"{self.name} inertia: principal moments {np.array2string(ev, precision=4)} kg m^2 are not a "
                "rigid body's (each must be positive and at most the sum of the other two, the triangle "
                "inequality every mass distribution obeys)"
            )
        if ev[0] < MIN_INERTIA:
            raise InputError(
                f"{self.name} inertia: the smallest principal moment {ev[0]:.3g} kg m^2 is below {MIN_INERTIA:g}: "
                "the chain's mass matrix would lose the object's rotation to round-off; check the units"
            )
        if not (np.all(np.isfinite(self.com)) and np.linalg.norm(self.com) <= MAX_COM_OFFSET):
            raise InputError(
                f"{self.name} com: the centre of mass must lie within {MAX_COM_OFFSET:g} m of the object frame"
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
    why = size_problem(size)
    if why is not None:
        raise InputError(f"{name} size: {why}")
    a, b, c = (float(s) for s in size)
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
