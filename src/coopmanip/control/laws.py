"""The built-in control laws, by ``controller.kind``: each one's declaration, class and build.

A law is added here with one :class:`Law` entry (its :class:`~coopmanip.control.schema.LawSchema`,
its controller class and, when the scenario's values need more than the generic
conversion, a ``prepare`` hook); everything a scenario, the docs, ``tune``, the results
and the compiled core know about it is derived from the entry (docs/extending.md).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from ..errors import InputError
from . import adaptive, computed_torque, gravity, impedance, ppc, ppc_authors
from .adaptive import PaperDelta
from .base import AgentContext, AgentController
from .schema import LawSchema

__all__ = ["LawSetup", "Law", "LAWS", "family_of", "law_of", "schema_of"]


@dataclass(frozen=True)
class LawSetup:
    """What a law's builder may use for agent ``ctx.index``: its nominal context, its
    true-model context (for a perfect-knowledge baseline only, ``LawSchema.model = "true"``),
    the known disturbance structure and the run's duration (s)."""

    ctx: AgentContext
    true_ctx: Callable[[], AgentContext]
    delta: PaperDelta | None
    duration: float


#: ``prepare(setup, values) -> values``: a law's own conversion of the scenario's values.
Prepare = Callable[[LawSetup, dict[str, Any]], dict[str, Any]]


@dataclass(frozen=True)
class Law:
    """One built-in law: its declaration, its controller class (built as
    ``controller(ctx, gains, update_on_failure=...)``, or ``controller(ctx, update_on_failure=...)``
    for a law without gains) and its optional ``prepare`` hook."""

    schema: LawSchema
    controller: type
    prepare: Prepare | None = None

    def build(self, setup: LawSetup, values: Mapping[str, Any], update_on_failure: bool = True) -> AgentController:
        """Agent ``setup.ctx.index``'s controller from the scenario's gain values (name -> value):
        a single funnel becomes one per task coordinate, and per-coordinate values are checked
        against the task's dimension (one-line :class:`~coopmanip.errors.InputError` naming the key)."""
        v = _per_coordinate(self.schema, dict(values), setup.ctx.arm.task.dim)
        if self.prepare is not None:
            v = self.prepare(setup, v)
        ctx = setup.true_ctx() if self.schema.model == "true" else setup.ctx
        if self.schema.gains is None:
            return self.controller(ctx, update_on_failure=update_on_failure)
        names = {f.name for f in dataclasses.fields(self.schema.gains)}
        gains = self.schema.gains(**{k: x for k, x in v.items() if k in names})
        return self.controller(ctx, gains, update_on_failure=update_on_failure)


def _per_coordinate(schema: LawSchema, v: dict[str, Any], k: int) -> dict[str, Any]:
    for f in schema.scenario_fields():
        x = v.get(f.name)
        if x is None or f.spec.kind not in ("funnels", "vector") or (f.spec.kind == "vector" and f.spec.size != "k"):
            continue
        if f.spec.kind == "funnels" and not isinstance(x, (list, tuple)):
            v[f.name] = x = [x] * k
        if isinstance(x, (list, tuple)) and len(x) != k:
            raise InputError(
                f"controller.{f.name}: {len(x)} entries for {k} task coordinates; give one per task coordinate "
                "or a single one for all"
            )
    return v


def _registry(*laws: Law) -> dict[str, Law]:
    out: dict[str, Law] = {}
    for law in laws:
        if law.schema.kind in out:
            raise ValueError(f"two laws of kind {law.schema.kind!r}")
        if getattr(law.controller, "schema", None) is not law.schema:
            raise ValueError(f"{law.controller.__name__}.schema is not the schema it is registered with")
        out[law.schema.kind] = law
    return out


#: Every built-in law by kind, in the order the docs list them.
LAWS: dict[str, Law] = _registry(
    Law(adaptive.SCHEMA, adaptive.AdaptiveController, adaptive.scenario_values),
    Law(ppc.SCHEMA, ppc.PPCController, ppc.scenario_values),
    Law(ppc_authors.SCHEMA, ppc_authors.AuthorsPPCController, ppc_authors.scenario_values),
    Law(computed_torque.SCHEMA, computed_torque.ComputedTorque),
    Law(impedance.SCHEMA, impedance.ImpedanceController),
    Law(gravity.SCHEMA, gravity.GravityCompensation),
)


def schema_of(controller: object) -> LawSchema | None:
    """The declaration of a controller's law (its class's ``schema``), or ``None`` (a user's law without one)."""
    s = getattr(type(controller), "schema", None)
    return s if isinstance(s, LawSchema) else None


def law_of(controller: object) -> Law | None:
    """The built-in :class:`Law` a controller is an instance of, or ``None``."""
    s = schema_of(controller)
    law = LAWS.get(s.kind) if s is not None else None
    return law if law is not None and type(controller) is law.controller else None


def family_of(kind: str) -> str:
    """The :attr:`~coopmanip.control.schema.LawSchema.family` of a built-in law's ``kind``;
    ``"other"`` for any other kind (a user's law)."""
    law = LAWS.get(kind)
    return law.schema.family if law is not None else "other"
