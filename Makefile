# HandHull: `make test` and `make demo` work on a fresh clone (they build .venv first).
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
PYTHON311 ?= $(shell command -v python3.11 2>/dev/null)
STAMP := $(VENV)/.installed

.DEFAULT_GOAL := help
.PHONY: help venv test demo lint format bench clean extension mutants peer-venv bench-peer

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-10s %s\n", $$1, $$2}'

$(PY):
	@if [ -z "$(PYTHON311)" ]; then \
	  echo "error: Python 3.11 not found (bpy 5.0.1 needs exactly 3.11). Install it, e.g. 'apt-get install python3.11 python3.11-venv' or 'pyenv install 3.11', or run 'make PYTHON311=/path/to/python3.11'." >&2; \
	  exit 2; fi
	$(PYTHON311) -m venv $(VENV)

$(STAMP): requirements.txt | $(PY)
	$(PY) -m pip install --disable-pip-version-check -q -r requirements.txt
	@touch $(STAMP)

venv: $(STAMP)  ## create .venv with the pinned packages

test: $(STAMP)  ## install and run the whole test suite
	$(PY) -m pytest

demo: $(STAMP)  ## the main job on built-in data; writes out/demo/
	$(PY) -m addon.demo --out out/demo

lint: $(STAMP)  ## ruff check + format check
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: $(STAMP)  ## ruff format + fixes
	$(VENV)/bin/ruff check --fix .
	$(VENV)/bin/ruff format .

bench: $(STAMP)  ## the benchmark tables (bench accuracy, the long one, runs on its own)
	$(PY) -m engine bench simulate
	$(PY) -m engine bench carve
	$(PY) -m engine bench policy
	$(PY) -m engine table1 --out out/table1
	$(PY) -m engine bench track

extension: $(STAMP)  ## build the per-platform extension zips into dist/ (wheels cached in build/wheels/)
	$(PY) tools/build_extension.py

mutants: $(STAMP)  ## the mutation check: which tests catch a broken fit, tracker, retarget (slow; ARGS=--list)
	$(PY) tools/mutants.py $(ARGS)

# The peer benchmark (issue 12, part 4): MediaPipe Hands lives in its own venv, never in .venv.
PEER_VENV := .venv-peer
PEER_STAMP := $(PEER_VENV)/.installed
PEER_DIR ?= out/bench_peer
PEER_POSES ?= 42

$(PEER_VENV)/bin/python:
	@if [ -z "$(PYTHON311)" ]; then echo "error: Python 3.11 not found (mediapipe 0.10.14 has wheels for it)" >&2; exit 2; fi
	$(PYTHON311) -m venv $(PEER_VENV)

$(PEER_STAMP): bench/peer/requirements.txt | $(PEER_VENV)/bin/python
	$(PEER_VENV)/bin/python -m pip install --disable-pip-version-check -q -r bench/peer/requirements.txt
	@touch $(PEER_STAMP)

peer-venv: $(PEER_STAMP)  ## create .venv-peer with MediaPipe (the peer benchmark only)

bench-peer: $(STAMP) $(PEER_STAMP)  ## HandHull vs MediaPipe+triangulation on shaded renders (held-out seed, PEER_POSES=42: twice the pose mix; about 20 min)
	$(PY) -m engine bench peer --render $(PEER_DIR) --held-out --poses $(PEER_POSES)
	$(PEER_VENV)/bin/python bench/peer/mediapipe_views.py $(PEER_DIR)
	$(PY) -m engine bench peer --score $(PEER_DIR) | tee $(PEER_DIR)/table.txt

clean:  ## remove outputs (keeps .venv)
	rm -rf out .pytest_cache
