"""The compiled implementation of the loop: the same sampled-data loop in C++ (``coopmanip_core``).

The Python code of :mod:`coopmanip.sim` is the reference; ``coopmanip_core``
(built from ``core/`` by ``make core``) runs the same plant, laws and loop
and is tested against it (``tests/core``). This module finds it and hands a
run over to it.
"""

from __future__ import annotations

import functools

from ..errors import InputError

__all__ = ["available", "simulate_compiled", "MISSING_HINT"]

#: What to do when the compiled core is missing.
MISSING_HINT = "install the compiled core with `make core` (C++ compiler and PyPI needed)"


@functools.cache
def available() -> tuple[bool, str]:
    """``(True, version)`` when ``coopmanip_core`` imports, else ``(False, why)``."""
    try:
        import coopmanip_core
    except ImportError as e:
        return False, str(e).splitlines()[0] if str(e) else "coopmanip_core is not installed"
    if not hasattr(coopmanip_core, "Loop"):
        return False, "the installed coopmanip_core has no loop (an older build)"
    return True, getattr(coopmanip_core, "__version__", "")


def simulate_compiled(
    plant, controllers, q0, v0, config, disturbances=(), trajectory=None, distribution=None, scenario="", progress=None
):
    """:func:`~coopmanip.sim.runner.simulate` in the compiled core (same arguments, same result)."""
    ok, why = available()
    if not ok:
        raise InputError(f'implementation "compiled": {why}; {MISSING_HINT}, or use implementation = "python"')
    raise InputError('implementation "compiled": the compiled loop is not in this build yet')
