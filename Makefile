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
test: $(STAMP)
	$(BIN)/ruff check --quiet .
	$(BIN)/lint-imports --no-logo --no-cache
	@$(BIN)/mypy > .mypy.log 2>&1 & mypy=$$!; \
	$(BIN)/python -m pytest -q; status=$$?; \
	if ! wait $$mypy; then cat .mypy.log; status=1; fi; rm -f .mypy.log; exit $$status

bench: $(STAMP)
	$(BIN)/vchain bench

clean:
	rm -rf $(VENV) runs .pytest_cache .mypy_cache .ruff_cache
