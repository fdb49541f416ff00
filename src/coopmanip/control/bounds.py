"""Appendix A: a-priori bounds on the PPC's agent velocities and inputs.

From the gains, the funnels, the initial transformed errors and *stated*
bounds on the dynamics (which the paper assumes known when it tunes
``g_s``, ``g_v``), following the proof of the PPC theorem (task dimension
``k`` in place of the paper's 6):

    J_O_bar = sqrt((|sin th~| + 1) / (1 - sin^2 th~)),  th~ = theta_bar + theta*
    B_s = sqrt(k) J_O_bar max rho_v0 + xd_dot_bar + sqrt(k) max_k l_k (rho_k0 - rho_k_inf)
    eps_s_bar = max(||eps_s(0)||, max rho_s0 B_s / (2 g_s)),  xi_bar = tanh(eps_bar / 2)
    r_bar = 1 + cosh(eps_bar),  v_r_bar = g_s sqrt(2) r_s_bar eps_s_bar / min rho_s_inf
    v_O_bar = v_r_bar + sqrt(k) max rho_v0,  v_i_bar = (||p_EO_i|| + 1) v_O_bar
    B_v = sqrt(k) max l_v (rho_v0 - rho_v_inf) + vr_dot_bar
          + (g_bar + d_bar + c_bar (v_r_bar + sqrt(k) max rho_v0)) / m_low
    eps_v_bar = max(||eps_v(0)||, max rho_v0 m_high B_v / (2 g_v))
    u_i_bar = g_v ||J_Mi|| r_v_bar eps_v_bar / min rho_v_inf

Departures from the paper's text:

* ``r_bar = 1 + cosh(eps_bar)`` is the paper's ``(e^eps + 1)^2 / (2 e^eps)``,
  equal to its ``2 / (1 - xi_bar^2)`` but without the cancellation in
  ``1 - xi_bar^2`` (which loses all digits near eps = 37, where ``xi_bar``
  rounds to 1). It is finite up to eps ~ 710 and ``inf`` above: the paper's
  own ``g_s = 0.005`` gives eps_s_bar ~ 1.9e3, i.e. no usable bound.
* The paper's ``||v_r(0)|| + alpha`` (a bound of ``||rho_v xi_v||`` that
  relies on ``v_O(0) = 0``) is replaced by ``max rho_v0``:
  ``||rho_v(t) xi_v(t)|| <= sqrt(k) max rho_v0`` whenever ``|xi_v| < 1``,
  whatever ``v_O(0)`` is.
* ``m_low``, ``m_high`` bound the eigenvalues of ``M~`` itself (see
  :class:`DynamicBounds`). The paper writes ``M~`` in eq. (ksi_v_dot_1) and
  (V_v dot 1) where ``M~^-1`` multiplies the input (``M~ v_O' = ... +
  G^T u``); its ``m_bar`` and ``underline m`` are bounds of ``M~^-1``,
  i.e. ``1 / m_low`` and ``1 / m_high`` here, which gives the ``/ m_low``
  in ``B_v`` and the ``m_high`` in ``eps_v_bar``.
* ``||J_Mi||``: the paper states it does not depend on the configuration.
  That holds (the grasp offsets turn with the object, ``J_Mi(R) =
  diag(R, R) J_Mi(I) diag(R, R)^T``) for Moore-Penrose, equal shares and
  Erhart-Hirche with isotropic ``J*_i`` (all multiples of I3); then the
  exact value at ``R = I`` is used. For anisotropic ``J*_i`` it varies with
  the orientation, and the orientation-independent upper bound of
  :func:`_J_M_norm_bar` is used instead.

A joint-torque bound follows from ``||tau_i|| <= ||J_i|| u_i_bar`` with the
largest ``||J_i||`` along the desired trajectory. The bounds are sufficient,
not tight: they are usually far above what a run shows.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..models.grasp import LoadDistribution, distribution_blocks
from ..models.task import TaskSpace

__all__ = ["DynamicBounds", "PPCBounds", "ppc_bounds", "torque_bound_report"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DynamicBounds:
    """Stated bounds on the coupled dynamics along the motion (SI units).

    ``m_low <= eig(M~) <= m_high`` (the eigenvalues of the coupled inertia
    ``M~`` itself, not of its inverse; the formulas divide by ``m_low`` and
    multiply by ``m_high`` because ``M~^-1`` multiplies the input, see the
    module docstring); ``c_bar >= ||C~||``; ``g_bar >= ||g~||``;
    ``d_bar >= ||d~||``; ``xd_dot_bar >= ||xdot_d||``; ``vr_dot_bar >= ||vdot_r||``
    (the paper leaves this one implicit).
    """

    m_low: float
    m_high: float
    c_bar: float
    g_bar: float
    d_bar: float
    xd_dot_bar: float
    vr_dot_bar: float


@dataclass(frozen=True)
class PPCBounds:
    eps_s_bar: float
    xi_s_bar: float
    r_s_bar: float
    v_r_bar: float
    v_O_bar: float
    v_i_bar: np.ndarray
    eps_v_bar: float
    xi_v_bar: float
    r_v_bar: float
    u_i_bar: np.ndarray
    J_O_bar: float
    J_M_bar: np.ndarray  # per agent: ||J_Mi|| (exact) or its orientation-independent upper bound


def _r_bar(eps: float) -> float:
    """``1 + cosh(eps) = (e^eps + 1)^2 / (2 e^eps) = 2 / (1 - tanh(eps/2)^2)``; ``inf`` above eps ~ 710."""
    with np.errstate(over="ignore"):
        return float(1.0 + np.cosh(eps))


def _times(c: float, x: float) -> float:
    """``c x`` for a bound ``c >= 0`` on an operator norm: 0 when ``c == 0`` even if the bound ``x`` is inf
    (``||C v|| <= c ||v|| = 0`` for any finite ``v``)."""
    return 0.0 if c == 0.0 else c * x


def _J_M_norm_bar(task: TaskSpace, distribution: LoadDistribution, p_EO_O: Sequence[np.ndarray]) -> np.ndarray:
    """Per agent, a bound of ``||P J_Mi(R) P^T||`` valid at every object orientation ``R``.

    Moore-Penrose, equal shares, Erhart-Hirche with isotropic ``J*_i``: every block
    is ``D J_Mi(I) D^T`` with ``D = diag(R, R)`` orthogonal (for Erhart-Hirche because
    ``R J*_i R^T = J*_i`` when every ``J*_i`` is a multiple of I3, so that
    ``J*_O(R) = R J*_O(I) R^T``), hence the value at ``R = I`` is exact (for a planar
    task the in-plane rotations keep the task subspace, so the same holds).

    Erhart-Hirche with anisotropic ``J*_i``: ``J_Mi = [[a I3, b], [0, c]]`` with
    ``a = m_i / m_O``, ``b = m_i S(R p_i) J*_O^-1``, ``c = J*_i J*_O^-1`` and
    ``J*_O = sum_j J*_j + R A R^T``, ``A = sum_j m_j (|p_j|^2 I - p_j p_j^T)`` (=
    ``-sum m_j S(p_j)^2``, PSD). For a unit ``(x1, x2)``:
    ``||J_Mi x|| <= a ||x1|| + ||[b; c] x2|| <= a + ||b|| + ||c||``, and
    ``||b|| <= m_i ||p_i|| ||J*_O^-1||``, ``||c|| <= ||J*_i|| ||J*_O^-1||``, while Weyl's
    inequality gives ``lambda_min(J*_O) >= lambda_min(sum J*) + lambda_min(R A R^T)
    = lambda_min(sum J*) + lambda_min(A)`` for every R. Hence
    ``||J_Mi|| <= m_i/m_O + (m_i ||p_i|| + ||J*_i||) / (lambda_min(sum J*) + lambda_min(A))``,
    and the task projection ``P . P^T`` does not increase the norm.
    """
    Js = np.asarray(distribution.J_star, dtype=float)
    isotropic = all(np.array_equal(J, J[0, 0] * np.eye(3)) for J in Js)
    if distribution.method != "erhart_hirche" or isotropic:
        blocks = distribution_blocks(distribution, np.eye(3), p_EO_O)
        return np.array([np.linalg.norm(task.mat(B), 2) for B in blocks])
    m = np.asarray(distribution.m_star, dtype=float)
    P = [np.asarray(p, dtype=float) for p in p_EO_O]
    A = sum(mj * (p @ p * np.eye(3) - np.outer(p, p)) for mj, p in zip(m, P))
    lam = float(np.linalg.eigvalsh(Js.sum(axis=0))[0] + np.linalg.eigvalsh(A)[0])
    return np.array(
        [mi / m.sum() + (mi * np.linalg.norm(p) + np.linalg.norm(J, 2)) / lam for mi, J, p in zip(m, Js, P)]
    )


def ppc_bounds(
    task: TaskSpace,
    g_s: float,
    g_v: float,
    rho_s0: np.ndarray,
    rho_s_inf: np.ndarray,
    l_s: np.ndarray,
    rho_v0: np.ndarray,
    rho_v_inf: np.ndarray,
    l_v: np.ndarray,
    eps_s0_norm: float,
    eps_v0_norm: float,
    theta_bar: float,
    distribution: LoadDistribution,
    p_EO_O: Sequence[np.ndarray],
    dyn: DynamicBounds,
) -> PPCBounds:
    """Evaluate Appendix A's bounds (see the module docstring for the formulas).

    Bounds that overflow are ``inf`` (then the sufficient bound says nothing).
    Raises ``ValueError`` when ``theta_bar + theta* >= pi/2`` or the inertia
    bounds are not ``0 < m_low <= m_high``.
    """
    if not 0 < dyn.m_low <= dyn.m_high:
        raise ValueError(f"DynamicBounds: need 0 < m_low <= m_high (eigenvalues of M~), got {dyn.m_low}, {dyn.m_high}")
    k = task.dim
    sk = np.sqrt(k)
    if task.is_spatial:
        th = theta_bar + float(rho_s0[task.coordinate_names.index("pitch")])
        if th >= np.pi / 2:
            raise ValueError(f"theta_bar + theta* = {th:.4f} rad >= pi/2: J_O is unbounded")
        s = abs(np.sin(th))
        J_O_bar = float(np.sqrt((s + 1) / (1 - s * s)))
        Jinv_bar = np.sqrt(2.0)
    else:
        J_O_bar, Jinv_bar = 1.0, 1.0
    ev_bar = sk * float(np.max(rho_v0))  # ||rho_v(t) xi_v(t)|| while |xi_v| < 1
    B_s = J_O_bar * ev_bar + dyn.xd_dot_bar + sk * float(np.max(l_s * (rho_s0 - rho_s_inf)))
    eps_s = max(eps_s0_norm, float(np.max(rho_s0)) * B_s / (2 * g_s))
    xi_s = float(np.tanh(eps_s / 2))  # = (e^eps - 1) / (e^eps + 1)
    r_s = _r_bar(eps_s)
    v_r = g_s * Jinv_bar * r_s * eps_s / float(np.min(rho_s_inf))
    v_O = v_r + ev_bar
    v_i = np.array([(np.linalg.norm(p) + 1) * v_O for p in p_EO_O])
    B_v = (
        sk * float(np.max(l_v * (rho_v0 - rho_v_inf)))
        + dyn.vr_dot_bar
        + (dyn.g_bar + dyn.d_bar + _times(dyn.c_bar, v_r + ev_bar)) / dyn.m_low
    )
    eps_v = max(eps_v0_norm, float(np.max(rho_v0)) * dyn.m_high * B_v / (2 * g_v))
    xi_v = float(np.tanh(eps_v / 2))
    r_v = _r_bar(eps_v)
    JM = _J_M_norm_bar(task, distribution, p_EO_O)
    u_i = g_v * JM * r_v * eps_v / float(np.min(rho_v_inf))
    return PPCBounds(eps_s, xi_s, r_s, v_r, v_O, v_i, eps_v, xi_v, r_v, u_i, J_O_bar, JM)


def torque_bound_report(u_i_bar: np.ndarray, J_norm_max: Sequence[float], limits: Sequence[np.ndarray]) -> list[str]:
    """Compare ``||J_i|| u_i_bar`` with each agent's smallest joint limit; a warning line per agent over it.

    A prediction above the limit is a warning, not a refusal: the bound is
    only sufficient.
    """
    lines = []
    for i, (u, Jn, lim) in enumerate(zip(u_i_bar, J_norm_max, limits)):
        tau_bar = float(Jn * u)
        lim_min = float(np.min(lim))
        if not tau_bar <= lim_min:
            msg = (
                f"agent {i}: Appendix A torque bound {tau_bar:.4g} N m exceeds its smallest joint limit "
                f"{lim_min:.4g} N m (the bound is sufficient, not tight)"
            )
            log.warning(msg)
            lines.append(msg)
    return lines
