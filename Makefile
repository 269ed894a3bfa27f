# pickpoint: `make run` starts the cell, `make test` checks it.
# Each target sets up what it needs (virtual environment, pinned install) when it is
# missing or out of date, and skips it when it is current. The set-up here is a developer's:
# the runtime, the simulated cell (`sim`) and the dev tools, from requirements-dev.lock. A real
# cell installs requirements.lock instead (README, "Real cell").

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.pickpoint-installed
UV_VERSION := 0.13.14

.PHONY: run test test-slow test-lowest lint format install lock train-install clean data table

SCENARIO ?= default
DATA ?= data/$(SCENARIO)

$(STAMP): pyproject.toml requirements-dev.lock scripts/system-deps.sh
	@bash scripts/system-deps.sh
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	@$(BIN)/python -c 'import sys; assert sys.version_info[:2] == (3, 11), "pickpoint needs Python 3.11, got %s" % sys.version.split()[0]'
	$(BIN)/python -m pip install --quiet --disable-pip-version-check uv==$(UV_VERSION)
	$(BIN)/uv pip install --quiet --python $(BIN)/python -r requirements-dev.lock
	$(BIN)/uv pip install --quiet --python $(BIN)/python --no-deps -e .
	$(BIN)/python -m localisation.jit
	@touch $@

install: $(STAMP)

run: $(STAMP)
	$(BIN)/pickpoint serve

# deptry twice: the code's imports against the runtime and its extras (pyproject's [tool.deptry]),
# then the tests' imports, each of them declared somewhere (the dev extra, mostly).
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/deptry .
	$(BIN)/deptry tests --exclude '^$$' --ignore DEP002,DEP004 --known-first-party tests \
		--known-first-party app --known-first-party robot --known-first-party localisation \
		--per-rule-ignores DEP001=pickpoint_client  # the client a test generates
	MUJOCO_GL=egl $(BIN)/python -m pytest -q -m "not slow" --durations=25

# The long runs that break the cell on purpose (schemathesis with hundreds of examples per
# operation, ...): CI runs them after `make test`.
test-slow: $(STAMP)
	MUJOCO_GL=egl $(BIN)/python -m pytest -q -m slow --durations=15

# The lower bounds of pyproject.toml: the lowest versions that resolve, in a venv of their own,
# through the tests that need no rig (scripts/lowest-bounds.sh; CI runs it last).
test-lowest: $(STAMP)
	bash scripts/lowest-bounds.sh

# The paper's experiment: collect 48 fruit poses on the simulated cell, then Table I.
data: $(STAMP)
	MUJOCO_GL=egl $(BIN)/pickpoint collect --scenario $(SCENARIO) --poses 48 --out $(DATA)

table: $(STAMP)
	$(BIN)/pickpoint evaluate --data $(DATA) --json results/$(SCENARIO).json \
		--report results/$(SCENARIO).md

lint: $(STAMP)
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

# Regenerate the pins after changing dependencies in pyproject.toml (the pins already there are
# kept where they still fit: `UPGRADE=--upgrade make lock` moves every package to its newest).
# requirements-dev.lock: the runtime, sim and dev, what `make install` and CI install.
# requirements.lock: a real cell's, the runtime and realsense, at the dev lock's versions.
# torch is in neither: see train-install.
LOCK := $(BIN)/uv pip compile pyproject.toml --quiet --generate-hashes --python-version 3.11 \
	--python-platform x86_64-unknown-linux-gnu $(UPGRADE)
lock: $(STAMP)
	$(LOCK) --extra sim --extra dev -o requirements-dev.lock
	$(LOCK) --extra realsense -c requirements-dev.lock -o requirements.lock

# torch's CPU build comes from pip (uv would fetch a multi-GB CUDA build). The pinned install
# above uses `uv pip install -r`, not `sync`, so it leaves torch in place.
train-install: $(STAMP)
	$(BIN)/python -m pip install --quiet torch==2.13.0

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis
