# The two commands a user needs: `make run` and `make test`. Both build .venv from nothing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test bench install clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	$(BIN)/python -c 'from world.sensors import compile_kernels; compile_kernels()'
	touch $(STAMP)

install: $(STAMP)

run: $(STAMP)
	$(BIN)/vchain run --robots 6 --sim-hours 1 --out runs

# Lint (ruff), the import contracts (lint-imports, pyproject.toml) and the type check (mypy over world/ and
# robot_agent/), then the tests. mypy takes about ten seconds, so it runs beside pytest and speaks only if it fails.
# pytest runs on two worker processes (pytest-xdist), one per core of the 2-core machines: most of the suite's time is
# real processes waiting on each other. Every integration test has its own ports and namespace, so they can overlap.
test: $(STAMP)
	$(BIN)/ruff check --quiet .
	$(BIN)/lint-imports --no-logo --no-cache
	@$(BIN)/mypy > .mypy.log 2>&1 & mypy=$$!; \
	$(BIN)/python -m pytest -q -n 2; status=$$?; \
	if ! wait $$mypy; then cat .mypy.log; status=1; fi; rm -f .mypy.log; exit $$status

bench: $(STAMP)
	$(BIN)/vchain bench

clean:
	rm -rf $(VENV) runs .pytest_cache .mypy_cache .ruff_cache
