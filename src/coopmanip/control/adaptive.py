"""The paper's adaptive controller with quaternion feedback (Section "Adaptive Control
with Quaternion Feedback"), per agent, with the reading notes' errata 4 (the
missing ``+`` in the bracket, the agent regressor at ``(v_f, vdot_f)``) and 5
(Slotine-Li regressors) applied; see docs/conventions.md.

Agent i, from its own ``(t, q_i, qdot_i)`` (6-D object quantities, then the
task projection ``P``):

    e_p = p_O - p_d,  e_zeta = zeta_d (x) zeta_O^+ = [e_phi, e_eps]
    s = e_eps (main text)  or  s = e_phi e_eps (Remark "Unwinding")
    e = [e_p; -s],  v_f = [pdot_d - k_p e_p; omega_d + k_zeta s],  e_vf = v_O - v_f
    vdot_f from the error dynamics and measured v_O (no acceleration sensing)
    u_i = Y_i theta_i^ + delta_i d_i^ + J_Mi [-e + Y_O theta_O^ + delta_O d_O^ - K_v e_vf]
    tau_i = J_i^T u_i

with ``Y_i = Y_i(q_i, qdot_i, J_Oi v_f, J_Oi vdot_f + Jdot_Oi v_f)`` the
task-space Slotine-Li regressor and ``Y_O = Y_O(R_O, v_O, v_f, vdot_f)``.
Adaptation (explicit Euler at the control instants), each agent keeping its own
copies of ``theta_O^`` and ``d_O^``:

    theta_i^' = -gamma_i Y_i^T J_Oi e_vf,   theta_O^' = -gamma_O Y_O^T e_vf
    d_i^'     = -beta_i delta_i^T J_Oi e_vf, d_O^'     = -beta_O delta_O^T e_vf

The law needs square task Jacobians (``n_i`` = task dimension); redundant arms
are refused (use PPC or computed torque for them; docs/controllers.md).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..errors import InputError
from ..models.arm import inertial_parameters, task_regressor
from ..models.disturbance import object_pose_norm, paper_delta_agent, paper_delta_object
from ..models.object import object_regressor
from .base import AgentContext, ControlOutput
from .common import AgentObserver, QuaternionTrack, quaternion_error, quaternion_error_rate
from .schema import Block, LawSchema, Offline, param

__all__ = ["AdaptiveGains", "PaperDelta", "AdaptiveController", "SCHEMA", "reference_velocity"]


@dataclass(frozen=True)
class PaperDelta:
    """The paper's known disturbance structure, with its frequencies and phases (rad/s, rad)."""

    omega_i: float
    phase_i: float
    omega_O: float
    phase_O: float
    object_norm: str = "pose"


