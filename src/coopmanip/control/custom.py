"""A user's own control law, named by a scenario: ``[controller] kind = "custom"``, ``factory``.

``factory = "MODULE:FUNCTION"`` is looked up first beside the scenario file (``MODULE.py`` or
a package folder there), then on ``sys.path``; ``factory = "NAME"`` (no colon) is a law a
package registers under the entry-point group ``coopmanip.controllers``. ``FUNCTION(ctx,
**params)`` is called once per agent with that agent's own
:class:`~coopmanip.control.base.AgentContext` and the scenario's ``[controller.params]``,
and returns an :class:`~coopmanip.control.base.AgentController`: decentralization holds by
construction, since nothing else reaches it.

Every agent's law is wrapped in :class:`GuardedLaw`, which turns what a user's code can do
wrong at run time into a stop with its time and value (a :class:`LawError`, a
:class:`~coopmanip.control.base.ControllerStop`): an exception from ``initialize`` or a
call, a command of the wrong shape or not finite, internals whose names or sizes change
between calls. Errors found before the run (no such module or function, a factory that
raises or returns something else) are one-line :class:`~coopmanip.errors.InputError`.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.metadata
import importlib.util
import logging
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..models.arm import SingularConfigurationError
from .base import AgentContext, AgentController, ControllerStop, ControlOutput, as_controller

__all__ = ["ENTRY_POINT_GROUP", "LawError", "GuardedLaw", "load_factory", "build_custom", "law_source_digest"]

log = logging.getLogger(__name__)

#: The entry-point group under which packages register control laws (``NAME = "module:function"``).
ENTRY_POINT_GROUP = "coopmanip.controllers"


class LawError(ControllerStop):
    """A user's law failed at run time (raised, or returned a bad command); the run stops and reports it."""


def _entry_point(name: str) -> Callable:
    found = [ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
    if not found:
        known = sorted(ep.name for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP))
        raise InputError(
            f"controller.factory = {name!r}: no law of that name is registered under the entry-point group "
            f"{ENTRY_POINT_GROUP!r} ({', '.join(known) or 'none installed'}); give MODULE:FUNCTION for a law file"
        )
    try:
        return found[0].load()
    except Exception as e:  # a broken package: its import error, in one line
        raise InputError(f"controller.factory = {name!r}: loading it failed: {type(e).__name__}: {e}") from None


