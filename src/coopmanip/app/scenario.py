"""Scenario files: the TOML schema of a whole experiment (pydantic, unknown keys rejected) and loading.

Every field is documented in docs/scenarios.md. ``load_scenario(name_or_path)``
returns a :class:`Scenario`; bad input is a :class:`ScenarioError` whose
message has one line per problem, each naming the field and the fix.
"""

from __future__ import annotations

import json
import logging
import tomllib
import unicodedata
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

from pydantic import Field, ValidationError, field_validator, model_validator

from .controllers import CONTROLLERS, ControllerSpec
from .specs import (
    TRAJECTORY_KINDS,
    ArmSpec,
    CheckSpec,
    DistributionSpec,
    ObjectSpec,
    OutputSpec,
    PoseSpec,
    ScenarioError,
    SimulationSpec,
    TrajectorySpec,
    _Spec,
)

if TYPE_CHECKING:
    from pydantic_core import ErrorDetails

log = logging.getLogger(__name__)

__all__ = [
    "MAX_ERRORS",
    "MAX_NAME",
    "printable_name",
    "validation_problems",
    "ScenarioError",
    "Scenario",
    "PoseSpec",
    "load_scenario",
    "parse_scenario",
    "builtin_scenarios",
    "scenario_text",
    "scenario_folder",
]


#: The longest scenario or sweep ``name`` accepted (characters).
MAX_NAME = 200


def printable_name(v: str) -> str:
    """A scenario's or sweep's ``name``: one line of printable text, at most :data:`MAX_NAME`
    characters (ValueError otherwise). It is shown in messages and pages, and put into file
    names only through :func:`~coopmanip.io.outputs.safe_name`."""
    bad = sorted({c for c in v if unicodedata.category(c) in ("Cc", "Cf", "Cs", "Zl", "Zp")})
    if bad:
        shown = ", ".join(f"U+{ord(c):04X}" for c in bad[:3])
        raise ValueError(f"contains control characters ({shown}); use printable text on one line")
    if not v.strip():
        raise ValueError("is empty; give the scenario a name")
    if len(v) > MAX_NAME:
        raise ValueError(f"is {len(v)} characters long; give at most {MAX_NAME}")
    return v


class Scenario(_Spec):
    """A whole experiment: arms, object, distribution, trajectory, controller, simulation, outputs,
    and what the pre-run check enforces (``check``)."""

    name: str
    description: str = ""
    deviations: list[str] = []
    object: ObjectSpec
    arms: list[ArmSpec] = Field(min_length=1)
    distribution: DistributionSpec = DistributionSpec()
    trajectory: TrajectorySpec
    initial: PoseSpec | None = None
    controller: ControllerSpec
    simulation: SimulationSpec
    outputs: OutputSpec = OutputSpec()
    check: CheckSpec = CheckSpec()

    @field_validator("name")
    @classmethod
    def _printable(cls, v: str) -> str:
        return printable_name(v)

    @model_validator(mode="after")
    def _sizes(self):
        n = len(self.arms)
        d = self.distribution
        if d.m_star is not None and len(d.m_star) != n:
            raise ValueError(f"distribution.m_star needs {n} entries (one per arm)")
        if d.J_star is not None and len(d.J_star) != n:
            raise ValueError(f"distribution.J_star needs {n} entries (one per arm)")
        for f in self.simulation.failures:
            if not 0 <= f.agent < n:
                raise ValueError(f"simulation.failures: agent {f.agent} does not exist (0..{n - 1})")
        return self


# --- loading ---------------------------------------------------------------------

