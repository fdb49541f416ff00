"""The compiled form of coopmanip's control laws: a Python law's C++ twin, built from its public fields.

Every built-in law whose declaration names a C++ class (``LawSchema.cxx``) has a compiled
form, derived from the declaration: its compiled gains (``controller.gains``, vectors
broadcast to their declared sizes), its offline data (``controller.offline_data()``) and
its context (:func:`~coopmanip.sim.compiled.convert.agent_context`). A law whose
conversion needs more registers its own with :func:`register_compiled_form`.

:class:`CompiledController` puts a C++ law behind the Python controller protocol
(``initialize(t0, q0, dq0)``, ``__call__(t, q, dq) -> ControlOutput``), raising coopmanip's
``FunnelViolation`` / ``SingularConfigurationError`` with the Python messages, so it drops
into ``coopmanip.sim.runner.simulate`` in place of the Python controller. At run time the
C++ agent sees only ``(t, q_i, qdot_i)``; ``t`` must lie on the control grid (an
``IndexError`` otherwise).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from ...control.base import ControlOutput
from ...control.laws import law_of, schema_of
from ...control.schema import LawSchema, resolve_size
from ...models.arm import SingularConfigurationError
from .convert import agent_context, analytic_trajectory, isotropic_J_star, sample_trajectory

__all__ = [
    "CompiledController",
    "compile_controller",
    "compiled_params",
    "no_compiled_form",
    "register_compiled_form",
    "dims_of",
]

#: Law kind -> ``f(controller) -> params`` for laws whose parameters the declaration does not give.
_FORMS: dict[str, Callable[[Any], dict]] = {}


def register_compiled_form(kind: str, params: Callable[[Any], dict]) -> None:
    """Register ``params(controller) -> {name: value}``, the compiled parameters of law ``kind``
    (instead of the ones derived from its declaration)."""
    _FORMS[kind] = params


def dims_of(controller) -> dict[str, int]:
    """The agent's dimensions a declared size may name (``k``, ``nq``, ``nv``, ``p``)."""
    arm = controller.ctx.arm
    return {"k": arm.task.dim, "nq": arm.nq, "nv": arm.nv, "p": arm.nparams}


def _value(kind: str, size, x: Any, dims: Mapping[str, int]) -> Any:
    if x is None:
        return None
    if kind == "vector":
        a = np.asarray(x, dtype=float)
        return np.broadcast_to(a, (resolve_size(size, dims),)).copy() if a.ndim == 0 else a.reshape(-1).copy()
    if kind == "funnels":
        return [(float(f.value), float(f.decay), float(f.rho_inf), str(f.start)) for f in x]
    if kind == "real":
        return float(x)
    if kind == "flag":
        return bool(x)
    return str(x)


def compiled_params(controller) -> dict:
    """The parameters of ``controller``'s compiled twin, by name: its compiled gains and its
    offline data, as declared (``NotImplementedError`` for what has no compiled form)."""
    schema = schema_of(controller)
    assert schema is not None and schema.compiled
    form = _FORMS.get(schema.kind)
    if form is not None:
        return form(controller)
    dims = dims_of(controller)
    out = {
        f.name: _value(f.spec.kind, f.spec.size, getattr(controller.gains, f.name), dims)
        for f in schema.compiled_fields()
    }
    offline = controller.offline_data() if schema.offline else {}
    for o in schema.offline:
        out[o.name] = _value(o.kind, o.size, offline[o.name], dims)
    return out


def no_compiled_form(controller) -> str:
    """Why ``controller`` has no compiled twin, or ``""`` when it has one (cheap: builds nothing)."""
    law = law_of(controller)
    if law is None or not law.schema.compiled:
        schema = schema_of(controller)
        factory = getattr(controller, "factory", None)
        if factory is not None:
            return f"the user's law {factory}"
        return f"the {schema.kind} law" if schema is not None else f"the controller {type(controller).__name__}"
    if not isotropic_J_star(controller.ctx.distribution):
        return "Erhart-Hirche load distributions with anisotropic J* (give scalar distribution.J_star values)"
    if law.schema.offline:
        try:
            controller.offline_data()
        except NotImplementedError as e:
            return str(e)
    return ""


def _core_law(schema: LawSchema):
    from coopmanip_core import _laws

    cls = _laws.LAWS.get(schema.kind)
    if cls is None:
        raise NotImplementedError(
            f"the installed compiled core has no {schema.kind} law (an older build); rebuild it with `make core`"
        )
    return cls


