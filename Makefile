# Two entry points for a fresh clone: `make reproduce` (the main job: the whole
# paper into out/reproduce/) and `make test`.
# Each creates the virtual environment .venv when it is missing or stale and builds
# the compiled core (core/) into it when its sources changed.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: reproduce demo test system-deps system-deps-test clean core ros2

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

OUT ?= out/reproduce

# A second `make reproduce` refreshes what the first wrote: --overwrite is given when OUT holds
# coopmanip's manifest (.coopmanip-manifest.json; only the files it lists are replaced or
# removed, your own files in OUT are kept) or does not exist yet (then it also clears the
# staging folder a killed run left). A folder of yours without a manifest is refused unless
# OVERWRITE=1. The parent folder is created first, so that the lock and the staging folder go
# into it (out/, ignored by git) and not into the repository root.
REFRESH = $(if $(or $(filter 1 yes true,$(OVERWRITE)),$(wildcard $(OUT)/.coopmanip-manifest.json),$(if $(wildcard $(OUT)),,new)),--overwrite)

# Without a working compiler the reproduction still runs, on the Python implementation
# (the run says so in one warning line); so a tool-chain that cannot be installed does not stop it.
reproduce: $(STAMP)
	-bash scripts/install-system-deps.sh main
	-$(MAKE) --no-print-directory core
	mkdir -p $(dir $(abspath $(OUT)))
	$(VENV)/bin/coopmanip reproduce --out $(OUT) $(REFRESH) || { rc=$$?; \
		[ $$rc -ne 2 ] || echo "make: to write into $(OUT) anyway give OVERWRITE=1, or choose another folder with OUT=DIR" >&2; \
		exit $$rc; }

demo: $(STAMP)
	$(VENV)/bin/coopmanip demo

# Optional compiled core (core/, Python module coopmanip_core): built and linked against
# the venv's own `pin`, hence no build isolation; an unchanged tree reinstalls in seconds
# (persistent core/build/). The ranges are the versions it was built and tested with;
# keep them in step with [build-system] requires in core/pyproject.toml.
CORE_BUILD_REQS := 'scikit-build-core>=1.2,<1.3' 'nanobind>=3.1,<3.2' 'cmeel-eigen>=3.4.1,<3.5' 'cmeel-urdfdom-headers>=3.0,<3.1'

CORE_STAMP := $(VENV)/.core-installed
CORE_SOURCES := $(shell find core -type f -not -path 'core/build/*' 2>/dev/null)

$(CORE_STAMP): $(STAMP) $(CORE_SOURCES)
	$(VENV)/bin/pip install -q $(CORE_BUILD_REQS)
	/usr/bin/time -f "core build: %e s wall, %M kB peak (largest process)" \
		$(VENV)/bin/pip install -q --no-build-isolation ./core
	touch $(CORE_STAMP)

core: $(CORE_STAMP)

# System packages (scripts/install-system-deps.sh; installs only what is missing, needs root for
# that). The main job's: the compiler tool-chain for core/. The tests' add headless Chromium
# (report and 3-D view tests) and Mesa EGL (offscreen MuJoCo rendering tests).
system-deps:
	bash scripts/install-system-deps.sh main

system-deps-test:
	bash scripts/install-system-deps.sh test

# The tests also need the ROS 2 extra (rclpy and its messages from PyPI, ~260 MB: the ros2
# verbs' tests run in CI); `make reproduce` does not install it.
ROS2_STAMP := $(VENV)/.ros2-installed

$(ROS2_STAMP): $(STAMP)
	$(PY) -m pip install -q -e '.[test,ros2]'
	touch $(ROS2_STAMP)

ros2: $(ROS2_STAMP)

test: system-deps-test $(STAMP) $(CORE_STAMP) $(ROS2_STAMP)
	$(PY) -m pytest -q -n 2 --durations=15

clean:
	rm -rf $(VENV) build core/build src/*.egg-info
