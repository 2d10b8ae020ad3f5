# G2P rig — one entry point for setup, tests, the demo and benchmarks.
# Every target that needs Python first installs what it needs into .venv (tools/setup_env.py:
# uv when it can be had, pip otherwise; a stamp makes it a no-op once done). Exact pins live
# in constraints.txt; pyproject.toml keeps only ranges.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
SETUP  := $(PYTHON) tools/setup_env.py $(VENV)
# The tests run in TEST_WORKERS pytest-xdist processes (2: the cores of the development VM and
# CI; TEST_WORKERS=auto takes one per core). `make test` hands them one test at a time
# (--dist loadgroup), except the files marked xdist_group (an expensive module fixture), which
# go whole to one worker; `make test-fast` hands out whole files (--dist loadfile), which was
# quickest for its many short tests.
TEST_WORKERS ?= 2
PYTEST := $(BIN)/python -m pytest -n $(TEST_WORKERS)

.DEFAULT_GOAL := help
.PHONY: help setup setup-demo system-packages test test-fast demo bench lint deploy deploy-keys restart undeploy wheelhouse clean

help: ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-15s %s\n", $$1, $$2}'

setup: ## create .venv and install everything (host, pi, sim, cluster, test and lint tools)
	@$(SETUP) dev

setup-demo: ## create .venv with only what the demo needs (host, sim)
	@$(SETUP) host,sim

system-packages: ## the Debian packages the tests need (sshd, rsync, sudo, systemd-analyze; EGL for MuJoCo; chromium)
	@sh deploy/system-packages.sh

test: setup system-packages ## the full suite, end-to-end tests included (about 12 min on 2 cores)
	$(PYTEST) --dist loadgroup -q

test-fast: setup ## the quick loop: all but the slow tests, stops at the first failure (~40 s, 2 idle cores)
	$(PYTEST) --dist loadfile -q -m "not slow" -x

demo: setup-demo ## simulated daemon + a full G2P treadmill session
	$(BIN)/g2p demo

bench: setup ## run every benchmark, print a table, write bench/results.json
	$(BIN)/python -m bench

lint: setup ## ruff + mypy
	$(BIN)/ruff check protocol pi_controller sim_bridge host_learner tests bench deploy tools
	$(BIN)/mypy

# make deploy PI=user@host [PI_PORT=22] [CONFIG=rig.toml] [PREFIX=/opt/g2p] [FORCE_CONFIG=1]
#             [WHEELHOUSE=DIR] [KEYS=DIR] [JSON=1]      (docs/deploy.md)
PI_PORT ?= 22
CONFIG  ?= deploy/rig.example.toml
PREFIX  ?= /opt/g2p
WHEEL_PLATFORM ?= manylinux_2_28_aarch64
DEPLOY_ARGS = --pi "$(PI)" --port $(PI_PORT) --prefix "$(PREFIX)" $(if $(KEYS),--keys "$(KEYS)") \
	$(if $(filter 1,$(JSON)),--json)

deploy: setup ## install or update the daemon on a Pi: PI=user@host (docs/deploy.md)
	@$(BIN)/python deploy/deploy.py install $(DEPLOY_ARGS) --config "$(CONFIG)" \
		$(if $(filter 1,$(FORCE_CONFIG)),--force-config) $(if $(WHEELHOUSE),--wheelhouse "$(WHEELHOUSE)")

deploy-keys: setup ## authorise this laptop on a deployed Pi: PI=user@host
	@$(BIN)/python deploy/deploy.py keys $(DEPLOY_ARGS)

restart: setup ## restart the daemon on PI=user@host, so it loads a config calibrate/bringup wrote
	@$(BIN)/python deploy/deploy.py restart $(DEPLOY_ARGS)

undeploy: setup ## stop and remove the service on PI=user@host (PURGE=1: journal, keys, config too)
	@$(BIN)/python deploy/deploy.py remove $(DEPLOY_ARGS) $(if $(filter 1,$(PURGE)),--purge)

wheelhouse: setup ## the Pi's wheels for an offline deploy: WHEELHOUSE=DIR [WHEEL_PLATFORM=]
	@$(BIN)/python deploy/deploy.py wheelhouse "$(WHEELHOUSE)" --platform "$(WHEEL_PLATFORM)"

clean: ## remove the virtual environment and caches
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
