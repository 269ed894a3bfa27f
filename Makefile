# pickpoint: `make run` starts the cell, `make test` checks it.
# Each target sets up what it needs (virtual environment, pinned install) when it is
# missing or out of date, and skips it when it is current.

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.pickpoint-installed
UV_VERSION := 0.13.14

.PHONY: run test test-slow lint format install lock train-install clean data table

SCENARIO ?= default
DATA ?= data/$(SCENARIO)

$(STAMP): pyproject.toml requirements.lock scripts/system-deps.sh
	@bash scripts/system-deps.sh
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	@$(BIN)/python -c 'import sys; assert sys.version_info[:2] == (3, 11), "pickpoint needs Python 3.11, got %s" % sys.version.split()[0]'
	$(BIN)/python -m pip install --quiet --disable-pip-version-check uv==$(UV_VERSION)
	$(BIN)/uv pip install --quiet --python $(BIN)/python -r requirements.lock
	$(BIN)/uv pip install --quiet --python $(BIN)/python --no-deps -e .
	$(BIN)/python -m localisation.jit
	@touch $@

install: $(STAMP)

run: $(STAMP)
	$(BIN)/pickpoint serve

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	MUJOCO_GL=egl $(BIN)/python -m pytest -q -m "not slow"

# The long runs that break the cell on purpose (schemathesis with hundreds of examples per
# operation, ...): CI runs them after `make test`.
test-slow: $(STAMP)
	MUJOCO_GL=egl $(BIN)/python -m pytest -q -m slow

# The paper's experiment: collect 48 fruit poses on the simulated cell, then Table I.
data: $(STAMP)
	MUJOCO_GL=egl $(BIN)/pickpoint collect --scenario $(SCENARIO) --poses 48 --out $(DATA)

table: $(STAMP)
	$(BIN)/pickpoint evaluate --data $(DATA) --json results/$(SCENARIO).json \
		--report results/$(SCENARIO).md

lint: $(STAMP)
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

# Regenerate the pins after changing dependencies in pyproject.toml.
lock: $(STAMP)
	$(BIN)/uv pip compile pyproject.toml --extra dev --python-version 3.11 \
		--python-platform x86_64-unknown-linux-gnu -o requirements.lock

# torch's CPU build comes from pip (uv would fetch a multi-GB CUDA build). The pinned install
# above uses `uv pip install -r`, not `sync`, so it leaves torch in place.
train-install: $(STAMP)
	$(BIN)/python -m pip install --quiet torch==2.13.0

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis
