"""The scenario's ``[controller]`` table: one spec per law, derived from the law's declaration.

Every built-in law of :data:`coopmanip.control.laws.LAWS` gets a spec class here, made from
its :class:`~coopmanip.control.schema.LawSchema` (the gains' names, types, defaults and
bounds); nothing about a law is written in this module. ``kind = "custom"`` is a user's own
law (:mod:`coopmanip.control.custom`): ``factory = "MODULE:FUNCTION"`` (or an entry-point
name) and ``[controller.params]``, handed to the factory as keywords.

Each spec's ``build(setup)`` returns agent ``setup.ctx.index``'s controller.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, ClassVar, Literal, TypeAlias, Union

from pydantic import Field, create_model, field_validator

from ..control.base import AgentController
from ..control.custom import build_custom, load_factory
from ..control.laws import LAWS, Law, LawSetup
from ..control.schema import GainField
from .specs import FunnelSpec, Vec3, Vec6, _Spec

__all__ = ["CONTROLLERS", "ControllerSpec", "CustomSpec", "LawSetup", "spec_class"]

#: Controller spec classes by ``kind``, in the order of the laws' registry, then ``custom``.
CONTROLLERS: dict[str, type[_ControllerCommon]] = {}


class _ControllerCommon(_Spec):
    """Fields every controller has: ``update_on_failure`` (recompute J_Mi after an
    announced failure) and ``internal_wrench`` (N rows of 6, object axes, N and N m)."""

    update_on_failure: bool = True
    internal_wrench: list[Vec6] | None = None
    if TYPE_CHECKING:  # each spec's own Literal field (pydantic must not see a field here)
        kind: str
    #: Upper bounds (exclusive) of fields, by name.
    below_fields: ClassVar[dict[str, float]] = {}
    law: ClassVar[Law | None] = None

    @field_validator("*", mode="after")
    @classmethod
    def _below(cls, v, info):
        b = cls.below_fields.get(info.field_name)
        if b is not None and v is not None and not v < b:
            raise ValueError(f"must be below {b:g}")
        return v

    def gain_values(self) -> dict[str, Any]:
        """The law's gains as its builder takes them: funnels as domain objects, vectors as lists."""
        law = self.law
        assert law is not None
        out: dict[str, Any] = {}
        for f in law.schema.scenario_fields():
            x = getattr(self, f.name)
            if isinstance(x, FunnelSpec):
                x = x.to_domain()
            elif isinstance(x, (list, tuple)):
                x = [
                    e.to_domain() if isinstance(e, FunnelSpec) else (list(e) if isinstance(e, tuple) else e) for e in x
                ]
            out[f.name] = x
        return out

    def build(self, setup: LawSetup, folder: Path | None = None) -> AgentController:
        """Agent ``setup.ctx.index``'s controller (``folder``: the scenario file's, for a user's law)."""
        law = self.law
        assert law is not None
        return law.build(setup, self.gain_values(), self.update_on_failure)


def _annotation(f: GainField) -> Any:
    s = f.spec
    if s.kind == "real":
        t: Any = float
    elif s.kind == "flag":
        t = bool
    elif s.kind == "choice":
        t = Literal[s.choices]
    elif s.kind == "funnels":
        t = FunnelSpec | list[FunnelSpec]
    elif s.kind == "vector":
        fixed = {3: Vec3, 6: Vec6}.get(s.size) if isinstance(s.size, int) else None
        t = float | (fixed if fixed is not None else list[float])
    else:
        t = s.annotation if s.annotation is not None else Any
    return t | None if s.optional or f.scenario_default is None else t


def spec_class(law: Law) -> type[_ControllerCommon]:
    """The pydantic spec of ``law``'s ``[controller]`` table, from its declaration."""
    schema = law.schema
    fields: dict[str, Any] = {"kind": (Literal[schema.kind], ...)}
    for f in schema.scenario_fields():
        d = f.scenario_default
        default = ... if d is dataclasses.MISSING else (list(d) if isinstance(d, tuple) else d)
        fields[f.name] = (_annotation(f), Field(default=default, description=f"{f.spec.doc} ({f.spec.unit})"))
    name = "".join(p.capitalize() for p in schema.kind.split("_")) + "Spec"
    cls = create_model(name, __base__=_ControllerCommon, __doc__=f"The {schema.title}.", **fields)
    scen = schema.scenario_fields()
    cls.positive_fields = frozenset(f.name for f in scen if f.spec.positive)
    cls.nonnegative_fields = frozenset(f.name for f in scen if f.spec.nonnegative)
    cls.below_fields = {f.name: f.spec.below for f in scen if f.spec.below is not None}
    cls.law = law
    return cls


class CustomSpec(_ControllerCommon):
    """A user's own law: ``factory`` = ``"MODULE:FUNCTION"`` (looked up beside the scenario
    file, then on ``sys.path``) or the name of an entry point of group
    ``coopmanip.controllers``; ``params``: keywords of ``FUNCTION(ctx, **params)``."""

    kind: Literal["custom"]
    factory: str = Field(min_length=1)
    params: dict[str, Any] = {}

    @field_validator("factory")
    @classmethod
    def _form(cls, v: str) -> str:
        if any(c.isspace() for c in v) or v.count(":") > 1 or v.startswith(":") or v.endswith(":"):
            raise ValueError("give MODULE:FUNCTION (e.g. my_law:make) or an entry-point name")
        return v

    def build(self, setup: LawSetup, folder: Path | None = None) -> AgentController:
        fn = load_factory(self.factory, folder)
        return build_custom(self.factory, fn, setup.ctx, self.params)


for _law in LAWS.values():
    CONTROLLERS[_law.schema.kind] = spec_class(_law)
CONTROLLERS["custom"] = CustomSpec


if TYPE_CHECKING:
    # What type checkers see (they cannot evaluate the registry).
    ControllerSpec: TypeAlias = _ControllerCommon
else:
    # The schema: a tagged union of every spec (Union of a tuple: ruff must not rewrite it as X | Y).
    ControllerSpec = Annotated[Union[tuple(CONTROLLERS.values())], Field(discriminator="kind")]  # noqa: UP007
