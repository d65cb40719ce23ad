# `make run` and `make test` each bootstrap .venv on a fresh machine.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test test-slow test-ray lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/usar-swarm run configs/demo.yaml

# Test files run in parallel, one worker a core (up to 4): each integration test's processes
# spend much of their time waiting on one another
test: $(STAMP)
	$(BIN)/pytest -q -n auto --maxprocesses 4 --dist loadfile

# Format, lint, types and the layer rule (base <- world_server, robot_agent <- apps)
# Acceptance runs of many sim minutes each (not in CI)
test-slow: $(STAMP)
	$(BIN)/pytest -q -m slow

# Trials on a local two-node Ray cluster and the RLlib smoke run (the ray extra, in this venv)
test-ray: $(STAMP)
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[ray]'
	$(BIN)/pytest -q -m ray

lint: $(STAMP)
	$(BIN)/ruff format --check .
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/lint-imports

bench: $(STAMP)
	$(BIN)/usar-swarm bench

clean:
	rm -rf $(VENV) runs .pytest_cache
