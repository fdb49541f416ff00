"""The compiled implementation: the conversion from coopmanip's Python run to ``coopmanip_core``.

``coopmanip_core`` (built from ``core/`` by ``make core``) is pure bindings of the C++ plant,
laws and loop; everything that knows coopmanip's Python objects lives here:

* :mod:`.decision`: :func:`decide`, the one function that decides which implementation runs
  a scenario and why (:class:`Decision`), and :func:`available`;
* :mod:`.convert`: arms, the plant, the paper's disturbances, agent contexts and the offline
  tables as C++ objects;
* :mod:`.laws`: each law's compiled form (derived from its declaration, or registered with
  :func:`register_compiled_form`), :func:`compile_controller` and :class:`CompiledController`;
* :mod:`.loop`: :func:`simulate_compiled`, ``coopmanip.sim.runner.simulate`` in C++;
* :mod:`.bundle`: :func:`export_agent_bundle`, one agent's law for C++ loops without Python.

Once :func:`available` has found the core, the C++ code raises coopmanip's own
:class:`~coopmanip.models.arm.SingularConfigurationError` (``coopmanip_core.use_exceptions``).
"""

from __future__ import annotations

from .decision import MISSING_HINT, Decision, available, decide

__all__ = [
    "MISSING_HINT",
    "Decision",
    "available",
    "decide",
    "build_loop",
    "simulate_compiled",
    "compile_controller",
    "CompiledController",
    "register_compiled_form",
    "export_agent_bundle",
]


def __getattr__(name: str):
    # The pieces that need coopmanip_core are imported when first used (the package imports without it).
    if name in ("build_loop", "simulate_compiled"):
        from . import loop

        return getattr(loop, name)
    if name in ("compile_controller", "CompiledController", "register_compiled_form"):
        from . import laws

        return getattr(laws, name)
    if name == "export_agent_bundle":
        from .bundle import export_agent_bundle

        return export_agent_bundle
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
