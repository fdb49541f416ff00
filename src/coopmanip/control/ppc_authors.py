"""The authors' experiment PPC, as coded (MatteoMast/widowx, ``windowx_PPC.py``; reading notes,
"The authors' experiment PPC, as coded"): the paper's law (:class:`~coopmanip.control.ppc.PPCController`)
wrapped with three options, all off by default.

* ``on_funnel_exit = "clip"``: ``xi_s`` and ``xi_v`` are clipped to
  ``+-xi_s_max`` / ``+-xi_v_max`` (the authors: 0.9999 and 0.99) instead of
  stopping; the law then goes on with ``eps`` and ``r`` of the clipped ratio
  (``|eps_s| <= ln(19999)`` = 9.9, ``r_s <= 5000``). The internals
  ``xi_clipped = [pose coordinates clipped, velocity coordinates clipped]``
  say at every call how many were clipped; the first clipping is logged as a
  warning, and the loop counts them over every call (``control_clipped``).
  The recorded ``e_s``, ``e_v`` are the true errors, so the funnel ratios
  reported for the run show how far outside the funnels it went.
* ``friction_feedforward = tau_c`` (N m per joint): ``tau += tau_c *
  sign(qdot_des)`` with ``qdot_des = J^-1 J_Oi J_O(eta_O)^-1 (-e_s)``, the
  joint velocity that moves the object straight back to the desired pose
  (``J``: the agent's end-effector Jacobian in task rows, pseudo-inverse for
  redundant arms; ``J_Oi``: its grasp Jacobian, ``v_i = J_Oi v_O``; the
  authors' ``J_1o`` maps the other way, so their ``J_1o^-1`` is our ``J_Oi``).
  Only the agent's own reading and model enter (decentralized).
* ``torque_norm_stop = L`` (N m): the law raises :class:`TorqueNormStop`
  (a :class:`~coopmanip.control.base.ControllerStop`: time, quantity ``"|tau|"``, value)
  when the norm of its own torque vector ``J^T u`` (before the feed-forward and the
  saturation, as the authors' code checks it) exceeds ``L``. The authors' loop stopped
  both arms when either norm exceeded 10 N m; here agents do not communicate, so the
  agent that sees it stops the run.

A Python-only law (no compiled twin): a scenario that uses it runs on the Python implementation.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..errors import InputError
from ..models.task import TaskSpace
from .base import AgentContext, ControllerStop, ControlOutput
from .ppc import SCHEMA as PPC_SCHEMA
from .ppc import PPCController, PPCGains, inv_JO, reference_velocity
from .ppc import scenario_values as ppc_scenario_values
from .schema import Block, LawSchema, param

__all__ = ["AuthorsPPCGains", "AuthorsPPCController", "TorqueNormStop", "friction_direction", "SCHEMA"]

log = logging.getLogger(__name__)


class TorqueNormStop(ControllerStop):
    """The agent's torque vector norm exceeded ``torque_norm_stop`` (the authors' safety stop)."""


#: One number for all joints, one per joint, or one list per agent (the authors' per-arm values).
FrictionFeedforward = float | list[float] | list[list[float]] | None


@dataclass(frozen=True)
class AuthorsPPCGains(PPCGains):
    """The paper's PPC gains and the authors' experiment options (module docstring)."""

    on_funnel_exit: Literal["stop", "clip"] = param(
        "stop",
        kind="choice",
        choices=("stop", "clip"),
        compiled=False,
        doc="stop the run when a funnel is left (the printed law) or clip xi at xi_s_max, xi_v_max",
    )
    xi_s_max: float = param(
        0.9999,
        kind="real",
        positive=True,
        below=1.0,
        compiled=False,
        doc="clip: largest |xi_s| = |e_s| / rho_s the law acts on",
    )
    xi_v_max: float = param(
        0.99,
        kind="real",
        positive=True,
        below=1.0,
        compiled=False,
        doc="clip: largest |xi_v| = |e_v| / rho_v the law acts on",
    )
    friction_feedforward: float | Sequence[float] | None = param(
        None,
        kind="custom",
        unit="N m",
        nonnegative=True,
        optional=True,
        compiled=False,
        annotation=FrictionFeedforward,
        doc="Coulomb friction feed-forward tau_c sign(qdot_des): one number, one per joint or one list per agent",
    )
    torque_norm_stop: float | None = param(
        None,
        kind="real",
        unit="N m",
        positive=True,
        optional=True,
        compiled=False,
        doc="stop the run when |J^T u| exceeds it",
    )

    def __post_init__(self) -> None:
        if self.on_funnel_exit not in ("stop", "clip"):
            raise InputError(f'PPC on_funnel_exit {self.on_funnel_exit!r}: use "stop" or "clip"')
        for name in ("xi_s_max", "xi_v_max"):
            x = getattr(self, name)
            if not 0.0 < x < 1.0:
                raise InputError(f"PPC {name} = {x}: must be in (0, 1) (the ratio |e| / rho it clips at)")
        ff = self.friction_feedforward
        if ff is not None and not np.all(np.isfinite(ff) & (np.asarray(ff, dtype=float) >= 0)):
            raise InputError("PPC friction_feedforward: give non-negative torques (N m), one per joint or one for all")
        L = self.torque_norm_stop
        if L is not None and not (np.isfinite(L) and L > 0):
            raise InputError(f"PPC torque_norm_stop = {L}: must be a positive torque norm (N m)")


class AuthorsPPCController:
    """The paper's PPC (``self.ppc``) with the authors' options; see the module docstring."""

    schema: LawSchema  # SCHEMA, set below

    def __init__(self, ctx: AgentContext, gains: AuthorsPPCGains, update_on_failure: bool = True):
        self.ppc = PPCController(ctx, gains, update_on_failure)
        self.ctx, self.gains, self.task = ctx, gains, self.ppc.task
        ff = gains.friction_feedforward
        self.tau_comp: np.ndarray | None = None
        if ff is not None:
            try:
                self.tau_comp = np.broadcast_to(np.asarray(ff, dtype=float), (ctx.arm.nv,)).copy()
            except ValueError:
                raise InputError(
                    f"agent {ctx.index}: friction_feedforward has {np.size(ff)} values for {ctx.arm.nv} joints; "
                    "give one per joint or one for all"
                ) from None
        #: control calls at which ``xi_s`` / ``xi_v`` were clipped (``on_funnel_exit = "clip"``)
        self.clipped_calls = 0

    def initialize(self, t0: float, q0: np.ndarray, dq0: np.ndarray) -> None:
        """The paper law's start (funnels from the first reading)."""
        self.ppc.initialize(t0, q0, dq0)

    def rho(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return self.ppc.rho(t)

    def __call__(self, t: float, q: np.ndarray, dq: np.ndarray) -> ControlOutput:
        ppc, g, P = self.ppc, self.gains, self.task
        s = ppc.errors(t, q, dq)
        clip = g.on_funnel_exit == "clip"
        ratio_s = np.abs(s.e_s) / s.rho_s
        n_clip_s = n_clip_v = 0
        e_s_law = s.e_s  # the error the law sees: e_s itself, or rho_s xi_s with xi_s clipped
        if clip:
            n_clip_s = int(np.count_nonzero(ratio_s > g.xi_s_max))
            if n_clip_s:
                e_s_law = np.clip(s.e_s / s.rho_s, -g.xi_s_max, g.xi_s_max) * s.rho_s
        else:
            ppc.stop_outside(t, "e_s", s.e_s, s.rho_s)
        v_r = reference_velocity(P, e_s_law, s.rho_s, s.eta_O, g.g_s)
        e_v = s.v_O - v_r
        ratio_v = np.abs(e_v) / s.rho_v
        e_v_law = e_v
        if clip:
            n_clip_v = int(np.count_nonzero(ratio_v > g.xi_v_max))
            if n_clip_v:
                e_v_law = np.clip(e_v / s.rho_v, -g.xi_v_max, g.xi_v_max) * s.rho_v
            if n_clip_s or n_clip_v:
                self._note_clip(t, P.coordinate_names, ratio_s, ratio_v)
        else:
            ppc.stop_outside(t, "e_v", e_v, s.rho_v)
        u, tau = ppc.command(s, e_v_law, q, dq)
        internals = {"e_s": s.e_s, "rho_s": s.rho_s, "e_v": e_v, "rho_v": s.rho_v, "v_r": v_r, "u": u}
        L = g.torque_norm_stop
        if L is not None:
            # The norm of the law's own torque, before the friction feed-forward, as the authors' code checks it.
            n = float(np.linalg.norm(tau))
            if n > L:
                raise TorqueNormStop(
                    f"agent {self.ctx.index}: torque norm |tau| = {n:.4g} N m exceeds torque_norm_stop = {L:g} N m "
                    f"at t = {t:.4f} s",
                    t,
                    "|tau|",
                    n,
                )
        if self.tau_comp is not None:
            est = s.obs.est
            qdot_des = friction_direction(P, P.rows_of(est.J), P.mat(est.J_O), s.eta_O, s.e_s)
            tau = tau + self.tau_comp * np.sign(qdot_des)
            internals["qdot_des"] = qdot_des
        if clip:
            internals["xi_clipped"] = np.array([n_clip_s, n_clip_v], dtype=float)
        return ControlOutput(tau, internals)

    def _note_clip(self, t: float, names, ratio_s: np.ndarray, ratio_v: np.ndarray) -> None:
        self.clipped_calls += 1
        if self.clipped_calls == 1:  # the first one is logged; the loop counts them all (control_clipped)
            ks, kv = int(np.argmax(ratio_s)), int(np.argmax(ratio_v))
            log.warning(
                "agent %d: xi clipped (on_funnel_exit = clip) first at t = %.4f s: |e_s|/rho_s[%s] = %.4g, "
                "|e_v|/rho_v[%s] = %.4g; the printed law would have stopped",
                self.ctx.index,
                t,
                names[ks],
                ratio_s[ks],
                names[kv],
                ratio_v[kv],
            )


def friction_direction(task: TaskSpace, J: np.ndarray, J_Oi: np.ndarray, eta_O: np.ndarray, e_s: np.ndarray):
    """``qdot_des = J^-1 J_Oi J_O(eta_O)^-1 (-e_s)`` (rad/s per unit error): the joint velocity that moves
    the object straight back along ``-e_s``; its sign is the direction of the friction feed-forward.

    ``J`` (k x n): the end-effector Jacobian in task rows; ``J_Oi`` (k x k): the grasp Jacobian in
    task rows (``v_i = J_Oi v_O``); ``e_s`` in task coordinates. Pseudo-inverse for redundant arms.
    """
    v_i = J_Oi @ (inv_JO(task, eta_O) @ -e_s)
    if J.shape[0] == J.shape[1]:
        return np.linalg.solve(J, v_i)
    return np.linalg.pinv(J) @ v_i


def scenario_values(setup, values: dict) -> dict:
    """The PPC's scenario values, and agent ``setup.ctx.index``'s row of a per-agent
    ``friction_feedforward`` (one list per agent, as the authors' per-arm values)."""
    values = ppc_scenario_values(setup, values)
    ff = values.get("friction_feedforward")
    if isinstance(ff, (list, tuple)) and ff and isinstance(ff[0], (list, tuple)):
        n = len(setup.ctx.p_EO_O)
        if len(ff) != n:
            raise InputError(
                f"controller.friction_feedforward: {len(ff)} lists for {n} agents; give one list per agent, "
                "one list for all or one number"
            )
        values["friction_feedforward"] = list(ff[setup.ctx.index])
    return values


#: The authors' PPC's declaration: the paper law's outputs, then the feed-forward's direction and the clip counts.
SCHEMA = LawSchema(
    family="ppc",
    kind="ppc_authors",
    title="the authors' experiment PPC (xi clipping, friction feed-forward, torque-norm stop)",
    gains=AuthorsPPCGains,
    outputs=PPC_SCHEMA.outputs
    + (
        Block("qdot_des", "nv", "rad/s", "friction feed-forward: the joint velocity back to the desired pose"),
        Block("xi_clipped", 2, "", "clip: pose and velocity coordinates clipped at this call"),
    ),
)
AuthorsPPCController.schema = SCHEMA