@dataclass(frozen=True)
class AdaptiveGains:
    """Gains and options of the adaptive law.

    ``k_p``, ``k_zeta``: 3-vectors (world x, y, z), or scalars. ``K_v``: one
    entry per task coordinate (or scalar). ``gamma_*``, ``beta_*``:
    adaptation gains. ``error``: ``"quaternion"`` (main text) or
    ``"unwinding_free"`` (``e = [e_p, -e_phi e_eps]``). ``delta``: ``None``
    (no disturbance model), a :class:`PaperDelta`, or a pair of callables
    ``(delta_i(t, q, dq) -> k x mu, delta_O(t, X_WO, v_O) -> k x mu_O)``.
    ``projection``: optional ``(lower, upper)`` boxes for ``theta_i^`` and
    ``theta_O^`` as ``((lo_i, hi_i), (lo_O, hi_O))`` (off by default, as in the paper).
    ``quaternion_sign``: ``"nearest"`` starts ``zeta_O`` on the sign with
    ``e_phi >= 0``; ``"canonical"`` takes ``w >= 0`` (can start at ``e_phi ~ -1``).
    """

    k_p: float | Sequence[float] = param(
        1.0,
        kind="vector",
        size=3,
        unit="1/s",
        positive=True,
        tune=True,
        doc="position error gain in v_f = pdot_d - k_p e_p (world x, y, z)",
    )
    k_zeta: float | Sequence[float] = param(
        1.0,
        kind="vector",
        size=3,
        unit="1/s",
        positive=True,
        tune=True,
        doc="orientation error gain in v_f = omega_d + k_zeta e_eps",
    )
    K_v: float | Sequence[float] = param(
        1.0,
        kind="vector",
        size="k",
        unit="N s/m, N m s/rad",
        positive=True,
        tune=True,
        doc="velocity error gain on e_vf = v_O - v_f, per task coordinate",
    )
    gamma_i: float = param(1.0, kind="real", positive=True, tune=True, doc="adaptation gain of the arm's theta_i^")
    gamma_O: float = param(1.0, kind="real", positive=True, tune=True, doc="adaptation gain of the object's theta_O^")
    beta_i: float = param(1.0, kind="real", positive=True, doc="adaptation gain of the arm's disturbance d_i^")
    beta_O: float = param(1.0, kind="real", positive=True, doc="adaptation gain of the object's disturbance d_O^")
    error: Literal["quaternion", "unwinding_free"] = param(
        "quaternion",
        kind="choice",
        choices=("quaternion", "unwinding_free"),
        doc='s = e_eps (main text) or e_phi e_eps (Remark "Unwinding")',
    )
    delta: PaperDelta | tuple[Callable, Callable] | None = param(
        None,
        kind="custom",
        compiled=False,
        annotation=Literal["none", "paper"],
        scenario_default="none",
        doc='disturbance model: "none", or "paper" (the structure of the paper\'s simulation.disturbances)',
    )
    projection: tuple | None = param(
        None,
        kind="custom",
        scenario=False,
        compiled=False,
        doc="boxes ((lo_i, hi_i), (lo_O, hi_O)) for the estimates (Python API only)",
    )
    quaternion_sign: Literal["nearest", "canonical"] = param(
        "nearest",
        kind="choice",
        choices=("nearest", "canonical"),
        doc="zeta_O's first sign: nearest zeta_d (e_phi >= 0) or canonical (w >= 0)",
    )


