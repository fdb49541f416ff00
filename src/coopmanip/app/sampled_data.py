"""Sampled-data stability of the prescribed-performance law along the desired trajectory.

Near its funnel centre (``xi_v = 0``) the PPC law is a linear velocity feedback:
``r_v eps_v = 4 xi_v + O(xi_v^3)``, so agent i commands ``u_i ~ -J_Mi K_v e_v``
with ``K_v = diag(4 g_v / rho_v,j(t)^2)`` (task coordinates, N s/m and
N m s/rad), and the agents together apply to the object the wrench

    f_O = sum_i J_Oi^T u_i = -K(t) e_v,   K(t) = sum_i J_Oi^T J_Mi K_v   (= K_v: G^T G_M^+ = I)

(:func:`ppc_velocity_gain`). The closed chain answers with its task-space
inertia ``M~ = M_O + sum_i J_Oi^T Lambda_i J_Oi`` (the plant's true arms and
object, ``Lambda_i = (J_i M_i^-1 J_i^T)^-1``, world axes at the object's centre
of mass; :func:`chain_inertia`). Under a zero-order hold of period ``T`` the
velocity error then evolves as ``e_v[k+1] = (I - T M~^-1 K) e_v[k]``: the loop
goes unstable (a period-2 oscillation) once the margin

    m(t) = T lambda_max(M~^-1 K(t))

passes 2. Per task axis j the estimate also gives ``T K_j / I_j`` with the
effective inertia ``I_j = 1 / (M~^-1)_jj`` (the axis pushed alone, the others
free: kg or kg m^2); it is the diagonal of the symmetric form
``T K^1/2 M~^-1 K^1/2`` and so never exceeds ``m(t)``. On ``paper-sim-ppc``
(pitch) the two differ by < 1 %; ``m(t)`` is the predicted exit because it is
the loop's exact linear growth rate (it crossed 2 before every simulated exit,
1-5 % earlier; ``T K_j / M~_jj``, with the diagonal inertia, predicted two of
three exits later than they happened). The prediction is the necessary
condition at the funnel centre: off centre the law is steeper
(slope ``4 (1 + xi^2 + ...)``), pose-loop and Coriolis terms are neglected.

Times are seconds from the run's start, rates in Hz.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..control.ppc import PPCController, as_ppc
from ..models.arm import ArmData, ArmModel, ee_jacobian, inverse_kinematics, mass_matrix
from ..models.grasp import grasp_jacobian
from ..models.object import RigidObject, object_mass_matrix
from ..sim.plant import ArmTruth, true_arm
from .build import RunSetup

__all__ = [
    "AxisMargin",
    "SampledDataEstimate",
    "chain_inertia",
    "ppc_velocity_gain",
    "sampled_data_estimate",
    "STABILITY_LIMIT",
]

log = logging.getLogger(__name__)

#: The sampled linear loop ``x[k+1] = (1 - m) x[k]`` is unstable for ``m > 2``.
STABILITY_LIMIT = 2.0
#: Crossing times and the largest margin are refined to this (s).
TIME_TOL = 1e-4


@dataclass(frozen=True)
class AxisMargin:
    """One task axis: ``T K_j / I_j`` along the run (``I_j = 1 / (M~^-1)_jj``).

    ``max_margin`` its largest value, at ``max_time`` (s); ``crossed_at`` the
    first time it reaches 2 (s, None if never); ``inertia`` the smallest and
    largest ``I_j`` along the trajectory (kg for x, y, z; kg m^2 for angles);
    ``gain`` ``K_j`` at the start and the end of the run (N s/m or N m s/rad).
    """

    axis: str
    max_margin: float
    max_time: float
    crossed_at: float | None
    inertia: tuple[float, float]
    gain: tuple[float, float]

    def to_dict(self) -> dict:
        return {
            "axis": self.axis,
            "max_margin": self.max_margin,
            "max_time_s": self.max_time,
            "crossed_at_s": self.crossed_at,
            "inertia_min_max": list(self.inertia),
            "gain_start_end": list(self.gain),
        }


@dataclass(frozen=True)
class SampledDataEstimate:
    """The PPC's sampled-data margin ``m(t) = T lambda_max(M~^-1 K(t))`` along the desired trajectory.

    ``control_rate`` the scenario's rate (Hz; ``T = 1 / control_rate``);
    ``max_margin`` the largest ``m(t)``, at ``max_time`` (s), whose unstable
    mode lies mostly along ``max_axis`` (largest component in funnel-normalized
    coordinates ``e_v,j / rho_v,j``); ``predicted_exit`` the first time ``m``
    reaches 2 (s; None: never within the run), along ``exit_axis``;
    ``min_control_rate`` the smallest rate keeping ``m < 2`` over the whole run
    (``max_t lambda_max / 2``, Hz). ``axes``: the per-axis margins. ``times`` (s)
    and ``margins`` are the samples (``n_samples`` evenly spaced over
    ``[0, duration]``, every ``spacing`` s); they are not in :meth:`to_dict`.
    """

    control_rate: float
    duration: float
    n_samples: int
    spacing: float
    max_margin: float
    max_time: float
    max_axis: str
    predicted_exit: float | None
    exit_axis: str | None
    min_control_rate: float
    axes: tuple[AxisMargin, ...]
    times: tuple[float, ...]
    margins: tuple[float, ...]

    @property
    def below_minimum(self) -> bool:
        """Whether the scenario's control rate is below :attr:`min_control_rate`."""
        return self.control_rate < self.min_control_rate

    def summary(self) -> str:
        """One line: the largest margin, when 2 is crossed and the minimum control rate."""
        when = (
            f"crosses 2 at t = {self.predicted_exit:.3f} s ({self.exit_axis}: predicted funnel exit)"
            if self.predicted_exit is not None
            else "stays below 2"
        )
        return (
            f"sampled-data PPC at {self.control_rate:g} Hz: largest T lambda_max(M~^-1 K) = {self.max_margin:.3g} "
            f"({self.max_axis}, t = {self.max_time:.2f} s), {when}; minimum control rate for the whole run "
            f"{self.min_control_rate:.4g} Hz"
        )

    def to_dict(self) -> dict:
        """JSON-ready (times in s, rates in Hz)."""
        return {
            "criterion": "T lambda_max(M~^-1 K) < 2, K = 4 g_v / rho_v^2 (linear law at the funnel centre)",
            "control_rate_hz": self.control_rate,
            "duration_s": self.duration,
            "n_samples": self.n_samples,
            "spacing_s": self.spacing,
            "max_margin": self.max_margin,
            "max_time_s": self.max_time,
            "max_axis": self.max_axis,
            "predicted_exit_s": self.predicted_exit,
            "exit_axis": self.exit_axis,
            "min_control_rate_hz": self.min_control_rate,
            "below_minimum": self.below_minimum,
            "axes": [a.to_dict() for a in self.axes],
        }


