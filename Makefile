# Two commands on a fresh machine: `make run` (the workstation) and `make test` (the whole suite).
# Each installs what it needs: Debian's EGL libraries (and chromium for tests), then a venv in .venv.

VENV ?= .venv
PYTHON ?= python3
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
export MUJOCO_GL ?= egl

.PHONY: run test bench lint system-deps system-deps-browser clean

run: system-deps $(STAMP)
	$(VENV)/bin/fts-workstation $(ARGS)

test: system-deps-browser $(STAMP)
	$(PY) -m pytest $(PYTEST_ARGS)

bench: system-deps $(STAMP)
	$(PY) bench/sim_rtf.py
	$(PY) bench/telemetry_latency.py
	$(PY) bench/cameras.py
	$(PY) bench/ik.py
	$(PY) bench/fanout.py
	$(PY) bench/delay_tracking.py
	$(PY) bench/robustness.py
	$(PY) bench/shaping.py
	$(PY) bench/clearance.py
	$(PY) bench/region_clearance.py
	$(PY) bench/force.py
	$(PY) bench/recording.py

lint: $(STAMP)
	$(VENV)/bin/ruff check .

system-deps:
	@bash .ci/system-deps.sh

system-deps-browser:
	@bash .ci/system-deps.sh --browser

# The editable install maps the top-level packages once: a new package (its __init__.py) must reinstall.
$(STAMP): pyproject.toml $(wildcard */__init__.py)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

clean:
	rm -rf $(VENV) build *.egg-info artifacts