def reference_velocity(
    p_O, v_O, z_O, z_d, ds, k_p, k_zeta, error: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(e6, v_f, vdot_f, e_zeta)`` of the adaptive law, all 6-D world quantities.

    ``z_O``, ``z_d``: object and desired quaternions, each kept continuous in
    sign by the caller (``ds.quat`` is canonical, ``w >= 0``, and would flip the
    error's sign where the desired rotation's ``w`` crosses zero). ``vdot_f`` is
    the exact time derivative of ``v_f`` along the motion with object twist
    ``v_O``, from eq. (error_dynamics); checked by finite differences in the tests.
    """
    e_z = quaternion_error(z_d, z_O)
    e_p = p_O - ds.p
    e_rate = quaternion_error_rate(e_z, v_O[3:], ds.v[3:])
    if error == "quaternion":
        s, sd = e_z[1:], e_rate[1:]
    elif error == "unwinding_free":
        s, sd = e_z[0] * e_z[1:], e_rate[0] * e_z[1:] + e_z[0] * e_rate[1:]
    else:
        raise ValueError(f"error must be 'quaternion' or 'unwinding_free', got {error!r}")
    v_f = np.concatenate((ds.v[:3] - k_p * e_p, ds.v[3:] + k_zeta * s))
    vd_f = np.concatenate((ds.a[:3] - k_p * (v_O[:3] - ds.v[:3]), ds.a[3:] + k_zeta * sd))
    return np.concatenate((e_p, -s)), v_f, vd_f, e_z


class AdaptiveController:
    """Agent controller implementing the adaptive quaternion law. See the module docstring."""

    schema: LawSchema  # SCHEMA, set below

    def __init__(
        self,
        ctx: AgentContext,
        gains: AdaptiveGains,
        theta_i0: np.ndarray | None = None,
        theta_O0: np.ndarray | None = None,
        update_on_failure: bool = True,
    ):
        arm = ctx.arm
        if arm.is_redundant:
            raise InputError(
                f"agent {ctx.index} ({arm.name}, {arm.nv} joints for a {arm.task.dim}-D task): the adaptive law "
                "assumes square Jacobians J_i; use the PPC or computed-torque controller for redundant arms"
            )
        if ctx.trajectory is None:
            raise InputError(f"agent {ctx.index}: the adaptive controller needs a desired trajectory")
        self.ctx, self.gains = ctx, gains
        self.task = arm.task
        self.observe = AgentObserver(ctx, update_on_failure)
        self.data = self.observe.data
        self.kp = np.broadcast_to(np.asarray(gains.k_p, dtype=float), (3,)).copy()
        self.kz = np.broadcast_to(np.asarray(gains.k_zeta, dtype=float), (3,)).copy()
        self.Kv = np.diag(np.broadcast_to(np.asarray(gains.K_v, dtype=float), (self.task.dim,)))
        self.theta_i0 = np.array(inertial_parameters(arm) if theta_i0 is None else theta_i0, dtype=float)
        self.theta_O0 = np.array(ctx.obj.parameters() if theta_O0 is None else theta_O0, dtype=float)
        self.initialize(0.0, np.zeros(arm.nq), np.zeros(arm.nv))

    def offline_data(self) -> dict:
        """The law's offline data (:data:`SCHEMA`'s ``offline``): the estimates' start, the
        paper's disturbance structure and the projection boxes (broadcast), ``None`` when absent.
        Raises ``NotImplementedError`` for user delta functions (they have no compiled form)."""
        g, p = self.gains, self.theta_i0.size
        out: dict = {
            "theta_i0": self.theta_i0,
            "theta_O0": self.theta_O0,
            "delta_paper": None,
            "delta_object_norm": "pose",
        }
        if g.delta is not None:
            if not isinstance(g.delta, PaperDelta):
                raise NotImplementedError("the adaptive law's user delta functions (controller gains.delta)")
            d = g.delta
            out["delta_paper"] = np.array([d.omega_i, d.phase_i, d.omega_O, d.phase_O], dtype=float)
            out["delta_object_norm"] = str(d.object_norm)
        boxes = ((None, None), (None, None)) if g.projection is None else g.projection
        for (lo, hi), name, m in zip(boxes, ("i", "O"), (p, 10)):
            for bound, key in ((lo, "lo"), (hi, "hi")):
                out[f"projection_{key}_{name}"] = (
                    None if bound is None else np.broadcast_to(np.asarray(bound, dtype=float), (m,)).copy()
                )
        return out

    def initialize(self, t0: float, q0: np.ndarray, dq0: np.ndarray) -> None:
        """Reset the estimates to their initial values and restart the quaternion tracks."""
        k = self.task.dim
        self.theta_i = self.theta_i0.copy()
        self.theta_O = self.theta_O0.copy()
        self.d_i: np.ndarray | None = np.zeros(k) if self.gains.delta is not None else np.zeros(0)
        self.d_O: np.ndarray | None = np.zeros(k) if self.gains.delta is not None else np.zeros(0)
        if self.gains.delta is not None and not isinstance(self.gains.delta, PaperDelta):
            # user-given delta functions: sizes learnt at the first call
            self.d_i = self.d_O = None
        self.zO, self.zd = QuaternionTrack(), QuaternionTrack()
        # (t_k, derivatives at t_k): integrated over [t_k, t_k+1] at the next call.
        self._pending: tuple[float, tuple[np.ndarray, ...]] | None = None

    # --- pieces, public for tests and for users who build their own loop -------

    def _deltas(self, t, q, dq, est) -> tuple[np.ndarray, np.ndarray]:
        k = self.task.dim
        dl = self.gains.delta
        if dl is None:
            return np.zeros((k, 0)), np.zeros((k, 0))
        if isinstance(dl, PaperDelta):
            di = np.diag(paper_delta_agent(t, q, dq, dl.omega_i, dl.phase_i))
            xn = object_pose_norm(self.task, est.X_WO.translation, est.X_WO.rotation, est.v_O, dl.object_norm)
            dO = np.diag(paper_delta_object(t, xn, self.task.vec(est.v_O), dl.omega_O, dl.phase_O))
            return di, dO
        fi, fO = dl
        return np.atleast_2d(fi(t, q, dq)), np.atleast_2d(fO(t, est.X_WO, est.v_O))

    def _integrate(self, t: float) -> None:
        """Explicit Euler: ``x(t_k+1) = x(t_k) + (t_k+1 - t_k) xdot(t_k)``."""
        if self._pending is None:
            return
        t0, (dth_i, dth_O, dd_i, dd_O) = self._pending
        assert self.d_i is not None and self.d_O is not None  # set by the call that set _pending
        h = t - t0
        self.theta_i += h * dth_i
        self.theta_O += h * dth_O
        self.d_i += h * dd_i
        self.d_O += h * dd_O
        self._project()

    def _project(self) -> None:
        if self.gains.projection is not None:
            (lo_i, hi_i), (lo_O, hi_O) = self.gains.projection
            np.clip(self.theta_i, lo_i, hi_i, out=self.theta_i)
            np.clip(self.theta_O, lo_O, hi_O, out=self.theta_O)

    # --- continuous-time control (SimulationConfig.control = "continuous") -----------

    def law_state(self) -> np.ndarray:
        """The adaptation's state ``[theta_i^, theta_O^, d_i^, d_O^]`` as one vector (a copy).

        With user-given delta functions the sizes of ``d^`` are learnt at the first
        call: call the controller once before.
        """
        if self.d_i is None or self.d_O is None:
            raise RuntimeError("AdaptiveController.law_state: call the controller once first (delta sizes unknown)")
        return np.concatenate((self.theta_i, self.theta_O, self.d_i, self.d_O))

    def set_law_state(self, x: np.ndarray) -> None:
        """Take ``x`` (layout of :meth:`law_state`) as the adaptation's state, inside the projection boxes."""
        self._unpack(x)
        self._project()

    def rate(self, t: float, q: np.ndarray, dq: np.ndarray, x: np.ndarray) -> tuple[ControlOutput, np.ndarray]:
        """The law with the adaptation's state ``x``: the command and ``dx/dt`` (no Euler step).

        The adaptation laws of the module docstring as an ODE, for an integrator
        that evaluates the controller at its stages; the controller keeps ``x``
        as its state until :meth:`set_law_state`.
        """
        self._unpack(x)
        out, rates = self._law(t, q, dq)
        return out, np.concatenate(rates)

    def _unpack(self, x: np.ndarray) -> None:
        assert self.d_i is not None and self.d_O is not None
        n_i, n_O, k_i = self.theta_i.size, self.theta_O.size, self.d_i.size
        if x.size != n_i + n_O + k_i + self.d_O.size:
            raise ValueError(f"adaptive law state: {x.size} entries for {n_i + n_O + k_i + self.d_O.size}")
        self.theta_i = np.array(x[:n_i], dtype=float)
        self.theta_O = np.array(x[n_i : n_i + n_O], dtype=float)
        self.d_i = np.array(x[n_i + n_O : n_i + n_O + k_i], dtype=float)
        self.d_O = np.array(x[n_i + n_O + k_i :], dtype=float)
        self._pending = None

    def __call__(self, t: float, q: np.ndarray, dq: np.ndarray) -> ControlOutput:
        self._integrate(t)
        out, rates = self._law(t, q, dq)
        self._pending = (t, rates)
        return out

    def _law(self, t: float, q: np.ndarray, dq: np.ndarray) -> tuple[ControlOutput, tuple[np.ndarray, ...]]:
        """The command at ``t`` with the current estimates, and the estimates' rates
        ``(theta_i^', theta_O^', d_i^', d_O^')``."""
        c, arm, d, P = self.ctx, self.ctx.arm, self.data, self.task
        o = self.observe(t, q, dq)
        est, ds = o.est, o.desired
        assert ds is not None  # the constructor refused a context without a trajectory
        R = est.X_WO.rotation
        z_d = self.zd.update(ds.R)
        if self.zO.z is None and self.gains.quaternion_sign == "nearest":
            z_O = self.zO.update(R, reference=z_d)
        else:
            z_O = self.zO.update(R)
        e6, v_f, vd_f, e_z = reference_velocity(
            est.X_WO.translation, est.v_O, z_O, z_d, ds, self.kp, self.kz, self.gains.error
        )
        e_vf = P.vec(est.v_O - v_f)
        v_ri = P.vec(est.J_O @ v_f)
        a_ri = P.vec(est.J_O @ vd_f + est.J_O_dot @ v_f)
        Y_i = task_regressor(arm, d, q, dq, v_ri, a_ri)
        Y_O = P.rows_of(object_regressor(R, est.v_O, v_f, vd_f, c.gravity_W))
        delta_i, delta_O = self._deltas(t, q, dq, est)
        if self.d_i is None or self.d_O is None:  # both None together: sizes learnt now
            self.d_i, self.d_O = np.zeros(delta_i.shape[1]), np.zeros(delta_O.shape[1])
        J_M = P.mat(o.J_M)
        J_Oi = P.mat(est.J_O)
        bracket = -P.vec(e6) + Y_O @ self.theta_O + delta_O @ self.d_O - self.Kv @ e_vf
        u = Y_i @ self.theta_i + delta_i @ self.d_i + J_M @ bracket
        if o.internal is not None:
            u = u + P.vec(o.internal)
        tau = P.rows_of(est.J).T @ u
        internals = {
            "e_p": est.X_WO.translation - ds.p,
            "e_zeta": e_z,
            "e_vf": e_vf,
            "u": u,
            "theta_hat": self.theta_i.copy(),
            "theta_O_hat": self.theta_O.copy(),
            "d_hat": self.d_i.copy(),
            "d_O_hat": self.d_O.copy(),
        }
        w = J_Oi @ e_vf
        rates = (
            -self.gains.gamma_i * (Y_i.T @ w),
            -self.gains.gamma_O * (Y_O.T @ e_vf),
            -self.gains.beta_i * (delta_i.T @ w),
            -self.gains.beta_O * (delta_O.T @ e_vf),
        )
        return ControlOutput(tau, internals), rates