def ppc_velocity_gain(controllers: Sequence[PPCController], t: float, R_WO: np.ndarray) -> np.ndarray:
    """``K`` (k x k, task coordinates, world axes): ``d f_O / d v_O = -K`` at the funnel centre.

    ``f_O = sum_i J_Oi^T u_i`` is the wrench (N, N m at the object's centre of
    mass) the agents' PPC commands apply together, ``u_i = -g_v J_Mi rho_v^-1 r_v
    eps_v`` with slope ``4 g_v / rho_v^2`` at ``xi_v = 0``; ``J_Mi`` each agent's
    failure-aware load-distribution block at ``t`` (s) and object orientation
    ``R_WO``. The controllers must be initialized (their funnels set).
    """
    P = controllers[0].task
    K = np.zeros((P.dim, P.dim))
    for c in controllers:
        _, rho_v = c.rho(t)
        J_O = P.mat(grasp_jacobian(R_WO @ c.ctx.grasp.p_EO_O))
        J_M = P.mat(c.observe.dist.block(t, R_WO))
        K += J_O.T @ J_M @ np.diag(4.0 * c.gains.g_v / rho_v**2)
    return K


def chain_inertia(
    arms: Sequence[ArmModel],
    datas: Sequence[ArmData],
    qs: Sequence[np.ndarray],
    p_EO_W: Sequence[np.ndarray],
    obj: RigidObject,
    R_WO: np.ndarray,
) -> np.ndarray:
    """``M~ = M_O + sum_i J_Oi^T Lambda_i J_Oi`` (k x k, task coordinates, world axes at the object's CoM).

    ``Lambda_i = (J_i M_i^-1 J_i^T)^-1`` (the arm's task-space inertia, armature
    included; ``J_i^-T M_i J_i^-1`` for a square arm, as in
    :func:`coopmanip.dynamics.coupled.coupled_dynamics`, the dynamically
    consistent one for a redundant arm). ``p_EO_W``: O from each grasp (m, world).
    """
    P = arms[0].task
    M = P.mat(object_mass_matrix(obj.parameters(), R_WO))
    for arm, d, q, p in zip(arms, datas, qs, p_EO_W):
        J = P.rows_of(ee_jacobian(arm, d, q))
        Lam = np.linalg.inv(J @ np.linalg.solve(mass_matrix(arm, d, q), J.T))
        J_O = P.mat(grasp_jacobian(p))
        M = M + J_O.T @ Lam @ J_O
    return 0.5 * (M + M.T)


