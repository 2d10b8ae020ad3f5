# G2P rig — one entry point for setup, tests, the demo and benchmarks.
# Every target that needs Python runs `setup` first (a stamp file makes it a no-op once done).

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
PIP    := $(BIN)/python -m pip
# Exact pins live in constraints.txt; pyproject.toml keeps only ranges.
INSTALL := $(PIP) install --quiet -c constraints.txt

.DEFAULT_GOAL := help
.PHONY: help setup test test-fast demo bench lint deploy clean

help: ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-10s %s\n", $$1, $$2}'

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip
	$(INSTALL) -e '.[dev]'
	touch $@

setup: $(STAMP) ## create .venv and install everything (host, pi, sim, dev)

test: setup ## the full suite, end-to-end tests included
	$(BIN)/python -m pytest -q

test-fast: setup ## the quick loop: everything but the slow end-to-end tests
	$(BIN)/python -m pytest -q -m "not slow" -x

demo: setup ## simulated daemon + a full G2P treadmill session
	$(BIN)/g2p demo

bench: setup ## run every benchmark, print a table, write bench/results.json
	$(BIN)/python -m bench

lint: setup ## ruff + mypy
	$(BIN)/ruff check protocol pi_controller sim_bridge host_learner tests bench
	$(BIN)/mypy

deploy: ## install the daemon on a Pi (see docs/deploy.md)
	@echo "make deploy: not available yet — the deploy issue has not landed (see README)." >&2; exit 1

clean: ## remove the virtual environment and caches
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