_BUILTIN = "coopmanip.scenarios"


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package."""
    root = resources.files(_BUILTIN)
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def scenario_folder(name_or_path: str) -> Path | None:
    """The folder of a scenario file (where a user's law, ``controller.factory``, is looked up
    first), ``None`` for a built-in scenario."""
    if name_or_path in builtin_scenarios():
        return None
    return Path(name_or_path).resolve().parent


def scenario_text(name_or_path: str) -> tuple[str, str]:
    """``(text, source)`` of a built-in scenario name or a TOML path."""
    if name_or_path in builtin_scenarios():
        return (resources.files(_BUILTIN) / f"{name_or_path}.toml").read_text("utf-8"), f"built-in {name_or_path}"
    p = Path(name_or_path)
    if not p.is_file():
        raise ScenarioError(
            f"scenario {name_or_path!r}: neither a built-in name ({', '.join(builtin_scenarios())}) "
            "nor an existing TOML file; check the spelling or the path"
        )
    try:
        return p.read_text(encoding="utf-8"), str(p)
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(
            f"scenario {name_or_path!r}: cannot read it ({e}); fix the file's permissions or encoding"
        ) from None


# Discriminated-union tags that pydantic puts into error locations.
_TAGS = frozenset(TRAJECTORY_KINDS) | frozenset(CONTROLLERS)
_TYPE_TAGS = frozenset({"float", "int", "str", "bool", "none"})

#: At most this many validation errors are listed, then "... and N more".
MAX_ERRORS = 10
#: The UTF-8 byte-order mark; a scenario file that starts with it is read without it.
BOM = "\ufeff"


def _loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in _TAGS or part in _TYPE_TAGS or "[" in str(part) or "-" in str(part):
            continue  # discriminated-union tags and type annotations add noise
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


def _what(x) -> str:
    if isinstance(x, bool):
        return f"the boolean {str(x).lower()}"
    if isinstance(x, str):
        return f"the text {x!r}"
    if isinstance(x, (int, float)):
        return f"the number {x!r}"
    if isinstance(x, (list, tuple)):
        return f"an array of {len(x)}"
    if isinstance(x, dict):
        return "a table"
    return type(x).__name__


_EXPECTED = {
    "float_type": "a number",
    "int_type": "an integer",
    "string_type": "a text in quotes",
    "bool_type": "true or false",
    "list_type": "an array",
    "tuple_type": "an array",
    "dict_type": "a table",
    "model_type": "a table",
    "model_attributes_type": "a table",
}


def _type_hint(errs: list[ErrorDetails]) -> str:
    """One hint for the type errors of one field (a union gives one error per member)."""
    wanted = []
    for e in errs:
        w = _EXPECTED.get(e["type"], e["msg"].replace("Input should be ", "").lower())
        if w not in wanted:
            wanted.append(w)
    got = errs[0].get("input")
    fix = ""
    if isinstance(got, str) and "a number" in wanted:
        fix = " (remove the quotes)"
    elif isinstance(got, bool) and ("a number" in wanted or "an integer" in wanted):
        fix = " (true/false are not numbers)"
    elif isinstance(got, float) and "an integer" in wanted:
        fix = " (write it without a decimal point)"
    return f"give {' or '.join(wanted)}, not {_what(got)}{fix}"


def _other_law(loc: tuple) -> str:
    """For a ``controller.<kind>.<field>`` unknown to its kind: the kinds that do have it."""
    if len(loc) != 3 or loc[0] != "controller" or not isinstance(loc[2], str):
        return ""
    kinds = [k for k, spec in CONTROLLERS.items() if k != loc[1] and loc[2] in spec.model_fields]
    if not kinds:
        return ""
    named = " or ".join(f'"{k}"' for k in kinds)
    return f"{loc[2]} is a field of kind = {named}: use that kind or remove it"


def _hint(err: ErrorDetails) -> str:
    t = err["type"]
    if t == "extra_forbidden":
        return _other_law(tuple(err["loc"])) or "remove it or check its spelling (unknown keys are rejected)"
    if t == "missing":
        return "add it"
    if t.endswith("_parsing") or t.endswith("_type"):
        return _type_hint([err])
    if t == "union_tag_invalid" or t == "literal_error":
        return err["msg"].replace("Input should be", "use")
    if t == "too_short" or t == "too_long":
        return err["msg"]
    return err["msg"].replace("Value error, ", "")


def validation_problems(e: ValidationError) -> list[str]:
    """One ``"field.path: fix"`` line per field in error, in the file's order.

    A union field gives pydantic one error per member type: they become one line.
    """
    by_loc: dict[str, list[ErrorDetails]] = {}
    for err in e.errors():
        by_loc.setdefault(_loc(err["loc"]), []).append(err)
    # A union member that got further (K_v[1]: not a number) says more than another
    # member's "not a number" at K_v: drop pure type errors at a prefix of a deeper location.
    for loc in [k for k in by_loc if any(o.startswith((k + "[", k + ".")) for o in by_loc)]:
        if all(x["type"].endswith(("_type", "_parsing")) for x in by_loc[loc]):
            del by_loc[loc]
    lines = []
    for loc, errs in by_loc.items():
        types = [x for x in errs if x["type"].endswith("_type") or x["type"].endswith("_parsing")]
        other = [x for x in errs if x not in types]
        # a value error of one union member says more than "not a list" of another
        hint = _hint(other[0]) if other else _type_hint(types)
        # a whole-file rule names its fields itself ("distribution.m_star needs 2 entries")
        lines.append(hint if loc == "(top level)" and other else f"{loc}: {hint}")
    return lines


def _json_default(x):
    return x.isoformat() if hasattr(x, "isoformat") else str(x)


def parse_scenario(text: str, source: str = "scenario") -> Scenario:
    """Validate TOML ``text`` strictly; raises :class:`ScenarioError` listing every problem.

    Numbers are strict: a quoted number or a boolean where a number is expected is
    refused (an integer is accepted for a float). The message has one line per
    field in error (``source: field.path: fix``), at most :data:`MAX_ERRORS`, then
    ``... and N more``. A leading UTF-8 byte-order mark is ignored (with a log warning).
    """
    if text.startswith(BOM):
        log.warning("%s: the file starts with a UTF-8 byte-order mark; it was ignored", source)
        text = text[len(BOM) :]
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{source}: malformed TOML ({e}); fix the syntax at that line") from None
    try:
        # JSON mode: strict numbers accept integers for floats and arrays for tuples
        # (Python-mode strictness would refuse TOML's arrays as tuples).
        return Scenario.model_validate_json(json.dumps(data, default=_json_default), strict=True)
    except ValidationError as e:
        lines = validation_problems(e)
        shown = [f"{source}: {line}" for line in lines[:MAX_ERRORS]]
        if len(lines) > MAX_ERRORS:
            shown.append(f"... and {len(lines) - MAX_ERRORS} more")
        raise ScenarioError(*shown) from None


def load_scenario(name_or_path: str) -> tuple[Scenario, str]:
    """``(scenario, text)`` for a built-in name or a TOML path."""
    text, source = scenario_text(name_or_path)
    scn = parse_scenario(text, source)
    return scn, text.removeprefix(BOM)
