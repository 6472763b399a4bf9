# The README's two commands: `make run` (default mission, headless) and `make test`.
# Both create .venv and install the project on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
export MUJOCO_GL ?= egl

.PHONY: run test test-all lint typecheck bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,cluster]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/hubo-drc run

test: $(STAMP)
	$(BIN)/python -m pytest -n 2 --dist worksteal -m "not slow" -q

# ruff, and mypy over the layers whose contracts others build on (files listed in pyproject's [tool.mypy]).
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

typecheck: $(STAMP)
	$(BIN)/mypy

test-all: $(STAMP)
	$(BIN)/python -m pytest -n 2 --dist worksteal -q --durations=15

# Writes benchmarks/RESULTS.md, a stamped section per benchmark; BENCH="can ik" runs only those.
BENCH ?=
bench: $(STAMP)
	$(BIN)/python -m benchmarks $(BENCH)

clean:
	rm -rf $(VENV) runs .pytest_cache
