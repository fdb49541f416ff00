"""One declaration per control law: its gains, offline data, continuous state and logged outputs.

A law declares itself once, next to its code, as a :class:`LawSchema`:

* its **gains** are the fields of its gains dataclass, each declared with :func:`param`
  (unit, meaning, default, bounds, whether ``coopmanip tune`` searches it by default,
  whether the compiled twin takes it);
* its **offline data** (:class:`Offline`): numbers computed once in Python from the
  agent's context and gains (an estimate's start, a maximum over the desired
  trajectory) that the compiled twin and the agent bundle take besides the gains;
* its **continuous state** (:class:`Block`, e.g. the adaptive estimates) and its
  **outputs** (:class:`Block`: the internals it logs under ``controller/``, in order).

Everything else is derived from that declaration: the scenario's ``[controller]``
section (:mod:`coopmanip.app.controllers`), the table of gains in the docs
(:mod:`coopmanip.app.law_docs`), ``tune``'s default search space, the results layout
under ``controller/`` (units and meanings as HDF5 attributes), the compiled law's
parameter struct, output and state visitors (``core/tools/generate_laws.py`` writes them
from here at build time) and the agent bundle's fields.

Sizes are numbers or the names of the agent's dimensions (:data:`DIMENSIONS`): ``k``
(task coordinates), ``nq``, ``nv`` (the arm's joints), ``p`` (the arm's inertial
parameters); a trailing ``?`` marks a size that may also be 0 (e.g. ``k?``: the
disturbance estimates exist only with a disturbance model).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

__all__ = [
    "DIMENSIONS",
    "FUNNEL_OUTPUTS",
    "Kind",
    "Param",
    "Offline",
    "Block",
    "LawSchema",
    "param",
    "resolve_size",
]

#: The named sizes a field may have: task coordinates, the arm's nq and nv, its inertial parameters.
DIMENSIONS = {"k": "task coordinates", "nq": "arm configuration size", "nv": "arm joints", "p": "arm parameters"}

#: Output pairs that are an error and its funnel: a law whose outputs hold both reports
#: ``max |e| / rho`` over every control call (pose funnel, velocity funnel).
FUNNEL_OUTPUTS = (("e_s", "rho_s"), ("e_v", "rho_v"))

#: What a field holds: a number; a vector (``size``); one of ``choices``; one funnel per task
#: coordinate (:class:`~coopmanip.control.ppc.Funnel`); a boolean; or anything else (Python only).
Kind = Literal["real", "vector", "choice", "funnels", "flag", "custom"]

_KINDS = ("real", "vector", "choice", "funnels", "flag", "custom")
#: ``Param.scenario_default`` when the scenario's default is the dataclass's.
_SAME = "<the dataclass default>"


@dataclass(frozen=True)
class Param:
    """What a gain is: ``kind`` (:data:`Kind`), ``unit`` (SI), ``doc`` (one sentence),
    ``size`` (vectors: a number or a :data:`DIMENSIONS` name; a single number is
    accepted for all entries), bounds (``positive``: > 0, ``nonnegative``: >= 0,
    ``below``: < that number), ``choices``, ``tune`` (searched by ``coopmanip tune`` by
    default; for funnels the name of the funnel field searched, e.g. ``"decay"``),
    ``scenario`` (a key of the scenario's ``[controller]`` table), ``compiled`` (the
    compiled twin takes it under its name), ``optional`` (may be ``None``: absent),
    ``annotation`` (the scenario's type for a ``custom`` field), ``cxx_type`` (a C++ enum
    defined elsewhere for a ``choice``), ``scenario_default`` (the scenario's default when
    it differs from the dataclass's, e.g. ``None`` for "the run's duration")."""

    kind: Kind
    unit: str = ""
    doc: str = ""
    size: int | str | None = None
    positive: bool = False
    nonnegative: bool = False
    below: float | None = None
    choices: tuple[str, ...] = ()
    tune: bool | str = False
    scenario: bool = True
    compiled: bool = True
    optional: bool = False
    annotation: Any = None
    cxx_type: str | None = None
    scenario_default: Any = _SAME

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise ValueError(f"param kind {self.kind!r}: use one of {', '.join(_KINDS)}")
        if self.kind == "vector" and self.size is None:
            raise ValueError("a vector param needs a size")
        if self.kind == "choice" and not self.choices:
            raise ValueError("a choice param needs its choices")
        if self.kind == "custom" and self.compiled:
            raise ValueError("a custom param has no compiled form: give compiled=False")


def param(default: Any = dataclasses.MISSING, **meta: Any) -> Any:
    """A gains-dataclass field declared with its :class:`Param` (``meta``); no ``default``: required."""
    kw: dict[str, Any] = {"metadata": {"coopmanip": Param(**meta)}}
    if default is not dataclasses.MISSING:
        if isinstance(default, (list, dict, set)):
            raise ValueError("give a tuple, not a mutable default")
        kw["default"] = default
    return dataclasses.field(**kw)


@dataclass(frozen=True)
class Offline:
    """A number or vector computed once in Python and handed to the compiled law (and bundles):
    ``kind`` ``"real"``, ``"vector"`` (``size``) or ``"choice"`` (``choices``); ``optional``:
    may be absent (``None``)."""

    name: str
    kind: Literal["real", "vector", "choice"]
    doc: str
    size: int | str | None = None
    unit: str = ""
    choices: tuple[str, ...] = ()
    optional: bool = False
    cxx_type: str | None = None


@dataclass(frozen=True)
class Block:
    """A named array of the law: a logged output or a block of its continuous state."""

    name: str
    size: int | str
    unit: str
    doc: str


@dataclass(frozen=True)
class GainField:
    """One gains-dataclass field with its declaration: ``name``, ``default`` (``MISSING``: required)."""

    name: str
    default: Any
    spec: Param

    @property
    def required(self) -> bool:
        return self.default is dataclasses.MISSING

    @property
    def scenario_default(self) -> Any:
        """The default of the scenario key (``MISSING``: required)."""
        return self.default if self.spec.scenario_default == _SAME else self.spec.scenario_default


@dataclass(frozen=True)
class LawSchema:
    """A control law's declaration (module docstring).

    ``kind``: the scenario's ``controller.kind``; ``title``: a few words;
    ``gains``: the gains dataclass (its :func:`param` fields; ``None`` for a law without
    gains); ``offline``, ``state``, ``outputs`` as in the module docstring; ``model``:
    ``"true"`` for a baseline built from the true arm and object (perfect knowledge);
    ``family``: the paper's law it is (or varies), which picks its figures and analyses
    (``"adaptive"``, ``"ppc"``: funnels, the sampled-data margin; ``"other"``);
    ``needs_trajectory``; ``square_only``: needs as many joints as task coordinates;
    ``cxx``: the compiled twin's C++ class (``coopmanip::control::<cxx>``, with its header
    ``cxx_header``), ``None`` for a Python-only law.
    """

    kind: str
    title: str
    gains: type | None = None
    offline: tuple[Offline, ...] = ()
    state: tuple[Block, ...] = ()
    outputs: tuple[Block, ...] = ()
    model: Literal["nominal", "true"] = "nominal"
    family: Literal["adaptive", "ppc", "other"] = "other"
    needs_trajectory: bool = True
    square_only: bool = False
    cxx: str | None = None
    cxx_header: str | None = None

    def __post_init__(self) -> None:
        names = [f.name for f in self.gain_fields()] + [o.name for o in self.offline]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"law {self.kind}: fields declared twice: {sorted(dup)}")
        outs = [b.name for b in self.outputs]
        if len(set(outs)) != len(outs) or "tau" in outs:
            raise ValueError(f"law {self.kind}: output names must be unique and not 'tau'")
        if (self.cxx is None) != (self.cxx_header is None):
            raise ValueError(f"law {self.kind}: give both cxx and cxx_header, or neither")

    def gain_fields(self) -> tuple[GainField, ...]:
        """The declared fields of the gains dataclass, in order."""
        if self.gains is None:
            return ()
        out = []
        for f in dataclasses.fields(self.gains):
            spec = f.metadata.get("coopmanip")
            if spec is None:
                raise ValueError(f"{self.gains.__name__}.{f.name}: declare it with coopmanip.control.schema.param")
            default = f.default if f.default is not dataclasses.MISSING else dataclasses.MISSING
            out.append(GainField(f.name, default, spec))
        return tuple(out)

    def scenario_fields(self) -> tuple[GainField, ...]:
        return tuple(f for f in self.gain_fields() if f.spec.scenario)

    def compiled_fields(self) -> tuple[GainField, ...]:
        return tuple(f for f in self.gain_fields() if f.spec.compiled)

    def tuned_paths(self) -> tuple[str, ...]:
        """``tune``'s default search space: dotted scenario paths (a funnel field as ``NAME.*.FIELD``)."""
        out = []
        for f in self.scenario_fields():
            t = f.spec.tune
            if t is True:
                out.append(f"controller.{f.name}")
            elif isinstance(t, str):
                out.append(f"controller.{f.name}.*.{t}")
        return tuple(out)

    @property
    def compiled(self) -> bool:
        """Whether the law has a compiled twin."""
        return self.cxx is not None


def resolve_size(size: int | str | None, dims: Mapping[str, int]) -> int:
    """The number of entries of ``size`` for an agent of dimensions ``dims`` (``k``, ``nq``, ``nv``, ``p``);
    a ``?`` size resolves to its dimension (the law decides when it is 0)."""
    if isinstance(size, int):
        return size
    if size is None:
        return 1
    return int(dims[size.rstrip("?")])
