# Two commands a newcomer needs (see README):
#   make run    set up .venv and run the main job
#   make test   set up .venv and run the test suite
PYTHON ?= python3.11
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup run test bench lint clean clean-cache

setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip
	# torch first and pinned: 2.13.0 is a local CPU build here; any other version pulls GBs of CUDA.
	$(PY) -m pip install torch==2.13.0
	$(PY) -m pip install -e ".[dev]"
	touch $(STAMP)

run: $(STAMP)
	$(PY) -m baselines.main

test: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) -m baselines.bench_speed

lint: $(STAMP)
	$(VENV)/bin/ruff check swarm_env agents baselines tests

clean-cache:
	find swarm_env agents baselines tests \( -name '*.nbi' -o -name '*.nbc' \) -delete

clean: clean-cache
	rm -rf $(VENV) results
