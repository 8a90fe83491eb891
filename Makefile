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

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/vchain bench

clean:
	rm -rf $(VENV) runs .pytest_cache
