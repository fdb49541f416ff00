"""Appendix A: a-priori bounds on the PPC's agent velocities and inputs.

From the gains, the funnels, the initial transformed errors and *stated*
bounds on the dynamics (which the paper assumes known when it tunes
``g_s``, ``g_v``), following the proof of the PPC theorem (task dimension
``k`` in place of the paper's 6):

    J_O_bar = sqrt((|sin th~| + 1) / (1 - sin^2 th~)),  th~ = theta_bar + theta*
    B_s = sqrt(k) J_O_bar (||v_r(0)|| + alpha) + xd_dot_bar + sqrt(k) max_k l_k (rho_k0 - rho_k_inf)
    eps_s_bar = max(||eps_s(0)||, max rho_s0 B_s / (2 g_s)),  xi_bar = tanh(eps_bar / 2)
    r_bar = 2 / (1 - xi_bar^2),  v_r_bar = g_s sqrt(2) r_s_bar eps_s_bar / min rho_s_inf
    v_O_bar = v_r_bar + sqrt(k) max rho_v0,  v_i_bar = (||p_EO_i|| + 1) v_O_bar
    B_v = sqrt(k) max l_v (rho_v0 - rho_v_inf) + vr_dot_bar + m_bar (g_bar + d_bar + c_bar (v_r_bar + sqrt(k)(||v_r(0)|| + alpha)))
    eps_v_bar = max(||eps_v(0)||, max rho_v0 B_v / (2 g_v m_low)),  u_i_bar = g_v ||J_Mi|| r_v_bar eps_v_bar / min rho_v_inf

``||J_Mi||`` does not depend on the configuration (the grasp offsets turn
with the object). A joint-torque bound follows from ``||tau_i|| <= ||J_i|| u_i_bar``
with the largest ``||J_i||`` along the desired trajectory. The bounds are
sufficient, not tight: they are usually far above what a run shows.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..models.grasp import LoadDistribution, distribution_blocks
from ..models.task import TaskSpace

__all__ = ["DynamicBounds", "PPCBounds", "ppc_bounds", "torque_bound_report"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DynamicBounds:
    """Stated bounds on the coupled dynamics along the motion (SI units).

    ``m_low <= eig(M~) <= m_high``; ``c_bar >= ||C~||``; ``g_bar >= ||g~||``;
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
    v_r0_norm: float,
    alpha: float,
    theta_bar: float,
    distribution: LoadDistribution,
    p_EO_O: Sequence[np.ndarray],
    dyn: DynamicBounds,
) -> PPCBounds:
    """Evaluate Appendix A's bounds (see the module docstring for the formulas)."""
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
    B_s = sk * J_O_bar * (v_r0_norm + alpha) + dyn.xd_dot_bar + sk * float(np.max(l_s * (rho_s0 - rho_s_inf)))
    eps_s = max(eps_s0_norm, float(np.max(rho_s0)) * B_s / (2 * g_s))
    xi_s = float(np.tanh(eps_s / 2))  # = (e^eps - 1) / (e^eps + 1)
    r_s = 2 / (1 - xi_s**2)
    v_r = g_s * Jinv_bar * r_s * eps_s / float(np.min(rho_s_inf))
    v_O = v_r + sk * float(np.max(rho_v0))
    v_i = np.array([(np.linalg.norm(p) + 1) * v_O for p in p_EO_O])
    B_v = (sk * float(np.max(l_v * (rho_v0 - rho_v_inf))) + dyn.vr_dot_bar
           + dyn.m_high * (dyn.g_bar + dyn.d_bar + dyn.c_bar * (v_r + sk * (v_r0_norm + alpha))))
    eps_v = max(eps_v0_norm, float(np.max(rho_v0)) * B_v / (2 * g_v * dyn.m_low))
    xi_v = float(np.tanh(eps_v / 2))
    r_v = 2 / (1 - xi_v**2) if xi_v < 1 else np.inf
    blocks = distribution_blocks(distribution, np.eye(3), p_EO_O)
    JM = np.array([np.linalg.norm(task.mat(B), 2) for B in blocks])
    u_i = g_v * JM * r_v * eps_v / float(np.min(rho_v_inf))
    return PPCBounds(eps_s, xi_s, r_s, v_r, v_O, v_i, eps_v, xi_v, r_v, u_i, J_O_bar)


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
            msg = (f"agent {i}: Appendix A torque bound {tau_bar:.4g} N m exceeds its smallest joint limit "
                   f"{lim_min:.4g} N m (the bound is sufficient, not tight)")
            log.warning(msg)
            lines.append(msg)
    return lines
