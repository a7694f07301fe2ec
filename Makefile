# Two commands a newcomer needs (see README):
#   make run    set up .venv and run the main job
#   make test   set up .venv and .venv-rllib and run the test suite in both
PYTHON ?= python3.11
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# a second environment at the other end of the supported Gymnasium range (1.2.2, which ray[rllib] 2.60 pins), with
# Ray/RLlib: the suite runs in both (docs/integrations.md)
VENV_RLLIB  ?= .venv-rllib
STAMP_RLLIB := $(VENV_RLLIB)/.installed

.PHONY: setup setup-rllib run test bench lint clean clean-cache

setup: $(STAMP)

setup-rllib: $(STAMP_RLLIB)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip
	# torch first and pinned: 2.13.0 is a local CPU build here; any other version pulls GBs of CUDA.
	$(PY) -m pip install torch==2.13.0
	$(PY) -m pip install -e ".[dev,integrations]"
	touch $(STAMP)

$(STAMP_RLLIB): pyproject.toml
	$(PYTHON) -m venv $(VENV_RLLIB)
	$(VENV_RLLIB)/bin/python -m pip install --upgrade pip
	$(VENV_RLLIB)/bin/python -m pip install torch==2.13.0
	$(VENV_RLLIB)/bin/python -m pip install -e ".[dev,integrations,rllib]"
	touch $(STAMP_RLLIB)

run: $(STAMP)
	$(PY) -m baselines.main

test: $(STAMP) $(STAMP_RLLIB)
	@echo "== the suite with gymnasium $$($(PY) -c 'import gymnasium; print(gymnasium.__version__)')"
	$(PY) -m pytest -q
	@echo "== the suite with gymnasium $$($(VENV_RLLIB)/bin/python -c 'import gymnasium; print(gymnasium.__version__)') and ray[rllib]"
	$(VENV_RLLIB)/bin/python -m pytest -q

bench: $(STAMP)
	$(PY) -m baselines.bench_speed

lint: $(STAMP)
	$(VENV)/bin/ruff check swarm_env agents baselines tests

clean-cache:
	find swarm_env agents baselines tests \( -name '*.nbi' -o -name '*.nbc' \) -delete

clean: clean-cache
	rm -rf $(VENV) $(VENV_RLLIB) results
