# Two entry points for a fresh clone: `make reproduce` (the main job: the whole
# paper into out/reproduce/) and `make test`.
# Each creates the virtual environment .venv when it is missing or stale.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: reproduce demo test system-deps clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

OUT ?= out/reproduce

reproduce: $(STAMP)
	$(VENV)/bin/coopmanip reproduce --out $(OUT)

demo: $(STAMP)
	$(VENV)/bin/coopmanip demo

# System packages the tests need (headless Chromium for the report test); needs root.
system-deps:
	bash scripts/install-system-deps.sh

test: system-deps $(STAMP)
	$(PY) -m pytest -q

clean:
	rm -rf $(VENV) build src/*.egg-info