@dataclass(frozen=True)
class _Point:
    """One sample: ``S = T K^1/2 M~^-1 K^1/2`` (its eigenvalues are those of ``T M~^-1 K``)."""

    t: float
    qs: list[np.ndarray]
    margin: float
    mode_axis: int
    axis_margins: np.ndarray
    inertia: np.ndarray
    gain: np.ndarray


class _Sweep:
    """Evaluates the margin at any time of the desired trajectory (IK warm-started)."""

    def __init__(self, rs: RunSetup, period: float):
        truths = [
            ArmTruth(
                a.truth.link_mass_scale, a.truth.viscous_friction, a.truth.coulomb_friction, armature=a.truth.armature
            )
            for a in rs.scenario.arms
        ]
        self.arms = [true_arm(a, tr, i) for i, (a, tr) in enumerate(zip(rs.arms, truths))]
        self.datas = [a.create_data() for a in self.arms]
        self.rs, self.T = rs, period
        self.controllers = [p for p in map(as_ppc, rs.controllers) if p is not None]

    def at(self, t: float, qs_guess: Sequence[np.ndarray]) -> _Point:
        rs = self.rs
        X = rs.trajectory.sample(t).X
        R = X.rotation
        qs = []
        for i, (arm, d, g, q0) in enumerate(zip(self.arms, self.datas, rs.grasps, qs_guess)):
            res = inverse_kinematics(arm, d, X * g.X_OE, q0, tol=1e-9)
            if not res.success:
                raise ValueError(f"arm {i}: no inverse kinematics at t = {t:.3f} s of the desired trajectory")
            qs.append(res.q)
        M = chain_inertia(self.arms, self.datas, qs, [R @ g.p_EO_O for g in rs.grasps], rs.obj_true, R)
        K = ppc_velocity_gain(self.controllers, t, R)
        Minv = np.linalg.inv(M)
        k_diag = np.diag(K)
        # K is diagonal (G^T G_M^+ = I); its symmetric square root scales M~^-1.
        Ks = np.sqrt(np.maximum(k_diag, 0.0))
        S = self.T * (Ks[:, None] * Minv * Ks[None, :])
        if not np.allclose(K, np.diag(k_diag), rtol=1e-9, atol=1e-9 * float(np.max(np.abs(k_diag)))):
            S = self.T * Minv @ K  # a general K (shares that do not add up): plain eigenvalues
            w, V = np.linalg.eig(S)
            j = int(np.argmax(np.abs(w)))
            margin, mode = float(np.abs(w[j])), np.abs(V[:, j])
        else:
            w, V = np.linalg.eigh(S)
            margin, mode = float(w[-1]), np.abs(V[:, -1])
        return _Point(t, qs, margin, int(np.argmax(mode)), np.diag(S).copy(), 1.0 / np.diag(Minv), k_diag)


def _crossing(sweep: _Sweep, a: _Point, b: _Point, value: Callable[[_Point], float]) -> float:
    """Bisection for ``value = 2`` between ``a`` (below) and ``b`` (at or above), to :data:`TIME_TOL`."""
    lo, hi = a, b
    while hi.t - lo.t > TIME_TOL:
        mid = sweep.at(0.5 * (lo.t + hi.t), lo.qs)
        if value(mid) >= STABILITY_LIMIT:
            hi = mid
        else:
            lo = mid
    return hi.t


