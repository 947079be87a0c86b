# Two entry points for a fresh machine: `make trace` (the main job) and `make test`.
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
STAMP   = $(VENV)/.installed

.PHONY: install trace test bench clean

$(STAMP): pyproject.toml plugins/no-oxidation-ode/pyproject.toml plugins/no-oxidation-kmc/pyproject.toml \
		plugins/reaction-network/pyproject.toml \
		plugins/co-oxidation-ode/pyproject.toml plugins/co-oxidation-kmc/pyproject.toml \
		examples/cubic-plugin/pyproject.toml examples/tubular-reactor/pyproject.toml \
		examples/no-chain/pyproject.toml examples/components-plugin/pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e ".[test,dask]" -e plugins/no-oxidation-ode -e plugins/no-oxidation-kmc \
		-e plugins/reaction-network \
		-e plugins/co-oxidation-ode -e plugins/co-oxidation-kmc \
		-e examples/cubic-plugin -e examples/tubular-reactor \
		-e examples/no-chain -e examples/components-plugin
	touch $(STAMP)

install: $(STAMP)

trace: $(STAMP)
	mkdir -p out
	$(BIN)/coarseframe trace no-oxidation-kmc --seed 1 --out out/kmc-trace.mcap \
		--json out/kmc-branch.json --plot out/kmc-diagram.png \
		--plot-eigenvalues out/kmc-eigenvalues.png

test: $(STAMP)
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python -m pytest -m slow
	$(BIN)/python benchmarks/kmc_step.py
	$(BIN)/python benchmarks/parallel.py
	$(BIN)/python benchmarks/trace_kmc.py
	$(BIN)/python benchmarks/seed_study.py

clean:
	rm -rf $(VENV)
