"""The docs match the program: their measured tables are the stored numbers of one reproduction,
those numbers are of the current claims and built-ins, and every file, module and name they
cite exists."""

from __future__ import annotations

import importlib
import json
import re
from pathlib import Path

import pytest

from coopmanip.app.claims import _CLAIM_SCENARIOS
from coopmanip.app.docs_numbers import NUMBERS, TABLES, blocks, render
from coopmanip.app.scenario import builtin_scenarios

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", ROOT / "CONTRIBUTING.md", *sorted((ROOT / "docs").glob("*.md"))]


@pytest.fixture(scope="module")
def numbers() -> dict:
    return json.loads((ROOT / NUMBERS).read_text())


def test_generated_tables_are_the_stored_numbers(numbers):
    """Every generated block, as the generator would write it now: a hand edit of a number, or a
    change of the report's table without regenerating the docs, fails here."""
    seen = set()
    for path in DOCS:
        for kind, body in blocks(path.read_text()):
            assert kind in TABLES, f"{path.name}: unknown generated block {kind!r}"
            assert body == render(kind, numbers), f"{path.name}: the {kind} table is not the stored numbers"
            seen.add(kind)
    assert seen == set(TABLES)  # each table is shown somewhere


def test_the_stored_numbers_are_of_the_current_claims_and_built_ins(numbers):
    """A claim renamed or added, or a built-in added, needs a new reproduction for the docs."""
    assert sorted(c["claim"] for c in numbers["claims"]) == sorted(_CLAIM_SCENARIOS)
    assert list(numbers["metrics"]) == builtin_scenarios()
    assert {c["holds"] for c in numbers["claims"]} <= {True, False, None}


# A repository path in backquotes: `docs/check.md`, `benchmarks/realtime.py`, `sim/friction.py`.
_PATH = re.compile(r"`((?:[\w.-]+/)+[\w.-]*\.(?:py|md|toml|sh|json|hpp|cpp|urdf|yaml))`")
# A repository path outside backquotes: (docs/check.md), benchmarks/layout_search.py.
_BARE = re.compile(r"(?<![\w/.`<-])((?:docs|benchmarks|examples|scripts|src|tests|core)/[\w./-]*\w)")
# Paths the docs give relative to the package or the core's headers.
_BASES = [ROOT, ROOT / "src", ROOT / "src" / "coopmanip", ROOT / "core", ROOT / "core" / "include" / "coopmanip"]
# Run outputs (written by coopmanip into DIR, not files of the repository).
_OUTPUT = re.compile(r"^(DIR|OUT|out|figures|rate-study|[\w-]+-evidence|paper-[\w-]+)/")


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.name)
def test_files_the_docs_cite_exist(path):
    text = path.read_text()
    missing = []
    for ref in sorted(set(_PATH.findall(text)) | set(_BARE.findall(text))):
        if _OUTPUT.match(ref) and not (ROOT / ref).exists():
            continue
        if not any((base / ref).exists() for base in _BASES):
            missing.append(ref)
    assert not missing, f"{path.name} cites files that do not exist: {missing}"
    # nor documents kept outside the repository
    assert not re.search(r"\breading notes\b|\bNOTES\b", text), f"{path.name} cites notes not in the repository"


def _resolves(dotted: str) -> bool:
    parts = dotted.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        try:
            for p in parts[k:]:
                obj = getattr(obj, p)
        except AttributeError:
            return False
        return True
    return False


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.name)
def test_modules_and_names_the_docs_cite_exist(path):
    refs = set(re.findall(r"`(coopmanip(?:\.\w+)+)", path.read_text()))
    missing = sorted(r for r in refs if not _resolves(r))
    assert not missing, f"{path.name} cites modules or names that do not exist: {missing}"