def _refine_max(sweep: _Sweep, pts: list[_Point], k: int, value: Callable[[_Point], float]) -> _Point:
    """Golden-section search for the largest ``value`` around sample ``k`` (its two neighbours)."""
    lo, hi = pts[max(k - 1, 0)].t, pts[min(k + 1, len(pts) - 1)].t
    guess = pts[k].qs
    best = pts[k]
    g = (math.sqrt(5.0) - 1.0) / 2.0
    c, d = hi - g * (hi - lo), lo + g * (hi - lo)
    pc, pd = sweep.at(c, guess), sweep.at(d, guess)
    while hi - lo > TIME_TOL:
        if value(pc) >= value(pd):
            hi, d, pd = d, c, pc
            c = hi - g * (hi - lo)
            pc = sweep.at(c, guess)
        else:
            lo, c, pc = c, d, pd
            d = lo + g * (hi - lo)
            pd = sweep.at(d, guess)
    for p in (pc, pd):
        if value(p) > value(best):
            best = p
    return best


def _first_crossing(sweep: _Sweep, pts: list[_Point], value: Callable[[_Point], float]) -> _Point | None:
    """The refined first point at or above 2 (None: never)."""
    for k, p in enumerate(pts):
        if value(p) >= STABILITY_LIMIT:
            if k == 0:
                return p
            t_c = _crossing(sweep, pts[k - 1], p, value)
            return sweep.at(t_c, pts[k - 1].qs)
    return None


def _axis_margins(sweep: _Sweep, pts: list[_Point], names) -> tuple[AxisMargin, ...]:
    """Each task axis's largest margin (refined), its first crossing of 2, inertia and gain ranges."""
    axes = []
    for j, name in enumerate(names):

        def axis_value(p: _Point, j: int = j) -> float:
            return float(p.axis_margins[j])

        kmax = int(np.argmax([axis_value(p) for p in pts]))
        top = _refine_max(sweep, pts, kmax, axis_value)
        cross = _first_crossing(sweep, pts, axis_value)
        inertia = [float(p.inertia[j]) for p in pts]
        axes.append(
            AxisMargin(
                name,
                axis_value(top),
                top.t,
                None if cross is None else cross.t,
                (min(inertia), max(inertia)),
                (float(pts[0].gain[j]), float(pts[-1].gain[j])),
            )
        )
    return tuple(axes)


def sampled_data_estimate(
    rs: RunSetup, n_samples: int = 200, control_rate: float | None = None
) -> SampledDataEstimate | None:
    """The sampled-data margin of a PPC run along its desired trajectory; None for other controllers.

    ``n_samples`` times evenly spaced over ``[0, duration]`` (200: every
    ``duration / 199`` s, 0.2 s for a 40 s run; IK of the true arms at each,
    warm-started); crossings of 2 and the largest margin are then refined to
    :data:`TIME_TOL`. ``control_rate`` (Hz) overrides the scenario's. Each PPC
    controller is initialized from the run's exact initial state to set its
    funnels (``initialize`` resets it completely, so a run started afterwards
    begins afresh). Raises ``ValueError`` when IK fails along the trajectory.
    """
    if not rs.controllers or not all(as_ppc(c) is not None for c in rs.controllers):
        return None
    for i, c in enumerate(rs.controllers):
        c.initialize(0.0, rs.q0[rs.plant.q_slices[i]], rs.v0[rs.plant.v_slices[i]])
    cfg = rs.config
    period = cfg.control_period if control_rate is None else 1.0 / control_rate
    rate = 1.0 / period
    sweep = _Sweep(rs, period)
    names = rs.arms[0].task.coordinate_names
    ts = np.linspace(0.0, cfg.duration, n_samples)
    qs = [rs.q0[rs.plant.q_slices[i]].copy() for i in range(len(rs.arms))]
    pts: list[_Point] = []
    for t in ts:
        pts.append(sweep.at(float(t), qs))
        qs = pts[-1].qs

    def margin(p: _Point) -> float:
        return p.margin

    axes = _axis_margins(sweep, pts, names)
    kmax = int(np.argmax([p.margin for p in pts]))
    top = _refine_max(sweep, pts, kmax, margin)
    cross = _first_crossing(sweep, pts, margin)
    est = SampledDataEstimate(
        control_rate=rate,
        duration=float(cfg.duration),
        n_samples=n_samples,
        spacing=float(ts[1] - ts[0]) if n_samples > 1 else 0.0,
        max_margin=top.margin,
        max_time=top.t,
        max_axis=names[top.mode_axis],
        predicted_exit=None if cross is None else cross.t,
        exit_axis=None if cross is None else names[cross.mode_axis],
        min_control_rate=top.margin * rate / STABILITY_LIMIT,
        axes=axes,
        times=tuple(p.t for p in pts),
        margins=tuple(p.margin for p in pts),
    )
    log.info("%s", est.summary())
    return est
