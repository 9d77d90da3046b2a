# Two entry points for a fresh machine: `make demo` (the paper experiment) and `make test`.
# Both create .venv on first use. DDS stays on loopback for everything started from here.
SHELL := /bin/bash
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 42
export MPLBACKEND := Agg
OUT ?= results
# The suite waits on DDS discovery and exit flushes more than it computes: two workers
# (pytest-xdist, each on its own DDS domains) cut its wall time on two cores (three were slower:
# the lockstep runs compute). The tests that time a 1 kHz loop against the wall clock (marker
# `realtime`) then run alone.
TEST_WORKERS ?= 2

.PHONY: demo test venv clean

$(STAMP): setup.py setup.cfg package.xml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[ros,test]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/tsmc experiment --out $(OUT)

test: $(STAMP)
	$(PY) -m pytest -q -n $(TEST_WORKERS) --durations=30 -m 'not realtime' test
	$(PY) -m pytest -q -m realtime test

clean:
	rm -rf $(VENV) build install log results