def compile_controller(
    controller, control_period: float | None = None, t_end: float | None = None, t0: float = 0.0, desired=None
) -> CompiledController:
    """The C++ twin of a Python agent controller, as a drop-in :class:`CompiledController`.

    ``control_period`` (s) and ``t_end`` (s) define the grid on which the desired
    trajectory is tabulated (``t0 + k control_period``); ``desired`` passes a table built
    before (:func:`~coopmanip.sim.compiled.convert.sample_trajectory` or
    :func:`~coopmanip.sim.compiled.convert.analytic_trajectory`). A law that needs no
    trajectory needs neither. ``NotImplementedError`` (with the reason) for a controller
    without a compiled twin.
    """
    if isinstance(controller, CompiledController):
        return controller
    why = no_compiled_form(controller)
    if why:
        raise NotImplementedError(f"no compiled twin for {why}")
    schema = schema_of(controller)
    assert schema is not None
    if schema.needs_trajectory and desired is None:
        ctx = controller.ctx
        if ctx.trajectory is None:
            raise ValueError(f"agent {ctx.index}: this controller needs a desired trajectory")
        if control_period is None or t_end is None:
            raise ValueError("compile_controller: control_period and t_end are needed to sample the trajectory")
        desired = sample_trajectory(ctx.trajectory, control_period, t_end, t0)
    law = _core_law(schema)(
        agent_context(controller, desired if schema.needs_trajectory else None), compiled_params(controller)
    )
    return CompiledController(law, controller)


def continuous_table(controller):
    """The closed-form desired motion of a controller's trajectory (continuous-time control), or
    ``None`` for a law that needs none."""
    schema = schema_of(controller)
    if schema is None or not schema.needs_trajectory or controller.ctx.trajectory is None:
        return None
    return analytic_trajectory(controller.ctx.trajectory)


class CompiledController:
    """A compiled law behind the Python controller protocol.

    ``law`` is the immutable C++ description (a law of ``coopmanip_core._laws``), ``data``
    its state and scratch; ``source`` the Python controller it was built from.
    """

    def __init__(self, law, source=None):
        from coopmanip_core import _laws

        self._laws = _laws
        self.law = law
        self.data = law.create_data()
        self.source = source
        self.ctx = getattr(source, "ctx", None)
        # One float64 buffer per call holds tau and the internals (views into it):
        # cheaper than one numpy export per array.
        layout, off, self._slices = _laws.output_layout(self.data), 0, []
        for name, n in layout:
            self._slices.append((name, slice(off, off + n)))
            off += n
        self._size = off
        self._tau, *self._internal_slices = self._slices
        schema = schema_of(source) if source is not None else None
        if schema is not None and [n for n, _ in self._internal_slices] != [b.name for b in schema.outputs]:
            raise RuntimeError(f"coopmanip_core: the {schema.kind} law's outputs differ from its declaration")

    @property
    def stop(self):
        """The stop status of the last ``initialize`` / call."""
        return self.data.stop

    def _raise_stop(self):
        s = self.data.stop
        if s.kind == "singular_configuration":
            raise SingularConfigurationError(s.message)
        from ...control.ppc import FunnelViolation

        raise FunnelViolation(s.message, s.time, s.quantity, s.value)

    def initialize(self, t0: float, q0: np.ndarray, dq0: np.ndarray) -> None:
        """Start from the first reading; raises ``FunnelViolation`` when the law cannot start."""
        if not self._laws.initialize(self.law, self.data, float(t0), q0, dq0):
            self._raise_stop()

    def __call__(self, t: float, q: np.ndarray, dq: np.ndarray) -> ControlOutput:
        """The command at ``t`` (a control-grid time) from the agent's own readings."""
        buf = np.empty(self._size)
        if not self._laws.step_into(self.law, self.data, float(t), q, dq, buf):
            self._raise_stop()
        return ControlOutput(buf[self._tau[1]], {name: buf[s] for name, s in self._internal_slices})

    def time_steps(self, ts, Q, DQ, passes: int = 1) -> np.ndarray:
        """Per-step durations (ns, shape ``(passes, len(ts))``) of steps run inside C++:
        each pass initializes at ``(ts[0], Q[0], DQ[0])`` (untimed), then steps at every row."""
        return self._laws._time_steps(
            self.law,
            self.data,
            np.asarray(ts, dtype=float),
            np.asarray(Q, dtype=float),
            np.asarray(DQ, dtype=float),
            int(passes),
        )
