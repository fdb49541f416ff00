"""Which implementation runs a scenario, and why: the one place that knows what the compiled core can run.

:func:`decide` looks at everything of a run that the compiled core must have a twin for
(the core itself, the engine, the control model, the plant's friction, every agent's law,
the disturbances, the trajectory in continuous time) and gives a :class:`Decision`:

* ``implementation`` left open: compiled when everything has a twin, otherwise the Python
  implementation, with the reason naming what has none;
* ``"compiled"`` asked for and impossible: an :class:`~coopmanip.errors.InputError` naming
  the first reason (one line);
* ``"python"`` asked for: the Python implementation.

``metrics.json`` and ``results.h5`` record the decision and its reason.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

from ...errors import InputError

__all__ = ["Decision", "decide", "available", "MISSING_HINT"]

#: What to do when the compiled core is missing.
MISSING_HINT = "install the compiled core with `make core` (C++ compiler and PyPI needed)"


@functools.cache
def available() -> tuple[bool, str]:
    """``(True, version)`` when ``coopmanip_core`` imports, else ``(False, why)``. Once found, the
    C++ code raises coopmanip's own :class:`~coopmanip.models.arm.SingularConfigurationError`."""
    try:
        import coopmanip_core
    except ImportError as e:
        return False, str(e).splitlines()[0] if str(e) else "coopmanip_core is not installed"
    if not hasattr(coopmanip_core, "Loop") or not hasattr(coopmanip_core, "use_exceptions"):
        return False, "the installed coopmanip_core is an older build; rebuild it with `make core`"
    import numpy as np

    from ...models.arm import SingularConfigurationError

    coopmanip_core.use_exceptions(SingularConfigurationError, np.linalg.LinAlgError)
    return True, getattr(coopmanip_core, "__version__", "")


@dataclass(frozen=True)
class Decision:
    """``implementation`` (``"compiled"`` or ``"python"``), ``reason`` (one sentence) and
    ``missing``: what of the run has no compiled twin (empty when the compiled core can run it)."""

    implementation: str
    reason: str
    missing: tuple[str, ...] = ()

    def attrs(self) -> dict:
        return {"implementation": self.implementation, "implementation_reason": self.reason}


def _missing(controllers, plant, disturbances, distribution, backend: str, control: str, integrator: str) -> list[str]:
    from ..disturbances import PaperAgentDisturbance, PaperObjectDisturbance
    from .convert import isotropic_J_star
    from .laws import continuous_table, no_compiled_form

    out = []
    if backend != "pinocchio":
        out.append(f'backend "{backend}" (the compiled core steps the Pinocchio plant only)')
    if control == "continuous" and integrator != "dopri5":
        out.append(f'integrator "{integrator}" (the compiled core has Dormand-Prince only)')
    if plant is not None and plant.static_friction is not None:
        out.append("static joint friction (truth.static_friction)")
    for c in controllers:
        why = no_compiled_form(c)
        if not why and control == "continuous":
            try:
                continuous_table(c)
            except NotImplementedError as e:
                why = str(e)
        if why:
            out.append(why)
            break  # the agents share one law: the first says it
    for d in disturbances:
        if not isinstance(d, (PaperAgentDisturbance, PaperObjectDisturbance)):
            out.append(f"the disturbance {type(d).__name__} (only the paper's disturbances are compiled)")
            break
    if distribution is not None and distribution.method == "erhart_hirche" and not isotropic_J_star(distribution):
        out.append(
            "the logged internal wrench of an Erhart-Hirche distribution with anisotropic J* "
            "(give scalar distribution.J_star values)"
        )
    return out


def decide(
    requested: str | None,
    controllers: Sequence,
    plant=None,
    disturbances: Sequence = (),
    distribution=None,
    backend: str = "pinocchio",
    control: str = "sampled",
    integrator: str = "dopri5",
) -> Decision:
    """The implementation of a run (module docstring); ``requested``: the scenario's
    ``simulation.implementation`` (``None``: left open); ``distribution``: the run's load
    distribution (its logged internal wrench)."""
    if requested not in (None, "compiled", "python"):
        raise InputError(f'simulation.implementation = "{requested}": use "compiled", "python" or leave it out')
    if requested == "python":
        return Decision("python", 'asked for (simulation.implementation = "python")')
    ok, why = available()
    if not ok:
        if requested == "compiled":
            raise InputError(f'simulation.implementation = "compiled": {why}; {MISSING_HINT}, or use "python"')
        return Decision("python", f"the compiled core is unavailable ({why}); {MISSING_HINT}", ("the core",))
    missing = tuple(_missing(controllers, plant, disturbances, distribution, backend, control, integrator))
    if requested == "compiled":
        if missing:
            raise InputError(
                f'simulation.implementation = "compiled": no compiled twin for {missing[0]}; '
                'use implementation = "python" or leave it out'
            )
        return Decision("compiled", 'asked for (simulation.implementation = "compiled")')
    if missing:
        return Decision("python", f"no compiled twin for {'; '.join(missing)}", missing)
    return Decision("compiled", "every part of the run has a compiled twin")
