# The two commands of the README: `make demo` and `make test`. Both build .venv from nothing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-quick lint typecheck bench bench-pytest check clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml setup.py
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/mgmpc run examples/robot.toml --json out/robot.json --plot out/
	@echo "figures and JSON written to out/"

# PYTHONDONTWRITEBYTECODE is emptied so that pytest's rewritten test modules and mgmpc's own
# bytecode are cached: otherwise every worker and every subprocess compiles them again
test: $(STAMP)
	PYTHONDONTWRITEBYTECODE= HYPOTHESIS_PROFILE=ci $(BIN)/python -m pytest -n 2 --dist worksteal --durations=15

# while you work: everything but the tests marked slow (docs/testing.md); `make test` runs all
test-quick: $(STAMP)
	PYTHONDONTWRITEBYTECODE= HYPOTHESIS_PROFILE=ci $(BIN)/python -m pytest -n 2 --dist worksteal --durations=15 -m "not slow"

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy framework plugins proofs

bench: $(STAMP)
	$(BIN)/mgmpc bench examples/robot.toml --baseline examples/robot_full.toml --json out/bench.json

bench-pytest: $(STAMP)
	$(BIN)/python -m pytest benchmarks -p no:randomly --benchmark-only --benchmark-json=out/step-bench.json

check: $(STAMP)
	$(BIN)/mgmpc check examples/robot.toml

clean:
	rm -rf $(VENV) out build dist *.egg-info
