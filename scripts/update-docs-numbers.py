#!/usr/bin/env python3
"""Regenerate the docs' measured numbers from a reproduction: after `make reproduce`, run

    .venv/bin/python scripts/update-docs-numbers.py out/reproduce

It stores the numbers in docs/reproduction-numbers.json and rewrites the generated tables of
README.md and docs/*.md (coopmanip.app.docs_numbers); tests/test_docs.py checks them.
"""

import sys
from pathlib import Path

from coopmanip.app.docs_numbers import update_docs

if len(sys.argv) != 2:
    sys.exit("usage: scripts/update-docs-numbers.py DIR  (DIR: a `coopmanip reproduce --out DIR` folder)")
for path in update_docs(Path(sys.argv[1]), Path(__file__).resolve().parents[1]):
    print(path)
