"""The paper's prescribed-performance controller (Section "Prescribed Performance
Control"), per agent, with the reading notes' errata 6 (wrapped angle errors),
7 (``J_O`` at ``eta_O``) and 8 (``d r / dt``) applied; see docs/conventions.md.

Pose error ``e_s = x_O - x_d`` (angles wrapped to (-pi, pi], erratum 6) in
the task coordinates, funnels ``rho_k(t) = A_k exp(-l_k t) + rho_inf_k``:

    xi_s = e_s / rho_s,  eps_s = ln((1 + xi_s) / (1 - xi_s)),  r_s = 2 / (1 - xi_s^2)
    v_r = -g_s J_O(eta_O)^-1 rho_s^-1 r_s eps_s          (erratum 7: J_O at eta_O)
    e_v = v_O - v_r,  xi_v = e_v / rho_v,  eps_v, r_v likewise
    u_i = -g_v J_Mi rho_v^-1 r_v eps_v,   tau_i = J_i^T u_i (+ null-space term)

:meth:`PPCController.initialize` sets the funnels from the first reading and
refuses to start when an initial error is not strictly inside
its funnel or, for spatial tasks, when ``max |theta_d| + rho_theta(0) >=
pi/2`` (Step I-a); it stops the run (``FunnelViolation``) with time,
coordinate and ratio ``|e| / rho`` if a funnel is left, and never clips.

The law is written as its steps (:meth:`PPCController.errors`,
:meth:`~PPCController.command`) so that a variant can change what happens between
them: the authors' experiment code clips instead of stopping
(:mod:`coopmanip.control.ppc_authors`).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..conventions import euler_rate_matrix, euler_rate_matrix_dot, rpy_from_matrix, wrap_angle
from ..errors import InputError
from ..models.task import TaskSpace
from .base import AgentContext, ControllerStop, ControlOutput
from .common import AgentObserver, Observation, redundancy_torque
from .schema import Block, LawSchema, Offline, param

__all__ = [
    "Funnel",
    "PPCGains",
    "PPCErrors",
    "FunnelViolation",
    "PPCController",
    "SCHEMA",
    "pose_error",
    "inv_JO",
    "as_ppc",
    "transformed_error",
    "reference_velocity",
    "reference_velocity_dot",
    "paper_ppc_gains",
    "earlier_ppc_gains",
]


class FunnelViolation(ControllerStop):
    """An error reached or left its funnel (``|e_k| >= rho_k``)."""


@dataclass(frozen=True)
class Funnel:
    """``rho(t) = (base + value) exp(-decay t) + rho_inf``.

    ``start`` picks ``base``: ``"given"`` (0: the amplitude is ``value``),
    ``"abs"`` (``|e_k(0)|``, per coordinate, as in the paper's simulation) or
    ``"norm"`` (``||e(0)||``, the paper's Step II-a ``rho_v0 = ||e_v(0)|| + alpha``
    is ``value = alpha - rho_inf``).
    """

    value: float
    decay: float
    rho_inf: float
    start: Literal["given", "abs", "norm"] = "given"

    def __post_init__(self) -> None:
        if not (self.decay > 0 and self.rho_inf > 0 and self.value >= 0):
            raise InputError(f"funnel {self}: decay and rho_inf must be positive and value non-negative")
        if self.start not in ("given", "abs", "norm"):
            raise InputError(f"funnel start {self.start!r}: use given, abs or norm")

    def amplitude(self, e0_k: float, e0_norm: float) -> float:
        base = {"given": 0.0, "abs": abs(e0_k), "norm": e0_norm}[self.start]
        return base + self.value


@dataclass(frozen=True)
class PPCGains:
    """The PPC's gains: one pose and one velocity funnel per task coordinate, the horizon
    of the pitch condition and the null-space posture/damping of redundant arms."""

    g_s: float = param(
        kind="real",
        unit="m^2/s",
        positive=True,
        tune=True,
        compiled=True,
        doc="pose gain: v_r = -g_s J_O^-1 rho_s^-1 r_s eps_s (rad^2/s on angles)",
    )
    g_v: float = param(
        kind="real",
        unit="N m/s",
        positive=True,
        tune=True,
        doc="velocity gain: u_i = -g_v J_Mi rho_v^-1 r_v eps_v (N m rad/s on angles)",
    )
    funnels_s: Sequence[Funnel] = param(
        kind="funnels",
        unit="m, rad",
        tune="decay",
        doc="pose funnels rho_s: one table for all task coordinates or one each",
    )
    funnels_v: Sequence[Funnel] = param(
        kind="funnels",
        unit="m/s, rad/s",
        tune="decay",
        doc="velocity funnels rho_v: one table for all task coordinates or one each",
    )
    pitch_horizon: float = param(
        60.0,
        kind="real",
        unit="s",
        positive=True,
        compiled=False,
        optional=True,
        scenario_default=None,
        doc="horizon of the pitch condition max |theta_d| + rho_theta(0) < pi/2 (scenarios: the run's duration)",
    )
    k_posture: float = param(
        10.0, kind="real", unit="N m/rad", nonnegative=True, doc="null-space posture stiffness (redundant arms)"
    )
    k_damping: float = param(
        2.0, kind="real", unit="N m s/rad", nonnegative=True, doc="null-space joint damping (redundant arms)"
    )


def paper_ppc_gains(task: TaskSpace, g_s: float = 0.005, g_v: float = 10.0) -> PPCGains:
    """The simulation section's PPC: ``rho_s = (|e_s(0)| + 0.09) e^-0.5t + 0.01``,
    ``rho_v = (|e_v(0)| + 0.95) e^-0.5t + 0.05``, ``g_s = 0.005``, ``g_v = 10``."""
    k = task.dim
    return PPCGains(g_s, g_v, [Funnel(0.09, 0.5, 0.01, "abs")] * k, [Funnel(0.95, 0.5, 0.05, "abs")] * k)


def earlier_ppc_gains(task: TaskSpace) -> PPCGains:
    """The comparison PPC of the authors' earlier work: same law and funnels, ``g_s = 1``, ``g_v = 200``."""
    return paper_ppc_gains(task, 1.0, 200.0)


def pose_error(task: TaskSpace, p_O, R_O, p_d, eta_d) -> tuple[np.ndarray, np.ndarray]:
    """``(e_s, eta_O)``: task coordinates of ``x_O - x_d``, angles wrapped (rad)."""
    eta_O = rpy_from_matrix(R_O)
    e6 = np.concatenate((p_O - p_d, wrap_angle(eta_O - eta_d)))
    return task.vec(e6), eta_O


def transformed_error(e: np.ndarray, rho: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(xi, eps, r)`` with ``xi = e/rho``, ``eps = ln((1+xi)/(1-xi))``, ``r = 2/(1-xi^2)``."""
    xi = e / rho
    return xi, np.log((1.0 + xi) / (1.0 - xi)), 2.0 / (1.0 - xi * xi)


def inv_JO(task: TaskSpace, eta_O: np.ndarray) -> np.ndarray:
    """``J_O(eta_O)^-1 = diag(I3, T(eta_O))`` restricted to the task (k x k)."""
    Ji = np.eye(6)
    Ji[3:, 3:] = euler_rate_matrix(eta_O)
    return task.mat(Ji)


def reference_velocity(task, e_s, rho_s, eta_O, g_s) -> np.ndarray:
    """``v_r = -g_s J_O(eta_O)^-1 rho_s^-1 r_s eps_s`` (task coordinates)."""
    _, eps, r = transformed_error(e_s, rho_s)
    return -g_s * inv_JO(task, eta_O) @ (r * eps / rho_s)


def reference_velocity_dot(task, e_s, rho_s, rho_s_dot, eta_O, v_O, xd_dot, g_s) -> np.ndarray:
    """Exact ``d/dt v_r`` (task coordinates) along object twist ``v_O`` (6-D world) with
    desired rates ``xd_dot`` (task coordinates of ``[pdot_d; eta_dot_d]``).

    Uses ``e_s_dot = J_O(eta_O) v_O - xd_dot``, ``xi_dot = (e_dot - rho_dot xi) / rho``,
    ``eps_dot = r xi_dot`` and ``r_dot = 4 xi xi_dot / (1 - xi^2)^2`` (erratum 8).
    """
    xi, eps, r = transformed_error(e_s, rho_s)
    eta_dot = np.linalg.solve(euler_rate_matrix(eta_O), v_O[3:])
    e_dot = task.vec(np.concatenate((v_O[:3], eta_dot))) - xd_dot
    xi_dot = (e_dot - rho_s_dot * xi) / rho_s
    eps_dot = r * xi_dot
    r_dot = 4.0 * xi * xi_dot / (1.0 - xi * xi) ** 2
    a = r * eps / rho_s
    a_dot = (r_dot * eps + r * eps_dot) / rho_s - r * eps * rho_s_dot / rho_s**2
    Td = euler_rate_matrix_dot(eta_O, eta_dot)
    Jid = np.zeros((6, 6))
    Jid[3:, 3:] = Td
    return -g_s * (inv_JO(task, eta_O) @ a_dot + task.mat(Jid) @ a)


class PPCErrors:
    """One control instant's observation and errors (:meth:`PPCController.errors`): the
    funnels ``rho_s``, ``rho_v`` at ``t``, the observation, ``e_s`` and ``eta_O`` (rad), and
    the object twist ``v_O`` in task coordinates."""

    __slots__ = ("t", "rho_s", "rho_v", "obs", "e_s", "eta_O", "v_O")

    def __init__(self, t, rho_s, rho_v, obs: Observation, e_s, eta_O, v_O):
        self.t, self.rho_s, self.rho_v, self.obs = t, rho_s, rho_v, obs
        self.e_s, self.eta_O, self.v_O = e_s, eta_O, v_O


class PPCController:
    """Agent controller implementing the prescribed-performance law. See the module docstring."""

    schema: LawSchema  # SCHEMA, set below

    def __init__(self, ctx: AgentContext, gains: PPCGains, update_on_failure: bool = True):
        self.ctx, self.gains = ctx, gains
        self.task = ctx.arm.task
        k = self.task.dim
        if len(gains.funnels_s) != k or len(gains.funnels_v) != k:
            raise InputError(f"PPC: need {k} pose and {k} velocity funnels, one per task coordinate")
        if ctx.trajectory is None:
            raise InputError(f"agent {ctx.index}: the PPC controller needs a desired trajectory")
        self.observe = AgentObserver(ctx, update_on_failure)
        self.data = self.observe.data
        self.A_s: np.ndarray | None = None
        self.A_v: np.ndarray | None = None
        self.l_s = np.array([f.decay for f in gains.funnels_s])
        self.l_v = np.array([f.decay for f in gains.funnels_v])
        self.inf_s = np.array([f.rho_inf for f in gains.funnels_s])
        self.inf_v = np.array([f.rho_inf for f in gains.funnels_v])

    @functools.cached_property
    def theta_bar(self) -> float:
        """``max |theta_d|`` over ``[0, pitch_horizon]`` sampled at 20 Hz (rad; offline, 0 for planar tasks)."""
        if not self.task.is_spatial:
            return 0.0
        traj = self.ctx.trajectory
        assert traj is not None  # the constructor refused a context without a trajectory
        h = self.gains.pitch_horizon
        ts = np.linspace(0.0, h, int(h * 20) + 1)
        return float(max(abs(traj.sample(t).eta[1]) for t in ts))

    def offline_data(self) -> dict:
        """The law's offline data (:data:`SCHEMA`'s ``offline``): ``theta_bar`` and the
        null-space posture ``q_posture`` (the arm's home; empty for square arms)."""
        arm = self.ctx.arm
        return {
            "theta_bar": self.theta_bar,
            "q_posture": np.asarray(arm.home(), dtype=float) if arm.is_redundant else np.zeros(0),
        }

    def rho(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Pose and velocity funnels at ``t`` (after :meth:`initialize`)."""
        if self.A_s is None or self.A_v is None:
            raise RuntimeError("PPCController: call initialize(t0, q0, dq0) before using the funnels")
        return self.A_s * np.exp(-self.l_s * t) + self.inf_s, self.A_v * np.exp(-self.l_v * t) + self.inf_v

    def initialize(self, t0: float, q0: np.ndarray, dq0: np.ndarray) -> None:
        """Set the funnels from the first reading ``(q0, dq0)`` at ``t0`` (s).

        Raises :class:`FunnelViolation` when an initial error is not strictly
        inside its funnel or the pitch condition fails (the law cannot start).
        """
        o = self.observe(t0, q0, dq0)
        assert o.desired is not None  # the constructor refused a context without a trajectory
        P, g = self.task, self.gains
        e_s, eta_O = pose_error(P, o.est.X_WO.translation, o.est.X_WO.rotation, o.desired.p, o.desired.eta)
        v_O = P.vec(o.est.v_O)
        self._start(t0, e_s, lambda rho_s0: v_O - reference_velocity(P, e_s, rho_s0, eta_O, g.g_s))

    def _start(self, t0: float, e_s: np.ndarray, e_v_of) -> None:
        g, names = self.gains, self.task.coordinate_names
        n_s = float(np.linalg.norm(e_s))
        self.A_s = np.array([f.amplitude(e, n_s) for f, e in zip(g.funnels_s, e_s)])
        rho_s0 = self.A_s + self.inf_s
        # Within 1e-9 (relative) of the boundary counts as on it: the initial pose
        # comes from kinematics and carries round-off of that order.
        on_edge = 1.0 - 1e-9
        for k, (e, r) in enumerate(zip(e_s, rho_s0)):
            if not abs(e) < r * on_edge:
                raise FunnelViolation(
                    f"agent {self.ctx.index}: initial pose error e_s[{names[k]}] = {e:.6g} is not strictly inside "
                    f"its funnel rho = {r:.6g} (ratio {abs(e) / r:.4f}); enlarge rho_s(0) for {names[k]} "
                    "or start closer to the desired pose",
                    t0,
                    f"e_s[{names[k]}]",
                    abs(e) / r,
                )
        if self.task.is_spatial:
            theta_bar = self.theta_bar
            k_th = self.task.coordinate_names.index("pitch")
            if theta_bar + rho_s0[k_th] >= np.pi / 2:
                raise FunnelViolation(
                    f"agent {self.ctx.index}: PPC is ill-posed: max |theta_d| = {theta_bar:.4f} rad plus "
                    f"rho_theta(0) = {rho_s0[k_th]:.4f} rad reaches pi/2 (J_O singular); keep the desired "
                    "pitch below pi/2 - rho_theta(0) or use the adaptive quaternion controller",
                    t0,
                    "theta_d",
                    theta_bar + rho_s0[k_th],
                )
        e_v = e_v_of(rho_s0)
        n_v = float(np.linalg.norm(e_v))
        self.A_v = np.array([f.amplitude(e, n_v) for f, e in zip(g.funnels_v, e_v)])
        rho_v0 = self.A_v + self.inf_v
        for k, (e, r) in enumerate(zip(e_v, rho_v0)):
            if not abs(e) < r * on_edge:
                raise FunnelViolation(
                    f"agent {self.ctx.index}: initial velocity error e_v[{names[k]}] = {e:.6g} is not strictly "
                    f"inside its funnel rho = {r:.6g} (ratio {abs(e) / r:.4f}); enlarge rho_v(0) for {names[k]}",
                    t0,
                    f"e_v[{names[k]}]",
                    abs(e) / r,
                )

    # --- the law's steps ------------------------------------------------------------------

    def errors(self, t: float, q: np.ndarray, dq: np.ndarray) -> PPCErrors:
        """The funnels at ``t``, the observation of ``(q, dq)``, the pose error and the twist."""
        rho_s, rho_v = self.rho(t)
        o = self.observe(t, q, dq)
        est, ds = o.est, o.desired
        assert ds is not None  # the constructor refused a context without a trajectory
        e_s, eta_O = pose_error(self.task, est.X_WO.translation, est.X_WO.rotation, ds.p, ds.eta)
        return PPCErrors(t, rho_s, rho_v, o, e_s, eta_O, self.task.vec(est.v_O))

    def stop_outside(self, t: float, which: Literal["e_s", "e_v"], e: np.ndarray, rho: np.ndarray) -> None:
        """Raise :class:`FunnelViolation` when ``|e_k| >= rho_k`` for a coordinate (the worst one named)."""
        ratio = np.abs(e) / rho
        if np.any(ratio >= 1.0):
            k = int(np.argmax(ratio))
            name = self.task.coordinate_names[k]
            what = "pose" if which == "e_s" else "velocity"
            raise FunnelViolation(
                f"agent {self.ctx.index}: {what} error {which}[{name}] left its funnel at t = {t:.4f} s "
                f"(|e|/rho = {ratio[k]:.4f})",
                t,
                f"{which}[{name}]",
                float(ratio[k]),
            )

    def command(self, s: PPCErrors, e_v: np.ndarray, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(u, tau)``: the end-effector wrench in task coordinates (N, N m) from the velocity
        error ``e_v`` the law acts on, and the joint torques (N m) with the null-space term."""
        P, g, o = self.task, self.gains, s.obs
        _, eps_v, r_v = transformed_error(e_v, s.rho_v)
        J_M = P.mat(o.J_M)
        u = -g.g_v * J_M @ (r_v * eps_v / s.rho_v)
        if o.internal is not None:
            u = u + P.vec(o.internal)
        J = P.rows_of(o.est.J)
        tau = J.T @ u + redundancy_torque(self.ctx.arm, self.data, q, dq, g.k_posture, g.k_damping)
        return u, tau

    def __call__(self, t: float, q: np.ndarray, dq: np.ndarray) -> ControlOutput:
        s = self.errors(t, q, dq)
        self.stop_outside(t, "e_s", s.e_s, s.rho_s)
        v_r = reference_velocity(self.task, s.e_s, s.rho_s, s.eta_O, self.gains.g_s)
        e_v = s.v_O - v_r
        self.stop_outside(t, "e_v", e_v, s.rho_v)
        u, tau = self.command(s, e_v, q, dq)
        return ControlOutput(tau, {"e_s": s.e_s, "rho_s": s.rho_s, "e_v": e_v, "rho_v": s.rho_v, "v_r": v_r, "u": u})


#: The PPC law's declaration (coopmanip.control.schema).
SCHEMA = LawSchema(
    family="ppc",
    kind="ppc",
    title="prescribed-performance control (the paper's Section 4)",
    gains=PPCGains,
    offline=(
        Offline("theta_bar", "real", "max |theta_d| over the pitch horizon (0 for planar tasks)", unit="rad"),
        Offline(
            "q_posture",
            "vector",
            "posture of the null-space term: the arm's home (empty for square arms)",
            size="nq?",
            unit="rad",
        ),
    ),
    outputs=(
        Block("e_s", "k", "m, rad", "pose error x_O - x_d (angles wrapped)"),
        Block("rho_s", "k", "m, rad", "pose funnels"),
        Block("e_v", "k", "m/s, rad/s", "velocity error v_O - v_r"),
        Block("rho_v", "k", "m/s, rad/s", "velocity funnels"),
        Block("v_r", "k", "m/s, rad/s", "reference velocity"),
        Block("u", "k", "N, N m", "end-effector wrench in task coordinates"),
    ),
    cxx="PPCController",
    cxx_header="coopmanip/control/ppc.hpp",
)
PPCController.schema = SCHEMA


def as_ppc(controller: object) -> PPCController | None:
    """The paper's PPC law of ``controller``: itself, the one a variant wraps (``.ppc``), or ``None``."""
    if isinstance(controller, PPCController):
        return controller
    inner = getattr(controller, "ppc", None)
    return inner if isinstance(inner, PPCController) else None


def scenario_values(setup, values: dict) -> dict:
    """``pitch_horizon`` left out of a scenario: the run's duration."""
    if values.get("pitch_horizon") is None:
        values["pitch_horizon"] = setup.duration
    return values
