"""Scenario files: the TOML schema of a whole experiment (pydantic, unknown keys rejected) and loading.

Every field is documented in docs/scenarios.md. ``load_scenario(name_or_path)``
returns a :class:`Scenario`; any problem is a :class:`ScenarioError` whose
message is one line naming the field and the fix.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

from pydantic import Field, ValidationError, model_validator

from .controllers import CONTROLLERS, ControllerSpec
from .specs import (
    TRAJECTORY_KINDS,
    ArmSpec,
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

__all__ = [
    "ScenarioError",
    "Scenario",
    "PoseSpec",
    "load_scenario",
    "parse_scenario",
    "builtin_scenarios",
    "scenario_text",
]


class Scenario(_Spec):
    """A whole experiment: arms, object, distribution, trajectory, controller, simulation, outputs."""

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


def scenario_text(name_or_path: str) -> tuple[str, str]:
    """``(text, source)`` of a built-in scenario name or a TOML path."""
    if name_or_path in builtin_scenarios():
        return (resources.files(_BUILTIN) / f"{name_or_path}.toml").read_text(), f"built-in {name_or_path}"
    p = Path(name_or_path)
    if not p.is_file():
        raise ScenarioError(
            f"scenario {name_or_path!r}: neither a built-in name ({', '.join(builtin_scenarios())}) "
            "nor an existing TOML file; check the spelling or the path"
        )
    try:
        return p.read_text(), str(p)
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(
            f"scenario {name_or_path!r}: cannot read it ({e}); fix the file's permissions or encoding"
        ) from None


# Discriminated-union tags that pydantic puts into error locations.
_TAGS = frozenset(TRAJECTORY_KINDS) | frozenset(CONTROLLERS)


def _loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in _TAGS or "[" in str(part):
            continue  # discriminated-union tags and type annotations add noise
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


def _hint(err: ErrorDetails) -> str:
    t = err["type"]
    if t == "extra_forbidden":
        return "remove it or check its spelling (unknown keys are rejected)"
    if t == "missing":
        return "add it"
    if t.endswith("_parsing") or t.endswith("_type") or t == "tuple_type":
        return f"give a value of the right type ({err['msg'].lower()})"
    if t == "union_tag_invalid" or t == "literal_error":
        return err["msg"].replace("Input should be", "use")
    if t == "too_short" or t == "too_long":
        return err["msg"]
    return err["msg"].replace("Value error, ", "")


def parse_scenario(text: str, source: str = "scenario") -> Scenario:
    """Validate TOML ``text``; raises :class:`ScenarioError` with one line."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{source}: malformed TOML ({e}); fix the syntax at that line") from None
    try:
        return Scenario.model_validate(data)
    except ValidationError as e:
        err = e.errors()[0]
        more = f" (and {e.error_count() - 1} more problems)" if e.error_count() > 1 else ""
        raise ScenarioError(f"{source}: {_loc(err['loc'])}: {_hint(err)}{more}") from None


def load_scenario(name_or_path: str) -> tuple[Scenario, str]:
    """``(scenario, text)`` for a built-in name or a TOML path."""
    text, source = scenario_text(name_or_path)
    return parse_scenario(text, source), text
