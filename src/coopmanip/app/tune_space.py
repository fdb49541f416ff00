"""The search space of ``coopmanip tune``: which numbers of a scenario file are searched, and the
tuned file written back.

A gain is a dotted path in the scenario file (as in sweep files; a ``*`` segment is every entry
of a list, e.g. ``controller.funnels_s.*.decay``), searched log-uniformly either as a factor on
the scenario's value (a vector gain such as ``K_v`` as one factor on every entry) or, for a
scalar, between absolute bounds. The tuned file is the scenario's own text with the values
set (tomlkit keeps its comments and layout).
"""

from __future__ import annotations

import logging
import math
import tomllib
from dataclasses import dataclass
from typing import Any

from ..control.laws import LAWS
from ..errors import InputError

__all__ = ["DEFAULT_GAINS", "FACTOR_RANGE", "Gain", "default_gains", "parse_gain", "short", "tuned_text"]

log = logging.getLogger(__name__)


#: The gains searched when none are named, by controller kind (dotted paths in the scenario file):
#: each law's declared ``tune`` gains (:meth:`coopmanip.control.schema.LawSchema.tuned_paths`).
DEFAULT_GAINS: dict[str, tuple[str, ...]] = {
    kind: law.schema.tuned_paths() for kind, law in LAWS.items() if law.schema.tuned_paths()
}
#: The default factor range on a gain's scenario value.
FACTOR_RANGE = (0.1, 10.0)


@dataclass(frozen=True)
class Gain:
    """One searched gain. ``path`` as given (may hold ``*``); ``targets``: the concrete dotted
    paths it sets, with ``bases`` their scenario values (a float or a list of floats);
    ``factor``: the searched number multiplies the bases (else it is the value itself, scalar
    targets only), log-uniform in ``[low, high]``."""

    path: str
    targets: tuple[str, ...]
    bases: tuple[Any, ...]
    low: float
    high: float
    factor: bool

    @property
    def baseline(self) -> float:
        """The searched number that reproduces the scenario (1 for a factor)."""
        return 1.0 if self.factor else float(self.bases[0])

    def values(self, x: float) -> dict[str, Any]:
        """The scenario values (target path -> value) for the searched number ``x``."""
        if not self.factor:
            return {t: float(x) for t in self.targets}
        return {
            t: ([float(b) * x for b in base] if isinstance(base, list) else float(base) * x)
            for t, base in zip(self.targets, self.bases)
        }


def _get(data: Any, path: str) -> Any:
    node = data
    for key in path.split("."):
        if isinstance(node, list) and key.isdigit() and int(key) < len(node):
            node = node[int(key)]
        elif isinstance(node, dict) and key in node:
            node = node[key]
        else:
            raise KeyError(key)
    return node