#: The adaptive law's declaration (coopmanip.control.schema).
SCHEMA = LawSchema(
    family="adaptive",
    kind="adaptive",
    title="adaptive control with quaternion feedback (the paper's Section 3)",
    gains=AdaptiveGains,
    offline=(
        Offline("theta_i0", "vector", "the arm's estimates at the start (its nominal inertial parameters)", size="p"),
        Offline("theta_O0", "vector", "the object's estimates at the start (its nominal parameters)", size=10),
        Offline(
            "delta_paper",
            "vector",
            "the paper's disturbance structure: omega_i, phase_i, omega_O, phase_O",
            size=4,
            unit="rad/s, rad",
            optional=True,
        ),
        Offline(
            "delta_object_norm",
            "choice",
            "the object disturbance's norm",
            choices=("pose", "pose_rate"),
            cxx_type="ObjectNorm",
        ),
        Offline("projection_lo_i", "vector", "projection box of theta_i^, lower bounds", size="p", optional=True),
        Offline("projection_hi_i", "vector", "projection box of theta_i^, upper bounds", size="p", optional=True),
        Offline("projection_lo_O", "vector", "projection box of theta_O^, lower bounds", size=10, optional=True),
        Offline("projection_hi_O", "vector", "projection box of theta_O^, upper bounds", size=10, optional=True),
    ),
    state=(
        Block("theta_i", "p", "SI", "the arm's inertial parameter estimates theta_i^"),
        Block("theta_O", 10, "SI", "the object's parameter estimates theta_O^"),
        Block("d_i", "k?", "N, N m", "the arm's disturbance estimates d_i^ (with a disturbance model)"),
        Block("d_O", "k?", "N, N m", "the object's disturbance estimates d_O^ (with a disturbance model)"),
    ),
    outputs=(
        Block("e_p", 3, "m", "position error p_O - p_d (world)"),
        Block("e_zeta", 4, "", "quaternion error zeta_d (x) zeta_O^+ = [e_phi, e_eps]"),
        Block("e_vf", "k", "m/s, rad/s", "velocity error v_O - v_f in task coordinates"),
        Block("u", "k", "N, N m", "end-effector wrench in task coordinates"),
        Block("theta_hat", "p", "SI", "theta_i^ at this call"),
        Block("theta_O_hat", 10, "SI", "theta_O^ at this call"),
        Block("d_hat", "k?", "N, N m", "d_i^ at this call"),
        Block("d_O_hat", "k?", "N, N m", "d_O^ at this call"),
    ),
    square_only=True,
    cxx="AdaptiveController",
    cxx_header="coopmanip/control/adaptive.hpp",
)
AdaptiveController.schema = SCHEMA


def scenario_values(setup, values: dict) -> dict:
    """The scenario's ``delta`` ("none" | "paper") as the law's: ``None`` or the run's
    :class:`PaperDelta` (``setup.delta``, present when the plant has the paper's disturbances)."""
    if values.get("delta") == "paper":
        if setup.delta is None:
            raise InputError(
                'controller.delta = "paper" needs simulation.disturbances.kind = "paper" '
                "(the controller knows the disturbance structure)"
            )
        values["delta"] = setup.delta
    elif values.get("delta") == "none":
        values["delta"] = None
    return values
