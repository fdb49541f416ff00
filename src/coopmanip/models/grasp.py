"""Rigid grasps, the grasp matrix and load distributions.

Frames: ``E_i`` end-effector of agent i, ``O`` object centre of mass, ``W``
world. A grasp is the constant pose ``X_EO`` (object in end-effector). The
paper's ``p_{O/E_i} = p_O - p_{E_i}`` is written ``p_EO_W`` here (monogram:
position of O measured from E, world axes); the agent-independent offline
offset is ``p_EO_O = R_WO^T p_EO_W``. Twists/wrenches are ``[linear; angular]``.

    v_i = J_Oi v_O,   J_Oi = [[I3, S(p_EO_W)], [0, I3]],   G = [J_O1; ...; J_ON]

Load distribution ``u = G_M^+ f_O`` with blocks ``J_Mi`` (Erhart and Hirche,
2015), with erratum 1 (docs/conventions.md) applied (top-right block
``m*_i S(p_EO_W) [J*_O]^-1``) and the condition of erratum 2
(``sum_i m*_i p_EO = 0``) enforced. Then ``G^T G_M^+ = I6``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pinocchio as pin
from scipy.optimize import linprog

from ..conventions import cross, skew
from ..errors import InputError

__all__ = [
    "Grasp",
    "CentroidConditionError",
    "LoadDistribution",
    "object_pose_from_ee",
    "object_twist_from_ee",
    "grasp_jacobian",
    "grasp_jacobian_dot",
    "grasp_matrix",
    "check_centroid_condition",
    "centroid_weights",
    "satisfying_weights",
    "distribution_blocks",
    "distribution_matrix",
    "internal_wrench_projector",
]


@dataclass(frozen=True, eq=False)
class Grasp:
    """A rigid grasp: ``X_EO``, the object frame in the end-effector frame (constant)."""

    X_EO: pin.SE3

    @property
    def X_OE(self) -> pin.SE3:
        return self.X_EO.inverse()

    @property
    def p_EO_O(self) -> np.ndarray:
        """Position of O from E in object axes (offline data shared with every agent), m."""
        return -np.array(self.X_OE.translation)

    @staticmethod
    def from_object_point(p_OE_O: np.ndarray, R_OE: np.ndarray) -> Grasp:
        """Grasp from the end-effector pose in the object frame (point on the object, m)."""
        return Grasp(pin.SE3(np.asarray(R_OE, dtype=float), np.asarray(p_OE_O, dtype=float)).inverse())


class CentroidConditionError(InputError):
    """The object's centre of mass is not the m*-weighted centroid of the grasp points.

    ``finding``: what is wrong, in words (the offset in mm); ``offset``: that centroid
    from the centre of mass (m, object axes); ``weights``: positive m* that satisfy the
    condition, written with as few digits as keep it (:func:`satisfying_weights`), or
    None when none exist (the centre of mass is not strictly inside the grasp points'
    convex hull). Set by :func:`check_centroid_condition`.
    """

    finding: str = ""
    offset: np.ndarray | None = None
    weights: np.ndarray | None = None


def _mm(v: np.ndarray) -> str:
    """A vector in m as rounded mm: ``[0, 33.3, 0] mm``."""
    return "[" + ", ".join(f"{x * 1e3:.3g}" if abs(x) >= 5e-7 else "0" for x in v) + "] mm"


def object_pose_from_ee(X_WE: pin.SE3, grasp: Grasp) -> pin.SE3:
    """``X_WO = X_WE X_EO``: what one agent infers from its own forward kinematics."""
    return X_WE * grasp.X_EO


def object_twist_from_ee(v_E: np.ndarray, p_EO_W: np.ndarray) -> np.ndarray:
    """``v_O = J_Oi^-1 v_E``: ``omega_O = omega_E``, ``pdot_O = pdot_E + omega x p_EO_W``."""
    w = v_E[3:]
    return np.concatenate((v_E[:3] + cross(w, p_EO_W), w))


def grasp_jacobian(p_EO_W: np.ndarray) -> np.ndarray:
    """``J_Oi`` (6x6): ``v_i = J_Oi v_O``."""
    J = np.eye(6)
    J[:3, 3:] = skew(p_EO_W)
    return J


def grasp_jacobian_dot(p_EO_W: np.ndarray, omega_O: np.ndarray) -> np.ndarray:
    """``d/dt J_Oi`` for a rigid grasp: ``d/dt p_EO_W = omega_O x p_EO_W``."""
    Jd = np.zeros((6, 6))
    Jd[:3, 3:] = skew(cross(omega_O, p_EO_W))
    return Jd


def grasp_matrix(p_EO_W: Sequence[np.ndarray]) -> np.ndarray:
    """``G = [J_O1; ...; J_ON]`` (6N x 6), full column rank."""
    return np.vstack([grasp_jacobian(p) for p in p_EO_W])


def _centroid(m: np.ndarray, P: np.ndarray) -> np.ndarray:
    """The m*-weighted mean of the offsets ``P`` (N x 3, m): ``sum m*_i p_EO_i / sum m*_i``."""
    return (m[:, None] * P).sum(axis=0) / m.sum()


def check_centroid_condition(
    m_star: np.ndarray | Sequence[float], p_EO_O: Sequence[np.ndarray], tol: float = 1e-9
) -> None:
    """Refuse grasps whose m*-weighted centroid is not the object's centre of mass.

    ``sum_i m*_i p_EO_i = 0`` (erratum 2, docs/conventions.md) is constant in object axes,
    so checking it once on the offline offsets covers the whole run.
    ``tol`` is in metres, on the weighted mean offset. The error carries weights that
    would satisfy it (or None) and the offset (:class:`CentroidConditionError`).
    """
    m = np.asarray(m_star, dtype=float)
    P = np.asarray(p_EO_O, dtype=float)
    c = _centroid(m, P)
    if np.linalg.norm(c) <= tol:
        return
    w = satisfying_weights(P, tol, mean=float(m.mean()))
    finding = (
        f"the m*-weighted centroid of the grasp points is {np.linalg.norm(c) * 1e3:.3g} mm from the object's "
        f"centre of mass (at {_mm(-c)} in object axes; it must be 0)"
    )
    fix = (
        f"the weights m* = [{', '.join(map(repr, w.tolist()))}] satisfy it"
        if w is not None
        else "no positive weights satisfy it (the centre of mass is not strictly inside the grasp points' "
        "convex hull): grasp the object around its centre of mass"
    )
    e = CentroidConditionError(f"load distribution: {finding}; {fix}")
    e.finding, e.offset, e.weights = finding, -c, w
    raise e


def satisfying_weights(
    p_EO_O: Sequence[np.ndarray] | np.ndarray, tol: float = 1e-9, floor: float = 1e-3, mean: float = 1.0
) -> np.ndarray | None:
    """Positive weights m* with ``|sum m*_i p_EO_i| / sum m*_i <= tol`` (m) and the given ``mean``
    (the scale of m* against J* matters to the distribution; keep the one the user gave), written
    with the fewest significant digits (3 to 17) that still satisfy it; None when none exist.

    :func:`centroid_weights` (closest to all ones) when it has them; else the weights whose
    smallest share is largest (a linear programme, SciPy's HiGHS), which finds positive
    weights whenever the centre of mass is strictly inside the grasp points' convex hull.
    """
    P = np.asarray(p_EO_O, dtype=float)
    n = len(P)
    try:
        w = centroid_weights(P, floor)
    except CentroidConditionError:
        # max t  s.t.  P^T m = 0, sum m = n, m_i >= t: variables (m, t)
        res = linprog(
            c=np.r_[np.zeros(n), -1.0],
            A_ub=np.c_[-np.eye(n), np.ones(n)],
            b_ub=np.zeros(n),
            A_eq=np.r_[np.c_[P.T, np.zeros(3)], [np.r_[np.ones(n), 0.0]]],
            b_eq=np.r_[np.zeros(3), n],
            bounds=[(0, None)] * n + [(0, 1)],
            method="highs",
        )
        if res.status != 0 or res.x[-1] < floor:
            return None
        w = res.x[:n]
    w = w * (mean / w.mean())
    for digits in (3, 4, 6, 9, 12, 15, 17):
        short = np.array([float(f"{x:.{digits}g}") for x in w])
        if np.linalg.norm(_centroid(short, P)) <= tol:
            return short
    return None  # (17 digits round-trip: reached only when the condition holds within tol at no precision)


def centroid_weights(p_EO_O: Sequence[np.ndarray] | np.ndarray, floor: float = 1e-3) -> np.ndarray:
    """Weights m* closest to all-ones (least squares) with ``sum m*_i p_EO_i = 0``.

    Raises :class:`CentroidConditionError` when no weights above ``floor`` exist,
    i.e. the centre of mass is not inside the convex hull of the grasp points.
    """
    P = np.asarray(p_EO_O, dtype=float).T  # 3 x N
    ones = np.ones(P.shape[1])
    m = ones - np.linalg.pinv(P) @ (P @ ones)
    if np.linalg.norm(P @ m) > 1e-9 * max(1.0, np.abs(P).max()) or m.min() < floor:
        raise CentroidConditionError(
            "load distribution: no positive weights m* put the object's centre of mass at the "
            "weighted centroid of the grasp points (it is outside their convex hull); grasp the object "
            "around its centre of mass"
        )
    return m


Method = Literal["erhart_hirche", "moore_penrose", "equal"]


@dataclass(frozen=True, eq=False)
class LoadDistribution:
    """How the object wrench is shared: ``u_i = J_Mi f_O``.

    ``erhart_hirche`` (the paper's, free of internal wrenches) uses
    ``m_star`` (N,) and ``J_star`` (N, 3, 3); ``moore_penrose`` uses
    ``G^+ = G (G^T G)^-1``; ``equal`` gives every agent ``J_Oi^-T / N``, which
    in general creates internal wrenches (kept as a baseline).
    """

    m_star: np.ndarray
    J_star: np.ndarray
    method: Method = "erhart_hirche"
    tol: float = 1e-9

    @staticmethod
    def create(
        m_star: np.ndarray | Sequence[float],
        J_star: np.ndarray | Sequence[float] | Sequence[np.ndarray],
        p_EO_O: Sequence[np.ndarray],
        method: Method = "erhart_hirche",
        tol: float = 1e-9,
    ) -> LoadDistribution:
        """Validated distribution; ``J_star`` entries may be scalars (times I3)."""
        m = np.asarray(m_star, dtype=float)
        Js = np.array([np.eye(3) * j if np.ndim(j) == 0 else np.asarray(j, dtype=float) for j in J_star])
        n = len(p_EO_O)
        if m.shape != (n,) or Js.shape != (n, 3, 3):
            raise InputError(f"load distribution: need one m* and one J* per agent ({n} agents)")
        if not np.all(np.isfinite(m)) or np.any(m <= 0):
            raise InputError("load distribution: every m* must be a positive number")
        for i, J in enumerate(Js):
            if not np.allclose(J, J.T) or np.linalg.eigvalsh(J)[0] <= 0:
                raise InputError(f"load distribution: J*[{i}] must be symmetric positive definite")
        if method not in ("erhart_hirche", "moore_penrose", "equal"):
            raise InputError(f"load distribution: method {method!r} unknown; use erhart_hirche, moore_penrose or equal")
        if method == "erhart_hirche":
            check_centroid_condition(m, p_EO_O, tol)
        return LoadDistribution(m, Js, method, tol)


def _eh_common(dist: LoadDistribution, p_W: list[np.ndarray]) -> tuple[float, np.ndarray]:
    m_O = float(dist.m_star.sum())
    J_O = dist.J_star.sum(axis=0)
    for mi, p in zip(dist.m_star, p_W):
        S = skew(p)
        J_O = J_O - mi * S @ S
    return m_O, np.linalg.inv(J_O)


def distribution_blocks(dist: LoadDistribution, R_WO: np.ndarray, p_EO_O: Sequence[np.ndarray]) -> list[np.ndarray]:
    """``[J_M1, ..., J_MN]`` (each 6x6) at object orientation ``R_WO``.

    Needs only ``R_WO`` (which every agent computes from its own kinematics)
    and the offline offsets ``p_EO_O``, so each agent evaluates it alone.
    """
    p_W = [R_WO @ np.asarray(p) for p in p_EO_O]
    if dist.method == "erhart_hirche":
        m_O, J_O_inv = _eh_common(dist, p_W)
        out = []
        for mi, Ji, p in zip(dist.m_star, dist.J_star, p_W):
            B = np.zeros((6, 6))
            B[:3, :3] = (mi / m_O) * np.eye(3)
            B[:3, 3:] = mi * skew(p) @ J_O_inv  # erratum 1: S(p) before [J*_O]^-1
            B[3:, 3:] = Ji @ J_O_inv
            out.append(B)
        return out
    if dist.method == "moore_penrose":
        G = grasp_matrix(p_W)
        Gp = G @ np.linalg.inv(G.T @ G)
        return [Gp[6 * i : 6 * i + 6] for i in range(len(p_W))]
    n = len(p_W)
    return [np.linalg.inv(grasp_jacobian(p)).T / n for p in p_W]


def distribution_matrix(dist: LoadDistribution, R_WO: np.ndarray, p_EO_O: Sequence[np.ndarray]) -> np.ndarray:
    """``G_M^+`` (6N x 6), the stacked :func:`distribution_blocks`."""
    return np.vstack(distribution_blocks(dist, R_WO, p_EO_O))


def internal_wrench_projector(G: np.ndarray, G_M_plus: np.ndarray) -> np.ndarray:
    """``I_6N - G_M^+ G^T``: maps any wrench stack to one with zero net object wrench.

    ``G^T (I - G_M^+ G^T) = 0`` whenever ``G^T G_M^+ = I`` (erratum 9, docs/conventions.md).
    """
    return np.eye(G.shape[0]) - G_M_plus @ G.T
