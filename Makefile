# Two entry points for a fresh machine: `make trace` (the main job) and `make test`.
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
STAMP   = $(VENV)/.installed

.PHONY: install trace test bench clean

$(STAMP): pyproject.toml plugins/no-oxidation-ode/pyproject.toml plugins/no-oxidation-kmc/pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e ".[test,dask]" -e plugins/no-oxidation-ode -e plugins/no-oxidation-kmc
	touch $(STAMP)

install: $(STAMP)

trace: $(STAMP)
	$(BIN)/coarseframe step no-oxidation-kmc --x 0.4920 --p 3.9617 --seed 1

test: $(STAMP)
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python benchmarks/kmc_step.py

clean:
	rm -rf $(VENV)
