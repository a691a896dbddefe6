# HandHull: `make test` and `make demo` work on a fresh clone (they build .venv first).
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
PYTHON311 ?= $(shell command -v python3.11 2>/dev/null)
STAMP := $(VENV)/.installed
# The other Blenders the add-on is tested on (README "Blender versions"), each in its own venv
# .venv-bpy<version> with requirements.txt's pins but bpy; .venv has bpy 5.0.1.
BPY_OTHER := 4.2.23 4.5.17
# The LTS whose add-on tests `make test` (CI) runs besides the whole suite on 5.0.1 (all but the
# Cycles photoreal run, which make test-blender runs on every version).
BPY_CI := 4.2.23

.DEFAULT_GOAL := help
.PHONY: help venv test test-blender demo lint format bench clean extension mutants peer-venv bench-peer

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-13s %s\n", $$1, $$2}'

$(PY):
	@if [ -z "$(PYTHON311)" ]; then \
	  echo "error: Python 3.11 not found (bpy 5.0.1 needs exactly 3.11). Install it, e.g. 'apt-get install python3.11 python3.11-venv' or 'pyenv install 3.11', or run 'make PYTHON311=/path/to/python3.11'." >&2; \
	  exit 2; fi
	$(PYTHON311) -m venv $(VENV)

$(STAMP): requirements.txt pyproject.toml | $(PY)
	$(PY) -m pip install --disable-pip-version-check -q -r requirements.txt
	$(PY) -m pip install --disable-pip-version-check -q --no-deps -e .
	@touch $(STAMP)

.venv-bpy%/.installed: requirements.txt
	@if [ -z "$(PYTHON311)" ]; then echo "error: Python 3.11 not found (bpy $* needs 3.11); run 'make PYTHON311=/path/to/python3.11'." >&2; exit 2; fi
	test -x .venv-bpy$*/bin/python || $(PYTHON311) -m venv .venv-bpy$*
	sed 's/^bpy==.*/bpy==$*/' requirements.txt > .venv-bpy$*/requirements.txt
	.venv-bpy$*/bin/python -m pip install --disable-pip-version-check -q -r .venv-bpy$*/requirements.txt
	@touch $@

venv: $(STAMP)  ## create .venv with the pinned packages (and the `handhull` command)

# make test on 2 cores (README "Blender versions"): the two venvs install side by side; the
# kernels compile once (python -m engine warmup fills numba's cache, which each pytest worker would
# otherwise fill again while collecting, both writing the same index files); each pytest runs on
# TEST_WORKERS workers (pytest-xdist), a test file on one worker, so a module's fixtures run once.
TEST_WORKERS ?= 2
XDIST := -n $(TEST_WORKERS) --dist loadfile

test:  ## install and run the whole test suite (bpy 5.0.1), then the add-on tests on bpy 4.2 LTS
	@$(MAKE) --no-print-directory -j2 $(STAMP) .venv-bpy$(BPY_CI)/.installed
	$(PY) -m engine warmup
	$(PY) -m pytest $(XDIST) --durations=25
	$(PY) tools/test_blender.py .venv-bpy$(BPY_CI) -- $(XDIST) --ignore=tests/addon/test_photoreal.py

test-blender: $(STAMP) $(BPY_OTHER:%=.venv-bpy%/.installed)  ## the add-on tests, installed zip included, on bpy 4.2 LTS, 4.5 LTS and 5.0
	$(PY) tools/test_blender.py $(BPY_OTHER:%=.venv-bpy%) $(VENV)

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
clean:  ## remove outputs (keeps the venvs)
	rm -rf out .pytest_cache
