"""C++ objects of ``coopmanip_core`` from coopmanip's Python ones: arms, the plant, the paper's
disturbances, an agent's context and its offline tables.

The Pinocchio models travel as ``pinocchio.Model.saveToString()``, so both sides run exactly
the same model; offline inputs are computed here once and handed over:

* the desired trajectory sampled on the control grid ``t_k = t0 + k control_period`` up to
  ``t_end`` (:func:`sample_trajectory`; ``trajectory.sample(t)`` as the Python controller
  calls it, plus ``quat_from_matrix(R)``), shared by agents that use the same trajectory
  object, or its closed form for continuous-time control (:func:`analytic_trajectory`);
* the load-distribution block per announced-failure epoch, in object axes
  (``J_Mi(R) = diag(R, R) B_i diag(R, R)^T``, exact for isotropic ``J*``), zero after the
  agent's own announced failure, and the internal-wrench term per epoch
  (:func:`distribution_epochs`).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from ...models.trajectory import ConstantPose, EulerSinusoid, sample_grid

__all__ = [
    "arm_from_python",
    "plant_from_python",
    "forcing_from_python",
    "sample_trajectory",
    "analytic_trajectory",
    "isotropic_J_star",
    "distribution_epochs",
    "agent_context",
]

# Tables shared between agents: (id(trajectory), t0, period, n) -> (trajectory, table).
# The trajectory is held so that its id stays valid.
_TABLES: dict = {}


def arm_from_python(arm):
    """C++ ``ArmModel`` from a ``coopmanip.models.arm.ArmModel`` (same Pinocchio model)."""
    import coopmanip_core as cc

    return cc.ArmModel(
        arm.model.saveToString(),
        int(arm.ee_frame_id),
        [int(r) for r in arm.task.rows],
        arm.task.name,
        float(arm.max_condition),
        str(arm.name),
    )


def plant_from_python(plant, solver: str = "blockwise"):
    """C++ ``PlantModel`` from a ``coopmanip.sim.plant.PlantModel``.

    ``solver``: ``"blockwise"`` (arm by arm, where the chain allows it; see
    ``PlantModel.blockwise``) or ``"constraint_dynamics"`` (Pinocchio's KKT
    factorization), as ``coopmanip.sim.plant.PlantModel.create_data``.
    The multibody model travels as ``saveToString()``; the grasp welds as their joint
    ids, placements and Baumgarte gains read from the Python constraint models.
    """
    import coopmanip_core as cc

    cons = []
    for cm in plant.constraints:
        if cm.type != pin.ContactType.CONTACT_6D or cm.reference_frame != pin.ReferenceFrame.LOCAL:
            raise ValueError("plant_from_python: only CONTACT_6D grasp welds in the LOCAL frame are supported")
        bp = cm.m_baumgarte_parameters
        cons.append(
            cc.GraspConstraint(
                int(cm.joint1_id),
                np.asarray(cm.joint1_placement.homogeneous),
                int(cm.joint2_id),
                np.asarray(cm.joint2_placement.homogeneous),
                float(bp.Kp),
                float(bp.Kd),
                str(cm.name),
            )
        )
    return cc.PlantModel(
        plant.model.saveToString(),
        [arm_from_python(a) for a in plant.arms],
        [np.asarray(g.p_EO_O, dtype=float) for g in plant.grasps],
        [s.start for s in plant.q_slices],
        [s.start for s in plant.v_slices],
        int(plant.object_joint),
        plant.object_q.start,
        plant.object_v.start,
        [int(f) for f in plant.ee_frames],
        cons,
        np.asarray(plant.viscous, dtype=float),
        np.asarray(plant.coulomb, dtype=float),
        np.asarray(plant.coulomb_smoothing, dtype=float),
        plant.chain_solver(solver) == "blockwise",
    )


def forcing_from_python(plant, disturbances=(), tau_held=None):
    """C++ ``Forcing`` from the Python plant, a sequence of disturbances and the held arm torques
    (plant nv, object entries ignored; zeros when ``None``).

    Only the paper's ``PaperAgentDisturbance`` and ``PaperObjectDisturbance`` have a C++
    form; anything else raises ``TypeError``.
    """
    import coopmanip_core as cc

    from ..disturbances import PaperAgentDisturbance, PaperObjectDisturbance

    k = plant.arms[0].task.dim
    agents, objects = [], []
    for d in disturbances:
        if not isinstance(d, (PaperAgentDisturbance, PaperObjectDisturbance)):
            raise TypeError(f"{type(d).__name__} has no C++ form; only the paper's disturbances do")
        dbar = np.broadcast_to(np.asarray(d.dbar, dtype=float), (k,)).copy()
        if isinstance(d, PaperAgentDisturbance):
            agents.append(cc.PaperAgentDisturbance(int(d.agent), dbar, float(d.omega), float(d.phase)))
        else:
            objects.append(cc.PaperObjectDisturbance(dbar, float(d.omega), float(d.phase), str(d.object_norm)))
    tau = np.zeros(plant.model.nv) if tau_held is None else np.asarray(tau_held, dtype=float)
    return cc.Forcing(tau, agents, objects)


def sample_trajectory(trajectory, control_period: float, t_end: float, t0: float = 0.0):
    """``trajectory.sample(t)`` at ``t_k = t0 + k control_period``, ``t_k <= t_end`` (+1e-9 T), as a
    ``coopmanip_core._laws.DesiredTrajectoryTable``.

    ``quat`` is the canonical quaternion of ``R`` (``w >= 0``) that the Python laws'
    ``QuaternionTrack`` starts from. Cached per trajectory object and grid.
    """
    from coopmanip_core import _laws

    T, t0 = float(control_period), float(t0)
    if not (T > 0 and math.isfinite(T)):
        raise ValueError(f"control_period must be a positive number of seconds, got {control_period!r}")
    n = int(math.floor((float(t_end) - t0) / T + 1e-9)) + 1
    if n < 1:
        raise ValueError(f"t_end = {t_end} s is before t0 = {t0} s")
    key = (id(trajectory), t0, T, n)
    hit = _TABLES.get(key)
    if hit is not None and hit[0] is trajectory:
        return hit[1]
    ts = np.array([t0 + k * T for k in range(n)], dtype=float)
    g = sample_grid(trajectory, ts)  # vectorized for the sinusoid and the constant pose
    c = np.ascontiguousarray
    table = _laws.DesiredTrajectoryTable(t0, T, ts, c(g.p), c(g.R), c(g.quat), c(g.eta), c(g.eta_dot), c(g.v), c(g.a))
    _TABLES[key] = (trajectory, table)
    return table


def analytic_trajectory(trajectory):
    """The closed-form desired motion for continuous-time control (its stages fall anywhere):
    ``EulerSinusoid`` as it is, ``ConstantPose`` as a sinusoid of amplitude 0; other
    trajectories raise ``NotImplementedError``. Cached per trajectory object."""
    from coopmanip_core import _laws

    key = (id(trajectory), "analytic")
    hit = _TABLES.get(key)
    if hit is not None and hit[0] is trajectory:
        return hit[1]
    f = lambda x: np.asarray(x, dtype=float).reshape(6)  # noqa: E731
    if isinstance(trajectory, EulerSinusoid):
        args = (f(trajectory.offset), f(trajectory.amplitude), f(trajectory.omega), f(trajectory.phase))
    elif isinstance(trajectory, ConstantPose):
        args = (np.concatenate((trajectory.p, trajectory.eta)).astype(float), np.zeros(6), np.zeros(6), np.zeros(6))
    else:
        raise NotImplementedError(
            f"the {type(trajectory).__name__} trajectory in continuous time (sinusoids and constant poses only)"
        )
    table = _laws.DesiredTrajectoryTable.sinusoid(*args)
    _TABLES[key] = (trajectory, table)
    return table


def isotropic_J_star(distribution) -> bool:
    """Whether every ``J*_i`` is a multiple of I3 (the distribution then turns with the object)."""
    return all(np.allclose(J, J[0, 0] * np.eye(3)) for J in distribution.J_star)


def distribution_epochs(controller) -> tuple[list[float], list[np.ndarray], list[np.ndarray] | None]:
    """``(starts, B, internal_O)``: the announced-failure epochs of the controller's own
    ``AgentDistribution`` (``controller.observe.dist``, its ``update_on_failure`` already
    applied), in object axes.

    ``starts[0] = -inf``; epoch ``e`` holds from ``t + 1e-12 >= starts[e]`` on, as
    ``AgentDistribution.block`` decides. ``internal_O`` is ``None`` when the context asks
    for no internal wrench. Refuses anisotropic ``J*`` (``NotImplementedError``).
    """
    from ...control.common import internal_wrench_term

    ctx, dist = controller.ctx, controller.observe.dist
    if not isotropic_J_star(dist.base):
        raise NotImplementedError(
            f"agent {ctx.index}'s anisotropic J* (the compiled laws need J*_i = j_i I3, as the scenarios use)"
        )
    starts = [-math.inf]
    for tf in sorted({float(tf) for tf, _ in dist.failures}):
        if tf - starts[-1] > 1e-12:  # failures closer than 1e-12 s are one epoch in Python too
            starts.append(tf)
    I3 = np.eye(3)
    blocks = [np.array(dist.block(t, I3), dtype=float) for t in starts]
    internal = None
    if ctx.internal_wrench_O is not None:
        internal = [
            np.asarray(
                internal_wrench_term(ctx.index, dist.all_blocks(t, I3), I3, ctx.p_EO_O, ctx.internal_wrench_O),
                dtype=float,
            )
            for t in starts
        ]
    return starts, blocks, internal


def agent_context(controller, desired=None):
    """The C++ ``AgentContext`` of a Python controller: its ``ctx`` (arm, grasp, the context's
    object parameters, gravity), the distribution epochs and ``desired`` (a desired-trajectory
    table, or ``None`` for a law that needs none)."""
    from coopmanip_core import _laws

    ctx = controller.ctx
    starts, blocks, internal = distribution_epochs(controller)
    return _laws.AgentContext(
        int(ctx.index),
        arm_from_python(ctx.arm),
        np.asarray(ctx.grasp.X_EO.homogeneous, dtype=float),
        np.asarray(ctx.grasp.p_EO_O, dtype=float),
        np.asarray(ctx.obj.parameters(), dtype=float),
        np.asarray(ctx.gravity_W, dtype=float),
        desired,
        starts,
        blocks,
        internal,
    )
