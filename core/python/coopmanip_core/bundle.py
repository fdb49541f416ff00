"""Agent bundles: one agent's compiled law saved to a directory, for C++ loops without Python.

:func:`export_agent_bundle` writes what :func:`coopmanip_core.agents.compile_controller`
builds from a Python ``AdaptiveController`` or ``PPCController``; the C++ side reads it
back with ``coopmanip::loadAgentBundle(directory)`` (``core/include/coopmanip/agent_bundle.hpp``,
which documents the format) and gets the identical law description: same Pinocchio model
(``saveToString``), same offline tables, every number written with ``repr`` (exact
round trip).

:func:`example_program` gives the path of a compiled example installed with the package
(``realtime_agent``: a bundle stepped at 1 kHz on recorded readings, see
``core/examples/realtime_agent.cpp``). :func:`read_agent_arrays` parses an ``agent.txt``
(for inspection and tests).

This module imports coopmanip only when exporting.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

__all__ = ["BUNDLE_FORMAT", "example_program", "export_agent_bundle", "read_agent_arrays"]

BUNDLE_FORMAT = 1

_HEADER = """\
# coopmanip agent bundle, bundle_format {fmt}: agent {agent}, {law} law, arm {arm}.
# Read with coopmanip::loadAgentBundle (core/include/coopmanip/agent_bundle.hpp has the format):
#   name rows cols v_1 ... v_(rows*cols)   (row-major)   |   name text words...
# The Pinocchio model is model.txt (pinocchio.Model.saveToString()).
# Control grid: t_k = desired_t0 + k control_period, k = 0..{last} (t_end = {t_end!r} s).
"""


def _num(x) -> str:
    """Exact decimal form of a double: integers as such (not -0.0), else ``repr`` (the
    shortest round-trip form; 'inf', '-inf', 'nan' as std::from_chars reads them)."""
    x = float(x)
    if x.is_integer() and abs(x) < 2.0**53 and not (x == 0.0 and math.copysign(1.0, x) < 0):
        return str(int(x))
    return repr(x)


class _Writer:
    def __init__(self):
        self.lines: list[str] = []
        self.names: set[str] = set()

    def _name(self, name: str) -> None:
        if name in self.names:
            raise AssertionError(f"bundle field {name!r} written twice")
        self.names.add(name)

    def array(self, name: str, a, shape: tuple[int, int] | None = None) -> None:
        """``a`` as rows x cols (1-D: 1 x n unless ``shape`` says otherwise)."""
        self._name(name)
        a = np.asarray(a, dtype=float)
        if shape is None:
            shape = (1, a.size) if a.ndim <= 1 else (a.shape[0], int(np.prod(a.shape[1:])))
        rows, cols = shape
        if rows * cols != a.size:
            raise AssertionError(f"bundle field {name!r}: {a.shape} is not {rows}x{cols}")
        flat = a.reshape(-1)
        self.lines.append(" ".join([name, str(rows), str(cols), *(_num(v) for v in flat)]))

    def scalar(self, name: str, x) -> None:
        self.array(name, [x], (1, 1))

    def text(self, name: str, *words: str) -> None:
        self._name(name)
        for w in words:
            if not w or any(c.isspace() for c in w):
                raise ValueError(f"bundle field {name!r}: {w!r} is not one word (no blanks)")
        self.lines.append(" ".join([name, "text", *words]))


def _arm_name_words(name: str) -> list[str]:
    words = str(name).split()
    if " ".join(words) != str(name):
        raise ValueError(f"export_agent_bundle: arm name {name!r}: use single spaces only (it is stored as words)")
    return words


def export_agent_bundle(controller, directory, control_period: float, t_end: float, t0: float = 0.0) -> Path:
    """Write agent ``controller``'s bundle into ``directory`` (created; files replaced).

    ``controller`` is a freshly built Python ``coopmanip.control.adaptive.AdaptiveController``
    or ``coopmanip.control.ppc.PPCController`` (its offline fields are read, it is not
    stepped). ``control_period`` (s), ``t_end`` (s) and ``t0`` (s) define the grid of the
    desired-trajectory table, ``t_k = t0 + k control_period <= t_end``, exactly as
    ``compile_controller(controller, control_period, t_end, t0)``: the C++ agent must be
    stepped on that grid. Returns the directory as a ``Path``.

    Writes ``model.txt`` (the arm's ``pinocchio.Model.saveToString()``) and ``agent.txt``
    (the named arrays; format in ``core/include/coopmanip/agent_bundle.hpp``). The law is
    first built by ``compile_controller``, so anything it refuses (user delta functions,
    anisotropic J*, redundant arms for the adaptive law) is refused here the same way; the
    arrays are then read from that compiled law where it exposes them and otherwise from the
    same helpers ``compile_controller`` uses, and the two are checked to agree.
    """
    from coopmanip.control.adaptive import AdaptiveController as PyAdaptive
    from coopmanip.control.adaptive import PaperDelta as PyPaperDelta
    from coopmanip.control.ppc import PPCController as PyPPC

    from . import agents

    if isinstance(controller, PyAdaptive):
        law_name = "adaptive"
    elif isinstance(controller, PyPPC):
        law_name = "ppc"
    else:
        raise TypeError(
            f"export_agent_bundle: {type(controller).__name__} has no bundle form; "
            "use an AdaptiveController or a PPCController"
        )
    law = agents.compile_controller(controller, control_period, t_end, t0).law
    ctx, arm = law.ctx, law.ctx.arm
    py_arm = controller.ctx.arm
    table = ctx.desired
    T = float(table.period)
    n = len(table)

    w = _Writer()
    w.scalar("bundle_format", BUNDLE_FORMAT)
    w.text("law", law_name)
    w.scalar("agent", int(ctx.index))
    w.text("arm_name", *_arm_name_words(arm.name))
    w.text("task_name", arm.task_name)
    w.array("task_rows", [int(r) for r in arm.rows])
    w.scalar("ee_frame_id", int(arm.ee_frame_id))
    w.scalar("max_condition", float(arm.max_condition))
    w.array("X_EO", np.asarray(ctx.X_EO), (4, 4))
    w.array("p_EO_O", ctx.p_EO_O)
    w.array("theta_O", ctx.theta_O)
    w.array("gravity_W", ctx.gravity_W)

    # The desired table compile_controller built (sample_trajectory), read back sample by sample.
    w.scalar("control_period", T)
    w.scalar("t_end", float(t_end))
    w.scalar("desired_t0", float(table.t0))
    samples = [table.sample(float(table.t0) + k * T) for k in range(n)]
    if any(table.index(s["t"]) != k for k, s in enumerate(samples)):
        raise AssertionError("export_agent_bundle: desired table samples out of order")
    w.array("desired_t", [s["t"] for s in samples], (n, 1))
    for key, cols in (("p", 3), ("R", 9), ("quat", 4), ("eta", 3), ("eta_dot", 3), ("v", 6), ("a", 6)):
        w.array(f"desired_{key}", np.array([np.asarray(s[key], dtype=float).reshape(-1) for s in samples]), (n, cols))

    # The load-distribution epochs: the same helper compile_controller called; the compiled
    # context exposes the starts and blocks (checked), the internal terms only through it.
    starts, blocks, internal = agents.distribution_epochs(controller)
    if list(ctx.epoch_starts) != [float(s) for s in starts] or bool(ctx.has_internal) != (internal is not None):
        raise AssertionError("export_agent_bundle: the epochs differ from the compiled law's")
    for s, B in zip(starts, blocks):
        if not np.array_equal(np.asarray(ctx.block_at(float(s))), np.asarray(B, dtype=float)):
            raise AssertionError("export_agent_bundle: an epoch block differs from the compiled law's")
    E = len(starts)
    w.array("epoch_start", starts, (E, 1))
    w.array("epoch_B", np.array([np.asarray(B, dtype=float).reshape(-1) for B in blocks]), (E, 36))
    if internal is not None:
        w.array("epoch_internal_O", np.array([np.asarray(x, dtype=float).reshape(-1) for x in internal]), (E, 6))

    if law_name == "adaptive":
        g, pg = law.gains, controller.g
        w.array("k_p", g.k_p)
        w.array("k_zeta", g.k_zeta)
        w.array("K_v", g.K_v)
        for name in ("gamma_i", "gamma_O", "beta_i", "beta_O"):
            w.scalar(name, getattr(g, name))
        w.text("error", g.error)
        w.text("quaternion_sign", g.quaternion_sign)
        if g.has_delta:  # compile_controller accepted it: a PaperDelta
            d = pg.delta
            assert isinstance(d, PyPaperDelta)
            w.array("delta", [d.omega_i, d.phase_i, d.omega_O, d.phase_O])
            w.text("delta_object_norm", str(d.object_norm))
        if g.has_projection:  # broadcast as agents._adaptive does
            (lo_i, hi_i), (lo_O, hi_O) = pg.projection
            p = len(law.theta_i0)
            for name, x, m in (("lo_i", lo_i, p), ("hi_i", hi_i, p), ("lo_O", lo_O, 10), ("hi_O", hi_O, 10)):
                w.array(f"projection_{name}", np.broadcast_to(np.asarray(x, dtype=float), (m,)))
        w.array("theta_i0", law.theta_i0)
        w.array("theta_O0", law.theta_O0)
    else:
        g = law.gains
        w.scalar("g_s", g.g_s)
        w.scalar("g_v", g.g_v)
        for name, fs in (("funnels_s", g.funnels_s), ("funnels_v", g.funnels_v)):
            w.array(name, [[f.value, f.decay, f.rho_inf] for f in fs], (len(fs), 3))
            w.text(f"{name}_start", *[f.start for f in fs])
        w.scalar("k_posture", g.k_posture)
        w.scalar("k_damping", g.k_damping)
        w.scalar("theta_bar", g.theta_bar)
        qp = np.asarray(g.q_posture, dtype=float)
        w.array("q_posture", qp, (1, qp.size) if qp.size else (0, 0))

    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    header = _HEADER.format(
        fmt=BUNDLE_FORMAT, agent=int(ctx.index), law=law_name, arm=arm.name or "(unnamed)", last=n - 1, t_end=t_end
    )
    _write(out / "model.txt", py_arm.model.saveToString())
    _write(out / "agent.txt", header + "\n".join(w.lines) + "\n")
    return out


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="ascii", newline="") as f:
        f.write(text)
    os.replace(tmp, path)


def read_agent_arrays(path) -> dict:
    """The fields of an ``agent.txt`` (or a bundle directory): numeric ones as 2-D float
    arrays (rows x cols), text ones as lists of words. Minimal checks (the C++ reader is
    the strict one)."""
    path = Path(path)
    if path.is_dir():
        path = path / "agent.txt"
    out: dict = {}
    for line in path.read_text(encoding="ascii").splitlines():
        words = line.split()
        if not words or words[0].startswith("#"):
            continue
        name = words[0]
        if len(words) >= 2 and words[1] == "text":
            out[name] = words[2:]
        else:
            rows, cols = int(words[1]), int(words[2])
            out[name] = np.array([float(v) for v in words[3:]], dtype=float).reshape(rows, cols)
    return out


def example_program(name: str) -> str:
    """The path of an example program installed with coopmanip_core (``"realtime_agent"``).

    Raises ``FileNotFoundError`` when this installation has no such program.
    """
    if os.sep in name or (os.altsep and os.altsep in name) or name in ("", ".", ".."):
        raise ValueError(f"example_program: {name!r} is a program name, not a path")
    path = Path(__file__).resolve().parent / "bin" / name
    if not path.is_file():
        raise FileNotFoundError(
            f"coopmanip_core has no example program {name!r} (looked for {path}); rebuild the core (make core)"
        )
    return str(path)