def _module_beside(name: str, folder: Path):
    """Module ``name`` from ``folder`` (``name.py`` or a package ``name/``), or ``None`` when not there."""
    top = name.split(".")[0]
    path = folder / f"{top}.py"
    if not path.is_file():
        path = folder / top / "__init__.py"
        if not path.is_file():
            return None
    if "." in name:  # a submodule of a package beside the scenario: import it with the folder on the path
        sys.path.insert(0, str(folder))
        try:
            return importlib.import_module(name)
        finally:
            sys.path.remove(str(folder))
    key = f"coopmanip_user_law_{abs(hash(str(path.resolve())))}_{top}"
    if key in sys.modules:  # one module for every agent of a run (and every run of this process)
        return sys.modules[key]
    spec = importlib.util.spec_from_file_location(key, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[key] = module  # dataclasses and pickling look modules up by name
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[key]
        raise
    return module


def _source_files(mod_name: str, folder: Path | None) -> list[Path]:
    """The files module ``mod_name``'s top-level module or package is read from (beside ``folder``
    first, as :func:`load_factory` looks), without importing it; ``[]`` when not found."""
    top = mod_name.split(".")[0]
    if folder is not None:
        if (folder / f"{top}.py").is_file():
            return [folder / f"{top}.py"]
        if (folder / top / "__init__.py").is_file():
            return sorted((folder / top).rglob("*.py"))
    try:
        spec = importlib.util.find_spec(top)
    except (ImportError, ValueError):
        return []
    if spec is None or spec.origin is None or not Path(spec.origin).is_file():
        return []
    origin = Path(spec.origin)
    return sorted(origin.parent.rglob("*.py")) if origin.name == "__init__.py" else [origin]


def law_source_digest(factory: str, folder: str | Path | None = None) -> str:
    """A hex SHA-256 of the source a user's law is built from (its module's files, or the
    entry point's distribution and version): two runs with the same digest ran the same law."""
    h = hashlib.sha256(factory.encode())
    if ":" not in factory:
        for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
            if ep.name == factory:
                h.update(f"{ep.value} {ep.dist.name if ep.dist else ''} {ep.dist.version if ep.dist else ''}".encode())
        return h.hexdigest()
    for path in _source_files(factory.partition(":")[0], Path(folder) if folder is not None else None):
        h.update(str(path.name).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def load_factory(factory: str, folder: str | Path | None = None) -> Callable:
    """The law factory named by ``factory`` (module docstring), ``folder`` being the scenario's;
    one-line :class:`InputError` naming what is missing."""
    if ":" not in factory:
        return _entry_point(factory)
    mod_name, _, fn_name = factory.partition(":")
    if not mod_name or not fn_name:
        raise InputError(f"controller.factory = {factory!r}: give MODULE:FUNCTION, e.g. my_law:make")
    where = f"beside the scenario ({folder}) or on sys.path" if folder is not None else "on sys.path"
    try:
        module = _module_beside(mod_name, Path(folder)) if folder is not None else None
        if module is None:
            module = importlib.import_module(mod_name)
    except ModuleNotFoundError as e:
        if e.name is not None and mod_name.startswith(e.name):
            raise InputError(f"controller.factory = {factory!r}: no module {mod_name!r} {where}") from None
        raise InputError(f"controller.factory = {factory!r}: importing {mod_name!r} failed: {e}") from None
    except Exception as e:  # the user's module raised while being imported
        raise InputError(
            f"controller.factory = {factory!r}: importing {mod_name!r} raised {type(e).__name__}: {e}"
        ) from None
    fn = getattr(module, fn_name, None)
    if not callable(fn):
        raise InputError(f"controller.factory = {factory!r}: module {mod_name!r} has no function {fn_name!r}")
    return fn


def build_custom(factory: str, fn: Callable, ctx: AgentContext, params: Mapping[str, Any]) -> GuardedLaw:
    """Agent ``ctx.index``'s law: ``fn(ctx, **params)``, checked and guarded."""
    try:
        law = fn(ctx, **params)
    except TypeError as e:  # most often a parameter the function does not take
        raise InputError(
            f"controller.factory = {factory!r} (agent {ctx.index}): {e}; check controller.params"
        ) from None
    except Exception as e:
        raise InputError(
            f"controller.factory = {factory!r} raised {type(e).__name__} for agent {ctx.index}: {e}"
        ) from None
    if not callable(law):
        raise InputError(
            f"controller.factory = {factory!r} returned {type(law).__name__} for agent {ctx.index}; return an "
            "AgentController (initialize(t0, q0, dq0) and __call__(t, q, dq) -> ControlOutput)"
        )
    if hasattr(law, "initialize") and not callable(law.initialize):
        raise InputError(f"controller.factory = {factory!r}: its controller's initialize is not a method")
    return GuardedLaw(as_controller(law), factory, ctx.index, ctx.arm.nv)


class GuardedLaw:
    """A user's law behind the controller protocol, its run-time faults turned into
    :class:`LawError` stops (module docstring). ``inner``: the user's controller;
    ``factory``: its name in the scenario; ``agent``, ``nv``: the agent and its joints."""

    def __init__(self, inner: AgentController, factory: str, agent: int, nv: int):
        self.inner, self.factory, self.agent, self.nv = inner, factory, agent, nv
        self.layout: dict[str, tuple[int, ...]] | None = None
        # A continuous state (law_state / rate / set_law_state) is passed through when the law has one.
        for name in ("law_state", "rate", "set_law_state"):
            f = getattr(inner, name, None)
            if callable(f):
                setattr(self, name, self._guard_method(f, name))
        if callable(getattr(inner, "rate", None)):
            guarded_rate = self.rate  # type: ignore[has-type]

            def rate(t, q, dq, x):
                out, dx = guarded_rate(t, q, dq, x)
                return self.checked(t, out), dx

            self.rate = rate

    @property
    def ctx(self):
        return getattr(self.inner, "ctx", None)

    def _stop(self, t: float, what: str, e: BaseException) -> LawError:
        return LawError(
            f"agent {self.agent}: the law {self.factory} raised {type(e).__name__} in {what} at t = {t:.4f} s: {e}",
            t,
            what,
        )

    def _guard_method(self, f: Callable, what: str) -> Callable:
        def guarded(*args):
            try:
                return f(*args)
            except (ControllerStop, SingularConfigurationError):
                raise
            except Exception as e:
                t = float(args[0]) if args and isinstance(args[0], (int, float)) else float("nan")
                raise self._stop(t, what, e) from e

        return guarded

    def initialize(self, t0: float, q0: np.ndarray, dq0: np.ndarray) -> None:
        try:
            self.inner.initialize(t0, q0, dq0)
        except (ControllerStop, SingularConfigurationError):
            raise
        except Exception as e:
            raise self._stop(t0, "initialize", e) from e

    def __call__(self, t: float, q: np.ndarray, dq: np.ndarray) -> ControlOutput:
        try:
            out = self.inner(t, q, dq)
        except (ControllerStop, SingularConfigurationError):
            raise
        except Exception as e:
            raise self._stop(t, "its call", e) from e
        return self.checked(t, out)

    def checked(self, t: float, out: Any) -> ControlOutput:
        """``out`` as a :class:`ControlOutput` with ``tau`` of ``nv`` finite numbers and the
        internals of the first call's names and sizes; a :class:`LawError` otherwise."""
        if not isinstance(out, ControlOutput):
            out = ControlOutput(np.asarray(out, dtype=float))
        try:
            tau = np.asarray(out.tau, dtype=float)
        except (TypeError, ValueError) as e:
            raise LawError(
                f"agent {self.agent}: the law {self.factory} returned a torque that is not numbers ({e})", t, "tau_cmd"
            ) from None
        if tau.shape != (self.nv,):
            raise LawError(
                f"agent {self.agent}: the law {self.factory} returned tau of shape {tau.shape} at t = {t:.4f} s; "
                f"it must have one torque per joint ({self.nv},)",
                t,
                "tau_cmd",
            )
        internals = {str(k): np.asarray(v, dtype=float) for k, v in dict(out.internals).items()}
        layout = {k: v.shape for k, v in internals.items()}
        if self.layout is None:
            self.layout = layout
        elif layout != self.layout:
            raise LawError(
                f"agent {self.agent}: the law {self.factory} changed its internals at t = {t:.4f} s "
                f"(first {self.layout}, now {layout}); log the same names and sizes at every call",
                t,
                "internals",
            )
        return ControlOutput(tau, internals)
