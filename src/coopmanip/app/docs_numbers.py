"""The docs' measured numbers, generated from a reproduction's own outputs.

``scripts/update-docs-numbers.py DIR`` (:func:`update_docs`) reads what ``coopmanip reproduce --out DIR``
wrote (``claims.json``, ``<scenario>/metrics.json``, ``rate-study/rate_study.json``),
stores the numbers the docs show in ``docs/reproduction-numbers.json`` and rewrites every
generated block of README.md and docs/*.md from it. A block is the text between

    <!-- generated: KIND (scripts/update-docs-numbers.py DIR; do not edit) -->
    <!-- end generated -->

with ``KIND`` one of :data:`TABLES`: ``scenarios`` (the report's metrics table, without
wall times), ``claims`` (claim, verdict, our number, why a claim does not hold) and ``rate-study`` (the report's
control-rate table). The tables are the report's own rows (:func:`~coopmanip.app.reproduce.metrics_row`,
:meth:`~coopmanip.app.rate_study.RateStudy.table`), so the docs say what ``report.html`` says;
``tests/test_docs.py`` holds each block to the stored numbers.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from ..viz.report import verdict
from .rate_study import RateStudy
from .reproduce import metrics_row
from .scenario import builtin_scenarios

__all__ = ["TABLES", "NUMBERS", "blocks", "numbers_of", "render", "update_text", "update_docs"]

#: Where the numbers are stored, relative to the repository root.
NUMBERS = Path("docs") / "reproduction-numbers.json"
#: The metrics.json keys the scenario table reads (kept in the stored numbers).
_METRIC_KEYS = (
    "controller",
    "control",
    "status",
    "sim_time_s",
    "max_position_error_m",
    "steady_position_error_m",
    "max_orientation_error_rad",
    "funnel_ratio_max",
    "velocity_funnel_ratio_max",
    "torque_ratio_max",
    "torque_ratio_urdf_max",
)
_BLOCK = re.compile(
    r"(<!-- generated: (?P<kind>[a-z-]+) \(scripts/update-docs-numbers\.py DIR; do not edit\) -->\n)"
    r"(?P<body>.*?)"
    r"(<!-- end generated -->)",
    re.S,
)


def numbers_of(out: Path) -> dict:
    """The numbers the docs show, from a reproduction folder ``out``."""
    metrics = {}
    for name in builtin_scenarios():
        m = json.loads((out / name / "metrics.json").read_text())
        metrics[name] = {k: m.get(k) for k in _METRIC_KEYS}
    claims = [
        {k: c[k] for k in ("claim", "holds", "measured", "note")} for c in json.loads((out / "claims.json").read_text())
    ]
    study = json.loads((out / "rate-study" / "rate_study.json").read_text())
    return {"metrics": metrics, "claims": claims, "rate_study": study}


def _markdown(rows: Sequence[Mapping[str, object]]) -> str:
    head = list(rows[0])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(str(r[k]).replace("|", "\\|") for k in head) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def _scenarios(n: dict) -> str:
    return _markdown([metrics_row(name, m) for name, m in n["metrics"].items()])


def _claims(n: dict) -> str:
    """Claim, verdict, our number, and for a claim that does not hold its reason (the note)."""
    rows = [
        {
            "claim": c["claim"],
            "verdict": verdict(c["holds"])[0],
            "measured": c["measured"],
            "why not": c["note"] if c["holds"] is False else "",
        }
        for c in n["claims"]
    ]
    return _markdown(rows)


def _rate_study(n: dict) -> str:
    return _markdown(RateStudy.from_dict(n["rate_study"]).table())


#: Block kind -> its table from the stored numbers.
TABLES: dict[str, Callable[[dict], str]] = {"scenarios": _scenarios, "claims": _claims, "rate-study": _rate_study}


def render(kind: str, numbers: dict) -> str:
    """The markdown of one block ``kind`` (:data:`TABLES`) from the stored numbers."""
    return TABLES[kind](numbers)


def update_text(text: str, numbers: dict) -> str:
    """``text`` with every generated block rewritten from ``numbers``."""
    return _BLOCK.sub(lambda m: m.group(1) + render(m.group("kind"), numbers) + m.group(4), text)


def blocks(text: str) -> list[tuple[str, str]]:
    """``(kind, body)`` of every generated block in ``text``."""
    return [(m.group("kind"), m.group("body")) for m in _BLOCK.finditer(text)]


def update_docs(out: Path, root: Path) -> list[Path]:
    """Store ``out``'s numbers under ``root`` (:data:`NUMBERS`) and rewrite the generated blocks of
    ``root``'s README.md and docs/*.md; returns the files changed."""
    numbers = numbers_of(out)
    (root / NUMBERS).write_text(json.dumps(numbers, indent=1) + "\n")
    changed = [root / NUMBERS]
    for path in [root / "README.md", *sorted((root / "docs").glob("*.md"))]:
        text = path.read_text()
        new = update_text(text, numbers)
        if new != text:
            path.write_text(new)
            changed.append(path)
    return changed
