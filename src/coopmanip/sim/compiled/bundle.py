"""One agent's compiled law saved to a directory (an agent bundle), for C++ loops without Python.

:func:`export_agent_bundle` writes what :func:`~coopmanip.sim.compiled.laws.compile_controller`
builds from a Python controller of any compiled law; the C++ side reads it back with
``coopmanip::loadAgentBundle(directory)`` (``core/include/coopmanip/agent_bundle.hpp``
documents the format) and gets the identical law: same Pinocchio model (``saveToString``),
same offline tables, the same parameters under the names of the law's declaration
(:class:`~coopmanip.control.schema.LawSchema`), every number exact (``repr``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...control.laws import schema_of
from .laws import compile_controller

__all__ = ["export_agent_bundle"]

_HEADER = """\
# coopmanip agent bundle, bundle_format {fmt}: agent {agent}, {law} law, arm {arm}.
# Read with coopmanip::loadAgentBundle (core/include/coopmanip/agent_bundle.hpp has the format):
#   name rows cols v_1 ... v_(rows*cols)   (row-major)   |   name text words...
# The Pinocchio model is model.txt (pinocchio.Model.saveToString()).
# Control grid: t_k = desired_t0 + k control_period, k = 0..{last} (t_end = {t_end!r} s).
"""


def _words(name: str) -> list[str]:
    words = str(name).split()
    if " ".join(words) != str(name):
        raise ValueError(f"export_agent_bundle: arm name {name!r}: use single spaces only (it is stored as words)")
    return words


def _context(w, ctx, table, control_period: float, t_end: float, grid: tuple[float, int] | None) -> None:
    """The agent context's fields, the grid (with the run's ``(dt, control_every)`` when given)
    and the desired table (when the law has one)."""
    arm = ctx.arm
    w.scalar("agent", int(ctx.index))
    w.text("arm_name", *_words(arm.name))
    w.text("task_name", arm.task_name)
    w.array("task_rows", [int(r) for r in arm.rows])
    w.scalar("ee_frame_id", int(arm.ee_frame_id))
    w.scalar("max_condition", float(arm.max_condition))
    w.array("X_EO", np.asarray(ctx.X_EO), (4, 4))
    w.array("p_EO_O", ctx.p_EO_O)
    w.array("theta_O", ctx.theta_O)
    w.array("gravity_W", ctx.gravity_W)
    w.scalar("control_period", float(control_period))
    w.scalar("t_end", float(t_end))
    if grid is not None:
        w.scalar("dt", float(grid[0]))
        w.scalar("control_every", int(grid[1]))
    if table is not None:
        T, n = float(table.period), len(table)
        w.scalar("desired_t0", float(table.t0))
        samples = [table.sample(float(table.t0) + k * T) for k in range(n)]
        w.array("desired_t", [s["t"] for s in samples], (n, 1))
        for key, cols in (("p", 3), ("R", 9), ("quat", 4), ("eta", 3), ("eta_dot", 3), ("v", 6), ("a", 6)):
            rows = np.array([np.asarray(s[key], dtype=float).reshape(-1) for s in samples])
            w.array(f"desired_{key}", rows, (n, cols))
    starts = list(ctx.epoch_starts)
    E = len(starts)
    w.array("epoch_start", starts, (E, 1))
    w.array("epoch_B", np.array([np.asarray(ctx.block_at(s), dtype=float).reshape(-1) for s in starts]), (E, 36))
    if ctx.has_internal:
        w.array("epoch_internal_O", np.array([ctx.internal_at(s) for s in starts]), (E, 6))


def _param(w, name: str, kind: str, value) -> None:
    """One parameter in the bundle's encoding for its kind (agent_bundle.hpp)."""
    if value is None:
        return  # an optional parameter left out
    if kind == "funnels":
        w.array(name, [[v, d, r] for v, d, r, _ in value], (len(value), 3))
        w.text(f"{name}_start", *[s for *_, s in value])
    elif kind == "choice":
        w.text(name, str(value))
    elif kind == "flag":
        w.scalar(name, int(bool(value)))
    elif kind == "real":
        w.scalar(name, float(value))
    else:
        a = np.asarray(value, dtype=float).reshape(-1)
        w.array(name, a, (1, a.size) if a.size else (0, 0))


def export_agent_bundle(
    controller,
    directory,
    control_period: float,
    t_end: float,
    t0: float = 0.0,
    dt: float | None = None,
    control_every: int | None = None,
) -> Path:
    """Write agent ``controller``'s bundle into ``directory`` (created; files replaced).

    ``controller`` is a freshly built Python controller of a compiled law (its offline fields
    are read, it is not stepped). ``control_period`` (s), ``t_end`` (s) and ``t0`` (s) define
    the grid of the desired-trajectory table, ``t_k = t0 + k control_period <= t_end``, exactly
    as ``compile_controller(controller, control_period, t_end, t0)``: the C++ agent must be
    stepped on that grid. Anything ``compile_controller`` refuses is refused here the same way
    (``NotImplementedError``); the parameters written are the compiled law's own. ``dt`` (s) and
    ``control_every`` (the run's plant step and steps per control period, ``control_period =
    control_every * dt``) are written too when given: a loop then steps control instant ``k`` at
    ``t = (k control_every) dt``, the exact time the in-process loop uses. Returns the
    directory as a ``Path``.
    """
    if (dt is None) != (control_every is None):
        raise ValueError("export_agent_bundle: give both dt and control_every, or neither")
    if dt is not None and control_every is not None and int(control_every) * float(dt) != float(control_period):
        raise ValueError(
            f"export_agent_bundle: control_every {control_every} x dt {dt!r} s is not {control_period!r} s"
        )
    import coopmanip_core as cc

    law = compile_controller(controller, control_period, t_end, t0).law
    schema = schema_of(controller)
    assert schema is not None
    ctx = law.ctx
    w = cc.BundleWriter()
    w.scalar("bundle_format", cc.BUNDLE_FORMAT)
    w.text("law", schema.kind)
    grid = (float(dt), int(control_every)) if dt is not None and control_every is not None else None
    _context(w, ctx, ctx.desired, control_period, t_end, grid)
    params = law.params
    kinds = {f.name: f.spec.kind for f in schema.compiled_fields()} | {o.name: o.kind for o in schema.offline}
    for name, kind in kinds.items():
        _param(w, name, kind, params[name])
    last = len(ctx.desired) - 1 if ctx.desired is not None else 0
    header = _HEADER.format(
        fmt=cc.BUNDLE_FORMAT,
        agent=int(ctx.index),
        law=schema.kind,
        arm=ctx.arm.name or "(unnamed)",
        last=last,
        t_end=t_end,
    )
    return cc.write_bundle(directory, controller.ctx.arm.model.saveToString(), w, header)