def _expand(data: dict, path: str) -> list[str]:
    """Concrete paths of ``path`` in ``data``: a ``*`` segment is every entry of a list (a table
    there is taken as itself, so ``funnels_s.*.decay`` also fits ``funnels_s = {...}``)."""
    paths = [""]
    for key in path.split("."):
        nxt = []
        for p in paths:
            if key != "*":
                nxt.append(f"{p}.{key}" if p else key)
                continue
            try:
                node = _get(data, p) if p else data
            except KeyError:
                nxt.append(p)
                continue
            nxt += [f"{p}.{i}" for i in range(len(node))] if isinstance(node, list) else [p]
        paths = nxt
    return paths


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def parse_gain(text: str, scenario: dict, factor_range: tuple[float, float] = FACTOR_RANGE) -> Gain:
    """A gain from ``PATH`` (a factor in ``factor_range``), ``PATH=xLO:HI`` (a factor in
    ``[LO, HI]``) or ``PATH=LO:HI`` (absolute bounds, scalar gains). ``scenario``: the validated
    scenario as JSON data (``Scenario.model_dump(mode="json")``), which gives the values and
    defaults. InputError naming the gain on a path that is not a positive number or list of them."""
    path, _, bounds = text.partition("=")
    path = path.strip()
    factor, (lo, hi) = True, factor_range
    if bounds:
        factor = bounds.startswith("x")
        try:
            lo, hi = (float(b) for b in bounds.removeprefix("x").split(":"))
        except ValueError:
            raise InputError(
                f"--gain {text}: bounds must be LO:HI (absolute) or xLO:HI (a factor), e.g. {path}=x0.5:2"
            ) from None
    if not 0 < lo < hi or not math.isfinite(hi):
        raise InputError(f"--gain {text}: the bounds need 0 < LO < HI (the search is log-uniform)")
    targets = _expand(scenario, path)
    bases = []
    for t in targets:
        try:
            base = _get(scenario, t)
        except KeyError:
            raise InputError(
                f"--gain {path}: the scenario has no {t!r}; name a controller gain such as controller.g_v"
            ) from None
        ok = (_is_number(base) and base > 0) or (
            isinstance(base, list) and base and all(_is_number(b) and b > 0 for b in base)
        )
        if not ok:
            raise InputError(f"--gain {path}: {t} is {base!r}; only positive numbers (or lists of them) can be tuned")
        bases.append(base)
    if not factor and (len(targets) > 1 or isinstance(bases[0], list)):
        raise InputError(
            f"--gain {text}: {path} is a list; tune it as one factor ({path}=x{lo:g}:{hi:g} or just {path})"
        )
    if not factor and not lo <= float(bases[0]) <= hi:
        log.warning(
            "--gain %s: the scenario's value %g lies outside the bounds; the baseline trial uses it anyway",
            text,
            bases[0],
        )
    return Gain(path, tuple(targets), tuple(bases), float(lo), float(hi), factor)


def default_gains(scenario: dict, factor_range: tuple[float, float] = FACTOR_RANGE) -> list[Gain]:
    """The :data:`DEFAULT_GAINS` of the scenario's controller kind, each a factor."""
    kind = scenario["controller"]["kind"]
    if kind == "custom":
        raise InputError(
            'controller.kind = "custom": a user\'s law declares no gains to tune by default; name them with '
            "--gain controller.params.NAME"
        )
    if kind not in DEFAULT_GAINS:
        raise InputError(f"controller.kind = {kind!r} has no gains to tune; name them with --gain PATH")
    # A funnel is one table or one per pose component: the declared "*" covers both.
    return [parse_gain(p, scenario, factor_range) for p in DEFAULT_GAINS[kind]]


def tuned_text(base_text: str, values: dict[str, Any], name: str, note: str) -> str:
    """The scenario file with ``values`` set (path -> value), renamed ``name``, its description
    saying so (its own words may quote the old gains) and ``note`` added to its ``deviations``,
    keeping the file's comments and layout (tomlkit)."""
    import tomlkit

    doc = tomlkit.parse(base_text)
    for path, v in values.items():
        keys = path.split(".")
        node: Any = doc
        for key in keys[:-1]:
            node = node[int(key)] if isinstance(node, list) else node.setdefault(key, tomlkit.table())
        last = keys[-1]
        if isinstance(node, list):
            node[int(last)] = v
        else:
            node[last] = v
    doc["name"] = name
    tuned = ", ".join(f"{p.removeprefix('controller.')} = {short(v)}" for p, v in values.items())
    doc["description"] = f"{doc.get('description', '')} Tuned by coopmanip tune: {tuned} (the last deviation).".lstrip()
    devs = doc.get("deviations")
    if devs is None:
        doc["deviations"] = tomlkit.array()
        devs = doc["deviations"]
    devs.append(note)
    devs.multiline(True)
    text = tomlkit.dumps(doc)
    tomllib.loads(text)  # tomlkit wrote valid TOML (a bug here is ours, not the user's)
    return text


def short(v: Any) -> str:
    """A gain value for people (4 significant digits; the tuned file keeps every digit)."""
    return "[" + ", ".join(f"{x:.4g}" for x in v) + "]" if isinstance(v, list) else f"{v:.4g}"
